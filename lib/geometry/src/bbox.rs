use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::{pose::Pose, wrap_angle, yaw_of};

/// Why a box was rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GeometryError {
    /// A coordinate, size or yaw is NaN or infinite.
    #[error("box has a non-finite field")]
    NonFinite,
    /// A size component is zero or negative.
    #[error("box has a zero or negative size")]
    NonPositiveSize,
}

/// An oriented 3D box: the shape every detector, tracker and label in the pipeline shares.
///
/// `center` is the geometric centre (not the bottom centre KITTI uses), `size` is
/// (length along heading, width, height), `yaw` is the heading about +z.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Box3 {
    /// Geometric centre of the box, in metres, in the frame the box is expressed in.
    pub center: Point3<f64>,
    /// (length along heading, width, height), in metres.
    pub size: Vector3<f64>,
    /// Heading about +z, in radians, counter-clockwise from +x.
    pub yaw: f64,
}

impl Box3 {
    /// Builds a box from its centre, (l, w, h) and yaw.
    pub fn new(center: Point3<f64>, size: Vector3<f64>, yaw: f64) -> Self {
        Self { center, size, yaw }
    }

    /// Checks that the box can be used by a filter or a metric: finite and with positive sizes.
    pub fn validate(&self) -> Result<(), GeometryError> {
        let finite = self.center.iter().all(|v| v.is_finite())
            && self.size.iter().all(|v| v.is_finite())
            && self.yaw.is_finite();
        if !finite {
            return Err(GeometryError::NonFinite);
        }
        if self.size.iter().any(|&v| v <= 0.0) {
            return Err(GeometryError::NonPositiveSize);
        }
        Ok(())
    }

    /// The same box expressed in another frame, given the pose of the box's frame in that frame.
    pub fn transformed(&self, pose: &Pose) -> Self {
        let center = pose * self.center;
        let heading = pose.rotation * Vector3::new(self.yaw.cos(), self.yaw.sin(), 0.0);
        Self {
            center,
            size: self.size,
            yaw: wrap_angle(yaw_of(&heading)),
        }
    }

    /// The four corners of the bird's-eye-view footprint, counter-clockwise, in (x, y).
    pub fn bev_corners(&self) -> [[f64; 2]; 4] {
        let (s, c) = self.yaw.sin_cos();
        let (hl, hw) = (self.size.x / 2.0, self.size.y / 2.0);
        let local = [[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw]];
        local.map(|[x, y]| [self.center.x + c * x - s * y, self.center.y + s * x + c * y])
    }

    /// Bottom and top z of the box.
    pub fn z_range(&self) -> (f64, f64) {
        let h = self.size.z / 2.0;
        (self.center.z - h, self.center.z + h)
    }

    /// Volume in cubic metres.
    pub fn volume(&self) -> f64 {
        self.size.x * self.size.y * self.size.z
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose_from_xyz_yaw;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn rejects_bad_boxes() {
        let good = Box3::new(Point3::new(1.0, 2.0, 0.5), Vector3::new(4.0, 2.0, 1.5), 0.3);
        assert!(good.validate().is_ok());
        let mut nan = good;
        nan.center.x = f64::NAN;
        assert_eq!(nan.validate(), Err(GeometryError::NonFinite));
        let mut flat = good;
        flat.size.z = 0.0;
        assert_eq!(flat.validate(), Err(GeometryError::NonPositiveSize));
    }

    #[test]
    fn transform_rotates_centre_and_heading() {
        let b = Box3::new(Point3::new(1.0, 0.0, 0.0), Vector3::new(4.0, 2.0, 1.5), 0.0);
        let pose = pose_from_xyz_yaw(10.0, 0.0, 0.0, FRAC_PI_2);
        let t = b.transformed(&pose);
        assert!((t.center - Point3::new(10.0, 1.0, 0.0)).norm() < 1e-12);
        assert!((t.yaw - FRAC_PI_2).abs() < 1e-12);
    }

    #[test]
    fn corners_of_rotated_box() {
        let b = Box3::new(
            Point3::new(0.0, 0.0, 0.0),
            Vector3::new(2.0, 1.0, 1.0),
            FRAC_PI_2,
        );
        let c = b.bev_corners();
        assert!((c[0][0] - -0.5).abs() < 1e-12 && (c[0][1] - 1.0).abs() < 1e-12);
    }
}
