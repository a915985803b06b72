//! 3D multi-object tracking for ppt-ros, with no ROS dependency: AB3DMOT-class tracking-by-
//! detection (constant-velocity Kalman filter, Hungarian or greedy association on 3D IoU, GIoU,
//! centre or Mahalanobis distance) and a CenterPoint-style velocity tracker, configured per class
//! from TOML; plus the KITTI 3D MOT evaluation (CLEAR MOT, sAMOTA/AMOTA, HOTA) in [`eval`].

#![deny(missing_docs)]

pub mod assignment;
mod associate;
pub mod config;
pub mod eval;
pub mod iou;
pub mod kalman;
mod track;
mod tracker;

pub use config::{
    ClassConfig, ConfigError, KalmanConfig, Matcher, Metric, MotionModel, ScoreMode, SpeedPrior,
    TrackerConfig, VelocityConfig, SPEED_MIN_HITS,
};
pub use track::TrackOutput;
pub use tracker::{StepOutcome, TimeReset, TrackError, Tracker, TrackerStats};
