//! End-to-end forecast quality of a bag's `PredictedObjects` against a bag's ground truth: the
//! bag reading around [`ppt_forecast::evaluate_end_to_end`] (matching and scoring live there),
//! shared by `ppt run` and `ppt eval forecast --gt BAG --predictions BAG`.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{bail, Result};
use ppt_forecast::{
    evaluate_end_to_end, E2eConfig, E2eReport, E2eRow, ForecastObject, ForecastPath, GtAgent,
};
use ppt_geometry::{ObjectClass, StampNs};
use ppt_msgs::autoware_perception_msgs::{PredictedObject, PredictedObjects};
use ppt_pipeline::convert::stamp_of;
use ppt_pipeline::names::{GROUND_TRUTH_TOPIC, PREDICTIONS_TOPIC};

use super::eval_tracking::{
    damage_lines, read_bag_tracks, read_bag_visibility, read_topic_in_one_frame, Gaps, GtScope,
};
use super::sim::GROUND_TRUTH_VISIBILITY_TOPIC;

/// What [`evaluate_forecast_bags`] reads and how it matches.
#[derive(Debug, Clone)]
pub struct E2eBagOptions {
    /// Ground-truth topic (`TrackedObjects`, every agent of the world).
    pub gt_topic: String,
    /// Visibility topic of the ground-truth bag (`ppt_msgs/GroundTruthVisibility`).
    pub visibility_topic: String,
    /// Predictions topic (`PredictedObjects`).
    pub predictions_topic: String,
    /// Match against every ground-truth object, visible or not.
    pub whole_world: bool,
    /// Matching radius and stamp tolerance.
    pub config: E2eConfig,
    /// Fail on the first damaged part of either bag instead of skipping it.
    pub strict: bool,
}

impl Default for E2eBagOptions {
    fn default() -> Self {
        Self {
            gt_topic: GROUND_TRUTH_TOPIC.into(),
            visibility_topic: GROUND_TRUTH_VISIBILITY_TOPIC.into(),
            predictions_topic: PREDICTIONS_TOPIC.into(),
            whole_world: false,
            config: E2eConfig::default(),
            strict: false,
        }
    }
}

/// Forecasts read from a bag, per header stamp.
#[derive(Debug, Clone, Default)]
pub struct BagForecasts {
    /// Frame id of the messages (all must agree).
    pub frame_id: String,
    /// Forecasts per header stamp.
    pub frames: BTreeMap<StampNs, Vec<ForecastObject>>,
    /// Objects without a known class, skipped.
    pub skipped_objects: usize,
    /// Most poses in one path.
    pub max_steps: usize,
    /// Time step of the first path, nanoseconds (0 without paths).
    pub time_step_ns: i64,
    /// Most paths of one object.
    pub max_paths: usize,
    /// Stamp ranges lost to damaged parts of the bag.
    pub gaps: Gaps,
}

fn forecast_of(o: &PredictedObject) -> Option<ForecastObject> {
    let best = o
        .classification
        .iter()
        .max_by(|a, b| a.probability.total_cmp(&b.probability))?;
    let class = ObjectClass::from_label(best.label).ok()?;
    let k = &o.kinematics;
    let p = &k.initial_pose_with_covariance.pose.position;
    let paths = k
        .predicted_paths
        .iter()
        .map(|path| ForecastPath {
            time_step_ns: i64::from(path.time_step.sec) * 1_000_000_000
                + i64::from(path.time_step.nanosec),
            confidence: f64::from(path.confidence),
            positions: path
                .path
                .iter()
                .map(|q| [q.position.x, q.position.y])
                .collect(),
        })
        .collect();
    Some(ForecastObject {
        class,
        position: [p.x, p.y],
        paths,
    })
}

/// Reads every `PredictedObjects` message on `topic`; objects without a known class are counted
/// and skipped, messages in another frame than the first one are an error; damaged parts of
/// the bag are skipped into [`BagForecasts::gaps`] unless `strict`.
pub fn read_bag_forecasts(path: &Path, topic: &str, strict: bool) -> Result<BagForecasts> {
    let (frame_id, messages, gaps) =
        read_topic_in_one_frame(path, topic, |m: &PredictedObjects| &m.header, strict)?;
    let mut out = BagForecasts {
        frame_id,
        gaps,
        ..BagForecasts::default()
    };
    for msg in messages {
        let frame = out.frames.entry(stamp_of(&msg.header.stamp)).or_default();
        for o in &msg.objects {
            match forecast_of(o) {
                Some(f) => {
                    out.max_paths = out.max_paths.max(f.paths.len());
                    for p in &f.paths {
                        if out.time_step_ns == 0 {
                            out.time_step_ns = p.time_step_ns;
                        }
                        out.max_steps = out.max_steps.max(p.positions.len());
                    }
                    frame.push(f);
                }
                None => out.skipped_objects += 1,
            }
        }
    }
    Ok(out)
}

/// The result of [`evaluate_forecast_bags`].
#[derive(Debug, Clone)]
pub struct E2eBagEvaluation {
    /// The scores.
    pub report: E2eReport,
    /// Which ground truth forecasts were matched to.
    pub scope: GtScope,
    /// Objects of either bag that could not be converted.
    pub skipped_objects: usize,
    /// Most poses in one path, and the paths' time step in nanoseconds.
    pub horizon: (usize, i64),
    /// Most paths of one object.
    pub max_paths: usize,
    /// Forecast frames not scored because their stamp lies in a range of the ground truth or
    /// its visibility lost to a damaged part of the bag.
    pub frames_in_gaps: usize,
    /// What each bag's reader skipped, one line per bag topic with damage.
    pub damage: Vec<String>,
}

/// Bag against bag: the forecasts on `opts.predictions_topic` of `predictions_path` scored end
/// to end against the ground truth of `gt_path` ([`evaluate_end_to_end`]); with the bag's
/// visibility topic (unless `whole_world`), ground truth the ego could not see is don't-care
/// (objects without a visibility entry count as visible, as in the tracking evaluation).
pub fn evaluate_forecast_bags(
    gt_path: &Path,
    predictions_path: &Path,
    opts: &E2eBagOptions,
) -> Result<E2eBagEvaluation> {
    let bags = ScoredBags::read(gt_path, predictions_path, opts)?;
    let report = evaluate_end_to_end(&bags.agents, &bags.forecasts, &opts.config);
    Ok(bags.evaluation(report))
}

/// As [`evaluate_forecast_bags`], and the forecasts of each `window_ns` of the drive scored
/// apart: `(window start, report)` for every window from the ground truth's first stamp to
/// the last forecast (windows without forecasts hold an empty report).
pub fn evaluate_forecast_bags_by_window(
    gt_path: &Path,
    predictions_path: &Path,
    opts: &E2eBagOptions,
    window_ns: i64,
) -> Result<(E2eBagEvaluation, Vec<(StampNs, E2eReport)>)> {
    anyhow::ensure!(window_ns > 0, "the scoring window must be positive");
    let bags = ScoredBags::read(gt_path, predictions_path, opts)?;
    let first = bags.agents.keys().next().copied().unwrap_or_default();
    let last = bags.forecasts.keys().next_back().copied().unwrap_or(first);
    let mut windows = Vec::new();
    let mut start = first;
    while start <= last {
        let end = start.saturating_add(window_ns);
        let part: BTreeMap<StampNs, Vec<ForecastObject>> = bags
            .forecasts
            .range(start..end)
            .map(|(s, f)| (*s, f.clone()))
            .collect();
        windows.push((
            start,
            evaluate_end_to_end(&bags.agents, &part, &opts.config),
        ));
        start = end;
    }
    let report = evaluate_end_to_end(&bags.agents, &bags.forecasts, &opts.config);
    Ok((bags.evaluation(report), windows))
}

/// Both bags read and matched up for scoring.
struct ScoredBags {
    agents: BTreeMap<StampNs, Vec<GtAgent>>,
    forecasts: BTreeMap<StampNs, Vec<ForecastObject>>,
    scope: GtScope,
    skipped_objects: usize,
    horizon: (usize, i64),
    max_paths: usize,
    frames_in_gaps: usize,
    damage: Vec<String>,
}

impl ScoredBags {
    fn read(gt_path: &Path, predictions_path: &Path, opts: &E2eBagOptions) -> Result<Self> {
        let gt = read_bag_tracks(gt_path, &opts.gt_topic, opts.strict)?;
        let mut forecasts =
            read_bag_forecasts(predictions_path, &opts.predictions_topic, opts.strict)?;
        if gt.frame_id != forecasts.frame_id {
            bail!(
                "ground truth is in frame {:?} but forecasts are in {:?}",
                gt.frame_id,
                forecasts.frame_id
            );
        }
        let (visibility, scope) = if opts.whole_world {
            (None, GtScope::WholeWorld)
        } else {
            match read_bag_visibility(gt_path, &opts.visibility_topic, opts.strict)? {
                Some(v) => (Some(v), GtScope::Visible),
                None => (None, GtScope::WholeWorldNoVisibility),
            }
        };
        // A forecast at a stamp whose ground truth (or visibility) was lost would score as
        // unmatched: those frames are left out.
        let mut gaps = vec![&gt.gaps];
        gaps.extend(visibility.as_ref().map(|v| &v.gaps));
        let before = forecasts.frames.len();
        forecasts
            .frames
            .retain(|s, _| !gaps.iter().any(|g| g.contains(*s)));
        let frames_in_gaps = before - forecasts.frames.len();
        let damage: Vec<String> = gaps
            .iter()
            .copied()
            .chain([&forecasts.gaps])
            .filter_map(|g| g.summary.clone())
            .collect();
        let agents: BTreeMap<StampNs, Vec<GtAgent>> = gt
            .frames
            .iter()
            .map(|(stamp, objects)| {
                let seen = visibility.as_ref().and_then(|v| v.frames.get(stamp));
                let agents = objects
                    .iter()
                    .map(|o| GtAgent {
                        id: o.id,
                        class: o.class,
                        position: [o.bbox.center.x, o.bbox.center.y],
                        visible: seen.and_then(|f| f.get(&o.id)).copied().unwrap_or(true),
                    })
                    .collect();
                (*stamp, agents)
            })
            .collect();
        Ok(Self {
            agents,
            scope,
            skipped_objects: gt.skipped_objects + forecasts.skipped_objects,
            horizon: (forecasts.max_steps, forecasts.time_step_ns),
            max_paths: forecasts.max_paths,
            forecasts: forecasts.frames,
            frames_in_gaps,
            damage,
        })
    }

    fn evaluation(self, report: E2eReport) -> E2eBagEvaluation {
        E2eBagEvaluation {
            report,
            scope: self.scope,
            skipped_objects: self.skipped_objects,
            horizon: self.horizon,
            max_paths: self.max_paths,
            frames_in_gaps: self.frames_in_gaps,
            damage: self.damage,
        }
    }
}

fn metric(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.3}")
    } else {
        "-".into()
    }
}

fn table_row(name: &str, r: &E2eRow) -> String {
    format!(
        "{name:<11} {:>9} {:>8} {:>9} {:>9} {:>8} {:>8} {:>8} {:>8}\n",
        r.forecasts,
        r.matched,
        r.unmatched,
        r.dont_care,
        metric(r.min_ade),
        r.fde_count,
        metric(r.min_fde),
        metric(r.miss_rate),
    )
}

impl E2eBagEvaluation {
    /// What was scored (one line), the table (per class, then `all`) and a line of counts of
    /// what was not evaluated when there is any.
    pub fn lines(&self, opts: &E2eBagOptions) -> String {
        let (steps, dt) = self.horizon;
        let scope = match self.scope {
            GtScope::Visible => format!("visible ground truth ({})", opts.visibility_topic),
            GtScope::WholeWorld => "every ground-truth object (--whole-world)".into(),
            GtScope::WholeWorldNoVisibility => format!(
                "every ground-truth object (warning: no {} in the ground-truth bag)",
                opts.visibility_topic
            ),
        };
        let mut s = damage_lines(
            &self.damage,
            self.frames_in_gaps,
            "forecast frames in the ground truth's lost ranges",
        );
        s += &format!(
            "matched: forecast centre to the nearest {scope} of its class within {} m; horizon {steps} steps x {:.3} s, best of up to {} paths (<= 6 most confident); minFDE and MR@2m over forecasts whose GT future covers the horizon\n",
            opts.config.match_radius_m,
            dt as f64 * 1e-9,
            self.max_paths,
        );
        s.push_str(&format!(
            "{:<11} {:>9} {:>8} {:>9} {:>9} {:>8} {:>8} {:>8} {:>8}\n",
            "class",
            "forecasts",
            "matched",
            "unmatched",
            "dont-care",
            "minADE6",
            "FDE n",
            "minFDE6",
            "MR@2m"
        ));
        for (class, r) in &self.report.per_class {
            s.push_str(&table_row(class.name(), r));
        }
        s.push_str(&table_row("all", &self.report.overall));
        let r = &self.report;
        let not_evaluated = [
            (r.forecasts_without_gt, "at stamps without ground truth"),
            (
                r.invalid_forecasts,
                "with a non-finite position or no usable path",
            ),
            (
                self.skipped_objects,
                "objects of unknown class (either bag)",
            ),
        ];
        let parts: Vec<String> = not_evaluated
            .iter()
            .filter(|(n, _)| *n > 0)
            .map(|(n, what)| format!("{n} {what}"))
            .collect();
        if !parts.is_empty() {
            s.push_str(&format!("not evaluated: {}\n", parts.join(", ")));
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Forecasts made from the sample bag's own ground truth: the exact future (minADE 0 against
    /// itself, every visible agent matched) and constant velocity from the last two true
    /// positions (the forecast error left with perfect tracking).
    #[test]
    fn sample_ground_truth_scores_itself_exactly() {
        let bag = Path::new(env!("CARGO_MANIFEST_DIR")).join("../bags/sample_urban");
        let gt = read_bag_tracks(&bag, GROUND_TRUTH_TOPIC, true).unwrap();
        let vis = read_bag_visibility(&bag, GROUND_TRUTH_VISIBILITY_TOPIC, true)
            .unwrap()
            .unwrap();
        let step = 100_000_000i64;
        let pos = |s: StampNs, id: u64| {
            gt.frames
                .get(&s)
                .and_then(|f| f.iter().find(|o| o.id == id))
                .map(|o| [o.bbox.center.x, o.bbox.center.y])
        };
        let mut agents = BTreeMap::new();
        let (mut exact, mut cv) = (BTreeMap::new(), BTreeMap::new());
        for (&t, objects) in &gt.frames {
            let mut a = Vec::new();
            let (mut e, mut c) = (Vec::new(), Vec::new());
            for o in objects {
                let visible = vis.frames[&t].get(&o.id).copied().unwrap_or(true);
                let p = [o.bbox.center.x, o.bbox.center.y];
                a.push(GtAgent {
                    id: o.id,
                    class: o.class,
                    position: p,
                    visible,
                });
                if !visible {
                    continue;
                }
                // The true future, 30 steps, padded with its last position where the bag ends
                // (those steps have no target: minADE still 0, no minFDE).
                let mut last = p;
                let future: Vec<[f64; 2]> = (1..=30)
                    .map(|k| {
                        if let Some(q) = pos(t + k * step, o.id) {
                            last = q;
                        }
                        last
                    })
                    .collect();
                let path = |positions| ForecastPath {
                    time_step_ns: step,
                    confidence: 1.0,
                    positions,
                };
                e.push(ForecastObject {
                    class: o.class,
                    position: p,
                    paths: vec![path(future)],
                });
                if let Some(q) = pos(t - step, o.id) {
                    let v = [p[0] - q[0], p[1] - q[1]];
                    let line = (1..=30)
                        .map(|k| [p[0] + k as f64 * v[0], p[1] + k as f64 * v[1]])
                        .collect();
                    c.push(ForecastObject {
                        class: o.class,
                        position: p,
                        paths: vec![path(line)],
                    });
                }
            }
            agents.insert(t, a);
            exact.insert(t, e);
            cv.insert(t, c);
        }
        let cfg = E2eConfig::default();
        let r = evaluate_end_to_end(&agents, &exact, &cfg);
        // Agents of one class can stand within 2 m of each other; greedy nearest matching still
        // gives each its own forecast (distance 0).
        assert_eq!(r.overall.unmatched + r.overall.dont_care, 0, "{r:?}");
        assert!(r.overall.fde_count > 0 && r.overall.fde_count < r.overall.matched);
        assert!(r.overall.min_ade.abs() < 1e-9 && r.overall.min_fde.abs() < 1e-9);
        let r = evaluate_end_to_end(&agents, &cv, &cfg);
        for (class, row) in r
            .per_class
            .iter()
            .map(|(c, r)| (c.name(), r))
            .chain([("all", &r.overall)])
        {
            eprintln!(
                "constant velocity from true positions, {class}: {} matched, minADE {:.3}, minFDE {:.3} (n {}), MR {:.3}",
                row.matched, row.min_ade, row.min_fde, row.fde_count, row.miss_rate
            );
        }
        assert!(r.overall.min_ade.is_finite() && r.overall.min_ade > 0.0);
    }
}
