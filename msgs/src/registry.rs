//! Lookup of generated message types by ROS 2 interface name.
//!
//! Bag readers and writers use this to find the schema text, DDS name and hash of a type they
//! only know by name, and to recognise (and skip) types this crate does not define.

use crate::TypeInfo;

/// Metadata of the message type `ros_type` (`pkg/msg/Type`), if this crate generates it.
pub fn lookup(ros_type: &str) -> Option<TypeInfo> {
    crate::ALL_TYPES
        .binary_search_by(|info| info.ros_type.cmp(ros_type))
        .ok()
        .and_then(|i| crate::ALL_TYPES.get(i))
        .copied()
}

/// Every generated message type, sorted by ROS type name.
pub fn all() -> &'static [TypeInfo] {
    crate::ALL_TYPES
}
