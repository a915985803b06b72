//! End-to-end forecasting inputs from trajectory tables: ground-truth label frames on the
//! forecasting grid, and forecasts of every tracked agent (from its tracked past only) turned
//! into map-frame [`PredAgent`]s ranked by track score.

use std::collections::{BTreeMap, HashMap};

use ppt_dataset::{State, Track, TrajectoryTable};
use ppt_forecast::{build_scenes, Forecaster, SampleConfig};

use crate::e2e::{av2_category, gt_frames, E2eFrame, LabelFrame, LabelObject, PredAgent};
use crate::ExperimentError;
use ppt_forecast::grid::{grid_step, resample};

/// Ego positions of each log at each stamp.
pub type EgoPositions = BTreeMap<String, BTreeMap<i64, [f64; 2]>>;

fn grid_index(stamp: i64, step: i64) -> Option<i64> {
    grid_step(stamp, step).map(|(idx, _)| idx)
}

fn nearest_ego(ego: Option<&BTreeMap<i64, [f64; 2]>>, stamp: i64) -> [f64; 2] {
    ego.and_then(|m| {
        m.range(..=stamp)
            .next_back()
            .or_else(|| m.range(stamp..).next())
    })
    .map_or([0.0, 0.0], |(_, p)| *p)
}

/// One label frame per grid step from a log's first to its last labelled step (empty frames
/// kept, so that consecutive frames are one step apart).
pub fn label_frames(
    gt: &TrajectoryTable,
    log: &str,
    step_ns: i64,
    ego: &EgoPositions,
) -> Vec<LabelFrame> {
    let mut by_step: BTreeMap<i64, Vec<LabelObject>> = BTreeMap::new();
    let gt = resample(gt, step_ns);
    for t in gt.tracks.iter().filter(|t| t.log == log) {
        for s in &t.states {
            if let Some(k) = grid_index(s.stamp_ns, step_ns) {
                let objects = by_step.entry(k).or_default();
                let id = t.track_id.to_string();
                if !objects.iter().any(|o| o.track_id == id) {
                    objects.push(LabelObject {
                        track_id: id,
                        category: av2_category(t.class).to_string(),
                        xy: [s.x, s.y],
                    });
                }
            }
        }
    }
    let (Some(&first), Some(&last)) = (by_step.keys().next(), by_step.keys().next_back()) else {
        return Vec::new();
    };
    (first..=last)
        .map(|k| LabelFrame {
            stamp_ns: k * step_ns,
            ego: nearest_ego(ego.get(log), k * step_ns),
            objects: by_step.remove(&k).unwrap_or_default(),
        })
        .collect()
}

/// The track extended by constant-velocity states on the grid after its end, so that scene
/// building keeps every tracked agent (the forecaster only reads the past).
fn padded(track: &Track, sample: &SampleConfig) -> Track {
    let mut t = track.clone();
    let step = sample.step_ns().max(1);
    if let Some(last) = track.states.last().copied() {
        let first_idx = last.stamp_ns.div_euclid(step) + 1;
        for k in 0..sample.future_steps as i64 {
            let stamp = (first_idx + k) * step;
            let dt = (stamp - last.stamp_ns) as f64 * 1e-9;
            t.states.push(State {
                stamp_ns: stamp,
                x: last.x + last.vx * dt,
                y: last.y + last.vy * dt,
                ..last
            });
        }
    }
    t
}

/// Forecasts of every agent of `tracked` at every grid step where it is tracked, keyed by
/// (log, stamp), in the map frame, modes ordered by decreasing probability, subsampled from the
/// forecaster's rate to `e2e_dt_s` and cut to `e2e_steps`.
pub fn tracked_forecasts(
    forecaster: &dyn Forecaster,
    tracked: &TrajectoryTable,
    sample: &SampleConfig,
    e2e_dt_s: f64,
    e2e_steps: usize,
) -> Result<BTreeMap<(String, i64), Vec<PredAgent>>, ExperimentError> {
    let stride = (e2e_dt_s * sample.hz).round().max(1.0) as usize;
    if stride * e2e_steps > sample.future_steps {
        return Err(ExperimentError::InvalidInput {
            what: format!(
                "forecasts of {} steps at {} Hz do not reach {e2e_steps} steps of {e2e_dt_s} s",
                sample.future_steps, sample.hz
            ),
        });
    }
    let step = sample.step_ns().max(1);
    let tracked = &resample(tracked, step);
    let mut scores: HashMap<(&str, i64, i64), f64> = HashMap::new();
    for t in &tracked.tracks {
        for s in &t.states {
            if let Some(k) = grid_index(s.stamp_ns, step) {
                scores
                    .entry((t.log.as_str(), t.track_id, k))
                    .or_insert(s.score);
            }
        }
    }
    let table = TrajectoryTable {
        tracks: tracked.tracks.iter().map(|t| padded(t, sample)).collect(),
    };
    let scene_cfg = SampleConfig {
        max_agents: usize::MAX / 2,
        min_past_observed: 1,
        ..*sample
    };
    let scenes = build_scenes(&table, &scene_cfg);
    let forecasts = forecaster.forecast(&scenes)?;
    let mut out: BTreeMap<(String, i64), Vec<PredAgent>> = BTreeMap::new();
    for (scene, fc) in scenes.iter().zip(&forecasts) {
        let k = scene.t0_ns / step;
        for f in fc {
            // Padded states are not tracked states: only agents tracked at t0 are forecast.
            let Some(&score) = scores.get(&(scene.log.as_str(), f.track_id, k)) else {
                continue;
            };
            let mut order: Vec<usize> = (0..f.modes.len()).collect();
            order.sort_by(|&a, &b| {
                let pa = f.probabilities.get(a).copied().unwrap_or(0.0);
                let pb = f.probabilities.get(b).copied().unwrap_or(0.0);
                pb.total_cmp(&pa).then(a.cmp(&b))
            });
            let modes: Vec<Vec<[f64; 2]>> = order
                .iter()
                .filter_map(|&m| f.modes.get(m))
                .map(|traj| {
                    (1..=e2e_steps)
                        .filter_map(|i| traj.get(i * stride - 1))
                        .map(|p| f.origin.to_map(*p))
                        .collect()
                })
                .collect();
            let mode_scores = order
                .iter()
                .map(|&m| f.probabilities.get(m).copied().unwrap_or(0.0))
                .collect();
            out.entry((scene.log.clone(), scene.t0_ns))
                .or_default()
                .push(PredAgent {
                    category: av2_category(f.class).to_string(),
                    current: [f.origin.x, f.origin.y],
                    modes,
                    mode_scores,
                    score,
                });
        }
    }
    Ok(out)
}

/// The scored frames of every log of `gt`, with the forecasts of the same (log, stamp).
pub fn e2e_frames(
    gt: &TrajectoryTable,
    forecasts: &BTreeMap<(String, i64), Vec<PredAgent>>,
    step_ns: i64,
    horizon: usize,
    ego: &EgoPositions,
) -> Vec<E2eFrame> {
    let mut out = Vec::new();
    for log in gt.logs() {
        for mut f in gt_frames(&log, &label_frames(gt, &log, step_ns, ego), horizon) {
            f.preds = forecasts
                .get(&(log.clone(), f.stamp_ns))
                .cloned()
                .unwrap_or_default();
            out.push(f);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::e2e::{evaluate, E2eConfig, Profile};
    use ppt_forecast::ConstantVelocity;
    use ppt_geometry::ObjectClass;

    /// A car at 10 Hz moving at (vx, vy) from (x0, y0) for `n` states.
    fn car(id: i64, n: usize, x0: f64, y0: f64, vx: f64, vy: f64) -> Track {
        Track {
            source: "gt".into(),
            log: "log".into(),
            track_id: id,
            class: ObjectClass::Car,
            states: (0..n)
                .map(|k| {
                    let t = k as f64 * 0.1;
                    State {
                        stamp_ns: k as i64 * 100_000_000,
                        x: x0 + vx * t,
                        y: y0 + vy * t,
                        z: 0.0,
                        yaw: vy.atan2(vx),
                        l: 4.0,
                        w: 2.0,
                        h: 1.5,
                        vx,
                        vy,
                        score: 0.9,
                    }
                })
                .collect(),
        }
    }

    #[test]
    fn constant_velocity_on_constant_velocity_truth_is_perfect() {
        // Two cars at 10 Hz over 0..=8 s, one heading north-east; forecasting at 2 Hz, 6 steps.
        let gt = TrajectoryTable {
            tracks: vec![
                car(1, 81, 0.0, 0.0, 8.0, 0.0),
                car(2, 81, 5.0, -10.0, 3.0, 3.0),
            ],
        };
        let sample = SampleConfig {
            hz: 2.0,
            past_steps: 4,
            future_steps: 6,
            ..Default::default()
        };
        let cv = ConstantVelocity { sample };
        let fc = tracked_forecasts(&cv, &gt, &sample, 0.5, 6).unwrap();
        let mut ego = EgoPositions::new();
        ego.insert("log".into(), BTreeMap::from([(0, [0.0, 0.0])]));
        let frames = e2e_frames(&gt, &fc, sample.step_ns(), 6, &ego);
        // Label frames every 0.5 s over 0..=8 s; the last one has no future.
        assert_eq!(frames.len(), 16);
        assert!(frames.iter().all(|f| f.preds.len() == 2));
        let r = evaluate(&frames, &E2eConfig::default()).unwrap();
        let c = r.cell("REGULAR_VEHICLE", Profile::Linear).unwrap();
        assert!(c.num_gt > 0);
        assert!((c.map_f - 1.0).abs() < 1e-9, "{c:?}");
        // Scene features are f32: errors of a few micrometres.
        assert!(c.ade < 1e-4 && c.fde < 1e-4, "{c:?}");
    }
}
