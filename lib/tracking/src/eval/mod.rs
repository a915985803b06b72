//! Multi-object tracking evaluation: the KITTI 3D MOT protocol as AB3DMOT runs it (CLEAR MOT with
//! the devkit's ignore rules, sAMOTA/AMOTA over 40 recall points, 3D IoU matching) plus HOTA on
//! the same similarity, and a motmetrics-compatible CLEAR accumulator for plain distance matrices.
//!
//! Inputs are generic frames ([`EvalFrame`]) so KITTI files and recorded bags use the same code.
//!
//! # Two rule sets
//!
//! [`EvalRules::Reference`] (the default) reproduces AB3DMOT's `scripts/KITTI/evaluate.py`
//! (commit 61f3bd7, the script behind every published KITTI 3D MOT sAMOTA) figure for figure,
//! including four behaviours of that script that [`EvalRules::Strict`] does not share:
//!
//! 1. **Recall thresholds from every match.** The 40 recall thresholds are sampled from the
//!    scores of *all* matched boxes of the first pass, matches to ignored ground truth (Van,
//!    Person_sitting, truncated or heavily occluded labels) included, and those matches also
//!    count in the ground-truth total the recalls are divided by (`num_gt = TP + FN` with the
//!    ignored matches in TP). Strict: only matches to scored ground truth, over the scored
//!    ground truth.
//! 2. **Averages of averages.** Each pass replaces every box's score by its track's mean (the
//!    script writes the mean into its box objects) and the next pass averages those values
//!    again, in frame order with Python's `sum`, so a track mean can drift by an ulp from pass
//!    to pass. A track whose first-pass mean is itself a recall threshold can then fall an ulp
//!    below it in a later pass, and the threshold drops the very track that defines it. In the
//!    same way a box keeps the script's `valid` flag once matched: a box matched in one pass is
//!    no longer ignored for its height or a DontCare region when a later pass (with another
//!    track back above the threshold) leaves it unmatched. Strict: every pass starts from the
//!    boxes' own scores and flags.
//! 3. **`Person` is no pedestrian.** Label type `Person` is neither a pedestrian nor the
//!    ignored neighbouring class (the script loads `pedestrian` and `person_sitting` labels
//!    only), so tracker boxes on a `Person` are false positives. Strict: a `Person` is ignored
//!    like `Person_sitting`. (The frames carry this: `ppt_kitti::devkit::kitti_frames` leaves
//!    `Person` labels out or marks them ignored.)
//! 4. **MOTP over every match.** MOTP and AMOTP average the overlap of all matches, ignored
//!    ones included, and TP (and recall, precision) counts them. Strict: scored matches only.
//!
//! MOTA, sMOTA, FP, FN, IDS, FRAG and MT/PT/ML count only scored ground truth under both.
//! HOTA is not part of the script; it scores the same objects under both rule sets.

mod amota;
mod clear;
mod hota;
mod kitti;
mod mot;

pub use amota::{evaluate, recall_thresholds, EvalSummary, RecallPoint, NUM_RECALL_POINTS};
pub use clear::ClearMetrics;
pub use hota::HotaMetrics;
pub use kitti::{kitti_clear, KittiPass, KittiRun};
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

/// Which evaluator's rules the passes follow (the module docs list the differences).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EvalRules {
    /// AB3DMOT's `evaluate.py` as it runs, quirks included: numbers that compare with
    /// published ones.
    #[default]
    Reference,
    /// The devkit's ignore rules applied consistently: thresholds, TP and MOTP from scored
    /// ground truth only, each pass on the boxes' own scores, `Person` ignored.
    Strict,
}

impl EvalRules {
    /// Lower-case name (`reference`, `strict`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Reference => "reference",
            Self::Strict => "strict",
        }
    }
}

impl std::fmt::Display for EvalRules {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for EvalRules {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "reference" => Ok(Self::Reference),
            "strict" => Ok(Self::Strict),
            other => Err(format!(
                "unknown evaluation rules {other:?} (reference, strict)"
            )),
        }
    }
}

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
    /// Reference (AB3DMOT `evaluate.py`, the default) or strict rules.
    #[serde(default)]
    pub rules: EvalRules,
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self {
            iou_threshold: 0.25,
            min_height_px: 25.0,
            dont_care_overlap: 0.5,
            rules: EvalRules::default(),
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
