//! Example scenes of a study's report, drawn with `ppt-render`: what the pseudo-labels of a
//! training world look like next to its ground truth, and what the study's forecasters predict
//! next to the true future of a validation scene. Examples come from the first seed only, so
//! that a report shows the same pictures whatever the number of threads.
//!
//! Everything is picked deterministically: the training log with the most labelled tracks, at
//! the time most of them are present; the validation scene with the most forecasting targets
//! (the first such scene in log and time order).

use std::collections::{BTreeMap, HashMap};

use ppt_dataset::{State, Track, TrajectoryTable};
use ppt_forecast::{AgentForecast, Forecaster, SampleConfig, Scene as ForecastScene};
use ppt_geometry::ObjectClass;
use ppt_render::{BoxStyle, Ego, Scene, SceneBox, ScenePath, View, INK};

use crate::study::data::SeedData;
use crate::ExperimentError;

/// Side of an example picture, pixels.
pub const SIZE_PX: u32 = 640;
/// Widest stretch of road an example shows, metres (a view that would need more is centred on
/// the ego, or the scene's first target, and cut to this).
pub const MAX_EXTENT_M: f64 = 120.0;
/// Objects farther than this from the ego are left out of the pseudo-label examples, metres.
const NEAR_EGO_M: f64 = 60.0;
/// Footprint of the ego vehicle, metres.
const EGO_SIZE: (f64, f64) = (4.6, 1.9);

/// One picture of the report: a scene, the part of the map shown and a caption.
#[derive(Debug, Clone)]
pub struct Example {
    /// Caption under the picture (Markdown inline text: `code` spans allowed).
    pub caption: String,
    /// What is drawn.
    pub scene: Scene,
    /// The part of the map shown.
    pub view: View,
}

impl Example {
    /// The picture as a PNG file.
    pub fn png(&self) -> Result<Vec<u8>, ExperimentError> {
        ppt_render::render(&self.scene, &self.view)
            .to_png()
            .map_err(|e| ExperimentError::Setup {
                what: format!("drawing the example scene {:?}", self.scene.title),
                detail: e.to_string(),
            })
    }
}

/// The state of `track` nearest to `t` within half a step `step_ns`, if any.
fn state_at(track: &Track, t: i64, step_ns: i64) -> Option<&State> {
    track
        .states
        .iter()
        .min_by_key(|s| (s.stamp_ns - t).abs())
        .filter(|s| (s.stamp_ns - t).abs() <= step_ns / 2)
}

/// The ego's pose in `log` at `t`: the nearest recorded position, heading along its motion
/// between the neighbouring positions (east when it stands still).
fn ego_at(data: &SeedData, log: &str, t: i64) -> Option<Ego> {
    let poses = data.ego.get(log)?;
    let (&stamp, &[x, y]) = poses
        .range(..=t)
        .next_back()
        .or_else(|| poses.range(t..).next())?;
    let before = poses.range(..stamp).next_back().map(|(_, p)| *p);
    let after = poses.range(stamp + 1..).next().map(|(_, p)| *p);
    let (a, b) = match (before, after) {
        (_, Some(b)) => ([x, y], b),
        (Some(a), None) => (a, [x, y]),
        (None, None) => ([x, y], [x, y]),
    };
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let yaw = if dx.hypot(dy) > 1e-3 {
        dy.atan2(dx)
    } else {
        0.0
    };
    Some(Ego {
        x,
        y,
        yaw,
        length: EGO_SIZE.0,
        width: EGO_SIZE.1,
    })
}

/// A square view holding `points` (with a margin), cut to [`MAX_EXTENT_M`] around `anchor`
/// when they spread wider.
fn view_of(points: &[(f64, f64)], anchor: (f64, f64)) -> View {
    let fitted = View::around(points.iter().copied(), 6.0, SIZE_PX)
        .unwrap_or_else(|| View::new(anchor, MAX_EXTENT_M, SIZE_PX));
    if fitted.extent_m > MAX_EXTENT_M {
        View::new(anchor, MAX_EXTENT_M, SIZE_PX)
    } else {
        fitted
    }
}

fn scene_box(s: &State, class: ObjectClass, style: BoxStyle) -> SceneBox {
    SceneBox {
        x: s.x,
        y: s.y,
        yaw: s.yaw,
        length: s.l,
        width: s.w,
        colour: class.colour(),
        style,
        label: None,
        velocity: None,
    }
}

/// The trajectory of `track` over `[from, to]` as a line in its class colour.
fn track_path(track: &Track, from: i64, to: i64) -> Option<ScenePath> {
    let points: Vec<(f64, f64)> = track
        .states
        .iter()
        .filter(|s| (from..=to).contains(&s.stamp_ns))
        .map(|s| (s.x, s.y))
        .collect();
    (points.len() >= 2).then(|| ScenePath {
        points,
        colour: track.class.colour(),
        alpha: 0.75,
        width_px: 2.0,
        label: None,
    })
}

/// The training log with the most labelled tracks (the first in name order among equals) and
/// the time at which most of them have a state.
fn busiest(gt: &TrajectoryTable) -> Option<(String, i64)> {
    let mut per_log: BTreeMap<&str, usize> = BTreeMap::new();
    for t in &gt.tracks {
        *per_log.entry(t.log.as_str()).or_default() += 1;
    }
    let (log, _) = per_log
        .iter()
        .max_by(|a, b| a.1.cmp(b.1).then(b.0.cmp(a.0)))?;
    let mut per_time: BTreeMap<i64, usize> = BTreeMap::new();
    for t in gt.tracks.iter().filter(|t| t.log == *log) {
        for s in &t.states {
            *per_time.entry(s.stamp_ns).or_default() += 1;
        }
    }
    let (t0, _) = per_time
        .iter()
        .max_by(|a, b| a.1.cmp(b.1).then(b.0.cmp(a.0)))?;
    Some((log.to_string(), *t0))
}

/// Ground truth and the pseudo-labels of `source` in the busiest training world of `data`, as
/// two pictures with the same view: each object's box at one time and its trajectory from
/// `past_s` seconds before to `future_s` seconds after. Empty when there is no labelled track
/// or no such source.
pub fn pseudo_label_examples(data: &SeedData, source: &str, sample: &SampleConfig) -> Vec<Example> {
    let (Some((log, t0)), Some(pseudo)) = (busiest(&data.train_gt), data.pseudo.get(source)) else {
        return Vec::new();
    };
    let step = sample.step_ns().max(1);
    let from = t0 - sample.past_steps as i64 * step;
    let to = t0 + sample.future_steps as i64 * step;
    let ego = ego_at(data, &log, t0);
    let near = |s: &State| ego.is_none_or(|e| (s.x - e.x).hypot(s.y - e.y) <= NEAR_EGO_M);
    let draw = |table: &TrajectoryTable, style: BoxStyle, title: String| {
        let mut scene = Scene {
            title,
            ego,
            ..Scene::default()
        };
        for t in table.tracks.iter().filter(|t| t.log == log) {
            let Some(s) = state_at(t, t0, step).filter(|s| near(s)) else {
                continue;
            };
            scene.boxes.push(scene_box(s, t.class, style));
            scene.paths.extend(track_path(t, from, to));
        }
        scene
    };
    let seconds = |t: i64| t as f64 * 1e-9;
    let window = format!(
        "{:.1} s to {:.1} s of `{log}`, boxes at {:.1} s",
        seconds(from),
        seconds(to),
        seconds(t0)
    );
    let gt = draw(&data.train_gt, BoxStyle::Dashed, "ground truth".to_string());
    let ps = draw(pseudo, BoxStyle::Filled, source.to_string());
    let mut points: Vec<(f64, f64)> = gt.boxes.iter().map(|b| (b.x, b.y)).collect();
    points.extend(ego.map(|e| (e.x, e.y)));
    let anchor = ego.map_or_else(
        || points.first().copied().unwrap_or_default(),
        |e| (e.x, e.y),
    );
    let view = view_of(&points, anchor);
    vec![
        Example {
            caption: format!(
                "Ground truth (labels, dashed boxes) of a training world: trajectories {window}."
            ),
            scene: gt,
            view,
        },
        Example {
            caption: format!(
                "Pseudo-labels of `{source}` (tracker output, filled boxes) in the same world and window."
            ),
            scene: ps,
            view,
        },
    ]
}

/// The scene of `scenes` with the most forecasting targets (the first among equals).
pub fn pick_scene(scenes: &[ForecastScene]) -> Option<&ForecastScene> {
    scenes
        .iter()
        .rev()
        .max_by_key(|s| s.num_targets())
        .filter(|s| s.num_targets() > 0)
}

/// One picture per forecaster of `forecasters` (a short name, drawn as the picture's title, and
/// the forecaster) on `scene`: every agent's box and observed past, each target's K modes
/// (opacity following the mode's probability, the most likely one labelled with it) and its
/// true future in black on top. The view holds every target's true future and modes (at most
/// [`MAX_EXTENT_M`] wide) and is the same for every forecaster. `gt` gives the boxes' sizes.
pub fn forecast_examples(
    scene: &ForecastScene,
    gt: &TrajectoryTable,
    sample: &SampleConfig,
    forecasters: &[(&str, &dyn Forecaster)],
) -> Result<Vec<Example>, ExperimentError> {
    let step = sample.step_ns().max(1);
    let tracks: HashMap<i64, &Track> = gt
        .tracks
        .iter()
        .filter(|t| t.log == scene.log)
        .map(|t| (t.track_id, t))
        .collect();
    let mut base = Scene::default();
    let mut truths = Vec::new();
    let mut points = Vec::new();
    for a in &scene.agents {
        let o = a.origin;
        let (length, width) = tracks
            .get(&a.track_id)
            .and_then(|t| state_at(t, scene.t0_ns, step))
            .map_or((1.0, 1.0), |s| (s.l, s.w));
        let target = a.future.is_some();
        base.boxes.push(SceneBox {
            x: o.x,
            y: o.y,
            yaw: o.yaw,
            length,
            width,
            colour: a.class.colour(),
            style: if target {
                BoxStyle::Filled
            } else {
                BoxStyle::Outline
            },
            label: None,
            velocity: None,
        });
        let frame = o.map_frame();
        let past: Vec<(f64, f64)> = a
            .past
            .iter()
            .zip(&a.past_mask)
            .filter(|(_, &seen)| seen)
            .map(|(r, _)| {
                let [x, y] = frame.to_map([f64::from(r[0]), f64::from(r[1])]);
                (x, y)
            })
            .collect();
        if past.len() >= 2 {
            base.paths.push(ScenePath {
                points: past,
                colour: a.class.colour(),
                alpha: 0.5,
                width_px: 3.0,
                label: None,
            });
        }
        if let Some(future) = &a.future {
            let mut line = vec![(o.x, o.y)];
            line.extend(future.iter().map(|p| {
                let [x, y] = frame.to_map(*p);
                (x, y)
            }));
            points.extend(line.iter().copied());
            truths.push(ScenePath {
                points: line,
                colour: INK,
                alpha: 0.9,
                width_px: 2.5,
                label: None,
            });
        }
    }
    // Where a view cut to MAX_EXTENT_M is centred: the targets' mean position.
    let origins: Vec<(f64, f64)> = scene
        .agents
        .iter()
        .filter(|a| a.future.is_some())
        .map(|a| (a.origin.x, a.origin.y))
        .collect();
    let n = origins.len().max(1) as f64;
    let anchor = origins
        .iter()
        .fold((0.0, 0.0), |(x, y), o| (x + o.0 / n, y + o.1 / n));
    let mut drawn = Vec::new();
    for (name, f) in forecasters {
        let forecasts = f.forecast(std::slice::from_ref(scene))?;
        let mut picture = base.clone();
        picture.title = name.to_string();
        let per_agent = forecasts.into_iter().next().unwrap_or_default();
        for (a, fc) in scene.agents.iter().zip(&per_agent) {
            if a.future.is_some() {
                let modes = mode_paths(fc);
                points.extend(modes.iter().flat_map(|m| m.points.iter().copied()));
                picture.paths.extend(modes);
            }
        }
        picture.paths.extend(truths.iter().cloned());
        let k = per_agent.first().map_or(0, |f| f.modes.len());
        drawn.push((name, picture, k));
    }
    let view = view_of(&points, anchor);
    let mut out = Vec::new();
    for (name, picture, k) in drawn {
        out.push(Example {
            caption: format!(
                "Forecasts of `{name}` on a validation scene of `{}` at {:.1} s: each target's {} modes \
                 (opacity by probability, the most likely labelled with it) and its true future \
                 (black); pasts as observed, other agents outlined.",
                scene.log,
                scene.t0_ns as f64 * 1e-9,
                k,
            ),
            scene: picture,
            view,
        });
    }
    Ok(out)
}

/// The modes of one forecast as map paths from the agent's position.
fn mode_paths(fc: &AgentForecast) -> Vec<ScenePath> {
    let frame = fc.origin.map_frame();
    let top = fc
        .probabilities
        .iter()
        .copied()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(i, _)| i);
    let best = top
        .and_then(|i| fc.probabilities.get(i))
        .copied()
        .unwrap_or(1.0);
    fc.modes
        .iter()
        .zip(&fc.probabilities)
        .enumerate()
        .map(|(i, (mode, &p))| {
            let mut points = vec![(fc.origin.x, fc.origin.y)];
            points.extend(mode.iter().map(|q| {
                let [x, y] = frame.to_map(*q);
                (x, y)
            }));
            ScenePath {
                points,
                colour: fc.class.colour(),
                alpha: (0.15 + 0.85 * p / best.max(1e-9)) as f32,
                width_px: 2.0,
                label: (Some(i) == top).then(|| format!("{p:.2}")),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use ppt_forecast::{build_scenes, ConstantVelocity};

    fn straight(log: &str, id: i64, class: ObjectClass, y: f64, speed: f64) -> Track {
        Track {
            source: "gt".into(),
            log: log.into(),
            track_id: id,
            class,
            states: (0..40)
                .map(|k| State {
                    stamp_ns: k * 100_000_000,
                    x: speed * k as f64 * 0.1,
                    y,
                    z: 0.0,
                    yaw: 0.0,
                    l: 4.0,
                    w: 2.0,
                    h: 1.5,
                    vx: speed,
                    vy: 0.0,
                    score: 1.0,
                })
                .collect(),
        }
    }

    fn data() -> SeedData {
        let mut d = SeedData::default();
        d.train_gt.tracks = vec![
            straight("a", 1, ObjectClass::Car, 0.0, 10.0),
            straight("b", 1, ObjectClass::Car, 0.0, 10.0),
            straight("b", 2, ObjectClass::Pedestrian, 8.0, 1.0),
        ];
        let mut pseudo = d.train_gt.clone();
        pseudo.tracks.retain(|t| t.track_id == 1);
        d.pseudo.insert("lidar+ab3dmot".into(), pseudo);
        d.ego.insert(
            "b".into(),
            (0..40)
                .map(|k| (k * 100_000_000, [k as f64, -5.0]))
                .collect(),
        );
        d
    }

    #[test]
    fn pseudo_labels_are_shown_beside_the_ground_truth_of_the_busiest_world() {
        let sample = SampleConfig {
            hz: 2.0,
            past_steps: 4,
            future_steps: 6,
            ..Default::default()
        };
        let ex = pseudo_label_examples(&data(), "lidar+ab3dmot", &sample);
        assert_eq!(ex.len(), 2);
        let (gt, ps) = (&ex[0].scene, &ex[1].scene);
        assert_eq!(gt.title, "ground truth");
        assert!(ex[0].caption.contains("`b`"), "{}", ex[0].caption);
        assert_eq!(gt.boxes.len(), 2);
        assert!(gt.boxes.iter().all(|b| b.style == BoxStyle::Dashed));
        assert_eq!(ps.boxes.len(), 1);
        assert_eq!(ps.boxes[0].colour, ObjectClass::Car.colour());
        assert_eq!(ex[0].view, ex[1].view);
        let ego = gt.ego.expect("ego");
        assert!(ego.yaw.abs() < 1e-9, "moving east: {}", ego.yaw);
        assert!(pseudo_label_examples(&data(), "nobody", &sample).is_empty());
        let png = ex[1].png().expect("png");
        assert_eq!(&png[1..4], b"PNG");
    }

    #[test]
    fn forecasts_are_drawn_over_the_true_future_of_the_busiest_scene() {
        let sample = SampleConfig {
            hz: 2.0,
            past_steps: 4,
            future_steps: 6,
            ..Default::default()
        };
        let gt = data().train_gt;
        let scenes = build_scenes(&gt, &sample);
        let scene = pick_scene(&scenes).expect("a scene with targets");
        assert_eq!(scene.log, "b");
        let cv = ConstantVelocity { sample };
        let ex = forecast_examples(scene, &gt, &sample, &[("constant velocity", &cv)])
            .expect("examples");
        assert_eq!(ex.len(), 1);
        let s = &ex[0].scene;
        let targets = scene.num_targets();
        assert_eq!(targets, 2);
        // Per target: its past, its true future (black) and one constant-velocity mode,
        // labelled with its probability.
        assert_eq!(s.paths.iter().filter(|p| p.colour == INK).count(), targets);
        let modes: Vec<_> = s.paths.iter().filter(|p| p.label.is_some()).collect();
        assert_eq!(modes.len(), targets);
        assert!(modes.iter().all(|p| p.label.as_deref() == Some("1.00")));
        // Constant velocity on a straight constant-speed track ends where the truth ends.
        let truth = s.paths.iter().find(|p| p.colour == INK).expect("truth");
        let end = truth.points.last().expect("end");
        assert!(modes.iter().any(|m| {
            let e = m.points.last().expect("end");
            (e.0 - end.0).hypot(e.1 - end.1) < 1e-6
        }));
    }
}
