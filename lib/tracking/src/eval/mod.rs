//! Multi-object tracking evaluation: the KITTI 3D MOT protocol as AB3DMOT runs it (CLEAR MOT with
//! the devkit's ignore rules, sAMOTA/AMOTA over 40 recall points, 3D IoU matching) plus HOTA on
//! the same similarity, and a motmetrics-compatible CLEAR accumulator for plain distance matrices.
//!
//! Inputs are generic frames ([`EvalFrame`]) so KITTI files and recorded bags use the same code.

mod amota;
mod clear;
mod hota;
mod kitti;
mod mot;

pub use amota::{evaluate, recall_thresholds, EvalSummary, NUM_RECALL_POINTS};
pub use clear::ClearMetrics;
pub use hota::HotaMetrics;
pub use kitti::{kitti_clear, KittiPass};
pub use mot::{MotAccumulator, MotEvent, MotSummary};

use ppt_geometry::Box3;
use serde::{Deserialize, Serialize};

/// A ground-truth object in one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalGt {
    /// Ground-truth track id (stable over the sequence).
    pub id: i64,
    /// 3D box (any frame, as long as tracks use the same one).
    pub bbox: Box3,
    /// Image box (x1, y1, x2, y2) in pixels, used for DontCare overlap.
    pub bbox2d: [f64; 4],
    /// Neither a miss when unmatched nor a true positive when matched: neighbouring class
    /// (Van for Car, Person_sitting for Pedestrian) or truncation/occlusion beyond the limits.
    pub ignore: bool,
}

/// A tracker output object in one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalTrack {
    /// Track id.
    pub id: i64,
    /// 3D box in the same frame as the ground truth.
    pub bbox: Box3,
    /// Image box (x1, y1, x2, y2) in pixels.
    pub bbox2d: [f64; 4],
    /// Track confidence (thresholded for sAMOTA).
    pub score: f64,
}

/// Everything scored in one frame of one class.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct EvalFrame {
    /// Ground truth of the class and its neighbouring classes.
    pub gt: Vec<EvalGt>,
    /// Tracker outputs of the class.
    pub tracks: Vec<EvalTrack>,
    /// DontCare image regions (x1, y1, x2, y2).
    pub dont_care: Vec<[f64; 4]>,
}

/// Frames of one sequence, in order.
pub type EvalSequence = Vec<EvalFrame>;

/// Protocol parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EvalConfig {
    /// Minimum 3D IoU of a true positive (AB3DMOT uses 0.25 on KITTI).
    pub iou_threshold: f64,
    /// Unmatched tracker boxes at most this tall in the image (pixels) are ignored (devkit: 25).
    pub min_height_px: f64,
    /// Unmatched tracker boxes covering more than this share of their own area with a DontCare
    /// region are ignored (devkit: 0.5).
    pub dont_care_overlap: f64,
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self {
            iou_threshold: 0.25,
            min_height_px: 25.0,
            dont_care_overlap: 0.5,
        }
    }
}

/// Share of `a`'s area covered by `b` (the devkit's `boxoverlap(a, b, "a")`).
pub fn box2d_overlap_of_first(a: &[f64; 4], b: &[f64; 4]) -> f64 {
    let w = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let h = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let area = (a[2] - a[0]) * (a[3] - a[1]);
    if area > 0.0 {
        w * h / area
    } else {
        0.0
    }
}
