//! Padding a set of scenes into dense tensors for the model.

use candle_core::{Device, Tensor};
use ppt_geometry::ObjectClass;
use rand::Rng;

use crate::scene::{Scene, PAST_FEATURES};
use crate::{ForecastError, SampleConfig};

/// Metres per network unit: positions and velocities are divided by this on the way in.
pub const POS_SCALE: f32 = 10.0;
/// Per-step input width: the past features plus the observed flag.
pub const STEP_INPUT: usize = PAST_FEATURES + 1;
/// Width of the relative-pose features of an agent pair: x, y, cos, sin of relative yaw, distance.
pub const PAIR_FEATURES: usize = 5;
/// Number of classes in the one-hot class input.
pub const NUM_CLASSES: usize = ObjectClass::ALL.len();

/// Dense, padded tensors of `B` scenes with up to `A` agents each.
#[derive(Debug, Clone)]
pub struct Batch {
    /// `[B, A, P, STEP_INPUT]` scaled past features and observed flag.
    pub past: Tensor,
    /// `[B*A, 1, P]` additive attention bias: 0 where observed, -1e9 where masked.
    pub past_bias: Tensor,
    /// `[B, A, NUM_CLASSES]` class one-hot.
    pub class: Tensor,
    /// `[B, A, A, PAIR_FEATURES]` pose of agent j in agent i's frame, scaled.
    pub pairs: Tensor,
    /// `[B, A, 1, A]` additive bias: 0 for the neighbours i attends to (itself included).
    pub pair_bias: Tensor,
    /// `[B, A, F, 2]` constant-velocity extrapolation in metres (the prior the model refines).
    pub cv: Tensor,
    /// `[B, A, F, 2]` ground-truth future in metres, zero for non-targets.
    pub future: Tensor,
    /// `[B, A]` 1 for targets, 0 otherwise.
    pub target_mask: Tensor,
    /// Host copy of the ground-truth futures, for picking the winning mode.
    pub future_host: Vec<f32>,
    /// Host copy of the target mask.
    pub target_host: Vec<bool>,
    /// Host copy of the constant-velocity extrapolations, for picking each target's anchor.
    pub cv_host: Vec<f32>,
    /// `[B, A]` class label of every agent (padding: unknown).
    pub class_host: Vec<u8>,
    /// Seconds per step.
    pub dt: f64,
    /// Number of scenes `B`.
    pub num_scenes: usize,
    /// Agents per scene after padding, `A`: the largest scene's agent count.
    pub num_agents: usize,
}

/// Span of the past, seconds, that the constant-velocity extrapolation fits its velocity to.
pub const CV_WINDOW_S: f64 = 0.5;

/// Constant-velocity extrapolation of an agent in its own frame, metres. The velocity is the
/// least-squares slope of the observed positions of the last [`CV_WINDOW_S`] seconds (at 10 Hz
/// six positions, which cuts the noise of a tracker's boxes several-fold against the difference
/// of the last two; at 2 Hz it is that difference); with one observation in that span, the
/// difference of the last two observed; with only `t0` observed, the state's velocity.
pub fn constant_velocity(agent: &crate::SceneAgent, cfg: &SampleConfig) -> Vec<[f64; 2]> {
    let dt = cfg.dt();
    let last = agent.past.len().saturating_sub(1);
    let obs: Vec<(f64, &[f32; PAST_FEATURES])> = agent
        .past
        .iter()
        .enumerate()
        .filter(|(k, _)| agent.past_mask.get(*k).copied().unwrap_or(false))
        .map(|(k, row)| (-((last - k.min(last)) as f64) * dt, row))
        .collect();
    let recent: Vec<&(f64, &[f32; PAST_FEATURES])> = obs
        .iter()
        .filter(|(t, _)| -t <= CV_WINDOW_S + 1e-9)
        .collect();
    let (vx, vy) = if recent.len() >= 2 {
        let n = recent.len() as f64;
        let mt = recent.iter().map(|(t, _)| t).sum::<f64>() / n;
        let mx = recent.iter().map(|(_, r)| f64::from(r[0])).sum::<f64>() / n;
        let my = recent.iter().map(|(_, r)| f64::from(r[1])).sum::<f64>() / n;
        let stt: f64 = recent.iter().map(|(t, _)| (t - mt).powi(2)).sum();
        let stx: f64 = recent
            .iter()
            .map(|(t, r)| (t - mt) * (f64::from(r[0]) - mx))
            .sum();
        let sty: f64 = recent
            .iter()
            .map(|(t, r)| (t - mt) * (f64::from(r[1]) - my))
            .sum();
        (stx / stt, sty / stt)
    } else {
        match obs.as_slice() {
            [.., (ta, a), (tb, b)] => {
                let span = tb - ta;
                (f64::from(b[0] - a[0]) / span, f64::from(b[1] - a[1]) / span)
            }
            [(_, b)] => (f64::from(b[4]), f64::from(b[5])),
            [] => (0.0, 0.0),
        }
    };
    (1..=cfg.future_steps)
        .map(|k| [vx * k as f64 * dt, vy * k as f64 * dt])
        .collect()
}

impl Batch {
    /// Gives each agent, with probability `rate` (clamped to 0..=1; NaN is 0), to the network
    /// as unknown: its class one-hot only, while `class_host`, which the plausibility bounds
    /// read, keeps the class. This trains the class-agnostic forecast that a class missing from
    /// the training data is given ([`crate::anchors::Anchors::own_class`]).
    pub fn drop_classes(&mut self, rate: f64, rng: &mut impl Rng) -> Result<(), ForecastError> {
        if rate.is_nan() || rate <= 0.0 {
            return Ok(());
        }
        let rate = rate.min(1.0);
        let unknown = ObjectClass::Unknown.label();
        let mut class = vec![0f32; self.class_host.len() * NUM_CLASSES];
        for (i, c) in self.class_host.iter().enumerate() {
            let given = if rng.random_bool(rate) { unknown } else { *c };
            if let Some(v) = class.get_mut(i * NUM_CLASSES + given as usize) {
                *v = 1.0;
            }
        }
        self.class = Tensor::from_slice(
            &class,
            (self.num_scenes, self.num_agents, NUM_CLASSES),
            self.class.device(),
        )?;
        Ok(())
    }

    /// Pads scenes into tensors on `device`.
    pub fn new(
        scenes: &[&Scene],
        cfg: &SampleConfig,
        device: &Device,
    ) -> Result<Self, ForecastError> {
        let b = scenes.len();
        let a = scenes
            .iter()
            .map(|s| s.agents.len())
            .max()
            .unwrap_or(0)
            .max(1);
        let p = cfg.past_steps.max(1);
        let f = cfg.future_steps;
        let mut past = vec![0f32; b * a * p * STEP_INPUT];
        let mut past_bias = vec![-1e9f32; b * a * p];
        let mut class = vec![0f32; b * a * NUM_CLASSES];
        let mut pairs = vec![0f32; b * a * a * PAIR_FEATURES];
        let mut pair_bias = vec![-1e9f32; b * a * a];
        let mut cv = vec![0f32; b * a * f * 2];
        let mut future = vec![0f32; b * a * f * 2];
        let mut target = vec![0f32; b * a];
        let mut class_host = vec![0u8; b * a];
        for (si, scene) in scenes.iter().enumerate() {
            for (ai, agent) in scene.agents.iter().enumerate().take(a) {
                let base = si * a + ai;
                for (k, row) in agent.past.iter().enumerate().take(p) {
                    let observed = agent.past_mask.get(k).copied().unwrap_or(false);
                    let o = (base * p + k) * STEP_INPUT;
                    if let Some(dst) = past.get_mut(o..o + STEP_INPUT) {
                        let scaled = [
                            row[0] / POS_SCALE,
                            row[1] / POS_SCALE,
                            row[2],
                            row[3],
                            row[4] / POS_SCALE,
                            row[5] / POS_SCALE,
                            f32::from(u8::from(observed)),
                        ];
                        dst.copy_from_slice(&scaled);
                    }
                    if observed {
                        if let Some(v) = past_bias.get_mut(base * p + k) {
                            *v = 0.0;
                        }
                    }
                }
                if let Some(v) = class.get_mut(base * NUM_CLASSES + agent.class.label() as usize) {
                    *v = 1.0;
                }
                if let Some(v) = class_host.get_mut(base) {
                    *v = agent.class.label();
                }
                for (k, q) in constant_velocity(agent, cfg).iter().enumerate() {
                    let o = (base * f + k) * 2;
                    if let Some(dst) = cv.get_mut(o..o + 2) {
                        dst.copy_from_slice(&[q[0] as f32, q[1] as f32]);
                    }
                }
                if let Some(fut) = &agent.future {
                    if let Some(t) = target.get_mut(base) {
                        *t = 1.0;
                    }
                    for (k, q) in fut.iter().enumerate().take(f) {
                        let o = (base * f + k) * 2;
                        if let Some(dst) = future.get_mut(o..o + 2) {
                            dst.copy_from_slice(&[q[0] as f32, q[1] as f32]);
                        }
                    }
                }
                // Neighbours: itself plus the nearest within the radius.
                let mut near: Vec<(f64, usize, [f64; 3])> = (0..scene.agents.len().min(a))
                    .filter_map(|j| {
                        let r = scene.relative_pose(ai, j)?;
                        let d = r[0].hypot(r[1]);
                        (j == ai || d <= cfg.neighbour_radius_m).then_some((d, j, r))
                    })
                    .collect();
                near.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)));
                for (d, j, r) in near.into_iter().take(cfg.max_neighbours + 1) {
                    let o = (base * a + j) * PAIR_FEATURES;
                    if let Some(dst) = pairs.get_mut(o..o + PAIR_FEATURES) {
                        dst.copy_from_slice(&[
                            (r[0] / f64::from(POS_SCALE)) as f32,
                            (r[1] / f64::from(POS_SCALE)) as f32,
                            r[2].cos() as f32,
                            r[2].sin() as f32,
                            (d / f64::from(POS_SCALE)) as f32,
                        ]);
                    }
                    if let Some(v) = pair_bias.get_mut(base * a + j) {
                        *v = 0.0;
                    }
                }
            }
            // Padding agents attend to themselves only, so no row of the softmax is empty.
            for ai in scene.agents.len()..a {
                let base = si * a + ai;
                if let Some(v) = pair_bias.get_mut(base * a + ai) {
                    *v = 0.0;
                }
                if let Some(v) = past_bias.get_mut(base * p + p - 1) {
                    *v = 0.0;
                }
            }
        }
        let t = |data: &[f32], shape: &[usize]| Tensor::from_slice(data, shape, device);
        Ok(Self {
            past: t(&past, &[b, a, p, STEP_INPUT])?,
            past_bias: t(&past_bias, &[b * a, 1, p])?,
            class: t(&class, &[b, a, NUM_CLASSES])?,
            pairs: t(&pairs, &[b, a, a, PAIR_FEATURES])?,
            pair_bias: t(&pair_bias, &[b, a, 1, a])?,
            cv: t(&cv, &[b, a, f, 2])?,
            future: t(&future, &[b, a, f, 2])?,
            target_mask: t(&target, &[b, a])?,
            future_host: future,
            target_host: target.iter().map(|v| *v > 0.5).collect(),
            cv_host: cv,
            class_host,
            dt: cfg.dt(),
            num_scenes: b,
            num_agents: a,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Pose2;

    fn agent(points: &[(usize, f32, f32)], steps: usize) -> crate::SceneAgent {
        let mut past = vec![[0f32; PAST_FEATURES]; steps];
        let mut mask = vec![false; steps];
        for &(k, x, y) in points {
            past[k] = [x, y, 1.0, 0.0, 7.0, 0.0];
            mask[k] = true;
        }
        crate::SceneAgent {
            track_id: 1,
            class: ppt_geometry::ObjectClass::Car,
            origin: Pose2 {
                x: 0.0,
                y: 0.0,
                yaw: 0.0,
            },
            past,
            past_mask: mask,
            future: None,
        }
    }

    #[test]
    fn constant_velocity_fits_the_last_half_second() {
        let cfg = SampleConfig {
            past_steps: 10,
            future_steps: 2,
            ..Default::default()
        };
        // 10 m/s along x at 10 Hz, the last position 0.3 m off: the last two alone say 13 m/s;
        // the fit over the six positions of the last 0.5 s says 10 + 0.3 * 2.5 / 1.75 m/s.
        let mut pts: Vec<(usize, f32, f32)> = (0..10).map(|k| (k, (k as f32 - 9.0), 0.0)).collect();
        pts[9].1 += 0.3;
        let cv = constant_velocity(&agent(&pts, 10), &cfg);
        let v = 10.0 + 0.3 * 2.5 / 17.5 * 10.0;
        assert!((cv[0][0] - v * 0.1).abs() < 1e-5, "{cv:?} vs {v}");
        assert!((cv[1][0] - v * 0.2).abs() < 1e-5);
        // At 2 Hz the half second holds two positions: their difference.
        let slow = SampleConfig {
            hz: 2.0,
            past_steps: 4,
            future_steps: 1,
            ..Default::default()
        };
        let cv = constant_velocity(&agent(&[(2, -1.0, 0.5), (3, 0.0, 0.0)], 4), &slow);
        assert!((cv[0][0] - 1.0).abs() < 1e-9 && (cv[0][1] + 0.5).abs() < 1e-9);
        // A gap before t0: the last two observations, 0.6 s apart at 10 Hz.
        let cv = constant_velocity(&agent(&[(3, -3.0, 0.0), (9, 0.0, 0.0)], 10), &cfg);
        assert!((cv[0][0] - 0.5).abs() < 1e-6, "{cv:?}");
        // Only t0: the state's velocity.
        let cv = constant_velocity(&agent(&[(9, 0.0, 0.0)], 10), &cfg);
        assert!((cv[0][0] - 0.7).abs() < 1e-6);
    }

    /// Class dropout changes the one-hot the network sees, never `class_host` (which the
    /// plausibility bounds read): none at rate 0 (or NaN), all at 1, about the rate between.
    #[test]
    fn dropped_classes_reach_the_one_hot_only() {
        use crate::scene::{build_scenes, tests::straight_track};
        use rand::SeedableRng;
        let cfg = SampleConfig {
            past_steps: 4,
            future_steps: 3,
            ..Default::default()
        };
        let tracks = (0..40)
            .map(|i| straight_track(i, 8, 0.0, 3.0 * i as f64, 2.0, 0.0))
            .collect();
        let scenes = build_scenes(&ppt_dataset::TrajectoryTable { tracks }, &cfg);
        let refs: Vec<&Scene> = scenes.iter().take(1).collect();
        let fresh = Batch::new(&refs, &cfg, &Device::Cpu).unwrap();
        let agents = fresh.class_host.len();
        assert!(agents >= 40);
        let car = ObjectClass::Car.label() as usize;
        let unknown = ObjectClass::Unknown.label() as usize;
        let share = |rate: f64| -> f64 {
            let mut b = fresh.clone();
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
            b.drop_classes(rate, &mut rng).unwrap();
            assert_eq!(b.class_host, fresh.class_host);
            let one_hot = b.class.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            let rows: Vec<&[f32]> = one_hot.chunks(NUM_CLASSES).collect();
            assert!(rows.iter().all(|r| r.iter().sum::<f32>() == 1.0));
            assert!(rows.iter().all(|r| r[car] == 1.0 || r[unknown] == 1.0));
            rows.iter().filter(|r| r[unknown] == 1.0).count() as f64 / agents as f64
        };
        assert_eq!(share(0.0), 0.0);
        assert_eq!(share(f64::NAN), 0.0);
        assert_eq!(share(1.0), 1.0);
        assert_eq!(share(7.0), 1.0);
        let half = share(0.5);
        assert!((0.25..0.75).contains(&half), "{half}");
    }
}
