//! Forecasting metrics with the Argoverse 2 definitions: the best of K modes is the one with
//! the smallest final displacement; minADE is that mode's average displacement, minFDE its final
//! one, a miss is minFDE > 2 m, and Brier-minFDE adds (1 - p)^2 of that mode. Beside them, what
//! says whether the modes mean something: their spread (mean pairwise distance of the final
//! positions), the share of paths beyond their class's speed and acceleration bounds
//! ([`crate::plausible`]), the mean probability of the most probable mode, and the expected
//! calibration error of the mode probabilities.

use std::collections::BTreeMap;

use ppt_geometry::ObjectClass;
use serde::Serialize;

use crate::forecast::Forecaster;
use crate::plausible::{is_plausible, limits};
use crate::scene::Scene;
use crate::ForecastError;

/// Miss threshold of AV2 and UniTraj, metres.
pub const MISS_THRESHOLD_M: f64 = 2.0;
/// Number of modes scored (the most probable ones when a model emits more).
pub const SCORED_MODES: usize = 6;

/// Average displacement error of one trajectory (AV2 `compute_ade` for one mode).
pub fn ade(pred: &[[f64; 2]], gt: &[[f64; 2]]) -> f64 {
    let n = pred.len().min(gt.len());
    if n == 0 {
        return f64::NAN;
    }
    pred.iter()
        .zip(gt)
        .map(|(p, g)| (p[0] - g[0]).hypot(p[1] - g[1]))
        .sum::<f64>()
        / n as f64
}

/// Final displacement error of one trajectory (AV2 `compute_fde` for one mode).
pub fn fde(pred: &[[f64; 2]], gt: &[[f64; 2]]) -> f64 {
    let n = pred.len().min(gt.len());
    match (pred.get(n.wrapping_sub(1)), gt.get(n.wrapping_sub(1))) {
        (Some(p), Some(g)) => (p[0] - g[0]).hypot(p[1] - g[1]),
        _ => f64::NAN,
    }
}

/// Scores of one forecast against its ground truth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SampleScore {
    /// ADE of the best (min-FDE) mode.
    pub min_ade: f64,
    /// FDE of the best mode.
    pub min_fde: f64,
    /// minFDE above the miss threshold.
    pub missed: bool,
    /// minFDE + (1 - p_best)^2.
    pub brier_min_fde: f64,
    /// Index of the best mode among the scored ones.
    pub best: usize,
}

/// Indices of the [`SCORED_MODES`] most probable modes, most probable first.
pub fn scored_modes(probabilities: &[f64]) -> Vec<usize> {
    let mut order: Vec<usize> = (0..probabilities.len()).collect();
    order.sort_by(|&a, &b| {
        let pa = probabilities.get(a).copied().unwrap_or(0.0);
        let pb = probabilities.get(b).copied().unwrap_or(0.0);
        pb.total_cmp(&pa).then(a.cmp(&b))
    });
    order.truncate(SCORED_MODES);
    order
}

/// Scores K modes with probabilities against the truth; keeps the [`SCORED_MODES`] most probable.
pub fn score(
    modes: &[Vec<[f64; 2]>],
    probabilities: &[f64],
    gt: &[[f64; 2]],
) -> Option<SampleScore> {
    let order = scored_modes(probabilities);
    let best = order
        .iter()
        .filter_map(|&m| modes.get(m).map(|t| (m, fde(t, gt))))
        .filter(|(_, e)| e.is_finite())
        .min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)))?;
    let traj = modes.get(best.0)?;
    let p = probabilities.get(best.0).copied().unwrap_or(0.0);
    Some(SampleScore {
        min_ade: ade(traj, gt),
        min_fde: best.1,
        missed: best.1 > MISS_THRESHOLD_M,
        brier_min_fde: best.1 + (1.0 - p).powi(2),
        best: best.0,
    })
}

/// Bins of the calibration error.
const CALIBRATION_BINS: usize = 10;

/// Mean distance between the final positions of every pair of modes (0 for one mode).
pub fn diversity<P: AsRef<[[f64; 2]]>>(modes: &[P]) -> f64 {
    let ends: Vec<[f64; 2]> = modes
        .iter()
        .filter_map(|m| m.as_ref().last().copied())
        .collect();
    let (mut sum, mut n) = (0.0, 0usize);
    for (i, a) in ends.iter().enumerate() {
        for b in ends.iter().skip(i + 1) {
            sum += (a[0] - b[0]).hypot(a[1] - b[1]);
            n += 1;
        }
    }
    if n == 0 {
        0.0
    } else {
        sum / n as f64
    }
}

/// Mean scores over a set of targets.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct MetricsRow {
    /// Number of targets scored.
    pub count: usize,
    /// Mean minADE (ADE of the best of [`SCORED_MODES`] modes), metres.
    pub min_ade: f64,
    /// Mean minFDE, metres.
    pub min_fde: f64,
    /// Fraction of targets whose minFDE exceeds [`MISS_THRESHOLD_M`].
    pub miss_rate: f64,
    /// Mean Brier-minFDE, minFDE + (1 - p_best)^2.
    pub brier_min_fde: f64,
    /// Mean pairwise distance between the modes' final positions, metres.
    pub diversity: f64,
    /// Share of the scored modes beyond their class's speed or acceleration bound.
    pub implausible: f64,
    /// Mean probability of the most probable mode.
    pub top_probability: f64,
    /// Expected calibration error of the mode probabilities: every scored mode's probability
    /// against whether it is the best (min-FDE) mode, in ten equal-width bins, the bins' gaps
    /// weighted by their share of modes.
    pub calibration_error: f64,
}

#[derive(Default)]
struct Acc {
    n: usize,
    ade: f64,
    fde: f64,
    miss: usize,
    brier: f64,
    diversity: f64,
    modes: usize,
    implausible: usize,
    top: f64,
    /// Per bin: modes, summed probability, modes that were the best.
    bins: [(usize, f64, usize); CALIBRATION_BINS],
}

impl Acc {
    fn add(&mut self, s: &SampleScore, f: &crate::AgentForecast, dt: f64) {
        self.n += 1;
        self.ade += s.min_ade;
        self.fde += s.min_fde;
        self.miss += usize::from(s.missed);
        self.brier += s.brier_min_fde;
        let scored = scored_modes(&f.probabilities);
        let modes: Vec<&Vec<[f64; 2]>> = scored.iter().filter_map(|&m| f.modes.get(m)).collect();
        self.diversity += diversity(&modes);
        let lim = limits(f.class);
        self.modes += modes.len();
        self.implausible += modes.iter().filter(|m| !is_plausible(m, dt, lim)).count();
        self.top += scored
            .first()
            .and_then(|&m| f.probabilities.get(m))
            .copied()
            .unwrap_or(0.0);
        for &m in &scored {
            let p = f
                .probabilities
                .get(m)
                .copied()
                .unwrap_or(0.0)
                .clamp(0.0, 1.0);
            let bin = ((p * CALIBRATION_BINS as f64) as usize).min(CALIBRATION_BINS - 1);
            if let Some(b) = self.bins.get_mut(bin) {
                b.0 += 1;
                b.1 += p;
                b.2 += usize::from(m == s.best);
            }
        }
    }

    fn row(&self) -> MetricsRow {
        let n = self.n.max(1) as f64;
        let total: usize = self.bins.iter().map(|b| b.0).sum();
        let ece = self
            .bins
            .iter()
            .filter(|b| b.0 > 0)
            .map(|(k, p, hit)| {
                let k = *k as f64;
                (k / total.max(1) as f64) * (p / k - *hit as f64 / k).abs()
            })
            .sum();
        MetricsRow {
            count: self.n,
            min_ade: self.ade / n,
            min_fde: self.fde / n,
            miss_rate: self.miss as f64 / n,
            brier_min_fde: self.brier / n,
            diversity: self.diversity / n,
            implausible: self.implausible as f64 / self.modes.max(1) as f64,
            top_probability: self.top / n,
            calibration_error: ece,
        }
    }
}

/// Metrics over all targets and per class.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct MetricsReport {
    /// Over every target.
    pub overall: MetricsRow,
    /// Per class, in class label order.
    pub per_class: Vec<(ObjectClass, MetricsRow)>,
}

/// Runs a forecaster on scenes and scores every target (agents with a ground-truth future).
pub fn evaluate(
    forecaster: &dyn Forecaster,
    scenes: &[Scene],
) -> Result<MetricsReport, ForecastError> {
    let mut e = Evaluator::default();
    e.add(forecaster, scenes)?;
    Ok(e.report())
}

/// [`evaluate`] over scenes given a few at a time (a dataset streamed from disk): adding every
/// scene in order in one or several calls gives the same report.
#[derive(Default)]
pub struct Evaluator {
    all: Acc,
    by_class: BTreeMap<ObjectClass, Acc>,
}

impl Evaluator {
    /// Forecasts `scenes` and scores their targets.
    pub fn add(
        &mut self,
        forecaster: &dyn Forecaster,
        scenes: &[Scene],
    ) -> Result<(), ForecastError> {
        let forecasts = forecaster.forecast(scenes)?;
        let dt = forecaster.sample().dt();
        for (scene, fc) in scenes.iter().zip(&forecasts) {
            for (agent, f) in scene.agents.iter().zip(fc) {
                let Some(gt) = &agent.future else { continue };
                if let Some(s) = score(&f.modes, &f.probabilities, gt) {
                    self.all.add(&s, f, dt);
                    self.by_class.entry(agent.class).or_default().add(&s, f, dt);
                }
            }
        }
        Ok(())
    }

    /// The metrics of every target scored so far.
    pub fn report(&self) -> MetricsReport {
        MetricsReport {
            overall: self.all.row(),
            per_class: self.by_class.iter().map(|(c, a)| (*c, a.row())).collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed_case() {
        // Truth: straight along x, 1 m per step for 3 steps.
        let gt = [[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]];
        // Mode 0: offset 1 m in y everywhere -> ADE 1, FDE 1.
        let m0 = vec![[1.0, 1.0], [2.0, 1.0], [3.0, 1.0]];
        // Mode 1: perfect until the end, which is 3 m off -> ADE 1, FDE 3.
        let m1 = vec![[1.0, 0.0], [2.0, 0.0], [3.0, 3.0]];
        // Mode 2: exact first steps, 0.5 m off at the end but 4 m off in the middle.
        let m2 = vec![[1.0, 0.0], [2.0, 4.0], [3.5, 0.0]];
        let s = score(&[m0, m1, m2], &[0.2, 0.7, 0.1], &gt).unwrap();
        // Best by FDE is mode 2 (0.5 m), not mode 0 with the best ADE.
        assert!((s.min_fde - 0.5).abs() < 1e-12);
        assert!((s.min_ade - 1.5).abs() < 1e-12); // (0 + 4 + 0.5) / 3
        assert!(!s.missed);
        assert!((s.brier_min_fde - (0.5 + 0.81)).abs() < 1e-12);
        let far = vec![[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]];
        let s = score(&[far], &[1.0], &gt).unwrap();
        assert!(
            s.missed && (s.min_fde - 3.0).abs() < 1e-12 && (s.brier_min_fde - 3.0).abs() < 1e-12
        );
    }

    #[test]
    fn only_the_six_most_probable_modes_count() {
        let gt = [[1.0, 0.0]];
        let mut modes = vec![vec![[5.0, 0.0]]; 6];
        modes.push(vec![[1.0, 0.0]]); // perfect but least probable of 7
        let mut probs = vec![0.15; 6];
        probs.push(0.1);
        let s = score(&modes, &probs, &gt).unwrap();
        assert!((s.min_fde - 4.0).abs() < 1e-12);
    }

    #[test]
    fn diversity_and_calibration_by_hand() {
        let modes = vec![vec![[0.0, 0.0]], vec![[3.0, 4.0]], vec![[0.0, 8.0]]];
        // Pairs: 5, 8, 5 -> mean 6.
        assert!((diversity(&modes) - 6.0).abs() < 1e-12);
        assert_eq!(diversity(&modes[..1]), 0.0);
        // Two targets, two modes each. Probabilities 0.75/0.25; the 0.75 mode is the best in
        // the first target only. Bin 7 (0.7-0.8): mean p 0.75, hit rate 0.5; bin 2: 0.25, 0.5.
        let mut acc = Acc::default();
        let gt_a = [[1.0, 0.0]];
        let gt_b = [[-1.0, 0.0]];
        let f = crate::AgentForecast {
            track_id: 1,
            class: ObjectClass::Pedestrian,
            origin: crate::Pose2 {
                x: 0.0,
                y: 0.0,
                yaw: 0.0,
            },
            modes: vec![vec![[1.0, 0.0]], vec![[-1.0, 0.0]]],
            probabilities: vec![0.75, 0.25],
        };
        for gt in [&gt_a, &gt_b] {
            let s = score(&f.modes, &f.probabilities, gt).unwrap();
            acc.add(&s, &f, 0.4);
        }
        let row = acc.row();
        assert!((row.calibration_error - 0.25).abs() < 1e-12, "{row:?}");
        assert!((row.top_probability - 0.75).abs() < 1e-12);
        assert!((row.diversity - 2.0).abs() < 1e-12);
        // 1 m in 0.4 s is 2.5 m/s: plausible for a pedestrian.
        assert_eq!(row.implausible, 0.0);
        let fast = crate::AgentForecast {
            modes: vec![vec![[10.0, 0.0]], vec![[-1.0, 0.0]]],
            ..f
        };
        let mut acc = Acc::default();
        acc.add(
            &score(&fast.modes, &fast.probabilities, &gt_a).unwrap(),
            &fast,
            0.4,
        );
        assert!((acc.row().implausible - 0.5).abs() < 1e-12);
    }
}
