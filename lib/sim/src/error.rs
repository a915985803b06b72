//! Errors of the simulator and of detector profiles.

use std::path::PathBuf;

/// Everything that can go wrong building a world, loading a profile or measuring detections.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A scenario name that is not one of the built-in scenarios.
    #[error("unknown scenario {name:?}; valid scenarios: {valid}")]
    UnknownScenario {
        /// The name asked for.
        name: String,
        /// Comma-separated valid names.
        valid: String,
    },
    /// A detector name with no built-in profile.
    #[error("unknown detector {name:?}; valid detectors: {valid}")]
    UnknownDetector {
        /// The name asked for.
        name: String,
        /// Comma-separated valid names.
        valid: String,
    },
    /// A profile file could not be read.
    #[error("reading detector profile {path}: {source}")]
    ReadProfile {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A profile is not valid TOML or has unknown fields or wrong types.
    #[error("detector profile {origin}: {message}")]
    ParseProfile {
        /// File path or built-in name.
        origin: String,
        /// The parser's message, which names the bad field.
        message: String,
    },
    /// A profile field is out of its allowed range.
    #[error("detector profile {origin}: field `{field}` = {value} is out of range ({expected})")]
    InvalidField {
        /// File path or built-in name.
        origin: String,
        /// Dotted path of the field.
        field: String,
        /// The offending value.
        value: f64,
        /// What is allowed.
        expected: &'static str,
    },
    /// The requested number of agents does not fit in the scenario.
    #[error("scenario {scenario}: could not place {requested} agents (placed {placed})")]
    TooManyAgents {
        /// Scenario name.
        scenario: String,
        /// Agents asked for.
        requested: usize,
        /// Agents that fitted.
        placed: usize,
    },
}
