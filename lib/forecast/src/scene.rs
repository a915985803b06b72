//! Samples: scenes cut from tracks at one timestamp of one log. Every agent observed at `t0`
//! carries its past (up to `past_steps`, missing steps masked, never filled from the future) in
//! its own frame (its pose at `t0`); agents with a complete future are forecasting targets.
//! Each agent's history is therefore encoded once per scene, and the pose of any neighbour in a
//! target's frame is available through [`Scene::relative_pose`].

use std::collections::{BTreeMap, HashMap};

use ppt_dataset::{State, TrajectoryTable};
use ppt_geometry::{wrap_angle, ObjectClass, StampNs};
use serde::{Deserialize, Serialize};

/// Most grid phases a [`SampleConfig`] may cut on: each phase holds its own index of the
/// tracks' states while scenes are cut.
pub const MAX_PHASES: usize = 100;

/// Per-step features of an agent's past: x, y, cos(dyaw), sin(dyaw), vx, vy in its own frame.
pub const PAST_FEATURES: usize = 6;

/// How scenes are cut from tracks.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SampleConfig {
    /// Sampling rate of the windows, Hz (the tracks may be denser).
    pub hz: f64,
    /// Past steps including the current one (2 s at 10 Hz = 20).
    pub past_steps: usize,
    /// Future steps to forecast (3 s at 10 Hz = 30; up to 6 s).
    pub future_steps: usize,
    /// Most neighbours each target attends to (nearest first).
    pub max_neighbours: usize,
    /// Neighbours farther than this from the target are ignored, metres.
    pub neighbour_radius_m: f64,
    /// Most agents kept in one scene (nearest to the first target).
    pub max_agents: usize,
    /// Distance between consecutive scene times, in steps.
    pub stride: usize,
    /// Fewest observed past steps (including `t0`) a target needs.
    pub min_past_observed: usize,
    /// Grids the scenes are cut on. 1: the grid of multiples of the step. N > 1: also the
    /// N - 1 grids shifted by 1/N, 2/N, ... of a step, so that tracks denser than `hz` give N
    /// times the windows (10 Hz tracks cut at 2 Hz with 5 phases: a scene every 0.1 s, each
    /// on its own 0.5 s grid). A phase's scenes hold only that phase's states. A training
    /// choice, like `stride`: evaluation cuts on the one grid ([`SampleConfig::for_evaluation`]).
    #[serde(default = "one_phase")]
    pub phases: usize,
}

fn one_phase() -> usize {
    1
}

impl Default for SampleConfig {
    fn default() -> Self {
        Self {
            hz: 10.0,
            past_steps: 20,
            future_steps: 30,
            max_neighbours: 16,
            neighbour_radius_m: 50.0,
            max_agents: 64,
            stride: 1,
            min_past_observed: 2,
            phases: 1,
        }
    }
}

impl SampleConfig {
    /// Grid step in nanoseconds.
    pub fn step_ns(&self) -> i64 {
        (1e9 / self.hz).round() as i64
    }

    /// Seconds per step.
    pub fn dt(&self) -> f64 {
        1.0 / self.hz
    }

    /// These windows as evaluation cuts them: every step, on the one grid (no stride, one
    /// phase), so that scores compare across models whatever they were trained on.
    pub fn for_evaluation(&self) -> SampleConfig {
        SampleConfig {
            stride: 1,
            phases: 1,
            ..*self
        }
    }
}

/// An agent planar pose: position and heading in the `map` frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose2 {
    /// Position x, metres.
    pub x: f64,
    /// Position y, metres.
    pub y: f64,
    /// Heading about +z, radians.
    pub yaw: f64,
}

impl Pose2 {
    /// Expresses a map point in this pose's frame.
    pub fn to_local(&self, x: f64, y: f64) -> [f64; 2] {
        let (s, c) = self.yaw.sin_cos();
        let (dx, dy) = (x - self.x, y - self.y);
        [c * dx + s * dy, -s * dx + c * dy]
    }

    /// Expresses a point of this pose's frame in the map.
    pub fn to_map(&self, p: [f64; 2]) -> [f64; 2] {
        self.map_frame().to_map(p)
    }

    /// [`Pose2::to_map`] with the heading's cosine and sine computed once, for callers that
    /// move many points (every pose of every forecast path).
    pub fn map_frame(&self) -> MapFrame {
        let (sin, cos) = self.yaw.sin_cos();
        MapFrame {
            x: self.x,
            y: self.y,
            cos,
            sin,
        }
    }
}

/// A pose's frame as a map transform: its origin and the cosine and sine of its heading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MapFrame {
    /// Origin in the map.
    pub x: f64,
    /// Origin in the map.
    pub y: f64,
    /// Cosine of the heading.
    pub cos: f64,
    /// Sine of the heading.
    pub sin: f64,
}

impl MapFrame {
    /// Expresses a point of this frame in the map.
    pub fn to_map(&self, p: [f64; 2]) -> [f64; 2] {
        let (c, s) = (self.cos, self.sin);
        [self.x + c * p[0] - s * p[1], self.y + s * p[0] + c * p[1]]
    }
}

/// One agent of a scene.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneAgent {
    /// Track id within the log.
    pub track_id: i64,
    /// Semantic class.
    pub class: ObjectClass,
    /// Pose at `t0` in the map: the origin of this agent's frame.
    pub origin: Pose2,
    /// `past_steps` feature rows in the agent's frame, oldest first; zero where masked.
    pub past: Vec<[f32; PAST_FEATURES]>,
    /// Which past steps were observed (the last one, `t0`, always is).
    pub past_mask: Vec<bool>,
    /// For targets: the future positions in the agent's frame, `future_steps` long.
    pub future: Option<Vec<[f64; 2]>>,
}

/// All agents observed at one time of one log.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// Log the scene was cut from.
    pub log: String,
    /// Time of the current step.
    pub t0_ns: StampNs,
    /// Agents, targets first.
    pub agents: Vec<SceneAgent>,
}

impl Scene {
    /// Pose of agent `j` in agent `i`'s frame: (x, y, relative yaw), or `None` if out of range.
    pub fn relative_pose(&self, i: usize, j: usize) -> Option<[f64; 3]> {
        let a = self.agents.get(i)?.origin;
        let b = self.agents.get(j)?.origin;
        let [x, y] = a.to_local(b.x, b.y);
        Some([x, y, wrap_angle(b.yaw - a.yaw)])
    }

    /// The scene seen in a mirror (the map's y axis flipped): left turns become right turns.
    /// Every agent's features stay in its own frame, so its past and future flip their y, its
    /// heading and lateral velocity their sign; training on both halves the data a model needs
    /// to learn that the two are alike.
    pub fn mirrored(&self) -> Scene {
        let agents = self
            .agents
            .iter()
            .map(|a| SceneAgent {
                origin: Pose2 {
                    x: a.origin.x,
                    y: -a.origin.y,
                    yaw: wrap_angle(-a.origin.yaw),
                },
                past: a
                    .past
                    .iter()
                    .map(|r| [r[0], -r[1], r[2], -r[3], r[4], -r[5]])
                    .collect(),
                future: a
                    .future
                    .as_ref()
                    .map(|f| f.iter().map(|p| [p[0], -p[1]]).collect()),
                ..a.clone()
            })
            .collect();
        Scene {
            agents,
            ..self.clone()
        }
    }

    /// Number of forecasting targets.
    pub fn num_targets(&self) -> usize {
        self.agents.iter().filter(|a| a.future.is_some()).count()
    }
}

/// A track's states indexed by grid step.
pub(crate) type Grid<'a> = HashMap<i64, &'a State>;

pub(crate) fn to_grid<'a>(states: &'a [State], step_ns: i64) -> Grid<'a> {
    to_shifted_grid(states, step_ns, 0)
}

fn to_shifted_grid<'a>(states: &'a [State], step_ns: i64, offset_ns: i64) -> Grid<'a> {
    crate::grid::nearest_states_shifted(states, step_ns, offset_ns)
        .into_iter()
        .collect()
}

/// The `past` grid steps ending at `t0` in `origin`'s frame, with a mask of observed steps;
/// missing steps are zero rows, never interpolated.
pub(crate) fn past_window(
    grid: &Grid<'_>,
    origin: &Pose2,
    t0: i64,
    past: i64,
) -> (Vec<[f32; PAST_FEATURES]>, Vec<bool>) {
    ((t0 - past + 1)..=t0)
        .map(|k| match grid.get(&k) {
            Some(s) => (past_row(origin, s), true),
            None => ([0.0; PAST_FEATURES], false),
        })
        .unzip()
}

fn past_row(origin: &Pose2, s: &State) -> [f32; PAST_FEATURES] {
    let [x, y] = origin.to_local(s.x, s.y);
    let dyaw = wrap_angle(s.yaw - origin.yaw);
    let (sn, c) = origin.yaw.sin_cos();
    let (vx, vy) = (c * s.vx + sn * s.vy, -sn * s.vx + c * s.vy);
    [
        x as f32,
        y as f32,
        dyaw.cos() as f32,
        dyaw.sin() as f32,
        vx as f32,
        vy as f32,
    ]
}

/// Cuts every scene of a table. Scenes are ordered by log then time; tracks of different
/// sources that share a log name are treated as the same scene.
pub fn build_scenes(table: &TrajectoryTable, cfg: &SampleConfig) -> Vec<Scene> {
    let cutter = SceneCutter::new(table, cfg);
    cutter
        .candidates()
        .filter_map(|(log, t0)| cutter.cut(log, t0))
        .collect()
}

/// Cuts the scenes of a table one at a time, in [`build_scenes`]'s order, so that a reader can
/// hold the tracks and a few scenes instead of every scene (a scene repeats each state in up to
/// `past_steps + future_steps` windows).
pub struct SceneCutter<'a> {
    table: &'a TrajectoryTable,
    cfg: SampleConfig,
    /// Per log, in name order.
    logs: Vec<CutterLog<'a>>,
}

/// A log on one phase's grid: its name, the grid's offset (ns), its tracks' grids (with their
/// index in the table), and its candidate times (every grid step a track of the log has, on
/// the stride).
type CutterLog<'a> = (&'a str, i64, Vec<(usize, Grid<'a>)>, Vec<i64>);

impl<'a> SceneCutter<'a> {
    /// Indexes `table`'s tracks by log, phase and grid step (log by log, phases in order).
    pub fn new(table: &'a TrajectoryTable, cfg: &SampleConfig) -> Self {
        let step = cfg.step_ns().max(1);
        let phases = cfg.phases.max(1) as i64;
        let mut by_log: BTreeMap<&str, Vec<usize>> = BTreeMap::new();
        for (i, t) in table.tracks.iter().enumerate() {
            by_log.entry(t.log.as_str()).or_default().push(i);
        }
        let stride = cfg.stride.max(1) as i64;
        let mut logs = Vec::with_capacity(by_log.len() * phases as usize);
        for (log, members) in by_log {
            for p in 0..phases {
                let offset = p * step / phases;
                let tracks: Vec<(usize, Grid<'_>)> = members
                    .iter()
                    .filter_map(|&i| table.tracks.get(i).map(|t| (i, t)))
                    .map(|(i, t)| (i, to_shifted_grid(&t.states, step, offset)))
                    .collect();
                let mut times: Vec<i64> =
                    tracks.iter().flat_map(|(_, g)| g.keys().copied()).collect();
                times.sort_unstable();
                times.dedup();
                times.retain(|t0| t0.rem_euclid(stride) == 0);
                logs.push((log, offset, tracks, times));
            }
        }
        Self {
            table,
            cfg: *cfg,
            logs,
        }
    }

    /// Every (log index, grid step) that may hold a scene, in order; [`SceneCutter::cut`] says
    /// whether it does.
    pub fn candidates(&self) -> impl Iterator<Item = (usize, i64)> + '_ {
        self.logs
            .iter()
            .enumerate()
            .flat_map(|(l, (_, _, _, times))| times.iter().map(move |&t0| (l, t0)))
    }

    /// The scene of candidate log `log` (a log on one phase's grid) at grid step `t0`: every
    /// agent observed then, targets first, or `None` when no agent there has a complete future.
    pub fn cut(&self, log: usize, t0: i64) -> Option<Scene> {
        let cfg = &self.cfg;
        let (name, offset, tracks, _) = self.logs.get(log)?;
        let step = cfg.step_ns().max(1);
        let past = cfg.past_steps.max(1) as i64;
        let fut = cfg.future_steps as i64;
        let mut agents = Vec::new();
        for (ti, grid) in tracks {
            let (Some(track), Some(now)) = (self.table.tracks.get(*ti), grid.get(&t0)) else {
                continue;
            };
            let origin = Pose2 {
                x: now.x,
                y: now.y,
                yaw: now.yaw,
            };
            let (rows, mask) = past_window(grid, &origin, t0, past);
            let observed = mask.iter().filter(|m| **m).count();
            let future = if fut > 0 && observed >= cfg.min_past_observed {
                ((t0 + 1)..=(t0 + fut))
                    .map(|k| grid.get(&k).map(|s| origin.to_local(s.x, s.y)))
                    .collect::<Option<Vec<_>>>()
            } else {
                None
            };
            agents.push(SceneAgent {
                track_id: track.track_id,
                class: track.class,
                origin,
                past: rows,
                past_mask: mask,
                future,
            });
        }
        let anchor = agents
            .iter()
            .find(|a| a.future.is_some())
            .map(|a| a.origin)?;
        // Targets first, then nearest to the first target; keep at most max_agents.
        agents.sort_by(|a, b| {
            let da = (a.origin.x - anchor.x).hypot(a.origin.y - anchor.y);
            let db = (b.origin.x - anchor.x).hypot(b.origin.y - anchor.y);
            b.future
                .is_some()
                .cmp(&a.future.is_some())
                .then(da.total_cmp(&db))
                .then(a.track_id.cmp(&b.track_id))
        });
        agents.truncate(cfg.max_agents.max(1));
        Some(Scene {
            log: name.to_string(),
            t0_ns: t0 * step + offset,
            agents,
        })
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use ppt_dataset::Track;

    pub(crate) fn straight_track(id: i64, n: usize, x0: f64, y0: f64, vx: f64, vy: f64) -> Track {
        Track {
            source: "test".into(),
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
                        score: 1.0,
                    }
                })
                .collect(),
        }
    }

    fn small_cfg() -> SampleConfig {
        SampleConfig {
            past_steps: 3,
            future_steps: 2,
            ..Default::default()
        }
    }

    #[test]
    fn scene_is_in_target_frame_and_masks_missing_past() {
        // Target moves along +y at 1 m/s: in its own frame the future is along +x.
        let mut target = straight_track(1, 10, 5.0, 5.0, 0.0, 1.0);
        target.states.remove(3); // step 3 missing: must be masked, not interpolated
        let other = straight_track(2, 10, 5.0, 15.0, 0.0, 1.0);
        let table = TrajectoryTable {
            tracks: vec![target, other],
        };
        let scenes = build_scenes(&table, &small_cfg());
        let s = scenes.iter().find(|s| s.t0_ns == 400_000_000).unwrap();
        let a = &s.agents[0];
        assert_eq!(a.track_id, 1);
        assert_eq!(a.past_mask, vec![true, false, true]);
        assert_eq!(a.past[1], [0.0; PAST_FEATURES]);
        let fut = a.future.as_ref().unwrap();
        assert!((fut[0][0] - 0.1).abs() < 1e-9 && fut[0][1].abs() < 1e-9);
        assert!((fut[1][0] - 0.2).abs() < 1e-9);
        // Past step t0-2 is 0.2 m behind; velocity along +x in own frame.
        assert!((a.past[0][0] + 0.2).abs() < 1e-6 && (a.past[0][4] - 1.0).abs() < 1e-6);
        // The neighbour 10 m ahead in map +y is 10 m ahead along the target's +x.
        let rel = s.relative_pose(0, 1).unwrap();
        assert!((rel[0] - 10.0).abs() < 1e-9 && rel[1].abs() < 1e-9 && rel[2].abs() < 1e-9);
    }

    #[test]
    fn targets_need_full_future_and_scenes_need_a_target() {
        let table = TrajectoryTable {
            tracks: vec![straight_track(1, 5, 0.0, 0.0, 1.0, 0.0)],
        };
        let scenes = build_scenes(&table, &small_cfg());
        // Steps 0..4: t0 = 1 and 2 have two future steps and >= 2 observed past steps.
        let t0s: Vec<i64> = scenes.iter().map(|s| s.t0_ns / 100_000_000).collect();
        assert_eq!(t0s, vec![1, 2]);
    }

    #[test]
    fn a_coarser_grid_uses_the_state_nearest_each_step() {
        // 10 Hz along +x at 1 m/s, cut at 2 Hz: step k must use the state at k * 0.5 s, not the
        // one 0.1 s before it that comes first within the quarter-step tolerance.
        let table = TrajectoryTable {
            tracks: vec![straight_track(1, 40, 0.0, 0.0, 1.0, 0.0)],
        };
        let cfg = SampleConfig {
            hz: 2.0,
            ..small_cfg()
        };
        let scenes = build_scenes(&table, &cfg);
        let s = scenes.iter().find(|s| s.t0_ns == 1_000_000_000).unwrap();
        let a = &s.agents[0];
        assert!((a.origin.x - 1.0).abs() < 1e-9, "origin {:?}", a.origin);
        assert!((a.past[0][0] + 1.0).abs() < 1e-6, "past {:?}", a.past);
        let fut = a.future.as_ref().unwrap();
        assert!((fut[0][0] - 0.5).abs() < 1e-9 && (fut[1][0] - 1.0).abs() < 1e-9);
    }

    #[test]
    fn phases_cut_a_dense_track_at_every_state_on_its_own_coarse_grid() {
        // 4 s of a 10 Hz track at 1 m/s, cut at 2 Hz (3 past, 2 future steps: 2 s a window).
        let table = TrajectoryTable {
            tracks: vec![straight_track(1, 40, 0.0, 0.0, 1.0, 0.0)],
        };
        let one = SampleConfig {
            hz: 2.0,
            ..small_cfg()
        };
        let five = SampleConfig { phases: 5, ..one };
        let t0s = |cfg: &SampleConfig| -> Vec<i64> {
            let mut t: Vec<i64> = build_scenes(&table, cfg)
                .iter()
                .map(|s| s.t0_ns / 100_000_000)
                .collect();
            t.sort_unstable();
            t
        };
        // One grid: from 0.5 s (two observed steps) to 3.0 s (its last step, 4.0 s, stands
        // for the state at 3.9 s, within a quarter step).
        assert_eq!(t0s(&one), vec![5, 10, 15, 20, 25, 30]);
        // Five: every state from 0.5 s to 2.9 s, and at either end one more whose first or
        // last step stands for a state 0.1 s away (0.4 s: -0.1 s for 0.0 s; 3.0 s as above).
        assert_eq!(t0s(&five), (4..=30).collect::<Vec<_>>());
        for s in build_scenes(&table, &five) {
            let a = &s.agents[0];
            let t0 = s.t0_ns as f64 * 1e-9;
            if !(1.0..2.95).contains(&t0) {
                continue; // a masked first step, or the last step's stand-in above
            }
            // Each scene is on its own 0.5 s grid: origin at t0, past and future 0.5 s apart.
            assert!((a.origin.x - t0).abs() < 1e-9, "t0 {t0}: {:?}", a.origin);
            assert!((a.past[0][0] + 1.0).abs() < 1e-6 && (a.past[1][0] + 0.5).abs() < 1e-6);
            let fut = a.future.as_ref().unwrap();
            assert!((fut[0][0] - 0.5).abs() < 1e-9 && (fut[1][0] - 1.0).abs() < 1e-9);
        }
        // Evaluation cuts on the one grid whatever the training phases.
        assert_eq!(t0s(&five.for_evaluation()), t0s(&one));
    }

    #[test]
    fn a_mirrored_scene_mirrors_relative_poses_and_comes_back() {
        let table = TrajectoryTable {
            tracks: vec![
                straight_track(1, 12, 0.0, 0.0, 3.0, 0.5),
                straight_track(2, 12, 5.0, 2.0, 1.0, -1.0),
            ],
        };
        let cfg = SampleConfig {
            past_steps: 4,
            future_steps: 3,
            ..Default::default()
        };
        let scenes = build_scenes(&table, &cfg);
        let s = scenes.iter().find(|s| s.agents.len() == 2).unwrap();
        let m = s.mirrored();
        let (r, rm) = (
            s.relative_pose(0, 1).unwrap(),
            m.relative_pose(0, 1).unwrap(),
        );
        assert!((r[0] - rm[0]).abs() < 1e-9 && (r[1] + rm[1]).abs() < 1e-9);
        assert!((r[2] + rm[2]).abs() < 1e-9);
        let f = s.agents[0].future.as_ref().unwrap();
        let fm = m.agents[0].future.as_ref().unwrap();
        assert!(f.iter().zip(fm).all(|(a, b)| a[0] == b[0] && a[1] == -b[1]));
        let mut back = m.mirrored();
        for (a, b) in back.agents.iter_mut().zip(&s.agents) {
            assert!((a.origin.yaw - b.origin.yaw).abs() < 1e-12);
            a.origin.yaw = b.origin.yaw;
        }
        assert_eq!(back, *s);
    }
}
