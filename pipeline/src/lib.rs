//! The pipeline without a transport: detections -> tracker -> forecaster -> recorder.
//!
//! Each stage turns input messages into output messages with `handle_*` methods and keeps
//! counters of what it dropped and why; the `ppt-nodes` crate feeds them from DDS, and the
//! `ppt` binary from a bag (`ppt run`, `ppt track BAG`). Around them:
//! - [`config`]: every stage's parameters, defaults and docs, the one source of the nodes'
//!   ROS parameters, the shipped params file and `ppt run --params-file`;
//! - [`driver`]: the stages over a bag in one process (`ppt run`, `ppt track BAG`);
//! - [`names`]: the topic and frame names every driver uses by default;
//! - [`convert`]: domain types to and from the wire messages;
//! - [`tf`]: the `map <- base_link` transform buffer the tracker stage places frames with;
//! - [`bagio`]: typed writing and decoding of rosbag2 messages;
//! - [`markers`]: `visualization_msgs/MarkerArray` views of the tracks and forecasts.

#![deny(missing_docs)]

pub mod bagio;
pub mod config;
pub mod convert;
pub mod counters;
pub mod detections;
pub mod driver;
mod error;
pub mod forecaster;
pub mod markers;
pub mod names;
pub mod recorder;
pub mod tf;
pub mod tracker;
pub mod trainer;

use std::path::Path;

pub use config::PipelineConfig;
pub use counters::Counters;
pub use detections::{DetectionFrame, DetectionsConfig, DetectionsStage, InputFormat};
pub use error::{PipelineError, Result};
pub use forecaster::ForecasterStage;
pub use recorder::{RecorderConfig, RecorderStage};
pub use tracker::{TrackerStage, TrackerStageConfig};
pub use trainer::TrainerStage;

/// A tracked state at `stamp` as a row of the trajectory dataset (the forecaster's history and
/// the recorder's output share it).
pub(crate) fn dataset_state(
    stamp: ppt_geometry::StampNs,
    s: &crate::convert::TrackedState,
) -> ppt_dataset::State {
    ppt_dataset::State::from_box(stamp, &s.bbox, (s.velocity.x, s.velocity.y), s.score)
}

/// The detector calibration a tracker stage uses: the profile `profile` names (shipped name or
/// file), or, when it is empty, the documented default that takes scores as probabilities,
/// with a warning (never a silent assumption about score units).
pub fn load_calibration(profile: &str) -> Result<ppt_tracking::DetectorCalibration> {
    if profile.is_empty() {
        tracing::warn!(
            "no detector profile given (--detector NAME|FILE, or the tracker's detector_profile \
             parameter): detection scores are taken as probabilities in [0, 1]"
        );
        return Ok(ppt_tracking::DetectorCalibration::assume_probabilities());
    }
    ppt_tracking::DetectorCalibration::resolve(profile).map_err(|source| {
        PipelineError::Calibration {
            profile: profile.to_string(),
            source,
        }
    })
}

/// The tracker configuration from a TOML file, or the shipped detector-agnostic default
/// (`configs/tracker/ab3dmot.toml`) when none is given.
pub fn load_tracker_config(config: Option<&Path>) -> Result<ppt_tracking::TrackerConfig> {
    let named = config.map_or_else(
        || "configs/tracker/ab3dmot.toml (shipped)".to_string(),
        |p| p.display().to_string(),
    );
    match config {
        Some(p) => ppt_tracking::TrackerConfig::from_file(p),
        None => ppt_tracking::TrackerConfig::ab3dmot(),
    }
    .map_err(|source| PipelineError::Tracker {
        config: named,
        source,
    })
}
