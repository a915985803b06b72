//! The [`RosMessage`] trait and the static metadata every generated message carries.

use std::fmt::Debug;

use serde::de::DeserializeOwned;
use serde::Serialize;

/// Static description of one message type, shared by [`RosMessage`] and the
/// [`registry`](crate::registry) so bag tools can list, record or skip types by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TypeInfo {
    /// ROS 2 interface name, e.g. `vision_msgs/msg/Detection3DArray`.
    pub ros_type: &'static str,
    /// rosbag2 `ros2msg` schema text: the `.msg` text followed by every dependency, each
    /// after a line of 80 `=` and `MSG: pkg/Type`, in rosbag2's order.
    pub definition: &'static str,
    /// DDS topic type name, e.g. `vision_msgs::msg::dds_::Detection3DArray_`.
    pub dds_type_name: &'static str,
    /// RIHS01 type-description hash, `RIHS01_<64 hex>`, as ROS 2 Iron+ computes it.
    pub type_hash: &'static str,
    /// The struct's fields in wire order, as declared in the `.msg` file.
    pub fields: &'static [FieldInfo],
}

/// One field of a generated struct, mirroring its `.msg` declaration.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FieldInfo {
    /// Field name exactly as in the `.msg` file (Rust keywords are raw identifiers in code).
    pub name: &'static str,
    /// Type exactly as written in the `.msg` file, e.g. `geometry_msgs/Pose[]`, `float64[36]`.
    pub msg_type: &'static str,
    /// Rust type of the struct field, e.g. `::std::vec::Vec<crate::geometry_msgs::Pose>`.
    pub rust_type: &'static str,
    /// Default value text from the `.msg` file, if it declares one.
    pub default_value: Option<&'static str>,
}

/// Implemented by every generated message type: what a ROS 2 publisher, subscriber or bag
/// writer needs to know about the type besides its serde (CDR) representation.
pub trait RosMessage:
    Serialize + DeserializeOwned + Clone + Debug + Default + PartialEq + Send + 'static
{
    /// ROS 2 interface name, e.g. `vision_msgs/msg/Detection3DArray`.
    const ROS_TYPE: &'static str;

    /// All static metadata of the type.
    const INFO: TypeInfo;

    /// rosbag2 `ros2msg` schema text with all dependencies (see [`TypeInfo::definition`]).
    fn definition() -> &'static str {
        Self::INFO.definition
    }

    /// DDS topic type name, e.g. `vision_msgs::msg::dds_::Detection3DArray_`.
    fn dds_type_name() -> &'static str {
        Self::INFO.dds_type_name
    }

    /// RIHS01 type-description hash (see [`TypeInfo::type_hash`]).
    fn type_hash() -> &'static str {
        Self::INFO.type_hash
    }

    /// Fields in wire order (see [`TypeInfo::fields`]).
    fn fields() -> &'static [FieldInfo] {
        Self::INFO.fields
    }
}
