//! What a forecast path may do: per-class bounds on speed and acceleration, physical limits of
//! the kind of road user (not of any dataset), used by the training loss (a penalty on every mode
//! beyond them), by the forecasts (each mode brought within them, [`bound_path`]) and by the
//! metrics (the share of implausible modes).

use ppt_geometry::ObjectClass;

/// Speed and acceleration bounds of a class.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Highest speed, m/s.
    pub speed: f64,
    /// Highest magnitude of acceleration (braking, speeding up and turning together), m/s^2.
    pub acceleration: f64,
}

/// The bounds of `class`: above what the fastest of its kind does on a public road (a sprinting
/// pedestrian 10 m/s; a car 70 m/s and about 1.2 g).
pub fn limits(class: ObjectClass) -> Limits {
    let (speed, acceleration) = match class {
        ObjectClass::Pedestrian => (10.0, 8.0),
        ObjectClass::Bicycle => (20.0, 8.0),
        ObjectClass::Motorcycle => (70.0, 12.0),
        ObjectClass::Truck | ObjectClass::Bus | ObjectClass::Trailer => (45.0, 8.0),
        ObjectClass::Car | ObjectClass::Unknown => (70.0, 12.0),
    };
    Limits {
        speed,
        acceleration,
    }
}

/// `|(x, y)| <= bound`, false for NaN, compared squared: `hypot` per step of every mode was a
/// quarter of a live frame's time at 64 agents (the squares overflow only far beyond any bound).
fn within(x: f64, y: f64, bound: f64) -> bool {
    let squared = x * x + y * y;
    squared.is_finite() && squared <= bound * bound
}

/// Whether a path of positions (metres, the agent's frame, origin at `t0`, one per `dt` seconds)
/// stays within `lim`: every step's speed, and every change of velocity between future steps.
/// The velocity at `t0` is not used: it is a finite difference of noisy past positions.
pub fn is_plausible(path: &[[f64; 2]], dt: f64, lim: Limits) -> bool {
    let mut prev = [0.0, 0.0];
    let mut prev_v: Option<[f64; 2]> = None;
    for p in path {
        let v = [(p[0] - prev[0]) / dt, (p[1] - prev[1]) / dt];
        if !within(v[0], v[1], lim.speed) {
            return false;
        }
        if let Some(u) = prev_v {
            if !within((v[0] - u[0]) / dt, (v[1] - u[1]) / dt, lim.acceleration) {
                return false;
            }
        }
        prev = *p;
        prev_v = Some(v);
    }
    true
}

/// Share of a bound a bounded path keeps below it, so that the rounding of the positions it is
/// rebuilt from cannot put a step back above the bound.
const MARGIN: f64 = 1.0 - 1e-9;

/// Brings a path (as [`is_plausible`] takes it) within `lim`, changing only what exceeds it:
/// step by step, the velocity that would reach the original position from the bounded one
/// before it has its change from the previous velocity shortened to the acceleration bound, then
/// its length to the speed bound, so the path returns to the original where the bounds let it
/// (after one wild step, a few steps later). A path within the bounds is left as it is; one with
/// a non-finite value becomes a standstill (nothing is known of it). The speed step keeps the
/// acceleration step's bound: the velocities within the speed bound are a convex set holding the
/// previous velocity, and projecting onto it shortens the change of velocity.
pub fn bound_path(path: &mut [[f64; 2]], dt: f64, lim: Limits) {
    if is_plausible(path, dt, lim) {
        return;
    }
    if !(dt.is_finite() && dt > 0.0) || path.iter().flatten().any(|v| !v.is_finite()) {
        path.iter_mut().for_each(|p| *p = [0.0, 0.0]);
        return;
    }
    let shorten = |v: [f64; 2], bound: f64| {
        let bound = bound * MARGIN;
        let squared = v[0] * v[0] + v[1] * v[1];
        if squared > bound * bound {
            let scale = bound / squared.sqrt();
            [v[0] * scale, v[1] * scale]
        } else {
            v
        }
    };
    let mut prev_new = [0.0, 0.0];
    let mut prev_v: Option<[f64; 2]> = None;
    for p in path.iter_mut() {
        let mut v = [(p[0] - prev_new[0]) / dt, (p[1] - prev_new[1]) / dt];
        if let Some(u) = prev_v {
            let dv = shorten([v[0] - u[0], v[1] - u[1]], lim.acceleration * dt);
            v = [u[0] + dv[0], u[1] + dv[1]];
        }
        v = shorten(v, lim.speed);
        *p = [prev_new[0] + v[0] * dt, prev_new[1] + v[1] * dt];
        prev_new = *p;
        prev_v = Some(v);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn walking_is_plausible_and_jumps_are_not() {
        let lim = limits(ObjectClass::Pedestrian);
        let walk: Vec<[f64; 2]> = (1..=12).map(|k| [0.5 * k as f64, 0.0]).collect();
        assert!(is_plausible(&walk, 0.4, lim));
        // The 10 m jump between 0.4 s steps: 25 m/s.
        let mut jump = walk.clone();
        jump[6][1] = 10.0;
        assert!(!is_plausible(&jump, 0.4, lim));
        // Fast but steady for a car; a stop from 30 m/s within 0.1 s is not.
        let car = limits(ObjectClass::Car);
        let fast: Vec<[f64; 2]> = (1..=30).map(|k| [3.0 * k as f64, 0.0]).collect();
        assert!(is_plausible(&fast, 0.1, car));
        let mut stop = fast.clone();
        for p in stop.iter_mut().skip(10) {
            *p = [33.0, 0.0];
        }
        assert!(!is_plausible(&stop, 0.1, car));
        let nan = vec![[f64::NAN, 0.0]];
        assert!(!is_plausible(&nan, 0.1, car));
    }

    /// Bounded paths are plausible, plausible ones are untouched, and a path over the bounds
    /// keeps what was within them: its steps before the first excess and its direction.
    #[test]
    fn bounded_paths_are_plausible_and_keep_what_was_within_the_bounds() {
        let lim = limits(ObjectClass::Pedestrian);
        let walk: Vec<[f64; 2]> = (1..=12).map(|k| [0.5 * k as f64, 0.0]).collect();
        let mut same = walk.clone();
        bound_path(&mut same, 0.4, lim);
        assert_eq!(same, walk);
        let mut jump = walk.clone();
        jump[6][1] = 10.0;
        bound_path(&mut jump, 0.4, lim);
        assert!(is_plausible(&jump, 0.4, lim));
        assert_eq!(jump[..6], walk[..6]);
        assert!(jump[6][1] > 0.0 && jump[6][1] < 10.0);
        // Back on the walk a few steps after the wild one.
        assert!(jump[9..]
            .iter()
            .zip(&walk[9..])
            .all(|(a, b)| (a[1] - b[1]).abs() < 1e-9));
        // Too fast from the first step (30 m/s for a pedestrian): 10 m/s along the same line.
        let mut fast: Vec<[f64; 2]> = (1..=5).map(|k| [12.0 * k as f64, 0.0]).collect();
        bound_path(&mut fast, 0.4, lim);
        assert!(is_plausible(&fast, 0.4, lim));
        for (k, p) in fast.iter().enumerate() {
            assert!(
                (p[0] - 4.0 * (k + 1) as f64).abs() < 1e-6 && p[1] == 0.0,
                "{p:?}"
            );
        }
        // Random paths of every class and rate end within the bounds.
        let mut seed = 7u64;
        let mut unit = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        for class in [ObjectClass::Pedestrian, ObjectClass::Car, ObjectClass::Bus] {
            let lim = limits(class);
            for dt in [0.1, 0.4, 0.5] {
                for _ in 0..200 {
                    let mut path: Vec<[f64; 2]> = (0..30)
                        .map(|_| [200.0 * (unit() - 0.5), 200.0 * (unit() - 0.5)])
                        .collect();
                    bound_path(&mut path, dt, lim);
                    assert!(is_plausible(&path, dt, lim), "{class:?} {dt}");
                }
            }
        }
        let mut nan = vec![[f64::NAN, 0.0], [1.0, 1.0]];
        bound_path(&mut nan, 0.1, lim);
        assert_eq!(nan, vec![[0.0, 0.0]; 2]);
    }
}
