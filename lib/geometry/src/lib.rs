//! Geometry shared by every stage of the pipeline: oriented 3D boxes, object classes, poses and
//! angle helpers. Everything is in ROS REP-103 conventions (x forward, y left, z up, metres,
//! radians, yaw counter-clockwise about +z) and carries no dependency on ROS or any transport.

#![deny(missing_docs)]

mod angle;
mod bbox;
mod class;
mod pose;

pub use angle::{angle_diff, wrap_angle};
pub use bbox::{Box3, GeometryError};
pub use class::{ObjectClass, UnknownClass, DETECTOR_COLOURS};
pub use pose::{pose_from_xyz_yaw, yaw_of, Pose};

/// A timestamp in nanoseconds since the Unix epoch (or since the start of a simulated run).
///
/// Kept as a plain integer so that frames can be compared and hashed exactly.
pub type StampNs = i64;

/// A single 3D detection as the pipeline sees it, independent of the message it came in.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Detection {
    /// Box in the frame named by the surrounding frame of detections (usually `base_link`).
    pub bbox: Box3,
    /// Semantic class.
    pub class: ObjectClass,
    /// Detector confidence; higher is more confident. Not necessarily in [0, 1].
    pub score: f64,
}
