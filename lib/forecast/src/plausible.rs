//! What a forecast path may do: per-class bounds on speed and acceleration, physical limits of
//! the kind of road user (not of any dataset), used by the training loss (a penalty on every mode
//! beyond them) and by the metrics (the share of implausible modes).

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

/// `value <= bound`, false for NaN.
fn within(value: f64, bound: f64) -> bool {
    value.is_finite() && value <= bound
}

/// Whether a path of positions (metres, the agent's frame, origin at `t0`, one per `dt` seconds)
/// stays within `lim`: every step's speed, and every change of velocity between future steps.
/// The velocity at `t0` is not used: it is a finite difference of noisy past positions.
pub fn is_plausible(path: &[[f64; 2]], dt: f64, lim: Limits) -> bool {
    let mut prev = [0.0, 0.0];
    let mut prev_v: Option<[f64; 2]> = None;
    for p in path {
        let v = [(p[0] - prev[0]) / dt, (p[1] - prev[1]) / dt];
        if !within(v[0].hypot(v[1]), lim.speed) {
            return false;
        }
        if let Some(u) = prev_v {
            if !within(
                ((v[0] - u[0]) / dt).hypot((v[1] - u[1]) / dt),
                lim.acceleration,
            ) {
                return false;
            }
        }
        prev = *p;
        prev_v = Some(v);
    }
    true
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
}
