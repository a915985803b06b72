use std::path::PathBuf;

/// Everything that can go wrong building, training, saving or running a forecaster.
#[derive(Debug, thiserror::Error)]
pub enum ForecastError {
    /// A tensor operation failed (shape mismatch, backend error).
    #[error("tensor: {0}")]
    Candle(#[from] candle_core::Error),
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A JSON config could not be read or written.
    #[error("{path}: {source}")]
    Json {
        /// The JSON file.
        path: PathBuf,
        /// The JSON error.
        #[source]
        source: serde_json::Error,
    },
    /// Saved weights do not match the saved (or requested) model config.
    #[error("{path}: weights do not match the model config: {problem}")]
    WeightMismatch {
        /// The checkpoint or weights file.
        path: PathBuf,
        /// What does not match.
        problem: String,
    },
    /// Writing a Parquet or PNG output failed.
    #[error("{path}: {problem}")]
    Output {
        /// The output file.
        path: PathBuf,
        /// What failed.
        problem: String,
    },
    /// The data cannot be used (no scenes, no targets).
    #[error("{0}")]
    Data(String),
}

impl ForecastError {
    /// Wraps an I/O error with its path.
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            source,
        }
    }
}
