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
    /// A weights file holds NaN or infinity in a tensor.
    #[error("{path}: tensor `{tensor}` has {count} non-finite values (NaN or infinity)")]
    NonFinite {
        /// The weights file.
        path: PathBuf,
        /// The first tensor (in name order) with non-finite values.
        tensor: String,
        /// How many of its values are NaN or infinite.
        count: usize,
    },
    /// A weights file is not readable safetensors (truncated, bad header).
    #[error("{path}: not a valid safetensors file: {problem}")]
    BadWeightsFile {
        /// The weights file.
        path: PathBuf,
        /// What is wrong with it.
        problem: String,
    },
    /// A saved model config holds values no model can have.
    #[error("{path}: invalid model config: {problem}")]
    InvalidConfig {
        /// The config file.
        path: PathBuf,
        /// Which value is out of range.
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
    /// A dataset table could not be listed or read.
    #[error(transparent)]
    Dataset(#[from] ppt_dataset::DatasetError),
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
