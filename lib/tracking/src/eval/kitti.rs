//! One pass of the KITTI tracking devkit (`evaluate_tracking.py`, as AB3DMOT's `evaluate.py`
//! runs it with 3D IoU): per-frame Hungarian on IoU with a threshold, DontCare / small-box /
//! neighbouring-class / truncation ignore rules, trajectory-based ID switches, fragmentations and
//! MT/PT/ML. [`KittiRun`] holds what passes of one evaluation share under the reference rules.

use std::collections::BTreeMap;

use super::clear::ClearMetrics;
use super::{box2d_overlap_of_first, EvalConfig, EvalRules, EvalSequence};
use crate::assignment::{hungarian_gated, CostMatrix};
use crate::iou::iou_3d;

/// What a pass found, beyond the counts: what HOTA and threshold selection need.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct KittiPass {
    /// CLEAR MOT counts.
    pub clear: ClearMetrics,
    /// Scores (track means) of the tracker objects of the true positives: every match under the
    /// reference rules, matches to scored ground truth only under the strict ones.
    pub tp_scores: Vec<f64>,
    /// Per sequence, per frame: (indices of scored ground truth, indices of scored tracker
    /// objects), i.e. everything the ignore rules did not remove.
    pub kept: Vec<Vec<(Vec<usize>, Vec<usize>)>>,
}

/// The passes of one evaluation over the same frames. Under the strict rules every pass starts
/// from the frames as given. Under the reference rules a pass leaves behind what `evaluate.py`
/// leaves on its tracker objects, which the next pass reads: every box's score replaced by its
/// track's mean, so later passes average those averages again; and each box's `valid` flag,
/// set when the box is matched and never reset, so a box matched in some pass is no longer
/// ignored for its height or a DontCare region when a later pass leaves it unmatched (a box
/// that took a ground truth only while a better-placed track was below the threshold, then lost
/// it when that track came back).
#[derive(Debug, Clone)]
pub struct KittiRun<'a> {
    seqs: &'a [EvalSequence],
    cfg: EvalConfig,
    /// Per sequence, frame and tracker object: the score the next pass averages.
    scores: Vec<Vec<Vec<f64>>>,
    /// Per sequence, frame and tracker object: matched in some pass so far.
    matched: Vec<Vec<Vec<bool>>>,
}

impl<'a> KittiRun<'a> {
    /// A run over `seqs` starting from the boxes' own scores, nothing matched yet.
    pub fn new(seqs: &'a [EvalSequence], cfg: &EvalConfig) -> Self {
        let scores = seqs
            .iter()
            .map(|seq| {
                seq.iter()
                    .map(|f| f.tracks.iter().map(|t| t.score).collect())
                    .collect()
            })
            .collect();
        let matched = seqs
            .iter()
            .map(|seq| seq.iter().map(|f| vec![false; f.tracks.len()]).collect())
            .collect();
        Self {
            seqs,
            cfg: *cfg,
            scores,
            matched,
        }
    }

    /// One pass keeping the tracks whose mean score over their sequence is at least
    /// `score_threshold` (AB3DMOT `evaluate.py`: whole tracks are kept or dropped).
    pub fn pass(&mut self, score_threshold: f64) -> KittiPass {
        let cfg = self.cfg;
        let reference = cfg.rules == EvalRules::Reference;
        let mut out = KittiPass::default();
        for (s, seq) in self.seqs.iter().enumerate() {
            let track_score = if reference {
                let Some(scores) = self.scores.get_mut(s) else {
                    continue;
                };
                replace_by_track_means(seq, scores)
            } else {
                track_mean_scores(seq)
            };
            let score_of = |id: i64| track_score.get(&id).copied().unwrap_or(f64::NEG_INFINITY);
            let mut matched_seq = self.matched.get_mut(s);
            // gt id -> per-frame (assigned tracker id or -1, ignored)
            let mut trajectories: BTreeMap<i64, Vec<(i64, bool)>> = BTreeMap::new();
            let mut kept_seq = Vec::with_capacity(seq.len());
            for (f, frame) in seq.iter().enumerate() {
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
                    if reference {
                        // `c <= 1 - min_overlap` on the cost c = 1 - IoU, as the script gates.
                        cost.get(i, j).is_some_and(|c| c <= 1.0 - cfg.iou_threshold)
                    } else {
                        sim.get(i, j).is_some_and(|s| s >= cfg.iou_threshold)
                    }
                });
                // The overlap a match adds to MOTP: the script sums 1 - c.
                let overlap = |i: usize, j: usize| {
                    if reference {
                        1.0 - cost.get(i, j).unwrap_or(1.0)
                    } else {
                        sim.get(i, j).unwrap_or(0.0)
                    }
                };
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
                // Unmatched boxes exempt from the ignore rules: under the reference rules those
                // matched in an earlier pass (`valid`); under the strict ones none.
                let mut exempt = vec![false; trk.len()];
                if let Some(flags) = matched_seq.as_mut().and_then(|m| m.get_mut(f)) {
                    for (j, &k) in trk.iter().enumerate() {
                        let (Some(flag), Some(e)) = (flags.get_mut(k), exempt.get_mut(j)) else {
                            continue;
                        };
                        *e = reference && *flag;
                        *flag |= trk_matched.get(j).copied().unwrap_or(false);
                    }
                }
                let mut kept_gt = Vec::new();
                let mut kept_trk = Vec::new();
                let mut trk_to_ignored_gt = vec![false; trk.len()];
                for (i, g) in frame.gt.iter().enumerate() {
                    let m = gt_match.get(i).copied().flatten();
                    let t = m
                        .and_then(|j| trk.get(j))
                        .and_then(|&k| frame.tracks.get(k));
                    trajectories
                        .entry(g.id)
                        .or_default()
                        .push((t.map_or(-1, |t| t.id), g.ignore));
                    if let (Some(j), Some(t)) = (m, t) {
                        if g.ignore {
                            out.clear.ignored_matches += 1;
                        }
                        if reference || !g.ignore {
                            out.clear.tp += 1;
                            out.clear.similarity_sum += overlap(i, j);
                            out.tp_scores.push(score_of(t.id));
                        }
                    }
                    if g.ignore {
                        if let Some(flag) = m.and_then(|j| trk_to_ignored_gt.get_mut(j)) {
                            *flag = true;
                        }
                        continue;
                    }
                    kept_gt.push(i);
                    out.clear.num_gt += 1;
                    if m.is_none() {
                        out.clear.fn_ += 1;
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
                    let exempt = exempt.get(j).copied().unwrap_or(false);
                    if (height <= cfg.min_height_px || in_dont_care) && !exempt {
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
}

/// One pass over all sequences from the boxes' own scores (the first pass of an evaluation),
/// keeping the tracks whose mean score over their sequence is at least `score_threshold`.
pub fn kitti_clear(seqs: &[EvalSequence], cfg: &EvalConfig, score_threshold: f64) -> KittiPass {
    KittiRun::new(seqs, cfg).pass(score_threshold)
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

/// `evaluate.py`'s track means: per track, `sum(scores) / float(len(scores))` over the scores
/// its boxes carry (frame by frame, in file order), then every box's score replaced by its
/// track's mean, which is what the next pass averages.
fn replace_by_track_means(seq: &EvalSequence, scores: &mut [Vec<f64>]) -> BTreeMap<i64, f64> {
    let mut lists: BTreeMap<i64, Vec<f64>> = BTreeMap::new();
    for (frame, s) in seq.iter().zip(scores.iter()) {
        for (t, &score) in frame.tracks.iter().zip(s) {
            lists.entry(t.id).or_default().push(score);
        }
    }
    let means: BTreeMap<i64, f64> = lists
        .into_iter()
        .map(|(id, l)| (id, python_sum(&l) / l.len().max(1) as f64))
        .collect();
    for (frame, s) in seq.iter().zip(scores.iter_mut()) {
        for (t, score) in frame.tracks.iter().zip(s.iter_mut()) {
            if let Some(&m) = means.get(&t.id) {
                *score = m;
            }
        }
    }
    means
}

/// Python's built-in `sum` of a list of floats as the reference figures were made with: left
/// to right from 0. (CPython 3.12 and later sum floats with Neumaier's compensation instead;
/// with that, the re-averaged means would mostly stay put and pc3t's car sAMOTA would read
/// 94.14 instead of the published script output 91.65, so the reference ran on an older Python.)
fn python_sum(values: &[f64]) -> f64 {
    values.iter().fold(0.0, |a, &b| a + b)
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
