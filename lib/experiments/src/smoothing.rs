//! Track smoothing for the "post-processing is unnecessary" ablation: a constant-velocity Kalman
//! filter on the planar centre of each pseudo-label track, run forward only (causal, what an
//! online node could do) or followed by a Rauch-Tung-Striebel pass (offline, uses the future).
//! Positions and velocities are replaced by the estimates; z, yaw, size and score are kept.

use nalgebra::{Matrix2, Vector2};
use ppt_dataset::{State, Track, TrajectoryTable};
use serde::{Deserialize, Serialize};

/// Which estimate replaces the track.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SmoothingMode {
    /// Filtered estimate: each state uses only the past.
    Causal,
    /// RTS-smoothed estimate: each state uses the whole track.
    Offline,
}

/// Noise model of the smoother.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SmootherConfig {
    /// Forward filter only or forward-backward.
    pub mode: SmoothingMode,
    /// Standard deviation of the white-noise acceleration, m/s^2.
    pub accel_std: f64,
    /// Standard deviation of the measured centre, metres.
    pub position_std: f64,
    /// Prior standard deviation of the initial velocity, m/s.
    pub initial_speed_std: f64,
}

impl SmootherConfig {
    /// Defaults for road users seen by a LiDAR detector, with the given mode.
    pub fn new(mode: SmoothingMode) -> Self {
        Self {
            mode,
            accel_std: 2.0,
            position_std: 0.3,
            initial_speed_std: 10.0,
        }
    }
}

/// One axis' filter state: position and velocity, and their covariance.
#[derive(Clone, Copy)]
struct Estimate {
    x: Vector2<f64>,
    p: Matrix2<f64>,
}

fn transition(dt: f64) -> Matrix2<f64> {
    Matrix2::new(1.0, dt, 0.0, 1.0)
}

fn process_noise(dt: f64, q: f64) -> Matrix2<f64> {
    let (d2, d3) = (dt * dt, dt * dt * dt);
    Matrix2::new(d3 / 3.0, d2 / 2.0, d2 / 2.0, dt) * q
}

/// Smooths one axis: `z` are measurements at times `t` (seconds); returns (position, velocity).
fn smooth_axis(t: &[f64], z: &[f64], cfg: &SmootherConfig) -> Vec<(f64, f64)> {
    let q = cfg.accel_std * cfg.accel_std;
    let r = cfg.position_std * cfg.position_std;
    let mut filtered: Vec<Estimate> = Vec::with_capacity(z.len());
    let mut predicted: Vec<Estimate> = Vec::with_capacity(z.len());
    let mut prev_t = t.first().copied().unwrap_or(0.0);
    for (&ti, &zi) in t.iter().zip(z) {
        let prior = match filtered.last() {
            None => Estimate {
                x: Vector2::new(zi, 0.0),
                p: Matrix2::new(r, 0.0, 0.0, cfg.initial_speed_std.powi(2)),
            },
            Some(e) => {
                let f = transition(ti - prev_t);
                Estimate {
                    x: f * e.x,
                    p: f * e.p * f.transpose() + process_noise(ti - prev_t, q),
                }
            }
        };
        // Update with H = [1, 0].
        let s = prior.p.m11 + r;
        let k = Vector2::new(prior.p.m11 / s, prior.p.m21 / s);
        let innovation = zi - prior.x.x;
        let x = prior.x + k * innovation;
        let kh = Matrix2::new(k.x, 0.0, k.y, 0.0);
        let p = (Matrix2::identity() - kh) * prior.p;
        predicted.push(prior);
        filtered.push(Estimate { x, p });
        prev_t = ti;
    }
    if cfg.mode == SmoothingMode::Offline {
        for i in (0..filtered.len().saturating_sub(1)).rev() {
            let (Some(&cur), Some(&next_s), Some(&next_p), Some(&t0), Some(&t1)) = (
                filtered.get(i),
                filtered.get(i + 1),
                predicted.get(i + 1),
                t.get(i),
                t.get(i + 1),
            ) else {
                continue;
            };
            let Some(inv) = next_p.p.try_inverse() else {
                continue;
            };
            let c = cur.p * transition(t1 - t0).transpose() * inv;
            let x = cur.x + c * (next_s.x - next_p.x);
            let p = cur.p + c * (next_s.p - next_p.p) * c.transpose();
            if let Some(e) = filtered.get_mut(i) {
                *e = Estimate { x, p };
            }
        }
    }
    filtered.iter().map(|e| (e.x.x, e.x.y)).collect()
}

/// The track with smoothed centres and velocities.
pub fn smooth_track(track: &Track, cfg: &SmootherConfig) -> Track {
    let t0 = track.states.first().map_or(0, |s| s.stamp_ns);
    let t: Vec<f64> = track
        .states
        .iter()
        .map(|s| (s.stamp_ns - t0) as f64 * 1e-9)
        .collect();
    let xs: Vec<f64> = track.states.iter().map(|s| s.x).collect();
    let ys: Vec<f64> = track.states.iter().map(|s| s.y).collect();
    let sx = smooth_axis(&t, &xs, cfg);
    let sy = smooth_axis(&t, &ys, cfg);
    let states = track
        .states
        .iter()
        .zip(sx.iter().zip(&sy))
        .map(|(s, (&(x, vx), &(y, vy)))| State { x, y, vx, vy, ..*s })
        .collect();
    Track {
        states,
        ..track.clone()
    }
}

/// Every track of a table smoothed.
pub fn smooth_table(table: &TrajectoryTable, cfg: &SmootherConfig) -> TrajectoryTable {
    TrajectoryTable {
        tracks: table.tracks.iter().map(|t| smooth_track(t, cfg)).collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ppt_geometry::ObjectClass;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn line(noise: f64, seed: u64) -> (Track, Vec<[f64; 2]>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let truth: Vec<[f64; 2]> = (0..60).map(|k| [5.0 * k as f64 * 0.1, 2.0]).collect();
        let states = truth
            .iter()
            .enumerate()
            .map(|(k, p)| State {
                stamp_ns: k as i64 * 100_000_000,
                x: p[0] + rng.random_range(-noise..=noise),
                y: p[1] + rng.random_range(-noise..=noise),
                z: 0.0,
                yaw: 0.0,
                l: 4.0,
                w: 2.0,
                h: 1.5,
                vx: 0.0,
                vy: 0.0,
                score: 0.8,
            })
            .collect();
        let track = Track {
            source: "s".into(),
            log: "l".into(),
            track_id: 3,
            class: ObjectClass::Car,
            states,
        };
        (track, truth)
    }

    fn rmse(track: &Track, truth: &[[f64; 2]]) -> f64 {
        let s: f64 = track
            .states
            .iter()
            .zip(truth)
            .map(|(s, p)| (s.x - p[0]).powi(2) + (s.y - p[1]).powi(2))
            .sum();
        (s / truth.len() as f64).sqrt()
    }

    #[test]
    fn exact_constant_velocity_is_kept_and_velocity_recovered() {
        let (track, truth) = line(0.0, 0);
        let out = smooth_track(&track, &SmootherConfig::new(SmoothingMode::Offline));
        assert!(rmse(&out, &truth) < 1e-3, "{}", rmse(&out, &truth));
        let last = out.states.last().unwrap();
        assert!((last.vx - 5.0).abs() < 1e-3 && last.vy.abs() < 1e-3);
        assert_eq!(out.states[10].score, 0.8);
    }

    #[test]
    fn offline_beats_causal_beats_raw_on_noise() {
        let (mut raw, mut causal, mut offline) = (0.0, 0.0, 0.0);
        for seed in 0..5 {
            let (track, truth) = line(0.5, seed);
            raw += rmse(&track, &truth);
            causal += rmse(
                &smooth_track(&track, &SmootherConfig::new(SmoothingMode::Causal)),
                &truth,
            );
            offline += rmse(
                &smooth_track(&track, &SmootherConfig::new(SmoothingMode::Offline)),
                &truth,
            );
        }
        assert!(causal < 0.9 * raw, "causal {causal} raw {raw}");
        assert!(offline < 0.8 * causal, "offline {offline} causal {causal}");
    }
}
