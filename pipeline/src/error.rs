//! The error type of this crate.

use std::path::PathBuf;

/// Everything the pipeline library can fail at, with what it was doing. The cause is the
/// error's `source()`, not part of its message, so a report of the chain names it once.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// A bag could not be created, read or written.
    #[error("{what}")]
    Bag {
        /// What was being done (`writing /tracks`, `creating bag DIR`, ...).
        what: String,
        /// The bag layer's error.
        #[source]
        source: ppt_rosbag::BagError,
    },
    /// A message could not be encoded or decoded.
    #[error("{what}")]
    Cdr {
        /// Which message, where.
        what: String,
        /// The CDR layer's error.
        #[source]
        source: ppt_msgs::cdr::CdrError,
    },
    /// A bag topic holds another type, or a stamp cannot be written.
    #[error("{0}")]
    Message(String),
    /// A stage parameter cannot be used.
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    /// A tracker configuration cannot be loaded or used.
    #[error("loading tracker config {config}")]
    Tracker {
        /// The file, or the shipped default.
        config: String,
        /// The tracking crate's error.
        #[source]
        source: ppt_tracking::ConfigError,
    },
    /// The detector profile cannot be used.
    #[error("detector profile {profile}")]
    Calibration {
        /// The name or file given.
        profile: String,
        /// The tracking crate's error.
        #[source]
        source: ppt_tracking::CalibrationError,
    },
    /// The dataset (shards) cannot be written.
    #[error("dataset {}", path.display())]
    Dataset {
        /// The dataset folder.
        path: PathBuf,
        /// The dataset crate's error.
        #[source]
        source: ppt_dataset::DatasetError,
    },
    /// The forecaster cannot be set up.
    #[error("{what}")]
    Forecast {
        /// What was being done.
        what: String,
        /// The forecasting crate's error.
        #[source]
        source: ppt_forecast::ForecastError,
    },
    /// A forecaster setting cannot be used with this model.
    #[error("forecaster: {0}")]
    Forecaster(String),
    /// The online trainer cannot go on (parameters, registry, training process).
    #[error("trainer: {0}")]
    Trainer(String),
    /// The driver's sink (the caller's output) failed.
    #[error(transparent)]
    Sink(Box<dyn std::error::Error + Send + Sync>),
}

impl PipelineError {
    /// A sink failure from any error.
    pub fn sink(e: impl Into<Box<dyn std::error::Error + Send + Sync>>) -> Self {
        Self::Sink(e.into())
    }
}

/// The crate's result type.
pub type Result<T, E = PipelineError> = std::result::Result<T, E>;
