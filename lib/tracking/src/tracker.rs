//! The multi-object tracker: tracking-by-detection in the `map` frame with AB3DMOT's birth and
//! death rules, per-class association, input validation and time-jump handling. Detection scores
//! are calibrated into probabilities on the way in ([`DetectorCalibration`]); the score rules are
//! in [`crate::score`].

use std::collections::BTreeSet;

use nalgebra::Point3;
use ppt_geometry::{Detection, ObjectClass, Pose, StampNs};

use crate::associate::associate;
use crate::calibration::{Calibration, DetectorCalibration};
use crate::config::{ConfigError, TrackerConfig};
use crate::score;
use crate::track::{Track, TrackOutput};

/// Horizontal (x, y) distance between two map-frame points.
fn bev_range(a: &Point3<f64>, b: &Point3<f64>) -> f64 {
    (a.x - b.x).hypot(a.y - b.y)
}

/// Counters a node can publish or log; they only grow until [`Tracker::reset_stats`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TrackerStats {
    /// Frames processed.
    pub frames: u64,
    /// Detections dropped for non-finite fields or non-positive sizes.
    pub dropped_invalid: u64,
    /// Detections dropped because the detector's calibration has no entry for their class.
    pub dropped_uncalibrated: u64,
    /// Times the tracker reset itself because a timestamp repeated or went backwards.
    pub time_resets: u64,
    /// Tracks created.
    pub tracks_created: u64,
}

/// A reset caused by a timestamp that did not move forward.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TimeReset {
    /// Stamp of the previous frame.
    pub previous: StampNs,
    /// Stamp that was not after it.
    pub current: StampNs,
}

/// The result of one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct StepOutcome {
    /// Tracks confirmed and output this frame, ordered by id.
    pub tracks: Vec<TrackOutput>,
    /// Set when this frame's stamp forced a reset before it was processed.
    pub time_reset: Option<TimeReset>,
    /// Invalid detections dropped in this frame.
    pub dropped_invalid: usize,
}

/// Why ego-motion compensation could not be done.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TrackError {
    /// The ego pose contains NaN or infinity.
    #[error("ego pose at stamp {0} ns is not finite")]
    NonFinitePose(StampNs),
}

/// A valid detection with its calibrated log-odds.
struct Scored<'a> {
    det: &'a Detection,
    log_odds: f64,
}

/// Tracking-by-detection over frames of detections in the `map` frame.
#[derive(Debug, Clone)]
pub struct Tracker {
    cfg: TrackerConfig,
    calibration: DetectorCalibration,
    /// Set once a score outside [0, 1] was seen under the scores-as-probabilities assumption.
    warned_out_of_range: bool,
    tracks: Vec<Track>,
    next_id: u64,
    frame_count: u64,
    last_stamp: Option<StampNs>,
    stats: TrackerStats,
}

impl Tracker {
    /// A tracker with a validated configuration, for detections whose scores `calibration`
    /// turns into probabilities.
    pub fn new(cfg: TrackerConfig, calibration: DetectorCalibration) -> Result<Self, ConfigError> {
        cfg.validate()?;
        Ok(Self {
            cfg,
            calibration,
            warned_out_of_range: false,
            tracks: Vec::new(),
            next_id: 1,
            frame_count: 0,
            last_stamp: None,
            stats: TrackerStats::default(),
        })
    }

    /// The configuration in use.
    pub fn config(&self) -> &TrackerConfig {
        &self.cfg
    }

    /// The detector calibration in use.
    pub fn calibration(&self) -> &DetectorCalibration {
        &self.calibration
    }

    /// Counters since construction.
    pub fn stats(&self) -> TrackerStats {
        self.stats
    }

    /// Number of live (confirmed or tentative) tracks.
    pub fn num_tracks(&self) -> usize {
        self.tracks.len()
    }

    /// Forgets all tracks and the sequence start (a new sequence begins with the next frame).
    /// Ids keep counting up so they stay unique for the tracker's lifetime.
    pub fn reset(&mut self) {
        self.tracks.clear();
        self.frame_count = 0;
        self.last_stamp = None;
    }

    /// Tracks detections given in `base_link`, with `map_from_base` the ego pose at `stamp`;
    /// the detections are moved into `map` first, so tracks are world trajectories.
    pub fn step_base_link(
        &mut self,
        stamp: StampNs,
        map_from_base: &Pose,
        detections: &[Detection],
    ) -> Result<StepOutcome, TrackError> {
        let finite = map_from_base
            .translation
            .vector
            .iter()
            .all(|v| v.is_finite())
            && map_from_base.rotation.coords.iter().all(|v| v.is_finite());
        if !finite {
            return Err(TrackError::NonFinitePose(stamp));
        }
        let in_map: Vec<Detection> = detections
            .iter()
            .map(|d| Detection {
                bbox: d.bbox.transformed(map_from_base),
                class: d.class,
                score: d.score,
            })
            .collect();
        let sensor = Point3::from(map_from_base.translation.vector);
        Ok(self.step_with_sensor(stamp, Some(sensor), &in_map))
    }

    /// Tracks one frame of detections already in the `map` frame, without knowing where the
    /// sensor is: a calibration's range term and `coast_min_range_m` do not apply. Use
    /// [`Tracker::step_with_sensor`] or [`Tracker::step_base_link`] for them.
    pub fn step(&mut self, stamp: StampNs, detections: &[Detection]) -> StepOutcome {
        self.step_with_sensor(stamp, None, detections)
    }

    /// Tracks one frame of detections in the `map` frame, seen from a sensor at `sensor` (in
    /// `map`, e.g. the ego pose's translation). With a sensor position, the calibration sees each
    /// detection's horizontal range, and unmatched tracks closer than `coast_min_range_m` are
    /// not output; with `None` this is [`Tracker::step`].
    pub fn step_with_sensor(
        &mut self,
        stamp: StampNs,
        sensor: Option<Point3<f64>>,
        detections: &[Detection],
    ) -> StepOutcome {
        let mut time_reset = None;
        if let Some(prev) = self.last_stamp {
            if stamp <= prev {
                tracing::warn!(
                    previous = prev,
                    current = stamp,
                    "tracker timestamp did not advance; resetting tracks"
                );
                self.reset();
                self.stats.time_resets += 1;
                time_reset = Some(TimeReset {
                    previous: prev,
                    current: stamp,
                });
            }
        }
        let dt_s = match self.last_stamp {
            Some(prev) => (stamp - prev) as f64 * 1e-9,
            None => self.cfg.kalman.nominal_dt_s,
        };
        self.last_stamp = Some(stamp);
        self.frame_count += 1;
        self.stats.frames += 1;

        let mut dropped_invalid = 0usize;
        let mut valid: Vec<Scored> = Vec::with_capacity(detections.len());
        for d in detections {
            if d.bbox.validate().is_err() || !d.score.is_finite() {
                dropped_invalid += 1;
                continue;
            }
            let Some(cal) = self.calibration.for_class(d.class) else {
                if self.stats.dropped_uncalibrated == 0 {
                    tracing::warn!(
                        detector = %self.calibration.name,
                        class = d.class.name(),
                        "the detector calibration has no entry for this class (and no default); \
                         its detections are dropped and counted"
                    );
                }
                self.stats.dropped_uncalibrated += 1;
                continue;
            };
            if matches!(cal, Calibration::Identity)
                && !(0.0..=1.0).contains(&d.score)
                && !self.warned_out_of_range
            {
                self.warned_out_of_range = true;
                tracing::warn!(
                    detector = %self.calibration.name,
                    score = d.score,
                    "a detection score outside [0, 1] is taken as a probability (clamped): give \
                     the detector's profile (--detector NAME|FILE) so its scores are calibrated"
                );
            }
            let range = sensor.map(|p| bev_range(&d.bbox.center, &p));
            let adjustment = self.calibration.tracking_for(d.class);
            valid.push(Scored {
                det: d,
                log_odds: score::detection_evidence(
                    cal.probability(d.score, range),
                    &adjustment,
                    range,
                ),
            });
        }
        self.stats.dropped_invalid += dropped_invalid as u64;

        for t in &mut self.tracks {
            t.predict(dt_s, &self.cfg.kalman);
        }

        let classes: BTreeSet<ObjectClass> = valid
            .iter()
            .map(|d| d.det.class)
            .chain(self.tracks.iter().map(|t| t.class))
            .collect();
        for class in classes {
            self.step_class(class, &valid);
        }

        let mut tracks: Vec<TrackOutput> = self
            .tracks
            .iter()
            .filter(|t| {
                let c = self.cfg.class(t.class);
                let coasting = t.time_since_update > 0;
                t.time_since_update <= c.max_coast_output
                    && !(coasting && t.hits < c.coast_min_hits)
                    && score::confirmed(c, &self.calibration.tracking_for(t.class), t.best_log_odds)
                    && !(coasting
                        && sensor
                            .is_some_and(|p| bev_range(&t.bbox().center, &p) < c.coast_min_range_m))
                    && (t.hits >= c.min_hits || self.frame_count <= u64::from(c.min_hits))
            })
            .map(|t| {
                let mut o = t.output(&self.cfg.velocity);
                o.score = score::reported_score(self.cfg.class(t.class), &o);
                o
            })
            .collect();
        tracks.sort_by_key(|t| t.id);
        let cfg = &self.cfg;
        self.tracks
            .retain(|t| t.time_since_update < cfg.class(t.class).max_age);
        StepOutcome {
            tracks,
            time_reset,
            dropped_invalid,
        }
    }

    /// The second association stage ([`crate::ClassConfig::second_stage_distance_m`]): the
    /// tracks in `track_idx` and the `boxes` that `first` left unmatched, paired greedily by
    /// horizontal centre distance. Returns (track index, box index) pairs like [`associate`].
    fn second_stage(
        &self,
        cfg: &crate::ClassConfig,
        track_idx: &[usize],
        boxes: &[ppt_geometry::Box3],
        first: &[(usize, usize)],
    ) -> Vec<(usize, usize)> {
        let matched_tracks: BTreeSet<usize> = first.iter().map(|&(t, _)| t).collect();
        let matched_boxes: BTreeSet<usize> = first.iter().map(|&(_, d)| d).collect();
        let tracks_left: Vec<usize> = track_idx
            .iter()
            .copied()
            .filter(|t| !matched_tracks.contains(t))
            .collect();
        let boxes_left: Vec<usize> = (0..boxes.len())
            .filter(|d| !matched_boxes.contains(d))
            .collect();
        let left: Vec<ppt_geometry::Box3> = boxes_left
            .iter()
            .filter_map(|&d| boxes.get(d).copied())
            .collect();
        let by_distance = crate::ClassConfig {
            matcher: crate::config::Matcher::Greedy,
            metric: crate::config::Metric::DistBev,
            threshold: cfg.second_stage_distance_m,
            ..cfg.clone()
        };
        associate(
            &self.tracks,
            &tracks_left,
            &left,
            &by_distance,
            &self.cfg.kalman,
        )
        .into_iter()
        .filter_map(|(t, d)| boxes_left.get(d).map(|&d| (t, d)))
        .collect()
    }

    /// Associates, updates and creates the tracks of one class.
    fn step_class(&mut self, class: ObjectClass, valid: &[Scored]) {
        let cfg = self.cfg.class(class).clone();
        let dets: Vec<&Scored> = valid.iter().filter(|d| d.det.class == class).collect();
        let boxes: Vec<_> = dets.iter().map(|d| d.det.bbox).collect();
        let track_idx: Vec<usize> = (0..self.tracks.len())
            .filter(|&i| self.tracks.get(i).is_some_and(|t| t.class == class))
            .collect();
        let mut pairs = associate(&self.tracks, &track_idx, &boxes, &cfg, &self.cfg.kalman);
        if cfg.second_stage_distance_m > 0.0 {
            pairs.extend(self.second_stage(&cfg, &track_idx, &boxes, &pairs));
        }
        let mut det_used = vec![false; dets.len()];
        for (ti, di) in pairs {
            let (Some(track), Some(det)) = (self.tracks.get_mut(ti), dets.get(di)) else {
                continue;
            };
            track.update(
                &det.det.bbox,
                det.log_odds,
                &self.cfg.kalman,
                &self.cfg.velocity,
            );
            if let Some(u) = det_used.get_mut(di) {
                *u = true;
            }
        }
        for (d, used) in dets.iter().zip(det_used) {
            if !used {
                self.tracks.push(Track::new(
                    self.next_id,
                    class,
                    &d.det.bbox,
                    d.log_odds,
                    cfg.motion,
                    &self.cfg.kalman,
                ));
                self.next_id += 1;
                self.stats.tracks_created += 1;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Vector3};
    use ppt_geometry::{pose_from_xyz_yaw, Box3};

    const DT: StampNs = 100_000_000;

    fn car(x: f64, y: f64) -> Detection {
        Detection {
            bbox: Box3::new(Point3::new(x, y, 0.8), Vector3::new(4.0, 1.8, 1.6), 0.0),
            class: ObjectClass::Car,
            score: 0.8,
        }
    }

    /// A tracker whose detection scores are probabilities already.
    fn tracker(cfg: TrackerConfig) -> Tracker {
        Tracker::new(cfg, DetectorCalibration::assume_probabilities()).unwrap()
    }

    fn ab() -> Tracker {
        tracker(TrackerConfig::ab3dmot().unwrap())
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-9
    }

    /// AB3DMOT's original Car rule: 3 hits before output, max age 2, only updated tracks output.
    fn ab_min_hits_3() -> Tracker {
        let mut cfg = TrackerConfig::ab3dmot().unwrap();
        for c in cfg.classes.values_mut() {
            c.min_hits = 3;
            c.max_age = 2;
            c.max_coast_output = 0;
        }
        tracker(cfg)
    }

    /// The shipped config with Car coasting limited to AB3DMOT v2's max age 2 (one coasting
    /// output frame).
    fn ab_max_age_2() -> Tracker {
        let mut cfg = TrackerConfig::ab3dmot().unwrap();
        if let Some(c) = cfg.classes.get_mut(&ObjectClass::Car) {
            c.max_age = 2;
            c.max_coast_output = 1;
        }
        tracker(cfg)
    }

    #[test]
    fn birth_after_min_hits_and_death_after_max_age() {
        let mut t = ab_min_hits_3();
        // Frames 1-3: within the first min_hits frames every updated track is output.
        for k in 0..3 {
            let out = t.step(k * DT, &[car(k as f64, 0.0)]);
            assert_eq!(out.tracks.len(), 1);
            assert_eq!(out.tracks[0].id, 1);
        }
        // A new car appearing at frame 4 needs 3 hits.
        let id_new = |out: &StepOutcome| out.tracks.iter().any(|o| o.id == 2);
        let out = t.step(3 * DT, &[car(3.0, 0.0), car(3.0, 20.0)]);
        assert!(!id_new(&out));
        let out = t.step(4 * DT, &[car(4.0, 0.0), car(3.0, 20.0)]);
        assert!(!id_new(&out));
        let out = t.step(5 * DT, &[car(5.0, 0.0), car(3.0, 20.0)]);
        assert!(id_new(&out));
        // Car 1 missing: not output (not updated), still alive for max_age=2 frames.
        let out = t.step(6 * DT, &[car(3.0, 20.0)]);
        assert_eq!(out.tracks.iter().map(|o| o.id).collect::<Vec<_>>(), vec![2]);
        assert_eq!(t.num_tracks(), 2);
        // Back after one miss: same id, velocity learned (10 m/s).
        let out = t.step(7 * DT, &[car(7.0, 0.0), car(3.0, 20.0)]);
        let c1 = out.tracks.iter().find(|o| o.id == 1).unwrap();
        assert!((c1.velocity.x - 10.0).abs() < 1.0, "{}", c1.velocity.x);
        assert_eq!(c1.hits, 7);
        // Two misses kill it.
        t.step(8 * DT, &[car(3.0, 20.0)]);
        t.step(9 * DT, &[car(3.0, 20.0)]);
        assert_eq!(t.num_tracks(), 1);
        let out = t.step(10 * DT, &[car(10.0, 0.0), car(3.0, 20.0)]);
        assert!(out.tracks.iter().all(|o| o.id != 1));
    }

    /// A car whose next detection is 2.9 m to the side fails the GIoU >= -0.2 gate (GIoU -0.23)
    /// but is within the 3 m second stage: it keeps its track. Without the second stage the
    /// detection births a second track beside the coasting first one.
    #[test]
    fn second_stage_pairs_what_the_overlap_gate_misses() {
        let (first, second) = (car(10.0, 0.0), car(10.0, 2.9));
        assert!(crate::iou::giou_3d(&first.bbox, &second.bbox) < -0.2);
        let mut with = ab();
        with.step(0, std::slice::from_ref(&first));
        let out = with.step(DT, std::slice::from_ref(&second));
        let ids: Vec<(u64, u32)> = out.tracks.iter().map(|o| (o.id, o.hits)).collect();
        assert_eq!(ids, [(1, 2)]);

        let mut cfg = TrackerConfig::ab3dmot().unwrap();
        for c in cfg.classes.values_mut() {
            c.second_stage_distance_m = 0.0;
        }
        let mut without = tracker(cfg);
        without.step(0, std::slice::from_ref(&first));
        let out = without.step(DT, std::slice::from_ref(&second));
        let ids: Vec<(u64, u32)> = out.tracks.iter().map(|o| (o.id, o.hits)).collect();
        assert_eq!(ids, [(1, 1), (2, 1)]);
    }

    #[test]
    fn unmatched_live_tracks_are_output_with_their_prediction() {
        // Car max_age 2, max_coast_output 1, min_hits 1.
        let mut t = ab_max_age_2();
        for k in 0..5 {
            let out = t.step(k * DT, &[car(k as f64, 0.0)]);
            assert_eq!(out.tracks.len(), 1, "min_hits 1: output from birth");
        }
        // Missed once: still output, moved on by its 10 m/s velocity, flagged as coasting.
        let out = t.step(5 * DT, &[]);
        let o = out.tracks.first().unwrap();
        assert_eq!((o.id, o.time_since_update), (1, 1));
        assert!((o.bbox.center.x - 5.0).abs() < 0.1, "{}", o.bbox.center.x);
        // Missed twice: dead, not output.
        let out = t.step(6 * DT, &[]);
        assert!(out.tracks.is_empty());
        assert_eq!(t.num_tracks(), 0);
    }

    #[test]
    fn invalid_detections_and_time_jumps_are_reported() {
        let mut t = ab();
        let mut bad = car(0.0, 0.0);
        bad.bbox.size.y = -1.0;
        let mut nan = car(0.0, 0.0);
        nan.score = f64::NAN;
        let out = t.step(DT, &[car(0.0, 0.0), bad, nan]);
        assert_eq!(out.dropped_invalid, 2);
        assert_eq!(out.tracks.len(), 1);
        let out = t.step(DT, &[car(0.0, 0.0)]);
        assert_eq!(
            out.time_reset,
            Some(TimeReset {
                previous: DT,
                current: DT
            })
        );
        assert_eq!(out.tracks[0].id, 2, "ids are never reused");
        assert_eq!(t.stats().time_resets, 1);
        assert_eq!(t.stats().dropped_invalid, 2);
    }

    #[test]
    fn ego_motion_is_compensated() {
        // A parked car seen from an ego vehicle driving at 10 m/s: in base_link it moves
        // backwards, in map it stands still.
        let mut t = ab();
        let mut last = None;
        for k in 0..10 {
            let ego_x = k as f64;
            let pose = pose_from_xyz_yaw(ego_x, 0.0, 0.0, 0.3);
            let in_map = Point3::new(30.0, 5.0, 0.8);
            let in_base = pose.inverse() * in_map;
            let mut d = car(in_base.x, in_base.y);
            d.bbox.yaw = -0.3;
            let out = t.step_base_link(k * DT, &pose, &[d]).unwrap();
            last = out.tracks.first().cloned();
        }
        let o = last.unwrap();
        assert_eq!(o.id, 1);
        assert!((o.bbox.center.x - 30.0).abs() < 1e-6 && (o.bbox.center.y - 5.0).abs() < 1e-6);
        assert!(o.velocity.norm() < 1e-6);
        assert!(o.bbox.yaw.abs() < 1e-9);
    }

    #[test]
    fn centerpoint_config_tracks_with_velocity() {
        let mut t = tracker(TrackerConfig::centerpoint().unwrap());
        for k in 0..5 {
            // 15 m/s: 1.5 m per frame is inside the 2 m gate only after prediction kicks in.
            let out = t.step(k * DT, &[car(1.5 * k as f64, 0.0)]);
            assert_eq!(out.tracks.len(), 1);
            assert_eq!(out.tracks[0].id, 1);
        }
        let out = t.step(5 * DT, &[car(7.5, 0.0)]);
        assert!((out.tracks[0].velocity.x - 15.0).abs() < 1e-6);
        // Scores are the latest detection's probability under this config (no score rules).
        assert!(close(out.tracks[0].score, 0.8));
    }

    #[test]
    fn reported_score_has_the_hit_bonus() {
        let mut cfg = TrackerConfig::ab3dmot().unwrap();
        let c = cfg.classes.get_mut(&ObjectClass::Car).unwrap();
        (c.hit_log_odds, c.hit_cap, c.score_temperature) = (1.0, 3, 1.0);
        (c.max_age, c.max_coast_output, c.coast_min_hits) = (3, 2, 0);
        let mut t = tracker(cfg);
        // Detection probability 0.8; one log-odds per hit up to 3 hits.
        let l = score::detection_log_odds(0.8);
        for k in 0..5 {
            let got = t.step(k * DT, &[car(k as f64, 0.0)]).tracks[0].score;
            let hits = (k + 1).min(3) as f64;
            assert!(
                close(got, crate::calibration::sigmoid(l + hits)),
                "frame {k}: {got}"
            );
        }
        // Coasting: hits unchanged, so is the score; it stays a probability.
        let out = t.step(5 * DT, &[]);
        assert!(close(
            out.tracks[0].score,
            crate::calibration::sigmoid(l + 3.0)
        ));
        assert!((0.0..=1.0).contains(&out.tracks[0].score));
    }

    #[test]
    fn coasting_needs_coast_min_hits() {
        let mut cfg = TrackerConfig::ab3dmot().unwrap();
        let c = cfg.classes.get_mut(&ObjectClass::Car).unwrap();
        (c.max_age, c.max_coast_output, c.coast_min_hits) = (4, 3, 2);
        let mut t = tracker(cfg);
        // Track 1 seen twice, track 2 once; both then missed.
        t.step(0, &[car(0.0, 0.0)]);
        let out = t.step(DT, &[car(1.0, 0.0), car(0.0, 30.0)]);
        assert_eq!(
            out.tracks.len(),
            2,
            "matched tracks are output whatever their hits"
        );
        let out = t.step(2 * DT, &[]);
        assert_eq!(out.tracks.iter().map(|o| o.id).collect::<Vec<_>>(), vec![1]);
        assert_eq!(t.num_tracks(), 2, "the one-hit track lives on unseen");
        // It is output again once matched.
        let out = t.step(3 * DT, &[car(0.0, 30.0)]);
        assert_eq!(
            out.tracks.iter().map(|o| o.id).collect::<Vec<_>>(),
            vec![1, 2]
        );
    }

    #[test]
    fn range_terms_apply_only_with_a_sensor_position() {
        let mut cfg = TrackerConfig::ab3dmot().unwrap();
        let c = cfg.classes.get_mut(&ObjectClass::Car).unwrap();
        (c.hit_log_odds, c.coast_min_range_m, c.score_temperature) = (0.0, 20.0, 1.0);
        (c.max_age, c.max_coast_output, c.coast_min_hits) = (3, 2, 0);
        // A logit detector whose scores fall 0.1 per metre: p = sigmoid(score + 0.1 range).
        let cal = DetectorCalibration {
            name: "test".into(),
            classes: [(
                ObjectClass::Car,
                Calibration::Logistic {
                    score_weight: 1.0,
                    range_weight_per_m: 0.1,
                    bias: 0.0,
                },
            )]
            .into(),
            default: None,
            tracking: Default::default(),
            tracking_default: Default::default(),
        };
        let sensor = Some(Point3::new(0.0, 0.0, 5.0));
        let mut with = Tracker::new(cfg.clone(), cal.clone()).unwrap();
        let mut without = Tracker::new(cfg, cal.clone()).unwrap();
        // A near car (10 m) and a far one (50 m), raw score 0.
        let raw = |x, y| Detection {
            score: 0.0,
            ..car(x, y)
        };
        let dets = [raw(6.0, 8.0), raw(30.0, 40.0)];
        let out = with.step_with_sensor(0, sensor, &dets);
        let sig = crate::calibration::sigmoid;
        assert!(close(out.tracks[0].score, sig(1.0)) && close(out.tracks[1].score, sig(5.0)));
        let out = without.step(0, &dets);
        assert!(out.tracks.iter().all(|o| close(o.score, 0.5)));
        // Both missed: only the far one coasts with a sensor; both coast without.
        let out = with.step_with_sensor(DT, sensor, &[]);
        assert_eq!(out.tracks.iter().map(|o| o.id).collect::<Vec<_>>(), vec![2]);
        assert_eq!(
            with.num_tracks(),
            2,
            "the near track is kept, just not output"
        );
        assert_eq!(without.step(DT, &[]).tracks.len(), 2);
        // step_base_link knows the sensor: the ego pose's translation.
        let mut t = Tracker::new(with.config().clone(), cal).unwrap();
        let pose = pose_from_xyz_yaw(100.0, 0.0, 0.0, 0.0);
        let out = t.step_base_link(0, &pose, &[raw(30.0, 40.0)]).unwrap();
        assert!(close(out.tracks[0].score, sig(5.0)));
        // A class the calibration does not cover is dropped and counted.
        let mut ped = raw(5.0, 5.0);
        ped.class = ObjectClass::Pedestrian;
        ped.bbox.size = Vector3::new(0.8, 0.6, 1.7);
        assert_eq!(t.step_base_link(DT, &pose, &[ped]).unwrap().tracks.len(), 1);
        assert_eq!(t.stats().dropped_uncalibrated, 1);
    }

    #[test]
    fn tracks_are_reported_once_confirmed_by_a_likely_detection() {
        let mut cal = DetectorCalibration::assume_probabilities();
        cal.tracking.insert(
            ObjectClass::Car,
            crate::calibration::TrackingAdjustment {
                confirm_min_probability: Some(0.6),
                range_log_odds_per_m: 0.0,
            },
        );
        let mut t = Tracker::new(TrackerConfig::ab3dmot().unwrap(), cal).unwrap();
        let scored = |x: f64, score: f64| Detection {
            score,
            ..car(x, 0.0)
        };
        // Two unlikely detections: tracked (one track, no duplicate), not reported.
        assert!(t.step(0, &[scored(0.0, 0.5)]).tracks.is_empty());
        assert!(t.step(DT, &[scored(1.0, 0.59)]).tracks.is_empty());
        assert_eq!(t.num_tracks(), 1);
        // A likely one confirms it; unlikely ones afterwards keep it reported.
        let out = t.step(2 * DT, &[scored(2.0, 0.6)]);
        assert_eq!(out.tracks.iter().map(|o| o.id).collect::<Vec<_>>(), vec![1]);
        let out = t.step(3 * DT, &[scored(3.0, 0.1)]);
        assert_eq!(out.tracks.iter().map(|o| o.id).collect::<Vec<_>>(), vec![1]);
    }

    #[test]
    fn speed_prior_scores_walkers_up_and_fast_pedestrians_down() {
        let mut cfg = TrackerConfig::ab3dmot().unwrap();
        let c = cfg.classes.get_mut(&ObjectClass::Pedestrian).unwrap();
        (c.hit_log_odds, c.score_temperature) = (0.0, 1.0);
        c.speed_prior = Some(crate::config::SpeedPrior {
            moving_mps: 0.6,
            max_mps: 3.0,
            moving_log_odds: 2.0,
            overspeed_log_odds: 5.0,
        });
        let mut t = tracker(cfg);
        let ped = |x: f64, y: f64| Detection {
            bbox: Box3::new(Point3::new(x, y, 0.9), Vector3::new(0.8, 0.6, 1.7), 0.0),
            class: ObjectClass::Pedestrian,
            score: 0.5,
        };
        // Standing, walking at 1.5 m/s and "walking" at 8 m/s (a misclassified cyclist).
        let scores = |k: i64, t: &mut Tracker| -> Vec<f64> {
            let s = k as f64 * 0.1;
            let dets = [ped(0.0, 0.0), ped(1.5 * s, 10.0), ped(8.0 * s, 20.0)];
            t.step(k * DT, &dets)
                .tracks
                .iter()
                .map(|o| o.score)
                .collect()
        };
        let sig = crate::calibration::sigmoid;
        let near = |a: Vec<f64>, b: [f64; 3]| a.iter().zip(b).all(|(x, y)| close(*x, y));
        assert!(near(scores(0, &mut t), [0.5; 3]));
        assert!(near(scores(1, &mut t), [0.5; 3]), "two hits: no prior yet");
        for k in 2..6 {
            assert!(
                near(scores(k, &mut t), [0.5, sig(2.0), sig(-5.0)]),
                "frame {k}"
            );
        }
    }

    #[test]
    fn classes_do_not_mix() {
        let mut t = ab();
        let mut ped = car(0.0, 0.0);
        ped.class = ObjectClass::Pedestrian;
        ped.bbox.size = Vector3::new(0.8, 0.6, 1.7);
        let out = t.step(DT, &[car(0.0, 0.0), ped]);
        assert_eq!(out.tracks.len(), 2);
        assert_ne!(out.tracks[0].class, out.tracks[1].class);
    }
}
