//! Conversions between the domain types of the `lib/` crates and ROS 2 messages. The only place
//! that knows both sides, so that algorithms never see a message and messages never see a filter.

use nalgebra::{Matrix3x4, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};
use ppt_geometry::{Box3, Detection, ObjectClass, Pose, StampNs};
use ppt_msgs::autoware_perception_msgs::{
    ObjectClassification, Shape, TrackedObject, TrackedObjectKinematics, TrackedObjects,
};
use ppt_msgs::builtin_interfaces::Time;
use ppt_msgs::geometry_msgs;
use ppt_msgs::sensor_msgs::CameraInfo;
use ppt_msgs::std_msgs::Header;
use ppt_msgs::unique_identifier_msgs::UUID;
use ppt_msgs::vision_msgs::{
    BoundingBox3D, Detection3D, Detection3DArray, ObjectHypothesis, ObjectHypothesisWithPose,
};

/// Why a message (or one object inside it) could not be turned into a domain value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConvertError {
    /// A number in the named part of the message (`position`, `orientation`, `twist`, ...) is
    /// NaN or infinite.
    #[error("non-finite number in {0}")]
    NonFinite(&'static str),
    /// An orientation quaternion has (near) zero length, so it stands for no rotation.
    #[error("zero-length quaternion")]
    BadQuaternion,
    /// A class id or label that no [`ObjectClass`] stands for.
    #[error("unknown class {0:?}")]
    UnknownClass(String),
    /// The object carries no classification (for a detection: none with a finite score).
    #[error("object has no classification")]
    NoClass,
    /// The box has a non-finite field or a non-positive size.
    #[error("invalid box: {0}")]
    BadBox(#[from] ppt_geometry::GeometryError),
}

/// `sensor_msgs/CameraInfo` of a rectified camera with projection `p` (3x4) and image size: K is
/// P's left 3x3, R the identity, no distortion. What `ppt import kitti` records on `/camera_info`.
pub fn camera_info_msg(
    stamp: StampNs,
    frame_id: &str,
    p: &Matrix3x4<f64>,
    width: u32,
    height: u32,
) -> CameraInfo {
    let row_major = |rows: usize, cols: usize| -> Vec<f64> {
        (0..rows)
            .flat_map(|r| (0..cols).map(move |c| p[(r, c)]))
            .collect()
    };
    let mut msg = CameraInfo {
        header: header(stamp, frame_id),
        height,
        width,
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        ..Default::default()
    };
    msg.k.copy_from_slice(&row_major(3, 3));
    msg.p.copy_from_slice(&row_major(3, 4));
    msg
}

/// The projection matrix P of a `sensor_msgs/CameraInfo` (rectified camera frame to pixels), or
/// `None` when it is unusable: a non-finite entry, or all zeros (an uncalibrated camera).
pub fn projection_of(msg: &CameraInfo) -> Option<Matrix3x4<f64>> {
    let usable = msg.p.iter().all(|v| v.is_finite()) && msg.p.iter().any(|v| *v != 0.0);
    usable.then(|| Matrix3x4::from_row_slice(&msg.p))
}

/// Nanoseconds to `builtin_interfaces/Time` (floor seconds, non-negative nanoseconds).
pub fn time_msg(stamp: StampNs) -> Time {
    Time {
        sec: stamp.div_euclid(1_000_000_000) as i32,
        nanosec: stamp.rem_euclid(1_000_000_000) as u32,
    }
}

/// `builtin_interfaces/Time` to nanoseconds.
pub fn stamp_of(t: &Time) -> StampNs {
    t.sec as i64 * 1_000_000_000 + t.nanosec as i64
}

/// A header for a message stamped `stamp` in `frame_id`.
pub fn header(stamp: StampNs, frame_id: &str) -> Header {
    Header {
        stamp: time_msg(stamp),
        frame_id: frame_id.to_string(),
    }
}

/// A rigid pose as `geometry_msgs/Pose`.
pub fn pose_msg(pose: &Pose) -> geometry_msgs::Pose {
    let t = pose.translation.vector;
    let q = pose.rotation.quaternion();
    geometry_msgs::Pose {
        position: geometry_msgs::Point {
            x: t.x,
            y: t.y,
            z: t.z,
        },
        orientation: geometry_msgs::Quaternion {
            x: q.i,
            y: q.j,
            z: q.k,
            w: q.w,
        },
    }
}

fn unit_quaternion(q: &geometry_msgs::Quaternion) -> Result<UnitQuaternion<f64>, ConvertError> {
    let raw = Quaternion::new(q.w, q.x, q.y, q.z);
    if !raw.coords.iter().all(|v| v.is_finite()) {
        return Err(ConvertError::NonFinite("orientation"));
    }
    if raw.norm() < 1e-9 {
        return Err(ConvertError::BadQuaternion);
    }
    Ok(UnitQuaternion::from_quaternion(raw))
}

fn finite_point(p: &geometry_msgs::Point, what: &'static str) -> Result<Point3<f64>, ConvertError> {
    let v = Point3::new(p.x, p.y, p.z);
    v.iter()
        .all(|c| c.is_finite())
        .then_some(v)
        .ok_or(ConvertError::NonFinite(what))
}

/// `geometry_msgs/Pose` to a rigid pose; the quaternion is normalised, non-finite values rejected.
pub fn pose_of(msg: &geometry_msgs::Pose) -> Result<Pose, ConvertError> {
    let p = finite_point(&msg.position, "position")?;
    Ok(Pose::from_parts(
        Translation3::from(p.coords),
        unit_quaternion(&msg.orientation)?,
    ))
}

/// A `geometry_msgs/Transform` as a pose.
pub fn pose_of_transform(t: &geometry_msgs::Transform) -> Result<Pose, ConvertError> {
    let v = Vector3::new(t.translation.x, t.translation.y, t.translation.z);
    if !v.iter().all(|c| c.is_finite()) {
        return Err(ConvertError::NonFinite("translation"));
    }
    Ok(Pose::from_parts(
        Translation3::from(v),
        unit_quaternion(&t.rotation)?,
    ))
}

/// A `parent <- child` pose as a `geometry_msgs/TransformStamped`.
pub fn transform_msg(
    stamp: StampNs,
    parent: &str,
    child: &str,
    pose: &Pose,
) -> geometry_msgs::TransformStamped {
    let p = pose_msg(pose);
    geometry_msgs::TransformStamped {
        header: header(stamp, parent),
        child_frame_id: child.to_string(),
        transform: geometry_msgs::Transform {
            translation: geometry_msgs::Vector3 {
                x: p.position.x,
                y: p.position.y,
                z: p.position.z,
            },
            rotation: p.orientation,
        },
    }
}

fn box_pose_msg(b: &Box3) -> geometry_msgs::Pose {
    pose_msg(&ppt_geometry::pose_from_xyz_yaw(
        b.center.x, b.center.y, b.center.z, b.yaw,
    ))
}

fn box_of(
    center: &geometry_msgs::Pose,
    size: &geometry_msgs::Vector3,
) -> Result<Box3, ConvertError> {
    let pose = pose_of(center)?;
    let heading = pose.rotation * Vector3::x();
    let b = Box3::new(
        Point3::from(pose.translation.vector),
        Vector3::new(size.x, size.y, size.z),
        ppt_geometry::yaw_of(&heading),
    );
    b.validate()?;
    Ok(b)
}

/// One frame of detections as a `vision_msgs/Detection3DArray`: one hypothesis per detection,
/// `class_id` the lower-case class name, `score` the detector's.
pub fn detection_array_msg(
    stamp: StampNs,
    frame_id: &str,
    detections: &[Detection],
) -> Detection3DArray {
    let header = header(stamp, frame_id);
    Detection3DArray {
        header: header.clone(),
        detections: detections
            .iter()
            .map(|d| {
                let center = box_pose_msg(&d.bbox);
                Detection3D {
                    header: header.clone(),
                    results: vec![ObjectHypothesisWithPose {
                        hypothesis: ObjectHypothesis {
                            class_id: d.class.name().to_string(),
                            score: d.score,
                        },
                        pose: geometry_msgs::PoseWithCovariance {
                            pose: center.clone(),
                            ..Default::default()
                        },
                    }],
                    bbox: BoundingBox3D {
                        center,
                        size: geometry_msgs::Vector3 {
                            x: d.bbox.size.x,
                            y: d.bbox.size.y,
                            z: d.bbox.size.z,
                        },
                    },
                    id: String::new(),
                }
            })
            .collect(),
    }
}

/// The best hypothesis of a `Detection3D` as a domain detection.
pub fn detection_of(msg: &Detection3D) -> Result<Detection, ConvertError> {
    let best = msg
        .results
        .iter()
        .filter(|r| r.hypothesis.score.is_finite())
        .max_by(|a, b| a.hypothesis.score.total_cmp(&b.hypothesis.score))
        .ok_or(ConvertError::NoClass)?;
    let class = ObjectClass::from_name(&best.hypothesis.class_id)
        .map_err(|_| ConvertError::UnknownClass(best.hypothesis.class_id.clone()))?;
    Ok(Detection {
        bbox: box_of(&msg.bbox.center, &msg.bbox.size)?,
        class,
        score: best.hypothesis.score,
    })
}

/// A tracked (or ground-truth) object's state, as the domain sees a `TrackedObject`.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackedState {
    /// Stable identity; see [`uuid_of_id`].
    pub id: u64,
    /// Most probable class.
    pub class: ObjectClass,
    /// Box in the message's frame.
    pub bbox: Box3,
    /// Velocity in the message's frame (m/s).
    pub velocity: Vector3<f64>,
    /// Existence probability (track score for pseudo-labels, 1 for ground truth).
    pub score: f64,
    /// Row-major 6x6 covariance of the pose (x, y, z, roll, pitch, yaw), where known; copied to
    /// and from the message unchanged.
    pub pose_covariance: [f64; 36],
    /// Row-major 6x6 covariance of the twist (linear x, y, z, angular x, y, z), where known;
    /// copied to and from the message unchanged.
    pub twist_covariance: [f64; 36],
}

/// A deterministic UUID for a numeric track id: the id in the last 8 bytes (big-endian) and a
/// fixed `ppt` tag in the first bytes, so ids survive a round trip through messages.
pub fn uuid_of_id(id: u64) -> UUID {
    let mut uuid = [0u8; 16];
    uuid[..4].copy_from_slice(b"ppt\0");
    uuid[8..].copy_from_slice(&id.to_be_bytes());
    UUID { uuid }
}

/// The numeric id inside a UUID; UUIDs not made by [`uuid_of_id`] hash their 16 bytes to 64 bits.
pub fn id_of_uuid(uuid: &UUID) -> u64 {
    let (head, tail) = uuid.uuid.split_at(8);
    let tail: [u8; 8] = tail.try_into().unwrap_or_default();
    if head[..4] == *b"ppt\0" && head[4..] == [0; 4] {
        u64::from_be_bytes(tail)
    } else {
        // FNV-1a: stable across runs and platforms.
        uuid.uuid.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
            (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
        })
    }
}

/// A tracked state as an autoware `TrackedObject`; the twist is in the object's own frame
/// (linear.x along its heading), as autoware publishes it.
pub fn tracked_object_msg(s: &TrackedState) -> TrackedObject {
    let (sin, cos) = s.bbox.yaw.sin_cos();
    let local = Vector3::new(
        cos * s.velocity.x + sin * s.velocity.y,
        -sin * s.velocity.x + cos * s.velocity.y,
        s.velocity.z,
    );
    TrackedObject {
        object_id: uuid_of_id(s.id),
        existence_probability: s.score as f32,
        classification: vec![ObjectClassification {
            label: s.class.label(),
            probability: 1.0,
        }],
        kinematics: TrackedObjectKinematics {
            pose_with_covariance: geometry_msgs::PoseWithCovariance {
                pose: box_pose_msg(&s.bbox),
                covariance: s.pose_covariance,
            },
            twist_with_covariance: geometry_msgs::TwistWithCovariance {
                twist: geometry_msgs::Twist {
                    linear: geometry_msgs::Vector3 {
                        x: local.x,
                        y: local.y,
                        z: local.z,
                    },
                    angular: geometry_msgs::Vector3::default(),
                },
                covariance: s.twist_covariance,
            },
            acceleration_with_covariance: Default::default(),
            orientation_availability: TrackedObjectKinematics::AVAILABLE,
            is_stationary: false,
        },
        shape: Shape {
            r#type: Shape::BOUNDING_BOX,
            footprint: Default::default(),
            dimensions: geometry_msgs::Vector3 {
                x: s.bbox.size.x,
                y: s.bbox.size.y,
                z: s.bbox.size.z,
            },
        },
    }
}

/// A frame of tracked states as `TrackedObjects`.
pub fn tracked_objects_msg(
    stamp: StampNs,
    frame_id: &str,
    states: &[TrackedState],
) -> TrackedObjects {
    TrackedObjects {
        header: header(stamp, frame_id),
        objects: states.iter().map(tracked_object_msg).collect(),
    }
}

/// An autoware `TrackedObject` as a domain state (inverse of [`tracked_object_msg`]).
pub fn tracked_state_of(msg: &TrackedObject) -> Result<TrackedState, ConvertError> {
    let best = msg
        .classification
        .iter()
        .max_by(|a, b| a.probability.total_cmp(&b.probability))
        .ok_or(ConvertError::NoClass)?;
    let class = ObjectClass::from_label(best.label).map_err(|e| ConvertError::UnknownClass(e.0))?;
    let k = &msg.kinematics;
    let bbox = box_of(&k.pose_with_covariance.pose, &msg.shape.dimensions)?;
    let l = &k.twist_with_covariance.twist.linear;
    if ![l.x, l.y, l.z].iter().all(|v| v.is_finite()) {
        return Err(ConvertError::NonFinite("twist"));
    }
    let (sin, cos) = bbox.yaw.sin_cos();
    Ok(TrackedState {
        id: id_of_uuid(&msg.object_id),
        class,
        bbox,
        velocity: Vector3::new(cos * l.x - sin * l.y, sin * l.x + cos * l.y, l.z),
        score: msg.existence_probability as f64,
        pose_covariance: k.pose_with_covariance.covariance,
        twist_covariance: k.twist_with_covariance.covariance,
    })
}

/// A car driving along x at 10 m/s with its box centred at `center`, for stage tests.
#[cfg(test)]
pub fn test_car(id: u64, center: Point3<f64>) -> TrackedState {
    TrackedState {
        id,
        class: ObjectClass::Car,
        bbox: Box3::new(center, Vector3::new(4.0, 1.8, 1.5), 0.0),
        velocity: Vector3::new(10.0, 0.0, 0.0),
        score: 0.9,
        pose_covariance: [0.0; 36],
        twist_covariance: [0.0; 36],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample_box() -> Box3 {
        Box3::new(
            Point3::new(10.0, -2.0, 0.8),
            Vector3::new(4.2, 1.8, 1.6),
            2.5,
        )
    }

    #[test]
    fn time_round_trips_including_negative() {
        for ns in [
            0,
            1,
            999_999_999,
            1_700_000_000_123_456_789,
            -1,
            -1_500_000_000,
        ] {
            assert_eq!(stamp_of(&time_msg(ns)), ns);
        }
        assert_eq!(
            time_msg(-1),
            Time {
                sec: -1,
                nanosec: 999_999_999
            }
        );
    }

    #[test]
    fn detections_round_trip() {
        let d = Detection {
            bbox: sample_box(),
            class: ObjectClass::Pedestrian,
            score: 7.5,
        };
        let msg = detection_array_msg(5, "base_link", std::slice::from_ref(&d));
        assert_eq!(
            msg.detections[0].results[0].hypothesis.class_id,
            "pedestrian"
        );
        let back = detection_of(&msg.detections[0]).unwrap();
        assert_eq!(back.class, d.class);
        assert!((back.bbox.center - d.bbox.center).norm() < 1e-12);
        assert!((back.bbox.yaw - d.bbox.yaw).abs() < 1e-12);
    }

    #[test]
    fn bad_detections_are_rejected() {
        let d = Detection {
            bbox: sample_box(),
            class: ObjectClass::Car,
            score: 1.0,
        };
        let mut msg = detection_array_msg(0, "base_link", &[d])
            .detections
            .remove(0);
        let mut nan = msg.clone();
        nan.bbox.center.position.x = f64::NAN;
        assert_eq!(detection_of(&nan), Err(ConvertError::NonFinite("position")));
        let mut unknown = msg.clone();
        unknown.results[0].hypothesis.class_id = "ufo".into();
        assert!(matches!(
            detection_of(&unknown),
            Err(ConvertError::UnknownClass(_))
        ));
        msg.bbox.size.y = -1.0;
        assert!(matches!(detection_of(&msg), Err(ConvertError::BadBox(_))));
    }

    #[test]
    fn tracked_objects_round_trip() {
        let s = TrackedState {
            id: 42,
            class: ObjectClass::Car,
            bbox: sample_box(),
            velocity: Vector3::new(-8.0, 4.0, 0.0),
            score: 0.75,
            pose_covariance: [0.0; 36],
            twist_covariance: [0.0; 36],
        };
        let msg = tracked_object_msg(&s);
        // Twist is longitudinal/lateral in the object frame.
        let speed = s.velocity.norm();
        let l = &msg.kinematics.twist_with_covariance.twist.linear;
        assert!(((l.x * l.x + l.y * l.y).sqrt() - speed).abs() < 1e-9);
        let back = tracked_state_of(&msg).unwrap();
        assert_eq!(back.id, 42);
        assert!((back.velocity - s.velocity).norm() < 1e-9);
        assert!((back.score - 0.75).abs() < 1e-7);
    }

    #[test]
    fn foreign_uuids_map_to_stable_ids() {
        let a = UUID { uuid: [7; 16] };
        assert_eq!(id_of_uuid(&a), id_of_uuid(&a.clone()));
        assert_ne!(id_of_uuid(&a), id_of_uuid(&UUID { uuid: [8; 16] }));
        assert_eq!(id_of_uuid(&uuid_of_id(u64::MAX)), u64::MAX);
    }
}
