//! The error type of this crate.

use std::path::PathBuf;

/// Why a node could not be set up or a topic could not be used.
#[derive(Debug, thiserror::Error)]
pub enum RosError {
    /// An environment variable holds a value ROS 2 would reject.
    #[error("environment variable {var}={value:?}: {reason}")]
    Env {
        /// Variable name.
        var: &'static str,
        /// Its value.
        value: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A `--ros-args` argument is malformed or unknown.
    #[error("ROS argument {arg:?}: {reason}")]
    Args {
        /// The offending argument.
        arg: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A topic or node name is not a valid ROS name.
    #[error("invalid ROS name {name:?}: {reason}")]
    Name {
        /// The name.
        name: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A params file could not be read or parsed.
    #[error("params file {path}: {reason}")]
    ParamsFile {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// A parameter value does not fit the declared type, or is not declared.
    #[error("parameter {name}: {reason}")]
    Param {
        /// Parameter name.
        name: String,
        /// What is wrong with it.
        reason: String,
    },
    /// The DDS layer refused to create an entity.
    #[error("DDS: {context}: {reason}")]
    Dds {
        /// What was being created.
        context: String,
        /// The middleware's message.
        reason: String,
    },
    /// A message could not be encoded for publishing.
    #[error("encoding a message for {topic}: {source}")]
    Encode {
        /// Topic.
        topic: String,
        /// Encoder error.
        source: ppt_msgs::cdr::CdrError,
    },
}

impl RosError {
    /// A DDS error with what was being done.
    pub(crate) fn dds(context: impl Into<String>, reason: impl std::fmt::Display) -> Self {
        Self::Dds {
            context: context.into(),
            reason: reason.to_string(),
        }
    }
}
