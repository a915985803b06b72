//! One pass of the KITTI tracking devkit (`evaluate_tracking.py`, as AB3DMOT's `evaluate.py`
//! runs it with 3D IoU): per-frame Hungarian on IoU with a threshold, DontCare / small-box /
//! neighbouring-class / truncation ignore rules, trajectory-based ID switches, fragmentations and
//! MT/PT/ML.

use std::collections::BTreeMap;

use super::clear::ClearMetrics;
use super::{box2d_overlap_of_first, EvalConfig, EvalSequence};
use crate::assignment::{hungarian_gated, CostMatrix};
use crate::iou::iou_3d;

/// What a pass found, beyond the counts: what HOTA and threshold selection need.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct KittiPass {
    /// CLEAR MOT counts.
    pub clear: ClearMetrics,
    /// Scores of the tracker objects of the non-ignored true positives.
    pub tp_scores: Vec<f64>,
    /// Per sequence, per frame: (indices of scored ground truth, indices of scored tracker
    /// objects), i.e. everything the ignore rules did not remove.
    pub kept: Vec<Vec<(Vec<usize>, Vec<usize>)>>,
}

/// Runs the devkit over all sequences, keeping the tracks whose mean score over their sequence
/// is at least `score_threshold` (AB3DMOT `evaluate.py`: whole tracks are kept or dropped).
pub fn kitti_clear(seqs: &[EvalSequence], cfg: &EvalConfig, score_threshold: f64) -> KittiPass {
    let mut out = KittiPass::default();
    for seq in seqs {
        let track_score = track_mean_scores(seq);
        let score_of = |id: i64| track_score.get(&id).copied().unwrap_or(f64::NEG_INFINITY);
        // gt id -> per-frame (assigned tracker id or -1, ignored)
        let mut trajectories: BTreeMap<i64, Vec<(i64, bool)>> = BTreeMap::new();
        let mut kept_seq = Vec::with_capacity(seq.len());
        for frame in seq {
            let trk: Vec<usize> = (0..frame.tracks.len())
                .filter(|&j| {
                    frame
                        .tracks
                        .get(j)
                        .is_some_and(|t| score_of(t.id) >= score_threshold)
                })
                .collect();
            let sim = CostMatrix::from_fn(frame.gt.len(), trk.len(), |i, j| {
                match (
                    frame.gt.get(i),
                    trk.get(j).and_then(|&k| frame.tracks.get(k)),
                ) {
                    (Some(g), Some(t)) => iou_3d(&g.bbox, &t.bbox),
                    _ => 0.0,
                }
            });
            let cost = CostMatrix::from_fn(sim.rows(), sim.cols(), |i, j| {
                1.0 - sim.get(i, j).unwrap_or(0.0)
            });
            let pairs = hungarian_gated(&cost, |i, j| {
                sim.get(i, j).is_some_and(|s| s >= cfg.iou_threshold)
            });
            let mut gt_match: Vec<Option<usize>> = vec![None; frame.gt.len()];
            let mut trk_matched = vec![false; trk.len()];
            for &(i, j) in &pairs {
                if let Some(m) = gt_match.get_mut(i) {
                    *m = Some(j);
                }
                if let Some(m) = trk_matched.get_mut(j) {
                    *m = true;
                }
            }
            let mut kept_gt = Vec::new();
            let mut kept_trk = Vec::new();
            let mut trk_to_ignored_gt = vec![false; trk.len()];
            for (i, g) in frame.gt.iter().enumerate() {
                let m = gt_match.get(i).copied().flatten();
                let tid = m
                    .and_then(|j| trk.get(j))
                    .and_then(|&k| frame.tracks.get(k))
                    .map_or(-1, |t| t.id);
                trajectories.entry(g.id).or_default().push((tid, g.ignore));
                if g.ignore {
                    if let Some(flag) = m.and_then(|j| trk_to_ignored_gt.get_mut(j)) {
                        *flag = true;
                    }
                    continue;
                }
                kept_gt.push(i);
                out.clear.num_gt += 1;
                match m {
                    Some(j) => {
                        out.clear.tp += 1;
                        out.clear.similarity_sum += sim.get(i, j).unwrap_or(0.0);
                        if let Some(t) = trk.get(j).and_then(|&k| frame.tracks.get(k)) {
                            out.tp_scores.push(score_of(t.id));
                        }
                    }
                    None => out.clear.fn_ += 1,
                }
            }
            for (j, &k) in trk.iter().enumerate() {
                let Some(t) = frame.tracks.get(k) else {
                    continue;
                };
                if trk_matched.get(j).copied().unwrap_or(false) {
                    if !trk_to_ignored_gt.get(j).copied().unwrap_or(false) {
                        kept_trk.push(k);
                    }
                    continue;
                }
                let height = (t.bbox2d[3] - t.bbox2d[1]).abs();
                let in_dont_care = frame
                    .dont_care
                    .iter()
                    .any(|d| box2d_overlap_of_first(&t.bbox2d, d) > cfg.dont_care_overlap);
                if height <= cfg.min_height_px || in_dont_care {
                    continue; // ignored tracker object
                }
                out.clear.fp += 1;
                kept_trk.push(k);
            }
            kept_seq.push((kept_gt, kept_trk));
        }
        for g in trajectories.values() {
            trajectory_stats(g, &mut out.clear);
        }
        out.kept.push(kept_seq);
    }
    out
}

/// AB3DMOT's confidence of a whole track: the mean of its per-frame scores over the sequence.
/// `evaluate.py` thresholds tracks, not boxes, on it (a track is kept or dropped as a whole) and
/// scores every box of the track with it, so the recall thresholds come from these means too.
fn track_mean_scores(seq: &EvalSequence) -> BTreeMap<i64, f64> {
    let mut sums: BTreeMap<i64, (f64, u32)> = BTreeMap::new();
    for t in seq.iter().flat_map(|f| &f.tracks) {
        let e = sums.entry(t.id).or_insert((0.0, 0));
        e.0 += t.score;
        e.1 += 1;
    }
    sums.into_iter()
        .map(|(id, (sum, n))| (id, sum / f64::from(n.max(1))))
        .collect()
}

/// The devkit's per-trajectory loop: ID switches, fragmentations and MT/PT/ML.
fn trajectory_stats(g: &[(i64, bool)], m: &mut ClearMetrics) {
    let Some(&(first, _)) = g.first() else {
        return;
    };
    if g.iter().all(|&(_, ign)| ign) {
        return;
    }
    if g.iter().all(|&(id, _)| id == -1) {
        m.mostly_lost += 1;
        return;
    }
    let id = |f: usize| g.get(f).map_or(-1, |x| x.0);
    let ign = |f: usize| g.get(f).is_some_and(|x| x.1);
    let mut last_id = first;
    let mut tracked = u64::from(first >= 0);
    let n = g.len();
    let mut f = 0;
    for ff in 1..n {
        f = ff;
        if ign(f) {
            last_id = -1;
            continue;
        }
        if last_id != id(f) && last_id != -1 && id(f) != -1 && id(f - 1) != -1 {
            m.id_switches += 1;
        }
        if f < n - 1 && id(f - 1) != id(f) && last_id != -1 && id(f) != -1 && id(f + 1) != -1 {
            m.fragments += 1;
        }
        if id(f) != -1 {
            tracked += 1;
            last_id = id(f);
        }
    }
    if n > 1 && id(f - 1) != id(f) && last_id != -1 && id(f) != -1 && !ign(f) {
        m.fragments += 1;
    }
    let counted = n - g.iter().filter(|x| x.1).count();
    let ratio = tracked as f64 / counted.max(1) as f64;
    if ratio > 0.8 {
        m.mostly_tracked += 1;
    } else if ratio < 0.2 {
        m.mostly_lost += 1;
    } else {
        m.partially_tracked += 1;
    }
}
