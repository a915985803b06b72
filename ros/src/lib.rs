//! ROS 2 plumbing shared by every `ppt node`: what `rclcpp` would give a C++ node, built on
//! `ros2-client`/RustDDS.
//!
//! - [`env`]: the DDS participant from `ROS_DOMAIN_ID`, `ROS_LOCALHOST_ONLY` and
//!   `ROS_AUTOMATIC_DISCOVERY_RANGE` (ros2-client reads none of them).
//! - [`args`]: `--ros-args` parsing (`-r from:=to`, `-r __node:=`, `-r __ns:=`, `-p n:=v`,
//!   `--params-file`), [`names`]: topic name resolution and remapping.
//! - [`params`]: typed parameters declared with defaults, overridden from YAML params files in
//!   the `node: {ros__parameters: {...}}` layout (with `/**` wildcards) and `-p`.
//! - [`qos`]: the reliable keep-last profiles the pipeline uses (`KeepAll` silently drops past
//!   64 samples in ros2-client, so it is never used).
//! - [`raw`]: topics carried as CDR bytes, so malformed payloads are counted instead of being
//!   dropped silently inside the middleware, and bags can be replayed without decoding.
//! - [`node`]: [`RosNode`], one DDS node per process with `/rosout`, parameter services and a
//!   periodic diagnostics line built from [`Diagnostics`].

#![deny(missing_docs)]

pub mod args;
pub mod diagnostics;
pub mod env;
mod error;
pub mod names;
pub mod node;
pub mod params;
pub mod qos;
pub mod raw;

pub use args::RosArgs;
pub use diagnostics::Diagnostics;
pub use env::{DiscoveryRange, RosEnv};
pub use error::RosError;
pub use node::{Incoming, RawPublisher, RosNode, SubId, TypedPublisher};
pub use params::{ParamDecl, ParamSet, ParameterValue};
