//! `ppt-rosbag`: read and write rosbag2 bags stored as MCAP, without a ROS install.
//!
//! Bags written here open in `ros2 bag` (jazzy) and the Python `rosbags` library: a directory
//! with `<name>_<n>.mcap` files (profile `ros2`, `ros2msg` schemas, `cdr` messages, zstd
//! chunks with indexes and summary) and a version-9 `metadata.yaml`. The crate deals only in
//! topics, type names, schema text and raw CDR bytes; message types live elsewhere.
//!
//! Reading uses the MCAP summary and chunk indexes so one topic can be read without
//! decompressing chunks of other topics, and falls back to a linear scan for files whose
//! writer was killed. Damaged input yields errors naming the file and byte offset, never a
//! panic.

#![deny(missing_docs)]

mod chunk;
mod error;
mod info;
mod messages;
pub mod metadata;
mod reader;
mod sink;
mod source;
mod topic;
mod writer;

pub use error::{BagError, Result};
pub use info::BagInfo;
pub use messages::{Messages, RawMessage};
pub use reader::{BagReader, TopicSummary};
pub use topic::{TopicId, TopicInfo, DEFAULT_QOS_YAML};
pub use writer::{BagSummary, BagWriter, ChunkCompression, WriterOptions};
