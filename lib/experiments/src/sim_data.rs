//! Pseudo-labels and labels from simulated worlds: each world is observed by a suite of
//! simulated detectors, each detector's output is tracked by each of our trackers, and every
//! (detector, tracker) pair becomes one pseudo-label source. The "human labels" are the exact
//! states of the objects within the labelling range of the ego; those the ego's sensor could not
//! see ([`ppt_sim::VisibilityRule::IDEAL`], the rule `ppt sim` records in its bags) are listed
//! in [`SimLog::hidden`] and are don't-care when tracking is scored.

use std::collections::{BTreeMap, BTreeSet, HashMap};

use ppt_dataset::{State, Track, TrajectoryTable};
use ppt_geometry::{Pose, StampNs};
use ppt_sim::{ScenarioConfig, Simulation, VisibilityRule};
use ppt_tracking::{DetectorCalibration, TrackOutput, Tracker, TrackerConfig};

use crate::ExperimentError;

/// Source name of the ground truth.
pub const GT_SOURCE: &str = "gt";

/// What one simulated log produced.
#[derive(Debug, Clone, Default)]
pub struct SimLog {
    /// Labels: exact object states within the labelling range, 10 Hz.
    pub gt: TrajectoryTable,
    /// Pseudo-labels by source name (`detector+tracker`).
    pub pseudo: BTreeMap<String, TrajectoryTable>,
    /// Ego position at every stamp.
    pub ego: BTreeMap<StampNs, [f64; 2]>,
    /// Labelled states (track id, stamp) the ego's sensor could not see.
    pub hidden: BTreeSet<(i64, StampNs)>,
    /// States of objects beyond the labelling range: no labels, but don't-care when tracks are
    /// scored (a detector that sees farther is not wrong to track them).
    pub unlabelled: TrajectoryTable,
}

/// How a simulated log is made.
#[derive(Debug, Clone)]
pub struct SimLogSpec {
    /// Log name (unique within a study).
    pub log: String,
    /// World.
    pub world: ScenarioConfig,
    /// Number of 10 Hz frames.
    pub frames: usize,
    /// Built-in detector profile names.
    pub detectors: Vec<String>,
    /// Tracker name and configuration.
    pub trackers: Vec<(String, TrackerConfig)>,
    /// Objects farther than this from the ego are not labelled, metres.
    pub label_range_m: f64,
}

fn push_state(tracks: &mut BTreeMap<i64, Track>, key: i64, template: Track, state: State) {
    tracks.entry(key).or_insert(template).states.push(state);
}

/// The dataset row of one tracker output.
pub(crate) fn output_state(stamp: StampNs, t: &TrackOutput) -> State {
    State::from_box(stamp, &t.bbox, (t.velocity.x, t.velocity.y), t.score)
}

/// Runs one simulated log.
pub fn simulate_log(spec: &SimLogSpec) -> Result<SimLog, ExperimentError> {
    let names: Vec<&str> = spec.detectors.iter().map(String::as_str).collect();
    let mut sim = Simulation::with_builtin(spec.world.clone(), &names).map_err(|e| {
        ExperimentError::Setup {
            what: format!("simulation for log {}", spec.log),
            detail: e.to_string(),
        }
    })?;
    let mut trackers: Vec<(String, String, Tracker)> = Vec::new();
    for d in &spec.detectors {
        for (tn, cfg) in &spec.trackers {
            // Each simulated detector's scores are calibrated with its own profile.
            let calibration =
                DetectorCalibration::resolve(d).map_err(|e| ExperimentError::Setup {
                    what: format!("calibration of detector {d}"),
                    detail: e.to_string(),
                })?;
            let tracker =
                Tracker::new(cfg.clone(), calibration).map_err(|e| ExperimentError::Setup {
                    what: format!("tracker {tn}"),
                    detail: e.to_string(),
                })?;
            trackers.push((d.clone(), format!("{d}+{tn}"), tracker));
        }
    }
    let mut gt: BTreeMap<i64, Track> = BTreeMap::new();
    let mut pseudo: BTreeMap<String, BTreeMap<i64, Track>> = BTreeMap::new();
    let mut poses: HashMap<StampNs, Pose> = HashMap::new();
    let mut ego = BTreeMap::new();
    let mut hidden = BTreeSet::new();
    let mut unlabelled: BTreeMap<i64, Track> = BTreeMap::new();
    for _ in 0..spec.frames {
        let out = sim.step();
        let pose = out.frame.ego_pose;
        let ego_xy = [pose.translation.vector.x, pose.translation.vector.y];
        ego.insert(out.frame.stamp_ns, ego_xy);
        poses.insert(out.frame.stamp_ns, pose);
        let visibility = VisibilityRule::IDEAL.assess_frame(&out.frame);
        for (o, vis) in out.frame.ground_truth.iter().zip(&visibility) {
            let (x, y) = (o.bbox.center.x, o.bbox.center.y);
            let labelled = (x - ego_xy[0]).hypot(y - ego_xy[1]) <= spec.label_range_m;
            let id = i64::try_from(o.id).unwrap_or(i64::MAX);
            if labelled && !vis.visible {
                hidden.insert((id, out.frame.stamp_ns));
            }
            let template = Track {
                source: GT_SOURCE.into(),
                log: spec.log.clone(),
                track_id: id,
                class: o.class,
                states: Vec::new(),
            };
            let state = State {
                stamp_ns: out.frame.stamp_ns,
                x,
                y,
                z: o.bbox.center.z,
                yaw: o.bbox.yaw,
                l: o.bbox.size.x,
                w: o.bbox.size.y,
                h: o.bbox.size.z,
                vx: o.velocity.x,
                vy: o.velocity.y,
                score: 1.0,
            };
            let table = if labelled { &mut gt } else { &mut unlabelled };
            push_state(table, id, template, state);
        }
        for df in &out.detections {
            let Some(pose) = poses.get(&df.stamp_ns) else {
                continue;
            };
            for (det, source, tracker) in trackers.iter_mut().filter(|t| t.0 == df.detector) {
                let outcome = tracker
                    .step_base_link(df.stamp_ns, pose, &df.detections)
                    .map_err(|e| ExperimentError::Setup {
                        what: format!("tracking {det} in log {}", spec.log),
                        detail: e.to_string(),
                    })?;
                let tracks = pseudo.entry(source.clone()).or_default();
                for t in &outcome.tracks {
                    let id = i64::try_from(t.id).unwrap_or(i64::MAX);
                    let template = Track {
                        source: source.clone(),
                        log: spec.log.clone(),
                        track_id: id,
                        class: t.class,
                        states: Vec::new(),
                    };
                    push_state(tracks, id, template, output_state(df.stamp_ns, t));
                }
            }
        }
        // Latency is a few frames at most: forget poses older than ten seconds.
        let now = out.frame.stamp_ns;
        poses.retain(|s, _| now - *s < 10_000_000_000);
    }
    Ok(SimLog {
        gt: TrajectoryTable {
            tracks: gt.into_values().collect(),
        },
        pseudo: pseudo
            .into_iter()
            .map(|(k, v)| {
                (
                    k,
                    TrajectoryTable {
                        tracks: v.into_values().collect(),
                    },
                )
            })
            .collect(),
        ego,
        hidden,
        unlabelled: TrajectoryTable {
            tracks: unlabelled.into_values().collect(),
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use ppt_sim::Scenario;

    #[test]
    fn a_good_detector_tracks_close_to_the_truth() {
        let spec = SimLogSpec {
            log: "t".into(),
            world: ScenarioConfig {
                agents: Some(30),
                ..ScenarioConfig::new(Scenario::Intersection, 3)
            },
            frames: 150,
            detectors: vec!["lidar_good".into()],
            trackers: vec![("ab3dmot".into(), TrackerConfig::ab3dmot().unwrap())],
            label_range_m: 60.0,
        };
        let log = simulate_log(&spec).unwrap();
        assert_eq!(log.ego.len(), 150);
        assert!(!log.gt.tracks.is_empty());
        // Some labelled states are hidden from the sensor, most are not.
        let states: usize = log.gt.tracks.iter().map(|t| t.states.len()).sum();
        assert!(
            !log.hidden.is_empty() && log.hidden.len() < states,
            "{} of {states}",
            log.hidden.len()
        );
        let pl = log.pseudo.get("lidar_good+ab3dmot").unwrap();
        assert!(!pl.tracks.is_empty());
        let q = crate::quality::pseudo_label_quality(
            &log.gt,
            pl,
            &crate::quality::QualityConfig {
                past_steps: 10,
                future_steps: 20,
                ..Default::default()
            },
        );
        assert!(q.covered > 0, "{q:?}");
        assert!(q.min_ade < 1.0, "{q:?}");
    }
}
