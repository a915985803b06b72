//! The DDS participant as ROS 2 would configure it from the environment. ros2-client reads no
//! `ROS_*` variable, so a node built on it would otherwise always join domain 0 on every
//! interface.

use std::net::{IpAddr, Ipv4Addr};

use rustdds::{DomainParticipant, DomainParticipantBuilder};

use crate::RosError;

/// How far discovery reaches (`ROS_AUTOMATIC_DISCOVERY_RANGE`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DiscoveryRange {
    /// Only participants on this host, over loopback.
    Localhost,
    /// Every interface (the ROS 2 default, `SUBNET`/`SYSTEM_DEFAULT`).
    Subnet,
}

/// The ROS 2 environment of a process.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RosEnv {
    /// `ROS_DOMAIN_ID` (default 0).
    pub domain_id: u16,
    /// Discovery range from `ROS_AUTOMATIC_DISCOVERY_RANGE`, or `ROS_LOCALHOST_ONLY=1`.
    pub range: DiscoveryRange,
}

/// Largest domain id whose RTPS ports fit in 16 bits with the default port mapping.
const MAX_DOMAIN_ID: u16 = 232;

impl RosEnv {
    /// Reads the process environment.
    pub fn from_env() -> Result<Self, RosError> {
        Self::from_lookup(|k| std::env::var(k).ok())
    }

    /// Reads the variables through `get` (the process environment in [`Self::from_env`]).
    ///
    /// `ROS_AUTOMATIC_DISCOVERY_RANGE` wins over the deprecated `ROS_LOCALHOST_ONLY` when both
    /// are set, as in ROS 2 Jazzy. `OFF` (no discovery at all) is rejected: a node that can
    /// reach nobody is a configuration mistake here.
    pub fn from_lookup(get: impl Fn(&str) -> Option<String>) -> Result<Self, RosError> {
        let domain_id = match get("ROS_DOMAIN_ID").filter(|v| !v.trim().is_empty()) {
            None => 0,
            Some(v) => match v.trim().parse::<u16>() {
                Ok(id) if id <= MAX_DOMAIN_ID => id,
                _ => {
                    return Err(RosError::Env {
                        var: "ROS_DOMAIN_ID",
                        value: v,
                        reason: format!("expected an integer 0..={MAX_DOMAIN_ID}"),
                    })
                }
            },
        };
        let localhost_only = get("ROS_LOCALHOST_ONLY").is_some_and(|v| v.trim() == "1");
        let range = match get("ROS_AUTOMATIC_DISCOVERY_RANGE").filter(|v| !v.trim().is_empty()) {
            None => {
                if localhost_only {
                    DiscoveryRange::Localhost
                } else {
                    DiscoveryRange::Subnet
                }
            }
            Some(v) => match v.trim().to_ascii_uppercase().as_str() {
                "LOCALHOST" => DiscoveryRange::Localhost,
                "SUBNET" | "SYSTEM_DEFAULT" => DiscoveryRange::Subnet,
                other => {
                    return Err(RosError::Env {
                        var: "ROS_AUTOMATIC_DISCOVERY_RANGE",
                        value: v.clone(),
                        reason: format!(
                            "{other:?} is not supported (use LOCALHOST, SUBNET or SYSTEM_DEFAULT)"
                        ),
                    })
                }
            },
        };
        Ok(Self { domain_id, range })
    }

    /// The interface addresses discovery and data are restricted to (`None`: all).
    pub fn only_networks(&self) -> Option<Vec<IpAddr>> {
        match self.range {
            DiscoveryRange::Localhost => Some(vec![IpAddr::V4(Ipv4Addr::LOCALHOST)]),
            DiscoveryRange::Subnet => None,
        }
    }

    /// Builds the DDS participant for this environment.
    pub fn participant(&self) -> Result<DomainParticipant, RosError> {
        let mut builder = DomainParticipantBuilder::new(self.domain_id);
        if let Some(nets) = self.only_networks() {
            builder = builder.with_only_networks(nets);
        }
        builder
            .build()
            .map_err(|e| RosError::dds(format!("participant in domain {}", self.domain_id), e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env(vars: &[(&str, &str)]) -> Result<RosEnv, RosError> {
        let vars: Vec<(String, String)> = vars
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        RosEnv::from_lookup(|k| vars.iter().find(|(n, _)| n == k).map(|(_, v)| v.clone()))
    }

    #[test]
    fn defaults_are_domain_zero_on_the_subnet() {
        let e = env(&[]).unwrap();
        assert_eq!(e.domain_id, 0);
        assert_eq!(e.range, DiscoveryRange::Subnet);
        assert_eq!(e.only_networks(), None);
    }

    #[test]
    fn domain_and_localhost_variables_are_honoured() {
        let e = env(&[("ROS_DOMAIN_ID", "42"), ("ROS_LOCALHOST_ONLY", "1")]).unwrap();
        assert_eq!(e.domain_id, 42);
        assert_eq!(e.range, DiscoveryRange::Localhost);
        assert_eq!(
            e.only_networks(),
            Some(vec![IpAddr::V4(Ipv4Addr::LOCALHOST)])
        );
        let e = env(&[("ROS_AUTOMATIC_DISCOVERY_RANGE", "localhost")]).unwrap();
        assert_eq!(e.range, DiscoveryRange::Localhost);
        // The new variable wins over the deprecated one.
        let e = env(&[
            ("ROS_LOCALHOST_ONLY", "1"),
            ("ROS_AUTOMATIC_DISCOVERY_RANGE", "SUBNET"),
        ])
        .unwrap();
        assert_eq!(e.range, DiscoveryRange::Subnet);
    }

    #[test]
    fn bad_values_are_rejected_with_the_variable_name() {
        for (k, v) in [
            ("ROS_DOMAIN_ID", "233"),
            ("ROS_DOMAIN_ID", "x"),
            ("ROS_AUTOMATIC_DISCOVERY_RANGE", "OFF"),
        ] {
            let err = env(&[(k, v)]).unwrap_err().to_string();
            assert!(err.contains(k), "{err}");
        }
    }
}
