//! Per-class physical parameters: sizes, speeds, accelerations and turn rates, so that every
//! simulated agent stays within what real cars, trucks, buses, cyclists and pedestrians do.

use nalgebra::Vector3;
use ppt_geometry::ObjectClass;
use rand::Rng;
use rand_distr::{Distribution, Normal};

/// Hard motion limits of a class; the simulator never exceeds them and tests check them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionLimits {
    /// Maximum speed, m/s.
    pub max_speed: f64,
    /// Maximum acceleration, m/s^2.
    pub max_accel: f64,
    /// Maximum deceleration (positive), m/s^2.
    pub max_decel: f64,
    /// Maximum yaw rate, rad/s.
    pub max_yaw_rate: f64,
}

/// Behaviour parameters of a vehicle class (IDM and bicycle model).
#[derive(Debug, Clone, Copy)]
pub(crate) struct VehicleParams {
    /// IDM maximum acceleration a.
    pub accel: f64,
    /// IDM comfortable deceleration b.
    pub decel: f64,
    /// IDM desired time headway T, s.
    pub headway: f64,
    /// IDM minimum gap s0, m.
    pub min_gap: f64,
    /// Desired speed relative to the speed limit.
    pub speed_factor: f64,
    /// Wheelbase relative to the body length.
    pub wheelbase_frac: f64,
    /// Maximum steering angle, rad.
    pub max_steer: f64,
    /// Comfortable lateral acceleration used to slow down for curves, m/s^2.
    pub lat_accel: f64,
}

/// The motion limits of `class`.
pub fn motion_limits(class: ObjectClass) -> MotionLimits {
    match class {
        ObjectClass::Pedestrian => MotionLimits {
            max_speed: 2.5,
            max_accel: 3.0,
            max_decel: 3.0,
            max_yaw_rate: 4.0,
        },
        ObjectClass::Bicycle | ObjectClass::Motorcycle => MotionLimits {
            max_speed: 10.0,
            max_accel: 1.5,
            max_decel: 8.0,
            max_yaw_rate: 1.2,
        },
        ObjectClass::Truck | ObjectClass::Trailer => MotionLimits {
            max_speed: 30.0,
            max_accel: 1.2,
            max_decel: 8.0,
            max_yaw_rate: 0.6,
        },
        ObjectClass::Bus => MotionLimits {
            max_speed: 28.0,
            max_accel: 1.2,
            max_decel: 8.0,
            max_yaw_rate: 0.5,
        },
        ObjectClass::Car | ObjectClass::Unknown => MotionLimits {
            max_speed: 42.0,
            max_accel: 2.5,
            max_decel: 8.0,
            max_yaw_rate: 1.0,
        },
    }
}

pub(crate) fn vehicle_params(class: ObjectClass) -> VehicleParams {
    let base = VehicleParams {
        accel: 1.6,
        decel: 2.5,
        headway: 1.4,
        min_gap: 2.0,
        speed_factor: 1.0,
        wheelbase_frac: 0.6,
        max_steer: 0.6,
        lat_accel: 2.5,
    };
    match class {
        ObjectClass::Truck | ObjectClass::Trailer => VehicleParams {
            accel: 0.9,
            decel: 2.0,
            headway: 1.8,
            speed_factor: 0.85,
            max_steer: 0.55,
            lat_accel: 1.8,
            ..base
        },
        ObjectClass::Bus => VehicleParams {
            accel: 0.9,
            decel: 2.0,
            headway: 1.8,
            speed_factor: 0.85,
            wheelbase_frac: 0.55,
            max_steer: 0.6,
            lat_accel: 1.5,
            ..base
        },
        ObjectClass::Bicycle | ObjectClass::Motorcycle => VehicleParams {
            accel: 1.0,
            decel: 2.0,
            headway: 1.2,
            min_gap: 1.5,
            wheelbase_frac: 0.6,
            max_steer: 0.7,
            lat_accel: 2.0,
            ..base
        },
        _ => base,
    }
}

/// Draws a body size (l, w, h) for `class` from a realistic distribution.
pub(crate) fn sample_size<R: Rng>(class: ObjectClass, rng: &mut R) -> Vector3<f64> {
    let (mean, sd): ([f64; 3], [f64; 3]) = match class {
        ObjectClass::Car | ObjectClass::Unknown => ([4.5, 1.8, 1.6], [0.3, 0.08, 0.1]),
        ObjectClass::Truck | ObjectClass::Trailer => ([7.5, 2.45, 3.0], [1.2, 0.1, 0.3]),
        ObjectClass::Bus => ([12.0, 2.55, 3.2], [0.6, 0.05, 0.1]),
        ObjectClass::Bicycle | ObjectClass::Motorcycle => ([1.8, 0.6, 1.7], [0.1, 0.05, 0.08]),
        ObjectClass::Pedestrian => ([0.6, 0.6, 1.75], [0.08, 0.08, 0.09]),
    };
    let mut out = [0.0; 3];
    for (o, (m, s)) in out.iter_mut().zip(mean.iter().zip(sd)) {
        let v = Normal::new(*m, s).map(|n| n.sample(rng)).unwrap_or(*m);
        *o = v.clamp(m - 2.5 * s, m + 2.5 * s);
    }
    Vector3::new(out[0], out[1], out[2])
}
