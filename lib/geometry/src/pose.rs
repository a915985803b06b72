use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

/// A rigid transform: the pose of a child frame in a parent frame (`p_parent = pose * p_child`).
pub type Pose = Isometry3<f64>;

/// A pose from a position and a heading about +z, the usual planar case.
pub fn pose_from_xyz_yaw(x: f64, y: f64, z: f64, yaw: f64) -> Pose {
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
    )
}

/// Heading of a direction vector projected on the x-y plane.
pub fn yaw_of(v: &Vector3<f64>) -> f64 {
    v.y.atan2(v.x)
}
