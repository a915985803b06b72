//! `BagWriter`: records raw CDR messages into a rosbag2 directory of MCAP files
//! (`<dir>/<dirname>_<n>.mcap` plus `metadata.yaml`), splitting files by size.

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use mcap::records::{MessageHeader, Metadata};

use crate::error::{BagError, Result};
use crate::metadata::{
    qos_to_text, BagMetadata, FileInformation, StartingTime, TopicMetadata, TopicWithMessageCount,
    METADATA_VERSION,
};
use crate::sink::SizedFile;
use crate::topic::{TopicId, TopicInfo, DEFAULT_QOS_YAML};

/// Compression applied to MCAP chunks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChunkCompression {
    /// zstd, what `ros2 bag record -s mcap` uses by default.
    Zstd,
    /// Uncompressed chunks.
    None,
}

/// How a bag is written.
#[derive(Debug, Clone)]
pub struct WriterOptions {
    /// Chunk compression.
    pub compression: ChunkCompression,
    /// Target uncompressed chunk size in bytes; a chunk is closed (and becomes readable after a
    /// crash) once it grows past this.
    pub chunk_size: u64,
    /// Start a new `.mcap` file before writing a message once the current file exceeds this
    /// many bytes (`None`: never split).
    pub max_file_size: Option<u64>,
    /// Close the open chunk when it has been open this long (wall clock), so slow live streams
    /// are committed to disk progressively. `None`: only close chunks by size.
    pub max_chunk_interval: Option<Duration>,
    /// `ros_distro` written to the metadata.
    pub ros_distro: String,
    /// `custom_data` written to the metadata.
    pub custom_data: BTreeMap<String, String>,
}

impl Default for WriterOptions {
    fn default() -> Self {
        Self {
            compression: ChunkCompression::Zstd,
            chunk_size: 1024 * 1024,
            max_file_size: None,
            max_chunk_interval: Some(Duration::from_secs(1)),
            ros_distro: "jazzy".into(),
            custom_data: BTreeMap::new(),
        }
    }
}

/// What a finished bag contains.
#[derive(Debug, Clone)]
pub struct BagSummary {
    /// Bag directory.
    pub dir: PathBuf,
    /// Storage files, in order.
    pub files: Vec<PathBuf>,
    /// The metadata written to `metadata.yaml` (counts, times, topics).
    pub metadata: BagMetadata,
}

struct TopicEntry {
    info: TopicInfo,
    qos: serde_yaml::Value,
    count: u64,
}

#[derive(Clone)]
struct FileStats {
    name: String,
    start: u64,
    end: u64,
    count: u64,
}

struct OpenFile {
    mcap: mcap::Writer<SizedFile>,
    path: PathBuf,
    size: Arc<AtomicU64>,
    channels: Vec<u16>,
    stats: FileStats,
}

/// Writes a rosbag2 bag. Call [`BagWriter::finish`]; dropping an unfinished writer finishes it
/// on a best-effort basis, ignoring errors.
pub struct BagWriter {
    dir: PathBuf,
    stem: String,
    options: WriterOptions,
    topics: Vec<TopicEntry>,
    current: Option<OpenFile>,
    closed: Vec<FileStats>,
    chunk_opened: Instant,
}

impl BagWriter {
    /// Creates the bag directory `dir` (which must not exist or be empty) and its first file.
    pub fn create(dir: impl AsRef<Path>, options: WriterOptions) -> Result<Self> {
        let dir = dir.as_ref().to_path_buf();
        if dir.exists() {
            let mut entries = std::fs::read_dir(&dir).map_err(BagError::io(&dir))?;
            if entries.next().is_some() {
                return Err(BagError::DirectoryNotEmpty { path: dir });
            }
        }
        std::fs::create_dir_all(&dir).map_err(BagError::io(&dir))?;
        let stem = dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "bag".to_string());
        let mut writer = Self {
            dir,
            stem,
            options,
            topics: Vec::new(),
            current: None,
            closed: Vec::new(),
            chunk_opened: Instant::now(),
        };
        writer.current = Some(writer.open_file(0)?);
        writer.metadata().write(&writer.dir)?;
        Ok(writer)
    }

    /// Registers a topic (idempotent for an identical registration) and returns its handle.
    pub fn add_topic(&mut self, topic: &TopicInfo) -> Result<TopicId> {
        if let Some(pos) = self.topics.iter().position(|t| t.info.name == topic.name) {
            let existing = &self.topics[pos].info;
            if existing == topic {
                return Ok(TopicId(pos));
            }
            return Err(BagError::ConflictingTopic {
                topic: topic.name.clone(),
                existing: existing.ros_type.clone(),
                requested: topic.ros_type.clone(),
            });
        }
        let qos_yaml = topic.qos.as_deref().unwrap_or(DEFAULT_QOS_YAML);
        let qos = if qos_yaml.trim().is_empty() {
            serde_yaml::Value::Sequence(Vec::new())
        } else {
            serde_yaml::from_str(qos_yaml).map_err(|source| BagError::InvalidQos {
                topic: topic.name.clone(),
                source,
            })?
        };
        let entry = TopicEntry {
            info: topic.clone(),
            qos,
            count: 0,
        };
        let file = self.open_mut()?;
        let channel = register_topic(file, &entry)?;
        file.channels.push(channel);
        self.topics.push(entry);
        Ok(TopicId(self.topics.len() - 1))
    }

    /// Writes one message; `log_time_ns` is used as both log and publish time.
    pub fn write(&mut self, topic: TopicId, log_time_ns: u64, cdr: &[u8]) -> Result<()> {
        if topic.0 >= self.topics.len() {
            return Err(BagError::UnknownTopic(topic.0));
        }
        if self.should_split()? {
            self.split()?;
        }
        let interval = self.options.max_chunk_interval;
        let chunk_opened = self.chunk_opened;
        let sequence = self
            .topics
            .get(topic.0)
            .map(|t| t.count as u32)
            .unwrap_or_default();
        let file = self.open_mut()?;
        let channel_id = *file
            .channels
            .get(topic.0)
            .ok_or(BagError::UnknownTopic(topic.0))?;
        let header = MessageHeader {
            channel_id,
            sequence,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        file.mcap
            .write_to_known_channel(&header, cdr)
            .map_err(|source| mcap_error(file, source))?;
        let stats = &mut file.stats;
        if stats.count == 0 {
            stats.start = log_time_ns;
            stats.end = log_time_ns;
        } else {
            stats.start = stats.start.min(log_time_ns);
            stats.end = stats.end.max(log_time_ns);
        }
        stats.count += 1;
        if let Some(entry) = self.topics.get_mut(topic.0) {
            entry.count += 1;
        }
        if interval.is_some_and(|i| chunk_opened.elapsed() >= i) {
            self.flush_chunk()?;
        }
        Ok(())
    }

    /// Closes the open chunk so everything written so far survives a crash, and refreshes
    /// `metadata.yaml`.
    pub fn flush(&mut self) -> Result<()> {
        self.flush_chunk()?;
        self.metadata().write(&self.dir)
    }

    /// Finishes the last file (summary, indexes, footer) and writes the final `metadata.yaml`.
    pub fn finish(mut self) -> Result<BagSummary> {
        self.finish_inner()
    }

    /// Bag directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    fn finish_inner(&mut self) -> Result<BagSummary> {
        let dir = self.dir.clone();
        let mut file = self
            .current
            .take()
            .ok_or(BagError::Finished { path: dir })?;
        file.mcap
            .finish()
            .map_err(|source| mcap_error(&file, source))?;
        self.closed.push(file.stats.clone());
        let metadata = self.metadata();
        metadata.write(&self.dir)?;
        Ok(BagSummary {
            dir: self.dir.clone(),
            files: self.closed.iter().map(|f| self.dir.join(&f.name)).collect(),
            metadata,
        })
    }

    fn flush_chunk(&mut self) -> Result<()> {
        self.chunk_opened = Instant::now();
        let file = self.open_mut()?;
        file.mcap.flush().map_err(|source| mcap_error(file, source))
    }

    fn open_mut(&mut self) -> Result<&mut OpenFile> {
        let dir = &self.dir;
        self.current
            .as_mut()
            .ok_or_else(|| BagError::Finished { path: dir.clone() })
    }

    fn should_split(&self) -> Result<bool> {
        let file = self.current.as_ref().ok_or_else(|| BagError::Finished {
            path: self.dir.clone(),
        })?;
        Ok(match self.options.max_file_size {
            Some(max) => file.stats.count > 0 && file.size.load(Ordering::Relaxed) >= max,
            None => false,
        })
    }

    fn split(&mut self) -> Result<()> {
        let dir = self.dir.clone();
        let mut file = self
            .current
            .take()
            .ok_or(BagError::Finished { path: dir })?;
        file.mcap
            .finish()
            .map_err(|source| mcap_error(&file, source))?;
        self.closed.push(file.stats.clone());
        drop(file);
        let mut next = self.open_file(self.closed.len())?;
        for entry in &self.topics {
            let channel = register_topic(&mut next, entry)?;
            next.channels.push(channel);
        }
        self.current = Some(next);
        self.chunk_opened = Instant::now();
        self.metadata().write(&self.dir)
    }

    fn open_file(&self, index: usize) -> Result<OpenFile> {
        let name = format!("{}_{index}.mcap", self.stem);
        let path = self.dir.join(&name);
        let file = File::create_new(&path).map_err(BagError::io(&path))?;
        let sink = SizedFile::new(file);
        let size = sink.size_counter();
        let compression = match self.options.compression {
            ChunkCompression::Zstd => Some(mcap::Compression::Zstd),
            ChunkCompression::None => None,
        };
        let options = mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("ppt-rosbag/", env!("CARGO_PKG_VERSION")))
            .compression(compression)
            .chunk_size(Some(self.options.chunk_size));
        let mcap = options.create(sink).map_err(|source| BagError::Mcap {
            path: path.clone(),
            offset: 0,
            source,
        })?;
        let mut file = OpenFile {
            mcap,
            path,
            size,
            channels: Vec::new(),
            stats: FileStats {
                name,
                start: 0,
                end: 0,
                count: 0,
            },
        };
        let distro = Metadata {
            name: "rosbag2".into(),
            metadata: BTreeMap::from([("ROS_DISTRO".to_string(), self.options.ros_distro.clone())]),
        };
        file.mcap
            .write_metadata(&distro)
            .map_err(|source| mcap_error(&file, source))?;
        Ok(file)
    }

    fn metadata(&self) -> BagMetadata {
        let files: Vec<FileStats> = self
            .closed
            .iter()
            .chain(self.current.as_ref().map(|f| &f.stats))
            .cloned()
            .collect();
        let with_messages = || files.iter().filter(|f| f.count > 0);
        let start = with_messages().map(|f| f.start).min().unwrap_or(0);
        let end = with_messages().map(|f| f.end).max().unwrap_or(0);
        BagMetadata {
            version: METADATA_VERSION,
            storage_identifier: "mcap".into(),
            duration: crate::metadata::Duration {
                nanoseconds: end.saturating_sub(start),
            },
            starting_time: StartingTime {
                nanoseconds_since_epoch: start,
            },
            message_count: files.iter().map(|f| f.count).sum(),
            topics_with_message_count: self
                .topics
                .iter()
                .map(|t| TopicWithMessageCount {
                    topic_metadata: TopicMetadata {
                        name: t.info.name.clone(),
                        ros_type: t.info.ros_type.clone(),
                        serialization_format: "cdr".into(),
                        offered_qos_profiles: t.qos.clone(),
                        type_description_hash: t.info.type_hash.clone().unwrap_or_default(),
                    },
                    message_count: t.count,
                })
                .collect(),
            compression_format: String::new(),
            compression_mode: String::new(),
            relative_file_paths: files.iter().map(|f| f.name.clone()).collect(),
            files: files
                .iter()
                .map(|f| FileInformation {
                    path: f.name.clone(),
                    starting_time: StartingTime {
                        nanoseconds_since_epoch: f.start,
                    },
                    duration: crate::metadata::Duration {
                        nanoseconds: f.end.saturating_sub(f.start),
                    },
                    message_count: f.count,
                })
                .collect(),
            custom_data: (!self.options.custom_data.is_empty())
                .then(|| self.options.custom_data.clone()),
            ros_distro: self.options.ros_distro.clone(),
        }
    }
}

impl Drop for BagWriter {
    fn drop(&mut self) {
        if self.current.is_some() {
            // Best effort: Drop cannot report errors; `finish` is the checked path.
            let _ = self.finish_inner();
        }
    }
}

/// Adds the schema and channel of `entry` to one MCAP file, in the form rosbag2 writes them.
fn register_topic(file: &mut OpenFile, entry: &TopicEntry) -> Result<u16> {
    let info = &entry.info;
    let schema = file
        .mcap
        .add_schema(&info.ros_type, "ros2msg", info.definition.as_bytes())
        .map_err(|source| mcap_error(file, source))?;
    let mut metadata = BTreeMap::new();
    metadata.insert("offered_qos_profiles".to_string(), qos_to_text(&entry.qos));
    if let Some(hash) = &info.type_hash {
        metadata.insert("topic_type_hash".to_string(), hash.clone());
    }
    file.mcap
        .add_channel(schema, &info.name, "cdr", &metadata)
        .map_err(|source| mcap_error(file, source))
}

fn mcap_error(file: &OpenFile, source: mcap::McapError) -> BagError {
    BagError::Mcap {
        path: file.path.clone(),
        offset: file.size.load(Ordering::Relaxed),
        source,
    }
}
