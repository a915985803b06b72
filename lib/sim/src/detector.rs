//! Simulated detectors: a [`DetectorProfile`] applied to the ground truth as seen from the ego,
//! with its own random stream so that detectors are independent of each other.

use std::collections::VecDeque;

use nalgebra::{Point3, Vector3};
use ppt_geometry::{wrap_angle, Box3, Detection, ObjectClass, StampNs};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal, Poisson, StandardNormal};

use crate::classes::sample_size;
use crate::occlusion::occluded_fractions;
use crate::profile::{ClassProfile, DetectorProfile};
use crate::rng::derive_seed;
use crate::world::SimFrame;

/// A detector's output for one sensor time.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct DetectorFrame {
    /// Detector (profile) name.
    pub detector: String,
    /// Sensor time the detections describe (earlier than the frame when the detector has latency).
    pub stamp_ns: StampNs,
    /// Detections in `base_link` at `stamp_ns`.
    pub detections: Vec<Detection>,
}

/// A simulated detector: a named profile plus its random stream and latency queue.
#[derive(Debug, Clone)]
pub struct Detector {
    name: String,
    profile: DetectorProfile,
    rng: ChaCha8Rng,
    pending: VecDeque<DetectorFrame>,
}

fn logistic(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

fn gauss<R: Rng>(rng: &mut R, sigma: f64) -> f64 {
    let z: f64 = StandardNormal.sample(rng);
    z * sigma
}

/// The ground truth of `frame` in the ego's `base_link`, with classes and ids.
pub fn ground_truth_in_base(frame: &SimFrame) -> Vec<(u64, ObjectClass, Box3)> {
    let to_base = frame.ego_pose.inverse();
    frame
        .ground_truth
        .iter()
        .map(|o| (o.id, o.class, o.bbox.transformed(&to_base)))
        .collect()
}

impl Detector {
    /// A detector named `name` with the given profile; its random stream depends only on
    /// (`seed`, `name`).
    pub fn new(name: impl Into<String>, profile: DetectorProfile, seed: u64) -> Self {
        let name = name.into();
        let rng = ChaCha8Rng::seed_from_u64(derive_seed(seed, &format!("detector/{name}")));
        Self {
            name,
            profile,
            rng,
            pending: VecDeque::new(),
        }
    }

    /// The detector's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The detector's profile.
    pub fn profile(&self) -> &DetectorProfile {
        &self.profile
    }

    /// Feeds one frame; returns the detections that come out now (those of the frame
    /// `latency_frames` earlier), or `None` while the latency pipeline is still filling.
    pub fn process(&mut self, frame: &SimFrame) -> Option<DetectorFrame> {
        let detections = self.observe(frame);
        self.pending.push_back(DetectorFrame {
            detector: self.name.clone(),
            stamp_ns: frame.stamp_ns,
            detections,
        });
        if self.pending.len() > self.profile.latency_frames as usize {
            self.pending.pop_front()
        } else {
            None
        }
    }

    /// Detections of `frame` in `base_link`, without latency.
    pub fn observe(&mut self, frame: &SimFrame) -> Vec<Detection> {
        let gt = ground_truth_in_base(frame);
        let max_range = self.profile.max_range_m;
        // Occluders: everything near enough to matter, whatever the detector's field of view.
        let near: Vec<&(u64, ObjectClass, Box3)> = gt
            .iter()
            .filter(|(_, _, b)| b.center.x.hypot(b.center.y) <= max_range + 10.0)
            .collect();
        let boxes: Vec<Box3> = near.iter().map(|g| g.2).collect();
        let occlusion = occluded_fractions(&boxes);
        let mut out = Vec::new();
        for (g, occ) in near.iter().zip(occlusion) {
            let (_, class, b) = **g;
            let Some(cp) = self.profile.classes.get(&class) else {
                continue;
            };
            if !self.covers(&b) {
                continue;
            }
            let cp = cp.clone();
            self.detect_object(&cp, class, &b, occ, &mut out);
        }
        self.add_clutter(&mut out);
        out
    }

    fn covers(&self, b: &Box3) -> bool {
        let range = b.center.x.hypot(b.center.y);
        let bearing = b.center.y.atan2(b.center.x).abs().to_degrees();
        range <= self.profile.max_range_m && bearing <= self.profile.fov_deg / 2.0
    }

    fn detect_object(
        &mut self,
        cp: &ClassProfile,
        class: ObjectClass,
        b: &Box3,
        occ: f64,
        out: &mut Vec<Detection>,
    ) {
        let range = b.center.x.hypot(b.center.y);
        let p = cp.recall_max
            * logistic((cp.recall_range_half_m - range) / cp.recall_range_width_m)
            * logistic((cp.occlusion_half - occ) / cp.occlusion_width);
        if self.rng.random::<f64>() >= p {
            return;
        }
        let nominal = cp.pos_sigma_m + cp.pos_sigma_per_m * range;
        let sigma = if self.rng.random::<f64>() < cp.pos_outlier_prob {
            nominal * cp.pos_outlier_scale
        } else {
            nominal
        };
        let (dx, dy, dz) = (
            gauss(&mut self.rng, sigma),
            gauss(&mut self.rng, sigma),
            gauss(&mut self.rng, sigma * 0.5),
        );
        let flip = self.rng.random::<f64>() < cp.flip_prob;
        let yaw = b.yaw
            + gauss(&mut self.rng, cp.yaw_sigma_deg.to_radians())
            + if flip { std::f64::consts::PI } else { 0.0 };
        let mut size = b.size;
        for (s, frac) in size.iter_mut().zip(cp.size_sigma_frac) {
            *s *= gauss(&mut self.rng, frac).exp();
        }
        let err = dx.hypot(dy) / nominal.max(1e-3);
        let score = cp.score_max
            - cp.score_per_m * range
            - cp.score_per_occlusion * occ
            - cp.score_per_error * err
            + gauss(&mut self.rng, cp.score_sigma);
        let reported = cp.detect_as.unwrap_or(class);
        let bbox = Box3::new(b.center + Vector3::new(dx, dy, dz), size, wrap_angle(yaw));
        if self.rng.random::<f64>() < cp.ghost_prob {
            let dir = self
                .rng
                .random_range(-std::f64::consts::PI..std::f64::consts::PI);
            let dist = cp.ghost_offset_m * (1.0 + gauss(&mut self.rng, 0.3)).abs();
            let mut ghost = bbox;
            ghost.center += Vector3::new(dir.cos() * dist, dir.sin() * dist, 0.0);
            ghost.yaw = wrap_angle(ghost.yaw + gauss(&mut self.rng, 0.3));
            out.push(Detection {
                bbox: ghost,
                class: reported,
                score: score + cp.ghost_score_offset,
            });
        }
        out.push(Detection {
            bbox,
            class: reported,
            score,
        });
    }

    fn add_clutter(&mut self, out: &mut Vec<Detection>) {
        let clutter = &self.profile.clutter;
        if clutter.rate_per_frame <= 0.0 {
            return;
        }
        let n =
            Poisson::new(clutter.rate_per_frame).map_or(0.0, |d| d.sample(&mut self.rng)) as usize;
        let total: f64 = clutter.classes.values().sum();
        let half_fov = (self.profile.fov_deg / 2.0).to_radians();
        let score = Normal::new(clutter.score_mean, clutter.score_sigma).ok();
        for _ in 0..n {
            let mut u = self.rng.random_range(0.0..total);
            let mut class = ObjectClass::Car;
            for (&c, &w) in &clutter.classes {
                class = c;
                if u < w {
                    break;
                }
                u -= w;
            }
            let r = (self.profile.max_range_m * self.rng.random::<f64>().sqrt()).max(2.0);
            let bearing = self.rng.random_range(-half_fov..=half_fov);
            let size = sample_size(class, &mut self.rng);
            let yaw = self
                .rng
                .random_range(-std::f64::consts::PI..std::f64::consts::PI);
            let s = score.map_or(clutter.score_mean, |d| d.sample(&mut self.rng));
            out.push(Detection {
                bbox: Box3::new(
                    Point3::new(r * bearing.cos(), r * bearing.sin(), size.z / 2.0),
                    size,
                    yaw,
                ),
                class,
                score: s,
            });
        }
    }
}
