//! Pseudo-label quality as the PPT paper assesses it: a pseudo-label track is matched to a
//! ground-truth track on the past (mean centre distance under 2 m over the observed past
//! window), and its continuation is scored as if it were a one-mode forecast of the ground-truth
//! future (minADE, minFDE, miss rate). Tracking metrics of the same tracks come from
//! ppt-tracking's evaluation ([`tracking_metrics`]).

use std::collections::{BTreeMap, BTreeSet, HashMap};

use nalgebra::{Point3, Vector3};
use ppt_dataset::{State, Track, TrajectoryTable};
use ppt_geometry::{Box3, StampNs};
use ppt_tracking::assignment::CostMatrix;
use ppt_tracking::eval::{self, EvalConfig, EvalFrame, EvalGt, EvalTrack, MotAccumulator};
use serde::{Deserialize, Serialize};

use crate::e2e::distance;
use ppt_forecast::grid::{grid_step, resample_track};

/// Windows and thresholds of the quality assessment.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct QualityConfig {
    /// Grid rate, Hz.
    pub hz: f64,
    /// Past steps including the current one.
    pub past_steps: usize,
    /// Future steps scored.
    pub future_steps: usize,
    /// A pseudo-label matches when its mean distance to the ground-truth past is below this, m.
    pub match_m: f64,
    /// A forecast misses when its final error exceeds this, m.
    pub miss_m: f64,
    /// Distance between evaluated times, steps.
    pub stride: usize,
}

impl Default for QualityConfig {
    fn default() -> Self {
        Self {
            hz: 10.0,
            past_steps: 20,
            future_steps: 30,
            match_m: 2.0,
            miss_m: 2.0,
            stride: 5,
        }
    }
}

/// Scores of one pseudo-label source.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct QualityRow {
    /// Ground-truth targets (fully observed past and future at an evaluated time).
    pub targets: usize,
    /// Targets with a pseudo-label matched on the past.
    pub matched: usize,
    /// Matched targets whose pseudo-label also covers the whole future: the scored ones.
    pub covered: usize,
    /// Mean ADE over covered targets, metres (NaN when none is covered).
    pub min_ade: f64,
    /// Mean FDE over covered targets, metres.
    pub min_fde: f64,
    /// Share of covered targets with FDE above the miss threshold.
    pub miss_rate: f64,
    /// Share of all targets that are not covered or missed: the miss rate when a missing
    /// pseudo-label counts as a miss.
    pub miss_rate_all: f64,
}

/// Positions of a track indexed by grid step (the state nearest to each step).
fn grid(track: &Track, step_ns: i64) -> HashMap<i64, [f64; 2]> {
    resample_track(track, step_ns)
        .states
        .iter()
        .filter_map(|s| grid_step(s.stamp_ns, step_ns).map(|(k, _)| (k, [s.x, s.y])))
        .collect()
}

fn by_log(table: &TrajectoryTable) -> BTreeMap<&str, Vec<&Track>> {
    let mut m: BTreeMap<&str, Vec<&Track>> = BTreeMap::new();
    for t in &table.tracks {
        m.entry(t.log.as_str()).or_default().push(t);
    }
    m
}

/// Mean distance between two tracks over the steps `from..=to` where both are present;
/// `None` unless both are present at `to`.
fn past_distance(
    a: &HashMap<i64, [f64; 2]>,
    b: &HashMap<i64, [f64; 2]>,
    from: i64,
    to: i64,
) -> Option<f64> {
    a.get(&to)?;
    b.get(&to)?;
    let (mut s, mut n) = (0.0, 0usize);
    for k in from..=to {
        if let (Some(p), Some(q)) = (a.get(&k), b.get(&k)) {
            s += distance(*p, *q);
            n += 1;
        }
    }
    (n > 0).then(|| s / n as f64)
}

/// Scores `pseudo` against `gt` (tables of the same logs, map frame).
pub fn pseudo_label_quality(
    gt: &TrajectoryTable,
    pseudo: &TrajectoryTable,
    cfg: &QualityConfig,
) -> QualityRow {
    let step = (1e9 / cfg.hz).round() as i64;
    let (past, fut) = (cfg.past_steps.max(1) as i64, cfg.future_steps.max(1) as i64);
    let pseudo_logs = by_log(pseudo);
    let mut row = QualityRow::default();
    let (mut ade_sum, mut fde_sum, mut misses) = (0.0, 0.0, 0usize);
    for (log, gts) in by_log(gt) {
        let gt_grids: Vec<HashMap<i64, [f64; 2]>> = gts.iter().map(|t| grid(t, step)).collect();
        let pl_grids: Vec<HashMap<i64, [f64; 2]>> = pseudo_logs
            .get(log)
            .map(|ts| ts.iter().map(|t| grid(t, step)).collect())
            .unwrap_or_default();
        let mut times: Vec<i64> = gt_grids.iter().flat_map(|g| g.keys().copied()).collect();
        times.sort_unstable();
        times.dedup();
        for t0 in times
            .into_iter()
            .filter(|t| t.rem_euclid(cfg.stride.max(1) as i64) == 0)
        {
            let targets: Vec<usize> = gt_grids
                .iter()
                .enumerate()
                .filter(|(_, g)| ((t0 - past + 1)..=(t0 + fut)).all(|k| g.contains_key(&k)))
                .map(|(i, _)| i)
                .collect();
            // Every (target, pseudo-label) pair under the threshold, matched greedily.
            let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
            for &ti in &targets {
                let Some(g) = gt_grids.get(ti) else { continue };
                for (pi, p) in pl_grids.iter().enumerate() {
                    if let Some(d) = past_distance(g, p, t0 - past + 1, t0) {
                        if d < cfg.match_m {
                            pairs.push((d, ti, pi));
                        }
                    }
                }
            }
            pairs.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
            let (mut used_gt, mut used_pl) = (Vec::new(), Vec::new());
            row.targets += targets.len();
            for (_, ti, pi) in pairs {
                if used_gt.contains(&ti) || used_pl.contains(&pi) {
                    continue;
                }
                used_gt.push(ti);
                used_pl.push(pi);
                row.matched += 1;
                let (Some(g), Some(p)) = (gt_grids.get(ti), pl_grids.get(pi)) else {
                    continue;
                };
                let errs: Option<Vec<f64>> = ((t0 + 1)..=(t0 + fut))
                    .map(|k| Some(distance(*g.get(&k)?, *p.get(&k)?)))
                    .collect();
                let Some(errs) = errs else { continue };
                row.covered += 1;
                let fde = errs.last().copied().unwrap_or(0.0);
                ade_sum += errs.iter().sum::<f64>() / errs.len().max(1) as f64;
                fde_sum += fde;
                misses += usize::from(fde > cfg.miss_m);
            }
        }
    }
    // NaN, not 0, when nothing is covered: there is no error to average.
    let n = row.covered as f64;
    row.min_ade = ade_sum / n;
    row.min_fde = fde_sum / n;
    row.miss_rate = misses as f64 / n;
    row.miss_rate_all = if row.targets == 0 {
        0.0
    } else {
        (misses + row.targets - row.covered) as f64 / row.targets as f64
    };
    row
}

/// Tracking metrics of a pseudo-label source, from ppt-tracking's evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrackingRow {
    /// CLEAR MOTA with 2 m centre-distance matching (motmetrics semantics).
    pub mota_2m: f64,
    /// Mean matched centre distance, metres.
    pub motp_2m: f64,
    /// Identity switches.
    pub id_switches: u64,
    /// sAMOTA with 3D IoU 0.25 (KITTI/AB3DMOT protocol, no image-space ignore rules).
    pub samota: f64,
    /// AMOTA of the same pass.
    pub amota: f64,
    /// HOTA of the same pass.
    pub hota: f64,
}

fn state_box(s: &State) -> Box3 {
    Box3::new(
        Point3::new(s.x, s.y, s.z),
        Vector3::new(s.l, s.w, s.h),
        s.yaw,
    )
}

/// Labelled ground-truth states the ego's sensor could not see (by log: track id and stamp),
/// don't-care for [`tracking_metrics`]; empty for real labels, which annotators made from what
/// the sensors saw. Simulated logs fill it with `ppt_sim::VisibilityRule::IDEAL`.
pub type HiddenStates = BTreeMap<String, BTreeSet<(i64, StampNs)>>;

type Frames<'a> = BTreeMap<(&'a str, i64), (Vec<(i64, &'a State)>, Vec<(i64, &'a State)>)>;

/// CLEAR (2 m), sAMOTA/AMOTA and HOTA (IoU 0.25) of `pseudo` against `gt`, frame by frame.
///
/// States in `hidden` are don't-care: in the IoU evaluation they are ignored ground truth (not a
/// miss when unmatched, a tracker box matched to one is no false positive, as the KITTI devkit
/// treats its ignored labels); for the 2 m CLEAR counts they are left out, and so is every
/// tracker box whose nearest ground truth within 2 m is a hidden one. The states of `unlabelled`
/// (objects beyond the labelling range) are don't-care in the same way.
pub fn tracking_metrics(
    gt: &TrajectoryTable,
    pseudo: &TrajectoryTable,
    hidden: &HiddenStates,
    unlabelled: &TrajectoryTable,
) -> TrackingRow {
    let mut frames: Frames<'_> = BTreeMap::new();
    let mut dont_care: BTreeSet<(&str, i64, StampNs)> = BTreeSet::new();
    for t in &unlabelled.tracks {
        for s in &t.states {
            dont_care.insert((t.log.as_str(), t.track_id, s.stamp_ns));
        }
    }
    for t in gt.tracks.iter().chain(&unlabelled.tracks) {
        for s in &t.states {
            frames
                .entry((t.log.as_str(), s.stamp_ns))
                .or_default()
                .0
                .push((t.track_id, s));
        }
    }
    for t in &pseudo.tracks {
        for s in &t.states {
            if let Some(f) = frames.get_mut(&(t.log.as_str(), s.stamp_ns)) {
                f.1.push((t.track_id, s));
            }
        }
    }
    let mut acc = MotAccumulator::new();
    let mut seqs: BTreeMap<&str, Vec<EvalFrame>> = BTreeMap::new();
    let full_image = [0.0, 0.0, 1e4, 1e4];
    for ((log, stamp), (g, p)) in &frames {
        let hidden_in_log = hidden.get(*log);
        let is_hidden = |id: i64| {
            hidden_in_log.is_some_and(|h| h.contains(&(id, *stamp)))
                || dont_care.contains(&(*log, id, *stamp))
        };
        // 2 m CLEAR: hidden ground truth and the tracker boxes nearest to it are left out.
        let seen: Vec<&(i64, &State)> = g.iter().filter(|(id, _)| !is_hidden(*id)).collect();
        let kept: Vec<&(i64, &State)> = p
            .iter()
            .filter(|(_, b)| {
                let nearest = g
                    .iter()
                    .map(|(id, a)| (distance([a.x, a.y], [b.x, b.y]), *id))
                    .filter(|(d, _)| *d <= 2.0)
                    .min_by(|x, y| x.0.total_cmp(&y.0));
                !nearest.is_some_and(|(_, id)| is_hidden(id))
            })
            .collect();
        let oids: Vec<i64> = seen.iter().map(|(id, _)| *id).collect();
        let hids: Vec<i64> = kept.iter().map(|(id, _)| *id).collect();
        let d = CostMatrix::from_fn(seen.len(), kept.len(), |i, j| {
            match (seen.get(i), kept.get(j)) {
                (Some((_, a)), Some((_, b))) => {
                    let d = distance([a.x, a.y], [b.x, b.y]);
                    if d <= 2.0 {
                        d
                    } else {
                        f64::NAN
                    }
                }
                _ => f64::NAN,
            }
        });
        acc.update(&oids, &hids, &d);
        seqs.entry(log).or_default().push(EvalFrame {
            gt: g
                .iter()
                .map(|(id, s)| EvalGt {
                    id: *id,
                    bbox: state_box(s),
                    bbox2d: full_image,
                    ignore: is_hidden(*id),
                })
                .collect(),
            tracks: p
                .iter()
                .map(|(id, s)| EvalTrack {
                    id: *id,
                    bbox: state_box(s),
                    bbox2d: full_image,
                    score: s.score,
                })
                .collect(),
            dont_care: Vec::new(),
        });
    }
    let mot = acc.summary();
    let seqs: Vec<Vec<EvalFrame>> = seqs.into_values().collect();
    let summary = eval::evaluate(
        &seqs,
        &EvalConfig {
            min_height_px: 0.0,
            ..Default::default()
        },
    );
    TrackingRow {
        mota_2m: mot.mota(),
        motp_2m: mot.motp(),
        id_switches: mot.num_switches,
        samota: summary.samota,
        amota: summary.amota,
        hota: summary.hota.hota,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ppt_geometry::ObjectClass;

    fn track(id: i64, n: usize, f: impl Fn(usize) -> [f64; 2]) -> Track {
        Track {
            source: "s".into(),
            log: "log".into(),
            track_id: id,
            class: ObjectClass::Car,
            states: (0..n)
                .map(|k| {
                    let [x, y] = f(k);
                    State {
                        stamp_ns: k as i64 * 100_000_000,
                        x,
                        y,
                        z: 0.0,
                        yaw: 0.0,
                        l: 4.0,
                        w: 2.0,
                        h: 1.5,
                        vx: 0.0,
                        vy: 0.0,
                        score: 1.0,
                    }
                })
                .collect(),
        }
    }

    fn cfg() -> QualityConfig {
        QualityConfig {
            past_steps: 3,
            future_steps: 4,
            stride: 1,
            ..Default::default()
        }
    }

    #[test]
    fn offset_track_scores_its_offset_and_far_or_short_tracks_do_not() {
        let gt = TrajectoryTable {
            tracks: vec![track(1, 10, |k| [k as f64, 0.0])],
        };
        // 0.5 m to the side the whole time: ADE = FDE = 0.5, never a miss.
        let near = TrajectoryTable {
            tracks: vec![track(7, 10, |k| [k as f64, 0.5])],
        };
        let q = pseudo_label_quality(&gt, &near, &cfg());
        // Targets at t0 = 2, 3, 4, 5 (3 past, 4 future within 0..=9).
        assert_eq!((q.targets, q.matched, q.covered), (4, 4, 4));
        assert!((q.min_ade - 0.5).abs() < 1e-12 && (q.min_fde - 0.5).abs() < 1e-12);
        assert_eq!((q.miss_rate, q.miss_rate_all), (0.0, 0.0));
        // Drifting sideways 0.75 m per step after step 2: mean past distances at t0 = 2..=5 are
        // 0, 0.25, 0.75, 1.5 (all matched); FDEs 3, 3.75, 4.5, 5.25 (all misses); ADEs 1.875,
        // 2.625, 3.375, 4.125.
        let drifting = TrajectoryTable {
            tracks: vec![track(7, 10, |k| {
                [k as f64, 0.75 * k.saturating_sub(2) as f64]
            })],
        };
        let q = pseudo_label_quality(&gt, &drifting, &cfg());
        assert_eq!((q.matched, q.covered), (4, 4));
        assert!((q.min_fde - 4.125).abs() < 1e-12 && (q.min_ade - 3.0).abs() < 1e-12);
        assert_eq!(q.miss_rate, 1.0);
        // A track 3 m away never matches; a track that ends early is matched but not covered.
        let far = TrajectoryTable {
            tracks: vec![track(7, 10, |k| [k as f64, 3.0])],
        };
        assert_eq!(pseudo_label_quality(&gt, &far, &cfg()).matched, 0);
        let short = TrajectoryTable {
            tracks: vec![track(7, 6, |k| [k as f64, 0.0])],
        };
        let q = pseudo_label_quality(&gt, &short, &cfg());
        // t0 = 2..=5 all match on the past; only t0 = 1 would be covered, and it is not a target.
        assert_eq!((q.matched, q.covered), (4, 0));
        assert_eq!(q.miss_rate_all, 1.0);
    }

    #[test]
    fn perfect_tracks_have_perfect_tracking_metrics() {
        let gt = TrajectoryTable {
            tracks: vec![
                track(1, 10, |k| [k as f64, 0.0]),
                track(2, 10, |k| [k as f64, 10.0]),
            ],
        };
        let none = HiddenStates::new();
        let r = tracking_metrics(&gt, &gt, &none, &TrajectoryTable::default());
        assert!((r.mota_2m - 1.0).abs() < 1e-12 && r.motp_2m.abs() < 1e-12);
        assert_eq!(r.id_switches, 0);
        assert!((r.hota - 1.0).abs() < 1e-9, "{r:?}");
        // Swapping identities half way is one switch per object.
        let mut swapped = gt.clone();
        let (a, b) = swapped.tracks.split_at_mut(1);
        for k in 5..10 {
            std::mem::swap(&mut a[0].states[k], &mut b[0].states[k]);
        }
        let r = tracking_metrics(&gt, &swapped, &none, &TrajectoryTable::default());
        assert_eq!(r.id_switches, 2);
        assert!(r.mota_2m < 1.0);
        // With object 2 hidden from frame 5 on, its swapped half is don't-care: no switch of 2,
        // and the box object 1's half went to is matched to hidden ground truth, not a false
        // positive. Object 1 still switches (from track 1 to track 2).
        let hidden: HiddenStates = [(
            "log".to_string(),
            (5..10).map(|k| (2, k as i64 * 100_000_000)).collect(),
        )]
        .into();
        let r = tracking_metrics(&gt, &swapped, &hidden, &TrajectoryTable::default());
        assert_eq!(r.id_switches, 1, "{r:?}");
        // Hiding everything a tracker misses restores a perfect score.
        let half = TrajectoryTable {
            tracks: vec![gt.tracks[0].clone()],
        };
        let all_of_2: HiddenStates = [(
            "log".to_string(),
            (0..10).map(|k| (2, k as i64 * 100_000_000)).collect(),
        )]
        .into();
        let r = tracking_metrics(&gt, &half, &all_of_2, &TrajectoryTable::default());
        // The same as a perfect tracker on a world with object 1 only.
        let alone = tracking_metrics(&half, &half, &none, &TrajectoryTable::default());
        assert!((r.mota_2m - 1.0).abs() < 1e-12, "{r:?}");
        assert!(
            (r.samota - alone.samota).abs() < 1e-12 && (r.hota - alone.hota).abs() < 1e-12,
            "{r:?} vs {alone:?}"
        );
    }
}
