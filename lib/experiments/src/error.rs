//! Errors of the experiments library.

/// What can go wrong while evaluating or running an experiment.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    /// Input data that the metric cannot score, with where it was found.
    #[error("invalid input: {what}")]
    InvalidInput {
        /// What was wrong and where.
        what: String,
    },
    /// A world, tracker, model or file that could not be set up.
    #[error("{what}: {detail}")]
    Setup {
        /// What was being set up.
        what: String,
        /// The underlying error.
        detail: String,
    },
    /// Training or running the forecaster failed.
    #[error("forecasting: {0}")]
    Forecast(#[from] ppt_forecast::ForecastError),
}
