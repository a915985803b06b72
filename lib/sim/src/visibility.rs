//! What the ego's sensor could see of the ground truth: the simulated counterpart of KITTI's
//! truncation/occlusion fields, and the one rule that decides which ground-truth objects a
//! tracking evaluation scores and which it treats as don't-care.
//!
//! The sensor sits at the origin of the ego's `base_link` (on the ground below the ego's
//! centre, x forward). For each object it gives the ground-plane range and bearing of the box
//! centre, whether the centre lies in the sensor's field of view, and the occluded fraction of
//! the box's bearing interval, nearest objects first ([`crate::occlusion`], the same coverage
//! map the simulated detectors use). Only other objects occlude: the simulated world has no
//! buildings or terrain, and box heights are ignored (a pedestrian hides a bus behind it over
//! the pedestrian's bearing interval).
//!
//! [`VisibilityRule::IDEAL`] is an ideal roof lidar: 360 degrees, 80 m, visible while less than
//! 80% occluded. 80 m is about how far KITTI labelled objects (and the reach of the lidar
//! profiles `lidar_medium` and `pointrcnn_kitti`); 0.8 is [`KITTI_LABEL_MAX_OCCLUSION`], the
//! occlusion beyond which KITTI's annotators stopped labelling, already used to measure the
//! simulated detectors. Neither was chosen by looking at tracker scores.

use ppt_geometry::Box3;

use crate::detector::ground_truth_in_base;
use crate::occlusion::occluded_fractions;
use crate::world::SimFrame;

/// Occluded fraction above which KITTI annotators did not label an object (they labelled what
/// they could see in the camera image).
pub const KITTI_LABEL_MAX_OCCLUSION: f64 = 0.8;

/// Which objects count as visible to a sensor at the `base_link` origin.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct VisibilityRule {
    /// Largest ground-plane distance from the sensor to a visible box centre, metres.
    pub max_range_m: f64,
    /// Horizontal field of view centred on the ego's heading (+x), degrees; 360 sees all round.
    pub fov_deg: f64,
    /// A visible object's occluded fraction is below this.
    pub max_occluded_fraction: f64,
}

/// How one object appears to the sensor.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Visibility {
    /// Ground-plane distance from the sensor to the box centre, metres.
    pub range_m: f64,
    /// Bearing of the box centre in `base_link` (0 ahead, positive to the left), radians.
    pub bearing_rad: f64,
    /// The box centre is within the field of view.
    pub in_fov: bool,
    /// Share of the box's bearing interval that nearer objects cover (0 = free view,
    /// 1 = hidden).
    pub occluded_fraction: f64,
    /// The rule's verdict: in range, in the field of view and not too occluded.
    pub visible: bool,
}

impl VisibilityRule {
    /// The ideal sensor every simulated ground truth is scored against (see the module docs).
    pub const IDEAL: Self = Self {
        max_range_m: 80.0,
        fov_deg: 360.0,
        max_occluded_fraction: KITTI_LABEL_MAX_OCCLUSION,
    };

    /// Whether a centre at `bearing_rad` lies in the field of view.
    pub fn in_fov(&self, bearing_rad: f64) -> bool {
        self.fov_deg >= 360.0 || bearing_rad.abs().to_degrees() <= self.fov_deg / 2.0
    }

    /// The rule itself: within range, in the field of view, occluded fraction below the limit.
    pub fn is_visible(&self, range_m: f64, in_fov: bool, occluded_fraction: f64) -> bool {
        range_m <= self.max_range_m && in_fov && occluded_fraction < self.max_occluded_fraction
    }

    /// Visibility of each box (in the sensor's frame, the sensor at the origin), in input order.
    /// Every box occludes, whether or not it is in range or in the field of view.
    pub fn assess(&self, boxes: &[Box3]) -> Vec<Visibility> {
        let occlusion = occluded_fractions(boxes);
        boxes
            .iter()
            .zip(occlusion)
            .map(|(b, occ)| {
                let range_m = b.center.x.hypot(b.center.y);
                let bearing_rad = b.center.y.atan2(b.center.x);
                let in_fov = self.in_fov(bearing_rad);
                Visibility {
                    range_m,
                    bearing_rad,
                    in_fov,
                    occluded_fraction: occ,
                    visible: self.is_visible(range_m, in_fov, occ),
                }
            })
            .collect()
    }

    /// Visibility of each object of `frame.ground_truth` (same order) from the ego's sensor.
    pub fn assess_frame(&self, frame: &SimFrame) -> Vec<Visibility> {
        let boxes: Vec<Box3> = ground_truth_in_base(frame)
            .into_iter()
            .map(|g| g.2)
            .collect();
        self.assess(&boxes)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Vector3};

    fn car(x: f64, y: f64) -> Box3 {
        Box3::new(Point3::new(x, y, 0.8), Vector3::new(4.5, 1.8, 1.6), 0.0)
    }

    #[test]
    fn behind_another_beyond_range_and_out_of_view() {
        // A: 10 m ahead spans bearings +-atan(0.9 / 7.75) = +-6.6 deg (nearest corners at
        // x = 7.75); B: 30 m ahead on the same line spans +-atan(0.9 / 27.75) = +-1.9 deg, all
        // inside A's interval: fully occluded. C: 30 m ahead, 3 m left, spans bearings
        // atan(2.1 / 32.25) = 3.7 deg to atan(3.9 / 27.75) = 8.0 deg; A covers up to 6.6 deg,
        // i.e. (6.6 - 3.7) / (8.0 - 3.7) = 0.67 of it (the 0.25 deg bins shift this a little).
        // D: 90 m to the right, free view but beyond 80 m. E: 20 m behind, free view.
        let boxes = [
            car(10.0, 0.0),
            car(30.0, 0.0),
            car(30.0, 3.0),
            car(0.0, -90.0),
            car(-20.0, 0.0),
        ];
        let v = VisibilityRule::IDEAL.assess(&boxes);
        assert!((v[0].range_m - 10.0).abs() < 1e-12);
        assert_eq!(v[0].occluded_fraction, 0.0);
        assert!(v[0].visible);
        assert_eq!(v[1].occluded_fraction, 1.0);
        assert!(!v[1].visible, "{:?}", v[1]);
        assert!(
            (v[2].occluded_fraction - 0.67).abs() < 0.1,
            "{}",
            v[2].occluded_fraction
        );
        assert!(v[2].visible, "{:?}", v[2]);
        assert!((v[3].range_m - 90.0).abs() < 1e-12);
        assert!((v[3].bearing_rad + std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert_eq!(v[3].occluded_fraction, 0.0);
        assert!(v[3].in_fov && !v[3].visible, "{:?}", v[3]);
        assert!(v[4].in_fov && v[4].visible, "{:?}", v[4]);

        // A 90 degree camera sees A but not E behind the ego.
        let camera = VisibilityRule {
            fov_deg: 90.0,
            ..VisibilityRule::IDEAL
        };
        let v = camera.assess(&boxes);
        assert!(v[0].visible);
        assert!(!v[4].in_fov && !v[4].visible);
        // Exactly at the limits: 80 m is in range, an occluded fraction of 0.8 is not visible.
        assert!(VisibilityRule::IDEAL.is_visible(80.0, true, 0.79));
        assert!(!VisibilityRule::IDEAL.is_visible(80.01, true, 0.0));
        assert!(!VisibilityRule::IDEAL.is_visible(10.0, true, 0.8));
    }
}
