//! End-to-end forecast scoring, as Modular4Cast and Valeo4Cast score a detect-track-forecast
//! stack: forecasts are made from *tracks*, not from ground-truth histories, so each forecast is
//! first matched to a ground-truth agent and then scored against that agent's future.
//!
//! At every forecast stamp `t`, per class, forecasts (their object's current position) and
//! ground-truth agents are paired greedily by bird's-eye-view centre distance, nearest pair
//! first, within [`E2eConfig::match_radius_m`]; each agent and each forecast is used at most
//! once. A forecast paired with an agent the ego's sensor could not see is don't-care (neither
//! scored nor unmatched, as tracking treats invisible ground truth); one paired with no agent is
//! unmatched. A matched forecast's targets are its agent's positions at `t + k * time_step`
//! (`k = 1..=steps` of each path), looked up by agent id in the ground truth of later stamps,
//! visible or not. Of the [`SCORED_MODES`] most confident paths:
//!
//! * minADE = the smallest over paths of the mean displacement over the steps whose target
//!   exists ([`ade`] on those steps); a forecast with no target at any step is not scored;
//! * minFDE = the smallest over paths of the final-step displacement ([`fde`]), counted only for
//!   forecasts whose ground-truth future covers every step of every scored path (forecasts near
//!   the end of a log or of an agent's life count for minADE only);
//! * a miss is minFDE > [`MISS_THRESHOLD_M`] (over the minFDE-scored forecasts).
//!
//! Unlike [`crate::metrics::score`] (Argoverse 2 motion forecasting: the ADE of the min-FDE
//! mode), minADE and minFDE are minimised independently here. Nothing panics on bad input:
//! forecasts with a non-finite position or no usable path are counted in
//! [`E2eReport::invalid_forecasts`], paths with non-finite poses or a non-positive time step are
//! dropped, ground truth with non-finite positions is ignored.

use std::collections::{BTreeMap, HashMap};

use ppt_geometry::{ObjectClass, StampNs};
use serde::Serialize;

use crate::metrics::{ade, fde, MISS_THRESHOLD_M, SCORED_MODES};

/// One ground-truth agent at one stamp.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GtAgent {
    /// Identity, stable across stamps.
    pub id: u64,
    /// Class.
    pub class: ObjectClass,
    /// Centre in the map frame (x, y), metres.
    pub position: [f64; 2],
    /// Whether the ego's sensor could see it (false: don't-care for matching).
    pub visible: bool,
}

/// One path of a forecast: positions at `t + k * time_step_ns`, `k = 1, 2, ...`.
#[derive(Debug, Clone, PartialEq)]
pub struct ForecastPath {
    /// Time between consecutive positions (and from `t` to the first), nanoseconds.
    pub time_step_ns: i64,
    /// Confidence (mode probability); the [`SCORED_MODES`] most confident paths are scored.
    pub confidence: f64,
    /// Future centres in the map frame (x, y), metres.
    pub positions: Vec<[f64; 2]>,
}

/// One forecast: a tracked object at stamp `t` and its paths.
#[derive(Debug, Clone, PartialEq)]
pub struct ForecastObject {
    /// The track's class.
    pub class: ObjectClass,
    /// The track's centre at `t` in the map frame (x, y), metres.
    pub position: [f64; 2],
    /// The predicted paths.
    pub paths: Vec<ForecastPath>,
}

/// How [`evaluate_end_to_end`] matches.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct E2eConfig {
    /// Largest centre distance of a forecast-to-ground-truth match, metres.
    pub match_radius_m: f64,
    /// Largest difference between `t + k * time_step` and the ground-truth stamp used as its
    /// target, nanoseconds.
    pub stamp_tolerance_ns: i64,
}

impl Default for E2eConfig {
    fn default() -> Self {
        Self {
            match_radius_m: 2.0,
            stamp_tolerance_ns: 1_000_000,
        }
    }
}

/// Counts and mean scores of one class (or all).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct E2eRow {
    /// Forecasts at stamps with ground truth.
    pub forecasts: usize,
    /// Forecasts matched to a visible ground-truth agent.
    pub matched: usize,
    /// Forecasts matched to an invisible agent (don't-care, not scored).
    pub dont_care: usize,
    /// Forecasts matched to no agent (not scored).
    pub unmatched: usize,
    /// Matched forecasts with a target at one step at least: the minADE count.
    pub ade_count: usize,
    /// Mean minADE over `ade_count`, metres (NaN when 0).
    pub min_ade: f64,
    /// Matched forecasts whose ground truth covers the whole horizon: the minFDE count.
    pub fde_count: usize,
    /// Mean minFDE over `fde_count`, metres (NaN when 0).
    pub min_fde: f64,
    /// Fraction of `fde_count` with minFDE > [`MISS_THRESHOLD_M`] (NaN when 0).
    pub miss_rate: f64,
}

/// The result of [`evaluate_end_to_end`].
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct E2eReport {
    /// Over every class.
    pub overall: E2eRow,
    /// Per forecast class, in label order (classes with forecasts only).
    pub per_class: Vec<(ObjectClass, E2eRow)>,
    /// Forecasts at stamps without ground truth (not evaluated).
    pub forecasts_without_gt: usize,
    /// Forecasts with a non-finite position or no usable path (not evaluated).
    pub invalid_forecasts: usize,
}

#[derive(Default)]
struct Acc {
    row: E2eRow,
    ade_sum: f64,
    fde_sum: f64,
    misses: usize,
}

impl Acc {
    fn finish(&self) -> E2eRow {
        let mean = |sum: f64, n: usize| if n == 0 { f64::NAN } else { sum / n as f64 };
        E2eRow {
            min_ade: mean(self.ade_sum, self.row.ade_count),
            min_fde: mean(self.fde_sum, self.row.fde_count),
            miss_rate: mean(self.misses as f64, self.row.fde_count),
            ..self.row
        }
    }
}

/// Ground truth indexed for future look-ups: per stamp, agent id -> position.
struct GtIndex(BTreeMap<StampNs, HashMap<u64, [f64; 2]>>);

impl GtIndex {
    fn position(&self, stamp: StampNs, id: u64, tolerance: i64) -> Option<[f64; 2]> {
        let lo = stamp.saturating_sub(tolerance);
        let hi = stamp.saturating_add(tolerance);
        self.0
            .range(lo..=hi)
            .min_by_key(|(s, _)| s.abs_diff(stamp))
            .and_then(|(_, f)| f.get(&id).copied())
    }
}

fn finite(p: &[f64; 2]) -> bool {
    p[0].is_finite() && p[1].is_finite()
}

/// minADE and, when the future covers every step of every path, minFDE of one matched forecast;
/// `None` when no path has a target at any step.
fn score_forecast(
    paths: &[&ForecastPath],
    t: StampNs,
    id: u64,
    gt: &GtIndex,
    tolerance: i64,
) -> Option<(f64, Option<f64>)> {
    let mut min_ade = f64::INFINITY;
    let mut min_fde = f64::INFINITY;
    let mut covered = true;
    for path in paths {
        let (mut pred, mut truth) = (Vec::new(), Vec::new());
        for (k, p) in path.positions.iter().enumerate() {
            let at = (k as i64 + 1)
                .checked_mul(path.time_step_ns)
                .and_then(|d| t.checked_add(d));
            match at.and_then(|s| gt.position(s, id, tolerance)) {
                Some(g) => {
                    pred.push(*p);
                    truth.push(g);
                }
                None => covered = false,
            }
        }
        let e = ade(&pred, &truth);
        if e.is_finite() {
            min_ade = min_ade.min(e);
        }
        if covered {
            min_fde = min_fde.min(fde(&pred, &truth));
        }
    }
    min_ade
        .is_finite()
        .then_some((min_ade, (covered && min_fde.is_finite()).then_some(min_fde)))
}

/// Scores forecasts end to end against ground truth (see the module documentation): `gt` holds
/// every agent of the world per stamp, `forecasts` the forecasts made at each stamp.
pub fn evaluate_end_to_end(
    gt: &BTreeMap<StampNs, Vec<GtAgent>>,
    forecasts: &BTreeMap<StampNs, Vec<ForecastObject>>,
    cfg: &E2eConfig,
) -> E2eReport {
    let index = GtIndex(
        gt.iter()
            .map(|(s, agents)| {
                let by_id = agents
                    .iter()
                    .filter(|a| finite(&a.position))
                    .map(|a| (a.id, a.position))
                    .collect();
                (*s, by_id)
            })
            .collect(),
    );
    let tolerance = cfg.stamp_tolerance_ns.max(0);
    let mut report = E2eReport::default();
    let mut all = Acc::default();
    let mut by_class: BTreeMap<ObjectClass, Acc> = BTreeMap::new();
    for (&t, objects) in forecasts {
        let Some(agents) = gt.get(&t) else {
            report.forecasts_without_gt += objects.len();
            continue;
        };
        // Usable forecasts: finite position, the most confident valid paths.
        let mut usable: Vec<(&ForecastObject, Vec<&ForecastPath>)> = Vec::new();
        for o in objects {
            let mut paths: Vec<&ForecastPath> = o
                .paths
                .iter()
                .filter(|p| {
                    p.time_step_ns > 0 && !p.positions.is_empty() && p.positions.iter().all(finite)
                })
                .collect();
            paths.sort_by(|a, b| b.confidence.total_cmp(&a.confidence));
            paths.truncate(SCORED_MODES);
            if !finite(&o.position) || paths.is_empty() {
                report.invalid_forecasts += 1;
            } else {
                usable.push((o, paths));
            }
        }
        // Greedy matching per class, nearest pair first.
        let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
        for (fi, (o, _)) in usable.iter().enumerate() {
            for (gi, a) in agents.iter().enumerate() {
                if a.class != o.class || !finite(&a.position) {
                    continue;
                }
                let d = (o.position[0] - a.position[0]).hypot(o.position[1] - a.position[1]);
                if d <= cfg.match_radius_m {
                    pairs.push((d, fi, gi));
                }
            }
        }
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
        let mut match_of: Vec<Option<usize>> = vec![None; usable.len()];
        let mut agent_used = vec![false; agents.len()];
        for (_, fi, gi) in pairs {
            if match_of[fi].is_none() && !agent_used[gi] {
                match_of[fi] = Some(gi);
                agent_used[gi] = true;
            }
        }
        for ((o, paths), m) in usable.iter().zip(match_of) {
            let class = by_class.entry(o.class).or_default();
            for acc in [&mut all, class] {
                acc.row.forecasts += 1;
            }
            let agent = match m.and_then(|gi| agents.get(gi)) {
                None => {
                    all.row.unmatched += 1;
                    by_class.entry(o.class).or_default().row.unmatched += 1;
                    continue;
                }
                Some(a) if !a.visible => {
                    all.row.dont_care += 1;
                    by_class.entry(o.class).or_default().row.dont_care += 1;
                    continue;
                }
                Some(a) => a,
            };
            let scored = score_forecast(paths, t, agent.id, &index, tolerance);
            let class = by_class.entry(o.class).or_default();
            for acc in [&mut all, class] {
                acc.row.matched += 1;
                if let Some((min_ade, min_fde)) = scored {
                    acc.row.ade_count += 1;
                    acc.ade_sum += min_ade;
                    if let Some(f) = min_fde {
                        acc.row.fde_count += 1;
                        acc.fde_sum += f;
                        acc.misses += usize::from(f > MISS_THRESHOLD_M);
                    }
                }
            }
        }
    }
    report.overall = all.finish();
    report.per_class = by_class.iter().map(|(c, a)| (*c, a.finish())).collect();
    report
}

#[cfg(test)]
mod tests {
    use super::*;

    const STEP: i64 = 100_000_000; // 10 Hz

    /// Agent 7, a car, at x = 1 m per 0.1 s from (0, 0): stamps 0..=n steps.
    fn moving_car(n: i64) -> BTreeMap<StampNs, Vec<GtAgent>> {
        (0..=n)
            .map(|k| {
                let a = GtAgent {
                    id: 7,
                    class: ObjectClass::Car,
                    position: [k as f64, 0.0],
                    visible: true,
                };
                (k * STEP, vec![a])
            })
            .collect()
    }

    fn path(confidence: f64, positions: Vec<[f64; 2]>) -> ForecastPath {
        ForecastPath {
            time_step_ns: STEP,
            confidence,
            positions,
        }
    }

    #[test]
    fn hand_computed_constant_velocity_case() {
        // Ground truth: the car at x = k at stamp k (k = 0..=5). A forecast at t = 0 from the
        // track at (0.5, 0) (0.5 m from the car, matched) with 3 steps:
        // path A (exact): (1,0) (2,0) (3,0): ADE 0, FDE 0.
        // path B: (1,1) (2,2) (3,3): errors 1, 2, 3: ADE 2, FDE 3.
        // -> minADE 0, minFDE 0, no miss.
        // A second forecast at t = 3 (track at (3, 0.3)) with path B' = (4,1) (5,1) (6,1):
        // steps 4 and 5 exist (errors 1, 1), step 6 does not: ADE 1, no FDE.
        // -> car: 2 matched, ADE over both = (0 + 1) / 2 = 0.5, FDE over the first only = 0.
        // A pedestrian forecast at t = 0 next to the car matches nothing (class differs), and a
        // car forecast 1.5 m from the car at t = 3 loses it to the nearer one: 2 unmatched.
        let gt = moving_car(5);
        let exact = path(0.6, vec![[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]]);
        let diag = path(0.4, vec![[1.0, 1.0], [2.0, 2.0], [3.0, 3.0]]);
        let mut forecasts = BTreeMap::new();
        forecasts.insert(
            0,
            vec![
                ForecastObject {
                    class: ObjectClass::Car,
                    position: [0.5, 0.0],
                    paths: vec![diag, exact],
                },
                ForecastObject {
                    class: ObjectClass::Pedestrian,
                    position: [0.0, 0.1],
                    paths: vec![path(1.0, vec![[0.0, 0.0]])],
                },
            ],
        );
        forecasts.insert(
            3 * STEP,
            vec![
                ForecastObject {
                    class: ObjectClass::Car,
                    position: [3.0, 1.5],
                    paths: vec![path(1.0, vec![[3.0, 1.5]])],
                },
                ForecastObject {
                    class: ObjectClass::Car,
                    position: [3.0, 0.3],
                    paths: vec![path(1.0, vec![[4.0, 1.0], [5.0, 1.0], [6.0, 1.0]])],
                },
            ],
        );
        let r = evaluate_end_to_end(&gt, &forecasts, &E2eConfig::default());
        let car = r.per_class[0];
        assert_eq!(car.0, ObjectClass::Car);
        let car = car.1;
        assert_eq!((car.forecasts, car.matched, car.unmatched), (3, 2, 1));
        assert_eq!((car.ade_count, car.fde_count), (2, 1));
        assert!((car.min_ade - 0.5).abs() < 1e-12, "{car:?}");
        assert!(car.min_fde.abs() < 1e-12 && car.miss_rate == 0.0);
        let ped = r.per_class[1].1;
        assert_eq!((ped.matched, ped.unmatched, ped.ade_count), (0, 1, 0));
        assert!(ped.min_ade.is_nan());
        assert_eq!((r.overall.forecasts, r.overall.unmatched), (4, 2));
        assert_eq!(r.overall.matched, 2);

        // Only the exact path scored alone: the same. Only the diagonal one: ADE 2, FDE 3 > 2 m,
        // a miss.
        let mut only_diag = forecasts.clone();
        only_diag.remove(&(3 * STEP));
        if let Some(o) = only_diag.get_mut(&0).and_then(|v| v.first_mut()) {
            o.paths.truncate(1);
        }
        let r = evaluate_end_to_end(&gt, &only_diag, &E2eConfig::default());
        let car = r.per_class[0].1;
        assert!((car.min_ade - 2.0).abs() < 1e-12 && (car.min_fde - 3.0).abs() < 1e-12);
        assert_eq!(car.miss_rate, 1.0);
    }

    #[test]
    fn invisible_truth_is_dont_care_and_bad_input_is_counted() {
        let mut gt = moving_car(3);
        if let Some(a) = gt.get_mut(&0).and_then(|v| v.first_mut()) {
            a.visible = false;
        }
        let ok = path(1.0, vec![[1.0, 0.0]]);
        let mut forecasts = BTreeMap::new();
        forecasts.insert(
            0,
            vec![
                ForecastObject {
                    class: ObjectClass::Car,
                    position: [0.0, 0.0],
                    paths: vec![ok.clone()],
                },
                ForecastObject {
                    class: ObjectClass::Car,
                    position: [f64::NAN, 0.0],
                    paths: vec![ok.clone()],
                },
                ForecastObject {
                    class: ObjectClass::Car,
                    position: [0.0, 0.0],
                    paths: vec![path(1.0, vec![[f64::NAN, 0.0]])],
                },
            ],
        );
        // A stamp without ground truth.
        forecasts.insert(
            STEP / 2,
            vec![ForecastObject {
                class: ObjectClass::Car,
                position: [0.0, 0.0],
                paths: vec![ok],
            }],
        );
        let r = evaluate_end_to_end(&gt, &forecasts, &E2eConfig::default());
        assert_eq!((r.invalid_forecasts, r.forecasts_without_gt), (2, 1));
        assert_eq!((r.overall.dont_care, r.overall.matched), (1, 0));
        assert!(r.overall.min_ade.is_nan() && r.overall.miss_rate.is_nan());
    }

    #[test]
    fn only_the_six_most_confident_paths_count() {
        let gt = moving_car(1);
        let mut paths = vec![path(0.15, vec![[1.0, 3.0]]); 6];
        paths.push(path(0.1, vec![[1.0, 0.0]])); // exact but least confident of 7
        let mut forecasts = BTreeMap::new();
        forecasts.insert(
            0,
            vec![ForecastObject {
                class: ObjectClass::Car,
                position: [0.0, 0.0],
                paths,
            }],
        );
        let r = evaluate_end_to_end(&gt, &forecasts, &E2eConfig::default());
        assert!((r.overall.min_fde - 3.0).abs() < 1e-12 && r.overall.miss_rate == 1.0);
    }
}
