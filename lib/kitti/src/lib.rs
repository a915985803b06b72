//! Reading the KITTI tracking benchmark: calibration, ego poses (oxts), PointRCNN detections,
//! human labels and other trackers' results, and the one place where the KITTI camera frame is
//! converted to and from ROS REP-103 frames.
//!
//! Frames:
//! - `camera`: KITTI's rectified camera frame (x right, y down, z forward); boxes are given by
//!   their bottom centre and a yaw `ry` about the camera's y axis.
//! - `base_link`: the vehicle frame, taken to be the IMU/GPS frame of the oxts unit (x forward,
//!   y left, z up, REP-103).
//! - `map`: KITTI's world frame (Mercator-projected GPS) translated so that the first frame's
//!   base_link sits at the origin, keeping coordinates small and axes east/north/up.

#![deny(missing_docs)]

mod calib;
pub mod devkit;
mod error;
mod objects;
mod oxts;
mod sequence;

pub use calib::{Calib, CamBox, IMAGE_HEIGHT, IMAGE_WIDTH};
pub use error::{KittiError, Parsed, SkippedLine};
pub use objects::{
    parse_detections, parse_detections_text, parse_tracking_file, parse_tracking_text,
    write_tracking_results, KittiObject, KittiType, MAX_FRAME,
};
pub use oxts::{parse_oxts, parse_oxts_text, poses_from_oxts, OxtsRecord};
pub use sequence::{KittiRoot, MapFrame, Sequence, LABELED_SEQUENCES};

/// Frame interval of KITTI recordings (10 Hz), in nanoseconds.
pub const FRAME_PERIOD_NS: i64 = 100_000_000;

/// The detector profile (profiles/detectors/NAME.toml) of the detections this crate reads: the
/// PointRCNN files of the AB3DMOT release, whose scores are raw logits.
pub const DETECTOR_PROFILE: &str = "pointrcnn_kitti";
