//! `metadata.yaml` of a rosbag2 directory, in the layout of rosbag2 metadata version 9 (ROS 2
//! jazzy). `ros2 bag` and the `rosbags` Python reader locate the storage files and topics
//! through it, so field names and nesting must match exactly.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{BagError, Result};

/// File name of the metadata inside a bag directory.
pub const METADATA_FILE: &str = "metadata.yaml";

/// Metadata version this crate writes (rosbag2 jazzy).
pub const METADATA_VERSION: u32 = 9;

/// Top-level document: everything sits under one key.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MetadataFile {
    /// The bag description.
    pub rosbag2_bagfile_information: BagMetadata,
}

/// Description of a whole bag, as rosbag2 stores it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BagMetadata {
    /// Metadata format version (9 when written here).
    pub version: u32,
    /// Storage plugin; always `mcap` for bags written here.
    pub storage_identifier: String,
    /// Time between the first and last message.
    pub duration: Duration,
    /// Log time of the first message.
    pub starting_time: StartingTime,
    /// Number of messages over all files.
    pub message_count: u64,
    /// Topics and their message counts.
    #[serde(default)]
    pub topics_with_message_count: Vec<TopicWithMessageCount>,
    /// rosbag2 file/message compression format (empty: none; MCAP chunk compression is separate).
    #[serde(default)]
    pub compression_format: String,
    /// rosbag2 compression mode (empty: none).
    #[serde(default)]
    pub compression_mode: String,
    /// Storage files, relative to the bag directory.
    #[serde(default)]
    pub relative_file_paths: Vec<String>,
    /// Per-file statistics.
    #[serde(default)]
    pub files: Vec<FileInformation>,
    /// Free-form user data (`~` when empty, as rosbag2 writes it).
    #[serde(default)]
    pub custom_data: Option<BTreeMap<String, String>>,
    /// ROS distribution the bag was written for.
    #[serde(default)]
    pub ros_distro: String,
}

/// A duration in nanoseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Duration {
    /// Nanoseconds.
    pub nanoseconds: u64,
}

/// A time point in nanoseconds since the Unix epoch.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct StartingTime {
    /// Nanoseconds since the epoch.
    pub nanoseconds_since_epoch: u64,
}

/// One topic entry of the metadata.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TopicWithMessageCount {
    /// Topic description.
    pub topic_metadata: TopicMetadata,
    /// Messages recorded on it.
    pub message_count: u64,
}

/// Topic description as rosbag2 stores it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TopicMetadata {
    /// Topic name, e.g. `/detections`.
    pub name: String,
    /// ROS type, e.g. `std_msgs/msg/String`.
    #[serde(rename = "type")]
    pub ros_type: String,
    /// Always `cdr` here.
    pub serialization_format: String,
    /// QoS profiles of the publishers: a YAML list in version 9, a YAML string in older versions.
    #[serde(default = "empty_list")]
    pub offered_qos_profiles: serde_yaml::Value,
    /// `RIHS01_…` type hash, empty when unknown.
    #[serde(default)]
    pub type_description_hash: String,
}

fn empty_list() -> serde_yaml::Value {
    serde_yaml::Value::Sequence(Vec::new())
}

/// Per-file statistics.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FileInformation {
    /// File name relative to the bag directory.
    pub path: String,
    /// Log time of the file's first message.
    pub starting_time: StartingTime,
    /// Time between the file's first and last message.
    pub duration: Duration,
    /// Messages in the file.
    pub message_count: u64,
}

impl BagMetadata {
    /// Reads and parses `dir/metadata.yaml`.
    pub fn read(dir: &Path) -> Result<Self> {
        let path = dir.join(METADATA_FILE);
        let text = std::fs::read_to_string(&path).map_err(BagError::io(&path))?;
        let file: MetadataFile =
            serde_yaml::from_str(&text).map_err(|source| BagError::Metadata { path, source })?;
        Ok(file.rosbag2_bagfile_information)
    }

    /// Writes `dir/metadata.yaml` atomically (temporary file + rename), so a crash never leaves
    /// a half-written metadata file behind.
    pub fn write(&self, dir: &Path) -> Result<()> {
        let path = dir.join(METADATA_FILE);
        let doc = MetadataFile {
            rosbag2_bagfile_information: self.clone(),
        };
        let text = serde_yaml::to_string(&doc).map_err(|source| BagError::Metadata {
            path: path.clone(),
            source,
        })?;
        let tmp = dir.join(format!("{METADATA_FILE}.tmp"));
        std::fs::write(&tmp, text).map_err(BagError::io(&tmp))?;
        std::fs::rename(&tmp, &path).map_err(BagError::io(&path))
    }
}

/// Renders QoS profiles for an MCAP channel's `offered_qos_profiles` entry: metadata.yaml v9
/// keeps a YAML list, the channel metadata keeps the same list as YAML text.
pub(crate) fn qos_to_text(value: &serde_yaml::Value) -> String {
    match value {
        serde_yaml::Value::String(s) => s.clone(),
        serde_yaml::Value::Sequence(items) if items.is_empty() => String::new(),
        other => serde_yaml::to_string(other).unwrap_or_default(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_through_yaml_with_rosbag2_key_names() {
        let meta = BagMetadata {
            version: METADATA_VERSION,
            storage_identifier: "mcap".into(),
            duration: Duration { nanoseconds: 5 },
            starting_time: StartingTime {
                nanoseconds_since_epoch: 7,
            },
            message_count: 2,
            topics_with_message_count: vec![TopicWithMessageCount {
                topic_metadata: TopicMetadata {
                    name: "/a".into(),
                    ros_type: "std_msgs/msg/String".into(),
                    serialization_format: "cdr".into(),
                    offered_qos_profiles: empty_list(),
                    type_description_hash: String::new(),
                },
                message_count: 2,
            }],
            compression_format: String::new(),
            compression_mode: String::new(),
            relative_file_paths: vec!["b_0.mcap".into()],
            files: vec![],
            custom_data: None,
            ros_distro: "jazzy".into(),
        };
        let dir = tempfile::tempdir().unwrap();
        meta.write(dir.path()).unwrap();
        let text = std::fs::read_to_string(dir.path().join(METADATA_FILE)).unwrap();
        assert!(text.starts_with("rosbag2_bagfile_information:\n  version: 9\n"));
        assert!(text.contains("    type: std_msgs/msg/String\n"));
        assert!(text.contains("nanoseconds_since_epoch: 7"));
        let back = BagMetadata::read(dir.path()).unwrap();
        assert_eq!(back.topics_with_message_count[0].topic_metadata.name, "/a");
        assert_eq!(back.message_count, 2);
        assert!(!dir.path().join("metadata.yaml.tmp").exists());
    }

    #[test]
    fn qos_text_of_empty_list_is_empty() {
        assert_eq!(qos_to_text(&empty_list()), "");
        let v: serde_yaml::Value = serde_yaml::from_str("- depth: 10").unwrap();
        assert_eq!(qos_to_text(&v), "- depth: 10\n");
    }
}
