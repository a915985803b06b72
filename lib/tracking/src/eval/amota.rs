//! AB3DMOT's evaluation driver (`evaluate.py`): a first pass collects the scores of true
//! positives, 40 recall points turn them into score thresholds, and a pass per threshold gives
//! MOTA and scaled MOTA; sAMOTA and AMOTA average them over the 40 points. Thresholds apply to
//! whole tracks (their mean score), as in `evaluate.py`. The CLEAR numbers reported are those at
//! the threshold with the best MOTA (none if no threshold reaches a positive MOTA), as AB3DMOT
//! reports them. Under the reference rules the passes run in the script's order on one
//! [`KittiRun`], so each sees what the previous ones left on the boxes (see the module docs of
//! `eval`).

use serde::{Deserialize, Serialize};

use super::clear::ClearMetrics;
use super::hota::{hota, HotaMetrics};
use super::kitti::KittiRun;
use super::{EvalConfig, EvalRules, EvalSequence};

/// Recall sample points including 0 (AB3DMOT `num_sample_pts`); 40 are used.
pub const NUM_RECALL_POINTS: usize = 41;

/// `evaluate.py`'s threshold of its first and, when no recall point reaches a positive MOTA,
/// final pass: tracks with a lower mean score are dropped even there.
const REFERENCE_NO_THRESHOLD: f64 = -10000.0;

/// One recall point of sAMOTA: the pass at its score threshold.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RecallPoint {
    /// Recall the point stands for (1/40, 2/40, ...).
    pub recall: f64,
    /// Track mean score threshold.
    pub threshold: f64,
    /// Scaled MOTA at this recall.
    pub smota: f64,
    /// CLEAR MOT of the pass.
    pub clear: ClearMetrics,
}

/// Full KITTI 3D MOT result for one class.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalSummary {
    /// Scaled AMOTA (AB3DMOT), in [0, 1].
    pub samota: f64,
    /// AMOTA: mean MOTA over the recall points.
    pub amota: f64,
    /// AMOTP: mean MOTP over the recall points.
    pub amotp: f64,
    /// Score threshold of the best MOTA.
    pub best_threshold: f64,
    /// CLEAR MOT at the best threshold.
    pub clear: ClearMetrics,
    /// HOTA at the best threshold.
    pub hota: HotaMetrics,
    /// CLEAR MOT with every tracker object kept.
    pub clear_all: ClearMetrics,
    /// Recall points actually reached (at most 40).
    pub num_thresholds: usize,
    /// The rules the passes followed.
    pub rules: EvalRules,
    /// The recall points, in order (the script's per-threshold table).
    pub points: Vec<RecallPoint>,
}

/// AB3DMOT's `getThresholds`: from the true-positive scores and the number of ground-truth
/// objects, the score thresholds that reach recalls 1/40, 2/40, ... and those recalls.
pub fn recall_thresholds(tp_scores: &[f64], num_gt: u64) -> (Vec<f64>, Vec<f64>) {
    let mut scores = tp_scores.to_vec();
    scores.sort_by(|a, b| b.total_cmp(a));
    let n = num_gt as f64;
    let step = 1.0 / (NUM_RECALL_POINTS as f64 - 1.0);
    let mut current = 0.0;
    let mut thresholds = Vec::new();
    let mut recalls = Vec::new();
    let last = scores.len().saturating_sub(1);
    for (i, &s) in scores.iter().enumerate() {
        let l_recall = (i + 1) as f64 / n;
        let r_recall = if i < last {
            (i + 2) as f64 / n
        } else {
            l_recall
        };
        if (r_recall - current) < (current - l_recall) && i < last {
            continue;
        }
        thresholds.push(s);
        recalls.push(current);
        current += step;
    }
    if !thresholds.is_empty() {
        thresholds.remove(0);
        recalls.remove(0);
    }
    (thresholds, recalls)
}

/// Evaluates one class over sequences with the KITTI protocol, sAMOTA/AMOTA and HOTA.
pub fn evaluate(seqs: &[EvalSequence], cfg: &EvalConfig) -> EvalSummary {
    let no_threshold = match cfg.rules {
        EvalRules::Reference => REFERENCE_NO_THRESHOLD,
        EvalRules::Strict => f64::NEG_INFINITY,
    };
    let mut run = KittiRun::new(seqs, cfg);
    let first = run.pass(no_threshold);
    // TP + FN: the scored ground truth under the strict rules; under the reference rules the
    // matches to ignored ground truth too (and `tp_scores` has their scores).
    let (thresholds, recalls) =
        recall_thresholds(&first.tp_scores, first.clear.tp + first.clear.fn_);
    let denom = (NUM_RECALL_POINTS - 1) as f64;
    let (mut s_sum, mut m_sum, mut p_sum) = (0.0, 0.0, 0.0);
    // AB3DMOT starts from MOTA 0 with no threshold and keeps the first strictly better one.
    let (mut best_mota, mut best_threshold) = (0.0, no_threshold);
    let mut points = Vec::with_capacity(thresholds.len());
    for (&th, &r) in thresholds.iter().zip(&recalls) {
        let pass = run.pass(th);
        let c = &pass.clear;
        let smota = c.smota(r);
        tracing::debug!(
            recall = r,
            threshold = th,
            tp = c.tp,
            fp = c.fp,
            fn_ = c.fn_,
            ids = c.id_switches,
            smota,
            "sAMOTA recall point"
        );
        s_sum += smota;
        m_sum += c.mota();
        p_sum += c.motp();
        if c.mota() > best_mota {
            (best_mota, best_threshold) = (c.mota(), th);
        }
        points.push(RecallPoint {
            recall: r,
            threshold: th,
            smota,
            clear: *c,
        });
    }
    // The script evaluates once more at the best threshold (under the reference rules on what
    // the passes before left behind).
    let final_pass = run.pass(best_threshold);
    EvalSummary {
        samota: s_sum / denom,
        amota: m_sum / denom,
        amotp: p_sum / denom,
        best_threshold,
        clear: final_pass.clear,
        hota: hota(seqs, &final_pass.kept),
        clear_all: first.clear,
        num_thresholds: thresholds.len(),
        rules: cfg.rules,
        points,
    }
}
