use std::path::PathBuf;

/// Everything that can go wrong reading, writing or building a trajectory dataset.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// A file could not be opened, read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The Parquet layer failed (corrupt file, unsupported encoding).
    #[error("{path}: parquet: {source}")]
    Parquet {
        /// The Parquet file.
        path: PathBuf,
        /// The Parquet error.
        #[source]
        source: parquet::errors::ParquetError,
    },
    /// Building an Arrow batch failed.
    #[error("arrow: {0}")]
    Arrow(#[from] arrow_schema::ArrowError),
    /// The manifest is not valid JSON of the expected shape.
    #[error("{path}: manifest: {source}")]
    Manifest {
        /// The manifest file.
        path: PathBuf,
        /// The JSON error.
        #[source]
        source: serde_json::Error,
    },
    /// The dataset was written with another schema version than this reader understands.
    #[error("{path}: dataset schema version {found}, but this build reads version {expected}; regenerate the dataset with this version of ppt")]
    SchemaVersion {
        /// The Parquet table or manifest.
        path: PathBuf,
        /// The version the file records (0 when it cannot be read).
        found: u32,
        /// The version this build writes and reads.
        expected: u32,
    },
    /// A column is missing or has the wrong type.
    #[error("{path}: column {column:?}: {problem}")]
    Column {
        /// The Parquet file.
        path: PathBuf,
        /// The column name.
        column: String,
        /// What is wrong with it (missing, nulls, unexpected type).
        problem: String,
    },
    /// A value in a table cell cannot be used (unknown class, bad number).
    #[error("{path}:{line}: {problem}")]
    Cell {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong with the value.
        problem: String,
    },
    /// An argument (column spec, rate) is invalid.
    #[error("invalid argument: {0}")]
    Argument(String),
    /// Object storage could not be reached or refused (bad URI, missing credentials, a
    /// missing object, a network or permission error).
    #[error("{uri}: {problem}")]
    Object {
        /// The `s3://` URI.
        uri: String,
        /// What failed.
        problem: String,
    },
    /// A table downloaded from object storage could not be read.
    #[error("{uri}: {source}")]
    Remote {
        /// The object's `s3://` URI.
        uri: String,
        /// What reading its downloaded copy said.
        #[source]
        source: Box<DatasetError>,
    },
}

impl DatasetError {
    /// Wraps an I/O error with the path it happened on.
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            source,
        }
    }
}
