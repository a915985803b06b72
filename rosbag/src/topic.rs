//! Description of a topic as the writer registers it: the bag layer only knows names, type
//! names, schema text and raw CDR bytes, so message crates stay independent of storage.

/// Default offered QoS profile (reliable, volatile, keep-last 10, infinite durations) in the
/// rosbag2 v9 YAML layout; used when a topic gives none so `ros2 bag play` has a profile to
/// offer.
pub const DEFAULT_QOS_YAML: &str = "\
- history: keep_last
  depth: 10
  reliability: reliable
  durability: volatile
  deadline:
    sec: 9223372036
    nsec: 854775807
  lifespan:
    sec: 9223372036
    nsec: 854775807
  liveliness: automatic
  liveliness_lease_duration:
    sec: 9223372036
    nsec: 854775807
  avoid_ros_namespace_conventions: false
";

/// A topic to record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicInfo {
    /// Topic name, e.g. `/perception/objects`.
    pub name: String,
    /// ROS type name, e.g. `std_msgs/msg/String`.
    pub ros_type: String,
    /// Full `ros2msg` definition text including dependencies (rosbag2's concatenated format,
    /// dependencies separated by `====…` lines and `MSG: pkg/Type` headers).
    pub definition: String,
    /// `RIHS01_…` type description hash, if known.
    pub type_hash: Option<String>,
    /// Offered QoS profiles as a YAML list in the rosbag2 v9 layout; `None` uses
    /// [`DEFAULT_QOS_YAML`], `Some("")` records no profile.
    pub qos: Option<String>,
}

impl TopicInfo {
    /// A topic with the default QoS profile and no type hash.
    pub fn new(
        name: impl Into<String>,
        ros_type: impl Into<String>,
        definition: impl Into<String>,
    ) -> Self {
        Self {
            name: name.into(),
            ros_type: ros_type.into(),
            definition: definition.into(),
            type_hash: None,
            qos: None,
        }
    }
}

/// Handle for a topic registered with a `BagWriter`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct TopicId(pub(crate) usize);
