use std::path::PathBuf;

/// Everything that can go wrong reading, writing or building a trajectory dataset.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// A file could not be opened, read or written.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The Parquet layer failed (corrupt file, unsupported encoding).
    #[error("{path}: parquet: {source}")]
    Parquet {
        path: PathBuf,
        #[source]
        source: parquet::errors::ParquetError,
    },
    /// Building an Arrow batch failed.
    #[error("arrow: {0}")]
    Arrow(#[from] arrow_schema::ArrowError),
    /// The manifest is not valid JSON of the expected shape.
    #[error("{path}: manifest: {source}")]
    Manifest {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },
    /// The dataset was written with another schema version than this reader understands.
    #[error("{path}: dataset schema version {found}, but this build reads version {expected}; regenerate the dataset with this version of ppt")]
    SchemaVersion {
        path: PathBuf,
        found: u32,
        expected: u32,
    },
    /// A column is missing or has the wrong type.
    #[error("{path}: column {column:?}: {problem}")]
    Column {
        path: PathBuf,
        column: String,
        problem: String,
    },
    /// A value in a table cell cannot be used (unknown class, bad number).
    #[error("{path}:{line}: {problem}")]
    Cell {
        path: PathBuf,
        line: usize,
        problem: String,
    },
    /// An argument (column spec, rate) is invalid.
    #[error("invalid argument: {0}")]
    Argument(String),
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
