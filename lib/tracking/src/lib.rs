//! 3D multi-object tracking for ppt-ros, with no ROS dependency: AB3DMOT-class tracking-by-
//! detection (constant-velocity Kalman filter, Hungarian or greedy association on 3D IoU, GIoU,
//! centre or Mahalanobis distance) and a CenterPoint-style velocity tracker, configured per class
//! from TOML; detector score calibration into probabilities in [`calibration`], the score policy
//! in [`score`]; plus the KITTI 3D MOT evaluation (CLEAR MOT, sAMOTA/AMOTA, HOTA) in [`eval`].

#![deny(missing_docs)]

pub mod assignment;
mod associate;
pub mod calibration;
pub mod config;
pub mod eval;
pub mod iou;
pub mod kalman;
pub mod score;
mod track;
mod tracker;

pub use calibration::{Calibration, CalibrationError, DetectorCalibration};
pub use config::{
    ClassConfig, ConfigError, KalmanConfig, Matcher, Metric, MotionModel, SpeedPrior,
    TrackerConfig, VelocityConfig,
};
pub use track::TrackOutput;
pub use tracker::{StepOutcome, TimeReset, TrackError, Tracker, TrackerStats};
