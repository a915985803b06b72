//! The QoS profiles of the pipeline. Everything is reliable keep-last with a configurable
//! depth: ros2-client's `KeepAll` silently drops past 64 samples, so it is never offered.

use std::time::Duration;

use ros2_client::qos::{Durability, History, Reliability, WhenFull};
use ros2_client::ros2::policy;
use ros2_client::QosProfile;

/// How long a reliable write may block when the history is full before it fails.
const MAX_BLOCKING: Duration = Duration::from_secs(1);

/// Reliable, volatile, keep-last `depth` (at least 1).
pub fn reliable(depth: usize) -> QosProfile {
    QosProfile {
        reliability: Reliability::Reliable {
            when_full: WhenFull::Wait(MAX_BLOCKING),
        },
        durability: Durability::Volatile,
        history: History::KeepLast {
            depth: depth.max(1),
        },
        ..QosProfile::publisher_default()
    }
}

/// Reliable, transient-local, keep-last `depth`: latched topics such as `/tf_static`, which
/// late joiners must still receive.
pub fn latched(depth: usize) -> QosProfile {
    QosProfile {
        durability: Durability::TransientLocal,
        ..reliable(depth)
    }
}

/// Whether a bag's recorded offered-QoS YAML says the topic was transient local.
pub fn is_latched_yaml(offered_qos_yaml: &str) -> bool {
    offered_qos_yaml.contains("transient_local")
}

/// The RustDDS policies of a profile (for entities created directly on the participant).
pub fn dds_policies(profile: &QosProfile) -> ros2_client::ros2::QosPolicies {
    profile.into()
}

/// The history depth of a profile's DDS policies, for reports and tests.
pub fn depth_of(profile: &QosProfile) -> Option<i32> {
    match dds_policies(profile).history() {
        Some(policy::History::KeepLast { depth }) => Some(depth),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn profiles_are_reliable_keep_last() {
        let q = reliable(250);
        assert_eq!(depth_of(&q), Some(250));
        assert!(matches!(q.reliability, Reliability::Reliable { .. }));
        assert_eq!(q.durability, Durability::Volatile);
        assert_eq!(depth_of(&reliable(0)), Some(1));
        assert_eq!(latched(1).durability, Durability::TransientLocal);
        assert!(is_latched_yaml("- durability: transient_local\n"));
        assert!(!is_latched_yaml("- durability: volatile\n"));
    }
}
