//! Transport-free pipeline stages. Each stage turns input messages into output messages with
//! `handle_*` methods and keeps counters; `ppt node` feeds them from DDS, `ppt track BAG` from
//! a bag, and an in-process runner can chain them with channels. Adding a stage is a module
//! here plus an arm in `cmd/node.rs`.

pub mod counters;
pub mod detections;
pub mod forecaster;
pub mod recorder;
pub mod tracker;

pub use counters::Counters;
pub use detections::{DetectionFrame, DetectionsConfig, DetectionsStage, InputFormat};
pub use tracker::{TrackerStage, TrackerStageConfig};

/// A tracked state at `stamp` as a row of the trajectory dataset (the forecaster's history and
/// the recorder's output share it).
pub(crate) fn dataset_state(
    stamp: ppt_geometry::StampNs,
    s: &crate::convert::TrackedState,
) -> ppt_dataset::State {
    ppt_dataset::State::from_box(stamp, &s.bbox, (s.velocity.x, s.velocity.y), s.score)
}
