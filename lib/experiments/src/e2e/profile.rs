//! Argoverse 2 motion profiles (static / linear / non-linear) and the per-category mean speeds
//! that scale every forecasting threshold, as `av2.evaluation.forecasting` defines them.

use ppt_geometry::ObjectClass;
use serde::{Deserialize, Serialize};

/// Mean speed of each AV2 sensor-competition category, m/s (`CATEGORY_TO_VELOCITY_M_PER_S`).
const CATEGORY_VELOCITY_M_PER_S: [(&str, f64); 26] = [
    ("ARTICULATED_BUS", 4.58),
    ("BICYCLE", 0.97),
    ("BICYCLIST", 3.61),
    ("BOLLARD", 0.02),
    ("BOX_TRUCK", 2.59),
    ("BUS", 3.10),
    ("CONSTRUCTION_BARREL", 0.03),
    ("CONSTRUCTION_CONE", 0.02),
    ("DOG", 0.72),
    ("LARGE_VEHICLE", 1.56),
    ("MESSAGE_BOARD_TRAILER", 0.41),
    ("MOBILE_PEDESTRIAN_CROSSING_SIGN", 0.03),
    ("MOTORCYCLE", 1.58),
    ("MOTORCYCLIST", 4.08),
    ("PEDESTRIAN", 0.80),
    ("REGULAR_VEHICLE", 2.36),
    ("SCHOOL_BUS", 4.44),
    ("SIGN", 0.05),
    ("STOP_SIGN", 0.09),
    ("STROLLER", 0.91),
    ("TRUCK", 2.76),
    ("TRUCK_CAB", 2.36),
    ("VEHICULAR_TRAILER", 1.72),
    ("WHEELCHAIR", 1.50),
    ("WHEELED_DEVICE", 0.37),
    ("WHEELED_RIDER", 2.03),
];

/// The AV2 category names, in the order av2 lists them.
pub fn av2_categories() -> impl Iterator<Item = &'static str> {
    CATEGORY_VELOCITY_M_PER_S.iter().map(|(n, _)| *n)
}

/// Mean speed of an AV2 category; 0 for names av2 does not know (as its `dict.get(name, 0)`).
pub fn category_velocity(category: &str) -> f64 {
    CATEGORY_VELOCITY_M_PER_S
        .iter()
        .find(|(n, _)| *n == category)
        .map_or(0.0, |(_, v)| *v)
}

/// The AV2 category our class is scored as, so that thresholds use av2's speeds. KITTI's
/// `Cyclist` (our `Bicycle`) is a rider on a bicycle, hence `BICYCLIST`; `Unknown` maps to a
/// name outside the table (speed 0).
pub fn av2_category(class: ObjectClass) -> &'static str {
    match class {
        ObjectClass::Car => "REGULAR_VEHICLE",
        ObjectClass::Truck => "TRUCK",
        ObjectClass::Bus => "BUS",
        ObjectClass::Trailer => "VEHICULAR_TRAILER",
        ObjectClass::Motorcycle => "MOTORCYCLIST",
        ObjectClass::Bicycle => "BICYCLIST",
        ObjectClass::Pedestrian => "PEDESTRIAN",
        ObjectClass::Unknown => "UNKNOWN",
    }
}

/// How an agent moves over the horizon: the cohorts mAP_f is reported for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Profile {
    /// Ends within the threshold of where it started.
    Static,
    /// Not static, but ends within the threshold of its constant-velocity extrapolation.
    Linear,
    /// Neither.
    NonLinear,
}

impl Profile {
    /// The three cohorts in av2's order.
    pub const ALL: [Profile; 3] = [Profile::Static, Profile::Linear, Profile::NonLinear];

    /// av2's name (`static`, `linear`, `non-linear`).
    pub fn name(self) -> &'static str {
        match self {
            Profile::Static => "static",
            Profile::Linear => "linear",
            Profile::NonLinear => "non-linear",
        }
    }
}

/// `numpy.linspace(0, 1, horizon + 1)[i]`: the share of the category speed added to a threshold
/// after `i` steps (numpy computes `i * (1 / horizon)` and sets the last value to exactly 1).
pub fn forecast_scalar(i: usize, horizon: usize) -> f64 {
    if horizon == 0 || i >= horizon {
        1.0
    } else {
        i as f64 * (1.0 / horizon as f64)
    }
}

/// Euclidean distance of two planar points, computed as `numpy.linalg.norm` does.
pub fn distance(a: [f64; 2], b: [f64; 2]) -> f64 {
    let (dx, dy) = (a[0] - b[0], a[1] - b[1]);
    (dx * dx + dy * dy).sqrt()
}

/// The profile of a trajectory that starts at `current`, moves with `velocity` (m/s, from its
/// first step) and ends at `last` after `time_s`; `threshold_m` is av2's
/// `1 + FORECAST_SCALAR[n] * category speed`.
pub fn classify(
    current: [f64; 2],
    velocity: [f64; 2],
    last: [f64; 2],
    time_s: f64,
    threshold_m: f64,
) -> Profile {
    let linear = [
        current[0] + time_s * velocity[0],
        current[1] + time_s * velocity[1],
    ];
    if distance(last, current) < threshold_m {
        Profile::Static
    } else if distance(last, linear) < threshold_m {
        Profile::Linear
    } else {
        Profile::NonLinear
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scalar_matches_numpy_linspace() {
        assert_eq!(forecast_scalar(0, 6), 0.0);
        assert_eq!(forecast_scalar(3, 6), 3.0 * (1.0 / 6.0));
        assert_eq!(forecast_scalar(6, 6), 1.0);
    }

    #[test]
    fn profiles_by_hand() {
        // 1 m threshold: moved 0.5 m -> static.
        assert_eq!(
            classify([0.0, 0.0], [0.0, 0.0], [0.5, 0.0], 3.0, 1.0),
            Profile::Static
        );
        // 1 m/s along x for 3 s, ends at (3, 0.5): linear.
        assert_eq!(
            classify([0.0, 0.0], [1.0, 0.0], [3.0, 0.5], 3.0, 1.0),
            Profile::Linear
        );
        // Turned: ends at (1, 2).
        assert_eq!(
            classify([0.0, 0.0], [1.0, 0.0], [1.0, 2.0], 3.0, 1.0),
            Profile::NonLinear
        );
    }

    #[test]
    fn category_table() {
        assert_eq!(category_velocity("REGULAR_VEHICLE"), 2.36);
        assert_eq!(
            category_velocity(av2_category(ObjectClass::Pedestrian)),
            0.80
        );
        assert_eq!(category_velocity(av2_category(ObjectClass::Unknown)), 0.0);
        assert_eq!(av2_categories().count(), 26);
    }
}
