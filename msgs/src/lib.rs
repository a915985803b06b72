//! ROS 2 wire types for ppt-ros, generated at build time from `.msg` files, with CDR
//! encoding byte-identical to what ROS 2 middlewares and rosbag2 produce.
//!
//! # Layout
//!
//! - `msgs/msg/<package>/<Type>.msg` — the single source of truth: upstream ROS 2 definitions
//!   (copied verbatim from `shared/ros_msgs`; licences in `msgs/licenses/`). `sensor_msgs`
//!   (CameraInfo, RegionOfInterest, CompressedImage), which `shared/ros_msgs` lacks, has the upstream fields with
//!   shortened comments; `tests/rosbags_interop.rs` checks its encoding and RIHS01 hash against
//!   rosbags' own definitions.
//! - `msgs/build/` — our own small generator (`build.rs`): `parse.rs` reads `.msg` files,
//!   `definition.rs` builds the rosbag2 schema text, `hash.rs` the RIHS01 hash, and
//!   `emit.rs` writes `$OUT_DIR/generated.rs`, included below.
//! - One module per ROS package, one struct per message, e.g. [`std_msgs::Header`],
//!   [`vision_msgs::Detection3DArray`], [`builtin_interfaces::Time`] `{ sec: i32, nanosec: u32 }`.
//!   Field names are the `.msg` names (keywords as raw identifiers, e.g. `r#type`), in wire
//!   order. `.msg` constants are associated consts (`ObjectClassification::PEDESTRIAN == 7`).
//!   `Default` honours `.msg` defaults (`Quaternion::default().w == 1.0`).
//! - Type mapping: `bool`→`bool`, `byte`/`char`/`uint8`→`u8`, `intN`/`uintN`→`iN`/`uN`,
//!   `float32/64`→`f32/f64`, `string`/`string<=N`→`String`, `T[N]`→`[T; N]` (serde-big-array
//!   above 32), `T[]`/`T[<=N]`→`Vec<T>` (bounds are recorded in [`FieldInfo`], not enforced).
//!   A message without fields gets rosidl's `structure_needs_at_least_one_member: u8`, so it
//!   serialises to one byte as in ROS 2.
//! - [`RosMessage`] gives each type its ROS name, rosbag2 schema text, DDS type name and
//!   RIHS01 hash; [`registry`] finds the same [`TypeInfo`] by name; [`for_each_message!`]
//!   expands a macro once per type.
//! - [`cdr`] encodes/decodes XCDR1 with the encapsulation header; [`retime`] shifts every
//!   `builtin_interfaces/Time` of an encoded message in place.
//! - Tests: `tests/fixtures/msg` is a test-only package that exercises generator features
//!   the real messages do not use; `tests/rosbags_interop.rs` checks every type against the
//!   independent Python `rosbags` (byte-identical re-encoding, same RIHS01).
//!
//! # Known limits
//!
//! - Bounds of `T[<=N]` and `string<=N` are not checked when encoding.
//! - The decoder (cdr-encoding) accepts a string whose last byte is not NUL, dropping that byte.
//! - `wstring` fields are rejected by the generator (none of the shipped messages use them).
//! - RIHS01 treats `.msg` `char` as `uint8`, as rosidl does; `rosbags` differs for
//!   `std_msgs/msg/Char` only.
//!
//! ```
//! use ppt_msgs::{cdr, std_msgs::Header, builtin_interfaces::Time, RosMessage};
//!
//! let header = Header { stamp: Time { sec: 1, nanosec: 2 }, frame_id: "map".into() };
//! let bytes = cdr::to_bytes(&header)?;
//! assert_eq!(cdr::from_bytes::<Header>(&bytes)?, header);
//! assert_eq!(Header::ROS_TYPE, "std_msgs/msg/Header");
//! assert!(ppt_msgs::registry::lookup("std_msgs/msg/Header").is_some());
//! # Ok::<(), ppt_msgs::cdr::CdrError>(())
//! ```

#![deny(missing_docs)]

pub mod cdr;
mod message;
pub mod registry;
pub mod retime;

pub use message::{FieldInfo, RosMessage, TypeInfo};

include!(concat!(env!("OUT_DIR"), "/generated.rs"));
