//! Errors of the bag reader and writer. Every variant that concerns a file names it, and every
//! variant about file contents names the byte offset where the problem was found.

use std::path::PathBuf;

/// Everything that can go wrong while reading or writing a bag.
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    /// An operating-system I/O call failed.
    #[error("I/O error on {path}: {source}")]
    Io {
        /// File or directory the call was about.
        path: PathBuf,
        /// Underlying error.
        source: std::io::Error,
    },
    /// `BagWriter::create` refuses to mix a new bag into an existing, non-empty directory.
    #[error("bag directory {path} already exists and is not empty")]
    DirectoryNotEmpty {
        /// The directory.
        path: PathBuf,
    },
    /// The path given to `BagReader::open` holds no MCAP file.
    #[error("{path} contains no .mcap file")]
    NoStorageFiles {
        /// The directory.
        path: PathBuf,
    },
    /// `metadata.yaml` could not be parsed or written.
    #[error("bag metadata {path}: {source}")]
    Metadata {
        /// The metadata file.
        path: PathBuf,
        /// Underlying YAML error.
        source: serde_yaml::Error,
    },
    /// The MCAP library rejected a record or a write.
    #[error("{path} at byte {offset}: {source}")]
    Mcap {
        /// The MCAP file.
        path: PathBuf,
        /// Byte offset of the record involved (the file position for writes).
        offset: u64,
        /// Underlying error.
        source: mcap::McapError,
    },
    /// The file's bytes are not a valid MCAP structure at `offset`.
    #[error("{path} is corrupt at byte {offset}: {reason}")]
    Corrupt {
        /// The MCAP file.
        path: PathBuf,
        /// Byte offset of the offending record.
        offset: u64,
        /// What was wrong.
        reason: String,
    },
    /// The file ends before its data section is complete (e.g. the writer was killed); every
    /// complete record before `offset` is still readable.
    #[error("{path} is truncated at byte {offset}: {reason}")]
    Truncated {
        /// The MCAP file.
        path: PathBuf,
        /// Offset of the first incomplete record (or the end of the file).
        offset: u64,
        /// What was missing.
        reason: String,
    },
    /// A chunk that the file's index lists could not be read; its messages, logged between
    /// `start_ns` and `end_ns`, are lost, and the reader goes on with the next chunk.
    #[error("{source} (the chunk's messages, logged {start_ns}..={end_ns} ns, are lost)")]
    DamagedChunk {
        /// Earliest log time of the chunk's messages (from the index).
        start_ns: u64,
        /// Latest log time of the chunk's messages (from the index).
        end_ns: u64,
        /// Why the chunk could not be read.
        source: Box<BagError>,
    },
    /// The QoS text given for a topic is not YAML.
    #[error("offered QoS profiles of topic {topic} are not valid YAML: {source}")]
    InvalidQos {
        /// The topic.
        topic: String,
        /// Underlying YAML error.
        source: serde_yaml::Error,
    },
    /// A topic was added twice with a different type or definition.
    #[error("topic {topic} was already added with type {existing}, not {requested}")]
    ConflictingTopic {
        /// The topic.
        topic: String,
        /// Type it was first added with.
        existing: String,
        /// Type of the rejected second registration.
        requested: String,
    },
    /// A `TopicId` that this writer did not hand out.
    #[error("unknown topic id {0}")]
    UnknownTopic(usize),
    /// The writer was used after `finish`, or after a failed write left it unusable.
    #[error("bag writer for {path} is already finished")]
    Finished {
        /// The bag directory.
        path: PathBuf,
    },
}

impl BagError {
    /// True for [`BagError::Truncated`]: the file was cut short (typically a killed writer) but
    /// everything before the cut was returned. Callers recovering a crashed recording can
    /// choose to continue past this error.
    pub fn is_truncation(&self) -> bool {
        match self {
            BagError::Truncated { .. } => true,
            BagError::DamagedChunk { source, .. } => source.is_truncation(),
            _ => false,
        }
    }

    /// The log times of the messages this error lost, when the index knows them.
    pub fn lost_range(&self) -> Option<(u64, u64)> {
        match self {
            BagError::DamagedChunk {
                start_ns, end_ns, ..
            } => Some((*start_ns, *end_ns)),
            _ => None,
        }
    }

    /// Builds an [`BagError::Io`] for `path`; used with `map_err`.
    pub(crate) fn io(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> BagError {
        let path = path.into();
        move |source| BagError::Io { path, source }
    }
}

/// Result alias used throughout this crate.
pub type Result<T, E = BagError> = std::result::Result<T, E>;
