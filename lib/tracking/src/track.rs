//! One track: its motion state (Kalman or CenterPoint velocity model), hit/miss counters and
//! causal score. The tracker owns a list of these.

use nalgebra::{Matrix3, Matrix4, Point3, Vector3};
use ppt_geometry::{Box3, ObjectClass};

use crate::config::{KalmanConfig, MotionModel, VelocityConfig};
use crate::kalman::{flip_toward, KalmanFilter};

/// A track as the tracker reports it for one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackOutput {
    /// Stable id, unique within one tracker (never reused, not even after a reset).
    pub id: u64,
    /// Class of the detections the track was built from.
    pub class: ObjectClass,
    /// Box in the map frame.
    pub bbox: Box3,
    /// Velocity in the map frame (m/s).
    pub velocity: Vector3<f64>,
    /// Covariance of (x, y, z, yaw).
    pub pose_covariance: Matrix4<f64>,
    /// Covariance of (vx, vy, vz).
    pub velocity_covariance: Matrix3<f64>,
    /// Causal score, a probability in [0, 1]: the last matched detection's calibrated
    /// probability with the class's hit bonus and speed prior ([`crate::score::reported_score`]).
    pub score: f64,
    /// Frames since the track was born (0 in its birth frame).
    pub age: u32,
    /// Frames in which a detection was matched, the birth included.
    pub hits: u32,
    /// Consecutive frames without a match (0 when updated this frame).
    pub time_since_update: u32,
}

/// Motion state of a track.
#[derive(Debug, Clone)]
pub(crate) enum Motion {
    Kalman(Box<KalmanFilter>),
    Velocity {
        bbox: Box3,
        last_center: Point3<f64>,
        velocity: Option<Vector3<f64>>,
        since_match_s: f64,
    },
}

/// A live track.
#[derive(Debug, Clone)]
pub(crate) struct Track {
    pub id: u64,
    pub class: ObjectClass,
    pub motion: Motion,
    pub hits: u32,
    pub age: u32,
    pub time_since_update: u32,
    /// Log-odds of the last matched detection.
    log_odds: f64,
    /// Highest log-odds of a matched detection so far.
    pub best_log_odds: f64,
}

impl Track {
    /// A track born from a detection.
    pub fn new(
        id: u64,
        class: ObjectClass,
        bbox: &Box3,
        log_odds: f64,
        model: MotionModel,
        kalman: &KalmanConfig,
    ) -> Self {
        let motion = match model {
            MotionModel::Kalman => Motion::Kalman(Box::new(KalmanFilter::new(bbox, kalman))),
            MotionModel::Velocity => Motion::Velocity {
                bbox: *bbox,
                last_center: bbox.center,
                velocity: None,
                since_match_s: 0.0,
            },
        };
        Self {
            id,
            class,
            motion,
            hits: 1,
            age: 0,
            time_since_update: 0,
            log_odds,
            best_log_odds: log_odds,
        }
    }

    /// Moves the track to the next frame, `dt_s` seconds later.
    pub fn predict(&mut self, dt_s: f64, kalman: &KalmanConfig) {
        match &mut self.motion {
            Motion::Kalman(kf) => kf.predict(dt_s, kalman),
            Motion::Velocity {
                bbox,
                velocity,
                since_match_s,
                ..
            } => {
                if let Some(v) = velocity {
                    bbox.center += *v * dt_s;
                }
                *since_match_s += dt_s;
            }
        }
        self.age = self.age.saturating_add(1);
        self.time_since_update = self.time_since_update.saturating_add(1);
    }

    /// Fuses a matched detection.
    pub fn update(
        &mut self,
        det: &Box3,
        det_log_odds: f64,
        kalman: &KalmanConfig,
        vel_cfg: &VelocityConfig,
    ) {
        match &mut self.motion {
            Motion::Kalman(kf) => kf.update(det, kalman),
            Motion::Velocity {
                bbox,
                last_center,
                velocity,
                since_match_s,
            } => {
                if *since_match_s > 0.0 {
                    let measured = (det.center - *last_center) / *since_match_s;
                    *velocity = Some(match velocity {
                        Some(v) => measured * vel_cfg.smoothing + *v * (1.0 - vel_cfg.smoothing),
                        None => measured,
                    });
                }
                let yaw = flip_toward(det.yaw, bbox.yaw);
                *bbox = Box3::new(det.center, det.size, yaw);
                *last_center = det.center;
                *since_match_s = 0.0;
            }
        }
        self.hits = self.hits.saturating_add(1);
        self.time_since_update = 0;
        self.best_log_odds = self.best_log_odds.max(det_log_odds);
        self.log_odds = det_log_odds;
    }

    /// Current (predicted or updated) box.
    pub fn bbox(&self) -> Box3 {
        match &self.motion {
            Motion::Kalman(kf) => kf.bbox(),
            Motion::Velocity { bbox, .. } => *bbox,
        }
    }

    /// Mahalanobis distance for Kalman tracks; Euclidean centre distance otherwise.
    pub fn mahalanobis(&self, det: &Box3, kalman: &KalmanConfig) -> f64 {
        match &self.motion {
            Motion::Kalman(kf) => kf.mahalanobis(det, kalman),
            Motion::Velocity { bbox, .. } => (bbox.center - det.center).norm(),
        }
    }

    /// The report of this track, its `score` still the last detection's log-odds (the tracker
    /// turns it into the reported probability).
    pub fn output(&self, vel_cfg: &VelocityConfig) -> TrackOutput {
        let (velocity, pose_covariance, velocity_covariance) = match &self.motion {
            Motion::Kalman(kf) => {
                let x = kf.state();
                let p = kf.covariance();
                let pose = Matrix4::from_fn(|r, c| p[(r, c)]);
                let vel = Matrix3::from_fn(|r, c| p[(r + 7, c + 7)]);
                (Vector3::new(x[7], x[8], x[9]), pose, vel)
            }
            Motion::Velocity { velocity, .. } => {
                let pv = vel_cfg.position_variance;
                let pose = Matrix4::from_diagonal(&nalgebra::Vector4::new(
                    pv,
                    pv,
                    pv,
                    vel_cfg.yaw_variance,
                ));
                let vel = Matrix3::identity() * vel_cfg.velocity_variance;
                (velocity.unwrap_or_else(Vector3::zeros), pose, vel)
            }
        };
        TrackOutput {
            id: self.id,
            class: self.class,
            bbox: self.bbox(),
            velocity,
            pose_covariance,
            velocity_covariance,
            score: self.log_odds,
            age: self.age,
            hits: self.hits,
            time_since_update: self.time_since_update,
        }
    }
}
