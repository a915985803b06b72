//! The `tracker` stage: normalised detections in `base_link` plus the `map -> base_link`
//! transforms from `/tf` in, `TrackedObjects` in `map` out (stable UUIDs, velocities,
//! covariances).
//!
//! Detections and `/tf` arrive on different topics, so over DDS a frame's detections can come
//! before its transform. Frames therefore wait (in order, at most `max_pending`) until a
//! transform at or after their stamp is known, and are then placed with the exact or
//! interpolated pose; this gives the same tracks live as offline. A frame that waits too long
//! uses the last known pose (counted `pose_fallback`, with a notice), or is dropped
//! (`no_pose`) if there never was one.

use std::collections::VecDeque;

use nalgebra::{Matrix3, Rotation3, Vector3};
use ppt_geometry::{Pose, StampNs};
use ppt_msgs::autoware_perception_msgs::TrackedObjects;
use ppt_msgs::tf2_msgs::TFMessage;
use ppt_tracking::{TrackOutput, Tracker, TrackerConfig};

use crate::convert::{self, tracked_objects_msg, TrackedState};
use crate::tf::TfBuffer;
use crate::{Counters, DetectionFrame};

/// Frames and buffering of the stage.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TrackerStageConfig {
    /// World frame the tracks are published in.
    pub map_frame: String,
    /// Vehicle frame the detections come in.
    pub base_frame: String,
    /// Frames that may wait for their transform before the last known pose is used.
    pub max_pending: usize,
    /// Transforms kept for lookup.
    pub tf_buffer: usize,
}

impl Default for TrackerStageConfig {
    /// The `tracker` parameters' defaults (declared once, in [`crate::config`]).
    fn default() -> Self {
        crate::config::TrackerParams::default().stage_config()
    }
}

/// The stage.
#[derive(Debug)]
pub struct TrackerStage {
    tracker: Tracker,
    cfg: TrackerStageConfig,
    tf: TfBuffer,
    pending: VecDeque<DetectionFrame>,
    counters: Counters,
    notices: Vec<String>,
}

impl TrackerStage {
    /// A stage around a tracker built from `tracker_cfg`.
    pub fn new(
        tracker_cfg: TrackerConfig,
        calibration: ppt_tracking::DetectorCalibration,
        cfg: TrackerStageConfig,
    ) -> Result<Self, ppt_tracking::ConfigError> {
        Ok(Self {
            tracker: Tracker::new(tracker_cfg, calibration)?,
            tf: TfBuffer::new(cfg.tf_buffer),
            cfg,
            pending: VecDeque::new(),
            counters: Counters::default(),
            notices: Vec::new(),
        })
    }

    /// Frames in/out, pose sources and drops by reason so far.
    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// Warnings since the last call (pose fallbacks, time resets), for the node to log.
    pub fn take_notices(&mut self) -> Vec<String> {
        std::mem::take(&mut self.notices)
    }

    /// Stores the `map -> base_link` transforms of a `/tf` message and releases the frames
    /// that were waiting for them.
    pub fn handle_tf(&mut self, msg: &TFMessage) -> Vec<TrackedObjects> {
        for t in &msg.transforms {
            if t.header.frame_id.trim_start_matches('/') != self.cfg.map_frame
                || t.child_frame_id.trim_start_matches('/') != self.cfg.base_frame
            {
                self.counters.inc("tf_other_frames");
                continue;
            }
            let pose = match convert::pose_of_transform(&t.transform) {
                Ok(p) => p,
                Err(_) => {
                    self.counters.inc("tf_invalid");
                    continue;
                }
            };
            let stamp = convert::stamp_of(&t.header.stamp);
            if let Some(latest) = self.tf.insert(stamp, pose) {
                self.counters.inc("tf_time_jumps");
                self.notices.push(format!(
                    "/tf went back in time ({latest} -> {stamp} ns): transform buffer cleared"
                ));
            }
        }
        self.release(false)
    }

    /// Queues a frame of normalised detections and returns the tracks of every frame that can
    /// now be placed.
    pub fn handle_detections(&mut self, frame: DetectionFrame) -> Vec<TrackedObjects> {
        self.counters.inc("frames_in");
        let f = frame.frame_id.trim_start_matches('/');
        if f != self.cfg.base_frame && f != self.cfg.map_frame {
            self.counters.inc("unknown_frame");
            self.notices.push(format!(
                "dropping detections in frame {:?} (expected {} or {})",
                frame.frame_id, self.cfg.base_frame, self.cfg.map_frame
            ));
            return vec![];
        }
        self.pending.push_back(frame);
        self.release(false)
    }

    /// Places every waiting frame with the best pose available (end of a bag).
    pub fn finish(&mut self) -> Vec<TrackedObjects> {
        self.release(true)
    }

    /// The `map <- base` pose of a frame stamped `stamp` that the stage has released: the one
    /// its tracks were computed with, while the transforms around it are still buffered, and
    /// otherwise the last known pose. What writes tracks back into a sensor frame needs it.
    pub fn map_from_base_at(&self, stamp: StampNs) -> Option<Pose> {
        self.tf.lookup(stamp).map(|(p, _)| p).or(self.tf.last())
    }

    /// The pose of a frame: identity for detections already in the map frame.
    fn lookup(&self, frame: &DetectionFrame) -> Option<(Pose, &'static str)> {
        if frame.frame_id.trim_start_matches('/') == self.cfg.map_frame {
            return Some((Pose::identity(), "in_map"));
        }
        self.tf.lookup(frame.stamp).map(|(p, how)| (p, how.name()))
    }

    fn release(&mut self, flush: bool) -> Vec<TrackedObjects> {
        let mut out = Vec::new();
        while let Some(front) = self.pending.front() {
            let pose = match self.lookup(front) {
                Some((p, how)) => {
                    self.counters.inc(how);
                    Some(p)
                }
                None if !flush && self.pending.len() <= self.cfg.max_pending => break,
                None => match self.tf.last() {
                    Some(p) => {
                        self.counters.inc("pose_fallback");
                        self.notices.push(format!(
                            "no {} -> {} transform at {} ns: using the last known pose",
                            self.cfg.map_frame, self.cfg.base_frame, front.stamp
                        ));
                        Some(p)
                    }
                    None => None,
                },
            };
            let Some(frame) = self.pending.pop_front() else {
                break;
            };
            match pose {
                Some(p) => out.push(self.track(&frame, &p)),
                None => {
                    self.counters.inc("no_pose");
                    self.notices.push(format!(
                        "dropping detections at {} ns: no {} -> {} transform received yet",
                        frame.stamp, self.cfg.map_frame, self.cfg.base_frame
                    ));
                }
            }
        }
        out
    }

    fn track(&mut self, frame: &DetectionFrame, map_from_base: &Pose) -> TrackedObjects {
        let in_map: Vec<_> = frame
            .detections
            .iter()
            .map(|d| ppt_geometry::Detection {
                bbox: d.bbox.transformed(map_from_base),
                class: d.class,
                score: d.score,
            })
            .collect();
        let sensor = nalgebra::Point3::from(map_from_base.translation.vector);
        let step = self
            .tracker
            .step_with_sensor(frame.stamp, Some(sensor), &in_map);
        if let Some(r) = step.time_reset {
            self.counters.inc("time_resets");
            self.notices.push(format!(
                "detection stamps went backwards ({} -> {} ns): tracker reset",
                r.previous, r.current
            ));
        }
        self.counters
            .add("dropped_invalid", step.dropped_invalid as u64);
        self.counters.inc("frames_out");
        let states: Vec<TrackedState> = step.tracks.iter().map(state_of).collect();
        tracked_objects_msg(frame.stamp, &self.cfg.map_frame, &states)
    }
}

/// A tracker output as the message-side state: pose covariance (x, y, z, yaw) placed in the
/// 6x6 (x, y, z, roll, pitch, yaw) matrix; velocity covariance rotated into the object frame,
/// where autoware's twist lives.
pub fn state_of(t: &TrackOutput) -> TrackedState {
    const POSE_INDEX: [usize; 4] = [0, 1, 2, 5];
    let mut pose_covariance = [0.0; 36];
    for (r, &i) in POSE_INDEX.iter().enumerate() {
        for (c, &j) in POSE_INDEX.iter().enumerate() {
            pose_covariance[i * 6 + j] = t.pose_covariance[(r, c)];
        }
    }
    let rot: Matrix3<f64> = *Rotation3::from_axis_angle(&Vector3::z_axis(), t.bbox.yaw).matrix();
    let local: Matrix3<f64> = rot.transpose() * t.velocity_covariance * rot;
    let mut twist_covariance = [0.0; 36];
    for r in 0..3 {
        for c in 0..3 {
            twist_covariance[r * 6 + c] = local[(r, c)];
        }
    }
    TrackedState {
        id: t.id,
        class: t.class,
        bbox: t.bbox,
        velocity: t.velocity,
        score: t.score,
        pose_covariance,
        twist_covariance,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::convert::{id_of_uuid, transform_msg};
    use nalgebra::Point3;
    use ppt_geometry::{Box3, Detection, ObjectClass};

    const T0: StampNs = 1_767_225_600_000_000_000;
    const DT: StampNs = 100_000_000;

    fn stage(max_pending: usize) -> TrackerStage {
        TrackerStage::new(
            TrackerConfig::ab3dmot().unwrap(),
            ppt_tracking::DetectorCalibration::assume_probabilities(),
            TrackerStageConfig {
                max_pending,
                ..Default::default()
            },
        )
        .unwrap()
    }

    fn tf(stamp: StampNs, x: f64) -> TFMessage {
        TFMessage {
            transforms: vec![transform_msg(
                stamp,
                "map",
                "base_link",
                &Pose::translation(x, 0.0, 0.0),
            )],
        }
    }

    /// A car 10 m ahead of the ego in base_link.
    fn frame(stamp: StampNs) -> DetectionFrame {
        DetectionFrame {
            detector: "primary".into(),
            stamp,
            frame_id: "base_link".into(),
            detections: vec![Detection {
                bbox: Box3::new(
                    Point3::new(10.0, 0.0, 0.8),
                    Vector3::new(4.0, 1.8, 1.5),
                    0.0,
                ),
                class: ObjectClass::Car,
                score: 0.9,
            }],
        }
    }

    fn x_of(t: &TrackedObjects) -> f64 {
        t.objects[0].kinematics.pose_with_covariance.pose.position.x
    }

    #[test]
    fn frames_wait_for_their_transform_and_use_it_exactly() {
        let mut s = stage(10);
        assert!(s.handle_detections(frame(T0)).is_empty(), "no pose yet");
        let out = s.handle_tf(&tf(T0, 5.0));
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].header.frame_id, "map");
        assert!((x_of(&out[0]) - 15.0).abs() < 1e-9);
        assert_eq!(s.counters().get("pose_exact"), 1);
        // Transform first, then detections: placed immediately.
        s.handle_tf(&tf(T0 + DT, 6.0));
        let out = s.handle_detections(frame(T0 + DT));
        assert_eq!(out.len(), 1);
        // The same object keeps its UUID.
        let ids: Vec<u64> = out[0]
            .objects
            .iter()
            .map(|o| id_of_uuid(&o.object_id))
            .collect();
        assert_eq!(ids, vec![1]);
    }

    #[test]
    fn poses_between_transforms_are_interpolated() {
        let mut s = stage(10);
        s.handle_tf(&tf(T0, 0.0));
        assert!(s.handle_detections(frame(T0 + DT)).is_empty());
        let out = s.handle_tf(&tf(T0 + 2 * DT, 2.0));
        assert_eq!(out.len(), 1);
        assert!((x_of(&out[0]) - 11.0).abs() < 1e-9);
        assert_eq!(s.counters().get("pose_interpolated"), 1);
    }

    #[test]
    fn missing_transforms_fall_back_or_drop_with_counts() {
        let mut never = stage(2);
        for i in 0..5 {
            assert!(never.handle_detections(frame(T0 + i * DT)).is_empty());
        }
        // Two may wait; the three that overflowed were dropped.
        assert_eq!(never.counters().get("no_pose"), 3);
        assert!(never
            .take_notices()
            .iter()
            .all(|n| n.contains("no map -> base_link")));

        let mut stale = stage(2);
        stale.handle_tf(&tf(T0, 1.0));
        let mut out = Vec::new();
        for i in 1..=4 {
            out.extend(stale.handle_detections(frame(T0 + i * DT)));
        }
        assert_eq!(out.len(), 2);
        assert_eq!(stale.counters().get("pose_fallback"), 2);
        assert!((x_of(&out[0]) - 11.0).abs() < 1e-9, "last known pose");
        assert_eq!(stale.finish().len(), 2);
        assert_eq!(stale.counters().get("pose_fallback"), 4);
        assert!(!stale.take_notices().is_empty());
    }

    #[test]
    fn stamps_going_backwards_reset_the_tracker() {
        let mut s = stage(10);
        for i in 0..3 {
            s.handle_tf(&tf(T0 + i * DT, 0.0));
            s.handle_detections(frame(T0 + i * DT));
        }
        // A replay from the start: /tf jumps back, then the detections do.
        s.handle_tf(&tf(T0, 0.0));
        let out = s.handle_detections(frame(T0));
        assert_eq!(out.len(), 1);
        assert_eq!(s.counters().get("time_resets"), 1);
        assert_eq!(s.counters().get("tf_time_jumps"), 1);
        let notices = s.take_notices();
        assert!(
            notices.iter().any(|n| n.contains("tracker reset")),
            "{notices:?}"
        );
        // Ids keep counting after a reset.
        assert_eq!(id_of_uuid(&out[0].objects[0].object_id), 2);
    }

    #[test]
    fn other_frames_are_ignored_or_dropped() {
        let mut s = stage(10);
        let mut msg = tf(T0, 0.0);
        msg.transforms[0].child_frame_id = "camera".into();
        s.handle_tf(&msg);
        assert_eq!(s.counters().get("tf_other_frames"), 1);
        let mut f = frame(T0);
        f.frame_id = "velodyne".into();
        assert!(s.handle_detections(f).is_empty());
        assert_eq!(s.counters().get("unknown_frame"), 1);
        // Detections already in map need no transform.
        let mut f = frame(T0);
        f.frame_id = "map".into();
        let out = s.handle_detections(f);
        assert!((x_of(&out[0]) - 10.0).abs() < 1e-9);
    }

    #[test]
    fn covariances_are_placed_in_ros_layout() {
        let t = TrackOutput {
            id: 3,
            class: ObjectClass::Car,
            bbox: Box3::new(
                Point3::origin(),
                Vector3::new(4.0, 2.0, 1.5),
                std::f64::consts::FRAC_PI_2,
            ),
            velocity: Vector3::new(0.0, 5.0, 0.0),
            pose_covariance: nalgebra::Matrix4::from_diagonal(&nalgebra::Vector4::new(
                1.0, 2.0, 3.0, 4.0,
            )),
            velocity_covariance: Matrix3::from_diagonal(&Vector3::new(0.5, 0.1, 0.0)),
            score: 0.8,
            age: 1,
            hits: 1,
            time_since_update: 0,
        };
        let s = state_of(&t);
        assert_eq!(s.pose_covariance[0], 1.0);
        assert_eq!(s.pose_covariance[7], 2.0);
        assert_eq!(s.pose_covariance[14], 3.0);
        assert_eq!(s.pose_covariance[35], 4.0, "yaw variance at (5, 5)");
        // Heading +y: map-x variance becomes lateral (object y) variance.
        assert!((s.twist_covariance[0] - 0.1).abs() < 1e-12);
        assert!((s.twist_covariance[7] - 0.5).abs() < 1e-12);
    }
}
