//! CLEAR MOT counts and the ratios derived from them.

use serde::{Deserialize, Serialize};

/// CLEAR MOT results of one evaluation pass.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct ClearMetrics {
    /// Ground-truth objects that count (ignored ones excluded).
    pub num_gt: u64,
    /// Matched pairs: to scored ground truth only under the strict rules; under the reference
    /// rules matches to ignored ground truth too, as `evaluate.py` counts its TP (so
    /// `tp + fn_` is its ground-truth total of the recall thresholds, and recall, precision and
    /// MOTP include them).
    pub tp: u64,
    /// Matches to ignored ground truth (in `tp` under the reference rules only).
    #[serde(default)]
    pub ignored_matches: u64,
    /// Tracker objects neither matched nor ignored.
    pub fp: u64,
    /// Ground-truth objects neither matched nor ignored.
    pub fn_: u64,
    /// Identity switches.
    pub id_switches: u64,
    /// Trajectory fragmentations.
    pub fragments: u64,
    /// Mostly tracked trajectories (> 80% of frames).
    pub mostly_tracked: u64,
    /// Partially tracked trajectories.
    pub partially_tracked: u64,
    /// Mostly lost trajectories (< 20% of frames).
    pub mostly_lost: u64,
    /// Sum of the similarity (IoU) over the matches counted in `tp`.
    pub similarity_sum: f64,
}

impl ClearMetrics {
    /// MOTA = 1 - (FN + FP + IDSW) / GT.
    pub fn mota(&self) -> f64 {
        if self.num_gt == 0 {
            return 0.0;
        }
        1.0 - (self.fn_ + self.fp + self.id_switches) as f64 / self.num_gt as f64
    }

    /// MOTP: mean similarity (IoU) of the matches counted in `tp`.
    pub fn motp(&self) -> f64 {
        if self.tp == 0 {
            0.0
        } else {
            self.similarity_sum / self.tp as f64
        }
    }

    /// Mostly tracked share of the ground-truth trajectories that count (those not ignored in
    /// every frame), as AB3DMOT prints MT.
    pub fn mostly_tracked_ratio(&self) -> f64 {
        self.trajectory_share(self.mostly_tracked)
    }

    /// Mostly lost share of the ground-truth trajectories that count, as AB3DMOT prints ML.
    pub fn mostly_lost_ratio(&self) -> f64 {
        self.trajectory_share(self.mostly_lost)
    }

    fn trajectory_share(&self, n: u64) -> f64 {
        let total = self.mostly_tracked + self.partially_tracked + self.mostly_lost;
        if total == 0 {
            0.0
        } else {
            n as f64 / total as f64
        }
    }

    /// TP / (TP + FN).
    pub fn recall(&self) -> f64 {
        let d = self.tp + self.fn_;
        if d == 0 {
            0.0
        } else {
            self.tp as f64 / d as f64
        }
    }

    /// TP / (TP + FP).
    pub fn precision(&self) -> f64 {
        let d = self.tp + self.fp;
        if d == 0 {
            0.0
        } else {
            self.tp as f64 / d as f64
        }
    }

    /// AB3DMOT's scaled MOTA at recall `r`: MOTA rescaled so a perfect tracker truncated at recall
    /// r scores 1, clamped to [0, 1].
    pub fn smota(&self, r: f64) -> f64 {
        if self.num_gt == 0 || r <= 0.0 {
            return 0.0;
        }
        let n = self.num_gt as f64;
        let errors = (self.fn_ + self.fp + self.id_switches) as f64;
        (1.0 - (errors - (1.0 - r) * n) / (r * n)).clamp(0.0, 1.0)
    }
}
