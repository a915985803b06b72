//! A buffer of one transform chain (`map <- base_link`) over time, looked up at any stamp as
//! tf2 does: the exact transform, an interpolation between the two around the stamp (linear in
//! translation, slerp in rotation), or the oldest one for a stamp before the buffer.

use std::collections::BTreeMap;

use ppt_geometry::{Pose, StampNs};

/// How a looked-up pose was obtained (its name is the tracker stage's counter).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PoseSource {
    /// A transform at exactly the stamp.
    Exact,
    /// Interpolated between the transforms before and after the stamp.
    Interpolated,
    /// The stamp is older than every buffered transform; the oldest one is used.
    BeforeBuffer,
}

impl PoseSource {
    /// Counter name of this source.
    pub fn name(self) -> &'static str {
        match self {
            Self::Exact => "pose_exact",
            Self::Interpolated => "pose_interpolated",
            Self::BeforeBuffer => "pose_before_buffer",
        }
    }
}

/// The transforms of one parent -> child chain, newest `capacity` kept.
#[derive(Debug, Clone)]
pub struct TfBuffer {
    poses: BTreeMap<StampNs, Pose>,
    capacity: usize,
    last: Option<Pose>,
}

impl TfBuffer {
    /// An empty buffer keeping at most `capacity` transforms (at least 2, to interpolate).
    pub fn new(capacity: usize) -> Self {
        Self {
            poses: BTreeMap::new(),
            capacity: capacity.max(2),
            last: None,
        }
    }

    /// Adds a transform. A stamp older than the newest one means time went back (a bag
    /// restarted): the buffer is cleared first and the newest stamp it held is returned.
    pub fn insert(&mut self, stamp: StampNs, pose: Pose) -> Option<StampNs> {
        let jumped = self
            .poses
            .last_key_value()
            .map(|(&latest, _)| latest)
            .filter(|&latest| stamp < latest);
        if jumped.is_some() {
            self.poses.clear();
        }
        self.poses.insert(stamp, pose);
        self.last = Some(pose);
        while self.poses.len() > self.capacity {
            self.poses.pop_first();
        }
        jumped
    }

    /// The pose at `stamp`, or `None` while no transform at or after it has arrived.
    pub fn lookup(&self, stamp: StampNs) -> Option<(Pose, PoseSource)> {
        if let Some(p) = self.poses.get(&stamp) {
            return Some((*p, PoseSource::Exact));
        }
        let before = self.poses.range(..stamp).next_back();
        let after = self.poses.range(stamp..).next();
        match (before, after) {
            (Some((&t0, p0)), Some((&t1, p1))) => {
                let a = (stamp - t0) as f64 / (t1 - t0) as f64;
                let translation = p0.translation.vector.lerp(&p1.translation.vector, a);
                let rotation = p0.rotation.slerp(&p1.rotation, a);
                Some((
                    Pose::from_parts(translation.into(), rotation),
                    PoseSource::Interpolated,
                ))
            }
            (None, Some((_, p1))) => Some((*p1, PoseSource::BeforeBuffer)),
            _ => None,
        }
    }

    /// The most recently inserted transform, kept across a clear.
    pub fn last(&self) -> Option<Pose> {
        self.last
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    fn pose(x: f64, yaw: f64) -> Pose {
        Pose::from_parts(
            Translation3::new(x, 0.0, 0.0),
            UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
        )
    }

    #[test]
    fn exact_interpolated_before_and_not_yet() {
        let mut tf = TfBuffer::new(10);
        assert!(tf.lookup(0).is_none());
        tf.insert(100, pose(0.0, 0.0));
        tf.insert(200, pose(10.0, 1.0));
        assert_eq!(tf.lookup(100).map(|l| l.1), Some(PoseSource::Exact));
        let (p, how) = tf.lookup(125).unwrap();
        assert_eq!(how, PoseSource::Interpolated);
        assert!((p.translation.x - 2.5).abs() < 1e-12);
        assert!((p.rotation.angle() - 0.25).abs() < 1e-12);
        assert_eq!(tf.lookup(50).map(|l| l.1), Some(PoseSource::BeforeBuffer));
        assert!(tf.lookup(201).is_none(), "no transform after the stamp yet");
    }

    #[test]
    fn keeps_capacity_and_clears_when_time_goes_back() {
        let mut tf = TfBuffer::new(0);
        for s in 1..=5 {
            assert_eq!(tf.insert(s * 100, pose(s as f64, 0.0)), None);
        }
        assert_eq!(tf.lookup(300).map(|l| l.1), Some(PoseSource::BeforeBuffer));
        assert_eq!(tf.insert(50, pose(-1.0, 0.0)), Some(500));
        assert!(tf.lookup(500).is_none());
        assert_eq!(tf.last().map(|p| p.translation.x), Some(-1.0));
    }
}
