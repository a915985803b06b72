//! `BagReader`: opens a rosbag2 directory (with or without `metadata.yaml`) or a single
//! `.mcap` file and exposes its topics, a `ros2 bag info`-style summary and its messages.

use std::path::{Path, PathBuf};

use crate::error::{BagError, Result};
use crate::info::BagInfo;
use crate::messages::Messages;
use crate::metadata::{BagMetadata, METADATA_FILE};
use crate::source::{index_file, Damage, FileIndex};

/// A topic as found in the bag's storage files.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicSummary {
    /// Topic name.
    pub name: String,
    /// ROS type name.
    pub ros_type: String,
    /// Message definition text stored with the type (schema data).
    pub definition: String,
    /// Schema encoding, `ros2msg` for rosbag2 bags.
    pub schema_encoding: String,
    /// Message serialization format, `cdr` for rosbag2 bags.
    pub serialization_format: String,
    /// Messages on this topic over all files.
    pub message_count: u64,
    /// Offered QoS profiles (YAML text) as recorded on the channel.
    pub offered_qos_profiles: String,
    /// `RIHS01_…` type hash, if recorded.
    pub type_hash: Option<String>,
}

/// An opened bag. Opening indexes every storage file (summary section, or a recovery scan for
/// files without one); reading happens in [`BagReader::messages`].
#[derive(Debug)]
pub struct BagReader {
    path: PathBuf,
    metadata: Option<BagMetadata>,
    files: Vec<FileIndex>,
}

impl BagReader {
    /// Opens a bag directory or a single `.mcap` file.
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref().to_path_buf();
        let (metadata, file_paths) = if path.is_dir() {
            let metadata = if path.join(METADATA_FILE).exists() {
                Some(BagMetadata::read(&path)?)
            } else {
                None
            };
            let files = storage_files(&path, metadata.as_ref())?;
            (metadata, files)
        } else if path.exists() {
            (None, vec![path.clone()])
        } else {
            return Err(BagError::Io {
                path,
                source: std::io::ErrorKind::NotFound.into(),
            });
        };
        let files = file_paths
            .iter()
            .map(|p| index_file(p))
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            path,
            metadata,
            files,
        })
    }

    /// The path the bag was opened from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Parsed `metadata.yaml`, when the bag directory has one.
    pub fn metadata(&self) -> Option<&BagMetadata> {
        self.metadata.as_ref()
    }

    /// Storage files, in bag order.
    pub fn files(&self) -> Vec<&Path> {
        self.files.iter().map(|f| f.path.as_path()).collect()
    }

    /// Problems found while opening (truncated or corrupt files), as errors. The same errors
    /// are yielded by [`BagReader::messages`] after every recoverable message.
    pub fn problems(&self) -> Vec<BagError> {
        self.files
            .iter()
            .flat_map(|f| f.damage.iter().map(Damage::to_error))
            .collect()
    }

    /// Topics over all files, in order of first appearance; counts are summed per topic name.
    pub fn topics(&self) -> Vec<TopicSummary> {
        let mut topics: Vec<TopicSummary> = Vec::new();
        for file in &self.files {
            for (id, ch) in &file.channels {
                let count = file.counts.get(id).copied().unwrap_or_default();
                if let Some(t) = topics.iter_mut().find(|t| *t.name == *ch.topic) {
                    t.message_count += count;
                    continue;
                }
                topics.push(TopicSummary {
                    name: ch.topic.to_string(),
                    ros_type: ch.ros_type.to_string(),
                    definition: ch.definition.clone(),
                    schema_encoding: ch.schema_encoding.clone(),
                    serialization_format: ch.message_encoding.clone(),
                    message_count: count,
                    offered_qos_profiles: ch.qos.clone(),
                    type_hash: ch.type_hash.clone(),
                });
            }
        }
        topics
    }

    /// What `ros2 bag info` prints about this bag (see the `Display` impl of [`BagInfo`]).
    pub fn info(&self) -> BagInfo {
        let ranges = self.files.iter().filter_map(|f| f.time_range);
        let start = ranges.clone().map(|r| r.0).min();
        let end = ranges.map(|r| r.1).max();
        let topics = self.topics();
        BagInfo {
            files: self
                .files
                .iter()
                .map(|f| {
                    f.path
                        .file_name()
                        .map(|n| n.to_string_lossy().into_owned())
                        .unwrap_or_default()
                })
                .collect(),
            bag_size: self.files.iter().map(|f| f.size).sum(),
            storage_id: "mcap".into(),
            ros_distro: self
                .metadata
                .as_ref()
                .map(|m| m.ros_distro.clone())
                .unwrap_or_default(),
            start_ns: start,
            end_ns: end,
            message_count: topics.iter().map(|t| t.message_count).sum(),
            topics,
        }
    }

    /// Messages on `topics` (empty: all topics) in log-time order across all files. Messages
    /// with equal log times keep file order.
    pub fn messages(&self, topics: &[&str]) -> Messages<'_> {
        Messages::new(&self.files, topics)
    }
}

/// Storage files of a bag directory: those listed in the metadata, in order and each once, then
/// the `.mcap` files a writer killed after its last metadata update left unlisted (split index
/// above every listed file's), by split index. Other unlisted `.mcap` files (a copy, another
/// bag's file) are left out with a warning; without a metadata file every `.mcap` is read.
fn storage_files(dir: &Path, metadata: Option<&BagMetadata>) -> Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = Vec::new();
    if let Some(meta) = metadata {
        for rel in &meta.relative_file_paths {
            let name = Path::new(rel).file_name().unwrap_or_default();
            let path = dir.join(name);
            if !path.is_file() {
                return Err(BagError::Io {
                    path,
                    source: std::io::Error::new(
                        std::io::ErrorKind::NotFound,
                        "listed in metadata.yaml but missing",
                    ),
                });
            }
            if files.contains(&path) {
                tracing::warn!(
                    "{} is listed twice in {}: read once",
                    path.display(),
                    dir.join(METADATA_FILE).display()
                );
                continue;
            }
            files.push(path);
        }
    }
    let last_listed = files.iter().filter_map(|p| split_index(p)).max();
    let mut extra = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(BagError::io(dir))? {
        let path = entry.map_err(BagError::io(dir))?.path();
        let is_mcap = path.extension().is_some_and(|e| e == "mcap");
        if !is_mcap || !path.is_file() || files.contains(&path) {
            continue;
        }
        let after_listed = match (metadata, split_index(&path), last_listed) {
            (None, _, _) => true,
            (Some(_), Some(i), Some(last)) => i > last,
            (Some(_), Some(_), None) => true,
            (Some(_), None, _) => false,
        };
        if after_listed {
            extra.push(path);
        } else {
            tracing::warn!(
                "{} is not listed in {} and is no later split of the bag: left out",
                path.display(),
                dir.join(METADATA_FILE).display()
            );
        }
    }
    extra.sort_by_key(|p| (split_index(p), p.clone()));
    files.extend(extra);
    if files.is_empty() {
        return Err(BagError::NoStorageFiles {
            path: dir.to_path_buf(),
        });
    }
    Ok(files)
}

/// `n` of a `<name>_<n>.mcap` split file (files without one sort first).
fn split_index(path: &Path) -> Option<u64> {
    let stem = path.file_stem()?.to_str()?;
    stem.rsplit_once('_')?.1.parse().ok()
}
