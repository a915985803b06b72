//! End-to-end forecasting mAP (mAP_f) of the Argoverse 2 protocol (Peri et al., "Forecasting
//! from LiDAR via future object detection"; used by Modular4Cast and Valeo4Cast), reimplemented
//! to agree with `av2.evaluation.forecasting.eval` number for number.
//!
//! Per category, motion profile and distance threshold: forecasts are ranked by detection score
//! and greedily matched to the nearest unmatched ground-truth agent of the frame on the current
//! position (strictly closer than the threshold). A match is a true positive when the chosen mode
//! (the most probable for top-1, else the lowest-ADE of the first `top_k`) ends strictly within
//! `threshold + category speed` of the ground-truth end point (the threshold grows linearly with
//! the horizon). AP interpolates precision at 101 recall samples; mAP_f averages the AP of the
//! thresholds, ADE/FDE are the means over matched agents at the 2 m threshold (capped at 50 m,
//! 50 m when nothing is a true positive). Unmatched forecasts count as false positives of the
//! profile of their most probable mode.
//!
//! Two av2 details are kept on purpose so that numbers are comparable: the profile of a forecast
//! scales its threshold by `FORECAST_SCALAR[number of modes]` (av2 indexes with the mode count,
//! not the horizon), and frames without any ground-truth agent are not scored at all.

mod ap;
mod convert;
mod profile;

use std::collections::{BTreeMap, BTreeSet, HashSet};

use serde::{Deserialize, Serialize};

pub use ap::{average_precision, interp, NUM_RECALL_SAMPLES};
pub use convert::{gt_frames, LabelFrame, LabelObject};
pub use profile::{
    av2_categories, av2_category, category_velocity, classify, distance, forecast_scalar, Profile,
};

use crate::ExperimentError;

/// Evaluation settings; [`E2eConfig::default`] is av2's (K = 5, 50 m, 6 steps of 0.5 s).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct E2eConfig {
    /// Modes scored: 1 scores the most probable mode, more the best-ADE of the first `top_k`.
    pub top_k: usize,
    /// Agents (ground truth and forecasts) farther than this from the ego are dropped, metres.
    pub max_range_m: f64,
    /// Matching thresholds on the current position, metres.
    pub thresholds_m: Vec<f64>,
    /// Threshold whose matches give ADE/FDE, metres.
    pub ade_threshold_m: f64,
    /// Steps of the full horizon (av2 `NUM_TIMESTEPS`).
    pub horizon_steps: usize,
    /// Seconds per step (av2 `TIME_DELTA_S`).
    pub dt_s: f64,
}

impl Default for E2eConfig {
    fn default() -> Self {
        Self {
            top_k: 5,
            max_range_m: 50.0,
            thresholds_m: vec![0.5, 1.0, 2.0, 4.0],
            ade_threshold_m: 2.0,
            horizon_steps: 6,
            dt_s: 0.5,
        }
    }
}

/// ADE/FDE cap and the value reported when nothing is a true positive (av2 `MAX_DISPLACEMENT_M`).
pub const MAX_DISPLACEMENT_M: f64 = 50.0;

/// A ground-truth agent at one frame: its position and its future (up to the horizon, shorter
/// when the track ends), in the map frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GtAgent {
    /// AV2 category name (see [`av2_category`]).
    pub category: String,
    /// Position now, metres.
    pub current: [f64; 2],
    /// Positions at the next steps, at least one.
    pub future: Vec<[f64; 2]>,
}

/// A forecast of one tracked (or detected) object at one frame, in the map frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PredAgent {
    /// AV2 category name.
    pub category: String,
    /// Position now, metres.
    pub current: [f64; 2],
    /// K trajectories, each at least as long as any ground-truth future it may match.
    pub modes: Vec<Vec<[f64; 2]>>,
    /// Score of each mode (the most probable is the top-1 mode).
    pub mode_scores: Vec<f64>,
    /// Detection (track) confidence that ranks forecasts.
    pub score: f64,
}

/// Ground truth and forecasts of one timestamp of one log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct E2eFrame {
    /// Log (sequence) name.
    pub log: String,
    /// Timestamp, nanoseconds.
    pub stamp_ns: i64,
    /// Ego position, for the range filter.
    pub ego: [f64; 2],
    /// Ground-truth agents with a future.
    pub gt: Vec<GtAgent>,
    /// Forecasts.
    pub preds: Vec<PredAgent>,
}

/// Metrics of one (category, profile) cell.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CellMetrics {
    /// Mean AP over the thresholds (NaN without ground truth).
    pub map_f: f64,
    /// Mean ADE of matched agents at the ADE threshold, metres.
    pub ade: f64,
    /// Mean FDE of matched agents at the ADE threshold, metres.
    pub fde: f64,
    /// AP at each threshold, in config order.
    pub ap: Vec<f64>,
    /// Ground-truth agents of the cell.
    pub num_gt: usize,
}

/// One row of the report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct E2eCell {
    /// AV2 category.
    pub category: String,
    /// Motion profile.
    pub profile: Profile,
    /// Its metrics.
    pub metrics: CellMetrics,
}

/// mAP_f, ADE and FDE per category and profile, and their NaN-skipping means.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct E2eReport {
    /// Every category present in ground truth or forecasts, times the three profiles.
    pub cells: Vec<E2eCell>,
    /// Mean mAP_f over cells with ground truth (av2 `mean_mAP_F`).
    pub mean_map_f: f64,
    /// Mean ADE over those cells.
    pub mean_ade: f64,
    /// Mean FDE over those cells.
    pub mean_fde: f64,
}

impl E2eReport {
    /// Mean mAP_f over the categories of one profile (NaN when none has ground truth).
    pub fn profile_map_f(&self, profile: Profile) -> f64 {
        nan_mean(
            self.cells
                .iter()
                .filter(|c| c.profile == profile)
                .map(|c| c.metrics.map_f),
        )
    }

    /// The cell of a category and profile.
    pub fn cell(&self, category: &str, profile: Profile) -> Option<&CellMetrics> {
        self.cells
            .iter()
            .find(|c| c.category == category && c.profile == profile)
            .map(|c| &c.metrics)
    }
}

/// Mean of the non-NaN values; NaN if there are none.
pub fn nan_mean(values: impl Iterator<Item = f64>) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for v in values.filter(|v| !v.is_nan()) {
        s += v;
        n += 1;
    }
    if n == 0 {
        f64::NAN
    } else {
        s / n as f64
    }
}

/// A ground-truth agent with its profile.
struct Gt<'a> {
    agent: &'a GtAgent,
    profile: Profile,
}

/// A forecast with its frame and the profile of its most probable mode.
struct Pred<'a> {
    frame: usize,
    agent: &'a PredAgent,
    top_mode: usize,
    profile: Profile,
}

fn argmax(values: &[f64]) -> usize {
    let mut best = 0;
    for (i, v) in values.iter().enumerate() {
        if values.get(best).is_some_and(|b| v > b) {
            best = i;
        }
    }
    best
}

fn check_frame(frame: &E2eFrame, cfg: &E2eConfig) -> Result<(), ExperimentError> {
    let bad = |what: String| ExperimentError::InvalidInput {
        what: format!("log {} at {} ns: {what}", frame.log, frame.stamp_ns),
    };
    for g in &frame.gt {
        if g.future.is_empty() || g.future.len() > cfg.horizon_steps {
            return Err(bad(format!(
                "ground-truth future has {} steps, want 1..={}",
                g.future.len(),
                cfg.horizon_steps
            )));
        }
    }
    let longest = frame.gt.iter().map(|g| g.future.len()).max().unwrap_or(0);
    for p in &frame.preds {
        if p.modes.is_empty() || p.modes.len() != p.mode_scores.len() {
            return Err(bad(format!(
                "forecast has {} modes and {} mode scores",
                p.modes.len(),
                p.mode_scores.len()
            )));
        }
        if !p.score.is_finite() || p.mode_scores.iter().any(|s| !s.is_finite()) {
            return Err(bad("forecast score is not finite".into()));
        }
        if p.modes.iter().any(|m| m.len() < longest.max(1)) {
            return Err(bad(format!(
                "forecast shorter than the ground-truth future ({longest} steps)"
            )));
        }
    }
    Ok(())
}

fn gt_profile(g: &GtAgent, cfg: &E2eConfig) -> Profile {
    let (first, last) = match (g.future.first(), g.future.last()) {
        (Some(f), Some(l)) => (*f, *l),
        _ => (g.current, g.current),
    };
    let v = [
        (first[0] - g.current[0]) / cfg.dt_s,
        (first[1] - g.current[1]) / cfg.dt_s,
    ];
    let n = g.future.len();
    let thr = 1.0 + forecast_scalar(n, cfg.horizon_steps) * category_velocity(&g.category);
    classify(g.current, v, last, n as f64 * cfg.dt_s, thr)
}

fn pred_profile(p: &PredAgent, mode: usize, cfg: &E2eConfig) -> Profile {
    let Some(m) = p.modes.get(mode) else {
        return Profile::NonLinear;
    };
    let (first, last) = match (m.first(), m.last()) {
        (Some(f), Some(l)) => (*f, *l),
        _ => (p.current, p.current),
    };
    let v = [
        (first[0] - p.current[0]) / cfg.dt_s,
        (first[1] - p.current[1]) / cfg.dt_s,
    ];
    // av2 quirk kept on purpose: the scalar is indexed by the number of modes.
    let thr =
        1.0 + forecast_scalar(p.modes.len(), cfg.horizon_steps) * category_velocity(&p.category);
    classify(p.current, v, last, m.len() as f64 * cfg.dt_s, thr)
}

/// Per-step distances of a mode to a ground-truth future (over the future's length).
fn step_distances(mode: &[[f64; 2]], future: &[[f64; 2]]) -> Vec<f64> {
    future
        .iter()
        .zip(mode)
        .map(|(g, p)| distance(*g, *p))
        .collect()
}

/// Outcome of one (category, profile, threshold) accumulation.
struct Accumulated {
    ap: f64,
    ade: f64,
    fde: f64,
}

fn accumulate(
    preds: &[Pred<'_>],
    gts: &BTreeMap<usize, Vec<Gt<'_>>>,
    num_gt: usize,
    profile: Profile,
    threshold: f64,
    category_speed: f64,
    cfg: &E2eConfig,
) -> Accumulated {
    // Python: sorted((score, index))[::-1] -> score descending, ties by index descending.
    let mut order: Vec<usize> = (0..preds.len()).collect();
    order.sort_by(|&a, &b| {
        let (sa, sb) = (
            preds.get(a).map_or(0.0, |p| p.agent.score),
            preds.get(b).map_or(0.0, |p| p.agent.score),
        );
        sb.total_cmp(&sa).then(b.cmp(&a))
    });
    let mut taken: HashSet<(usize, usize)> = HashSet::new();
    let (mut tp, mut ades, mut fdes) = (Vec::new(), Vec::new(), Vec::new());
    let empty = Vec::new();
    for pred in order.iter().filter_map(|&i| preds.get(i)) {
        let frame_gt = gts.get(&pred.frame).unwrap_or(&empty);
        let mut best: Option<(usize, f64)> = None;
        for (gi, g) in frame_gt.iter().enumerate() {
            if taken.contains(&(pred.frame, gi)) {
                continue;
            }
            let d = distance(g.agent.current, pred.agent.current);
            if best.is_none_or(|(_, bd)| d < bd) {
                best = Some((gi, d));
            }
        }
        let matched = best
            .filter(|(_, d)| *d < threshold)
            .and_then(|(gi, _)| frame_gt.get(gi).map(|g| (gi, g)));
        let Some((gi, g)) = matched else {
            if pred.profile == profile {
                tp.push(false);
            }
            continue;
        };
        taken.insert((pred.frame, gi));
        let future = &g.agent.future;
        let end_threshold =
            threshold + forecast_scalar(future.len(), cfg.horizon_steps) * category_speed;
        let candidates: Vec<usize> = if cfg.top_k <= 1 {
            vec![pred.top_mode]
        } else {
            (0..cfg.top_k.min(pred.agent.modes.len())).collect()
        };
        let mut chosen: Option<(f64, f64)> = None; // (ade, fde) of the best-ADE mode
        for m in candidates {
            let Some(mode) = pred.agent.modes.get(m) else {
                continue;
            };
            let d = step_distances(mode, future);
            let ade = d.iter().sum::<f64>() / d.len().max(1) as f64;
            let fde = d.last().copied().unwrap_or(f64::NAN);
            if cfg.top_k <= 1 || chosen.is_none_or(|(a, _)| ade < a) {
                chosen = Some((ade, fde));
            }
        }
        let (ade, fde) = chosen.unwrap_or((f64::INFINITY, f64::INFINITY));
        ades.push(ade);
        fdes.push(fde);
        tp.push(fde < end_threshold);
    }
    if num_gt == 0 {
        return Accumulated {
            ap: f64::NAN,
            ade: f64::NAN,
            fde: f64::NAN,
        };
    }
    if !tp.iter().any(|t| *t) {
        return Accumulated {
            ap: 0.0,
            ade: MAX_DISPLACEMENT_M,
            fde: MAX_DISPLACEMENT_M,
        };
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    Accumulated {
        ap: average_precision(&tp, num_gt),
        ade: mean(&ades).min(MAX_DISPLACEMENT_M),
        fde: mean(&fdes).min(MAX_DISPLACEMENT_M),
    }
}

/// Computes mAP_f, ADE and FDE per category and profile over `frames`.
pub fn evaluate(frames: &[E2eFrame], cfg: &E2eConfig) -> Result<E2eReport, ExperimentError> {
    if cfg.thresholds_m.is_empty()
        || !(cfg.dt_s.is_finite() && cfg.dt_s > 0.0)
        || cfg.horizon_steps == 0
    {
        return Err(ExperimentError::InvalidInput {
            what: "e2e config needs thresholds, a positive dt and a horizon".into(),
        });
    }
    for f in frames {
        check_frame(f, cfg)?;
    }
    let in_range = |ego: [f64; 2], p: [f64; 2]| -> bool { distance(p, ego) < cfg.max_range_m };
    let mut gts: Vec<(usize, Gt<'_>)> = Vec::new();
    let mut preds: Vec<Pred<'_>> = Vec::new();
    let mut categories = BTreeSet::new();
    for (fi, f) in frames.iter().enumerate().filter(|(_, f)| !f.gt.is_empty()) {
        for g in f.gt.iter().filter(|g| in_range(f.ego, g.current)) {
            categories.insert(g.category.as_str());
            gts.push((
                fi,
                Gt {
                    agent: g,
                    profile: gt_profile(g, cfg),
                },
            ));
        }
        for p in f.preds.iter().filter(|p| in_range(f.ego, p.current)) {
            categories.insert(p.category.as_str());
            let top_mode = argmax(&p.mode_scores);
            preds.push(Pred {
                frame: fi,
                agent: p,
                top_mode,
                profile: pred_profile(p, top_mode, cfg),
            });
        }
    }
    let mut cells = Vec::new();
    for category in categories {
        let cat_preds: Vec<Pred<'_>> = preds
            .iter()
            .filter(|p| p.agent.category == category)
            .map(|p| Pred {
                frame: p.frame,
                agent: p.agent,
                top_mode: p.top_mode,
                profile: p.profile,
            })
            .collect();
        let speed = category_velocity(category);
        for profile in Profile::ALL {
            let mut by_frame: BTreeMap<usize, Vec<Gt<'_>>> = BTreeMap::new();
            let mut num_gt = 0;
            for (fi, g) in gts
                .iter()
                .filter(|(_, g)| g.agent.category == category && g.profile == profile)
            {
                num_gt += 1;
                by_frame.entry(*fi).or_default().push(Gt {
                    agent: g.agent,
                    profile: g.profile,
                });
            }
            let mut ap = Vec::new();
            let (mut ade, mut fde) = (f64::NAN, f64::NAN);
            for &th in &cfg.thresholds_m {
                let acc = accumulate(&cat_preds, &by_frame, num_gt, profile, th, speed, cfg);
                ap.push(acc.ap);
                if th == cfg.ade_threshold_m {
                    ade = acc.ade;
                    fde = acc.fde;
                }
            }
            let map_f = ap.iter().sum::<f64>() / ap.len() as f64;
            cells.push(E2eCell {
                category: category.to_string(),
                profile,
                metrics: CellMetrics {
                    map_f,
                    ade,
                    fde,
                    ap,
                    num_gt,
                },
            });
        }
    }
    Ok(E2eReport {
        mean_map_f: nan_mean(cells.iter().map(|c| c.metrics.map_f)),
        mean_ade: nan_mean(cells.iter().map(|c| c.metrics.ade)),
        mean_fde: nan_mean(cells.iter().map(|c| c.metrics.fde)),
        cells,
    })
}

#[cfg(test)]
mod tests;
