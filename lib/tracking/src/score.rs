//! The tracker's score policy, one named function per rule, in probability units.
//!
//! Detections enter with their calibrated probability of being a true positive
//! ([`crate::calibration`]); the rules work on log-odds, where independent evidence adds, and a
//! track's reported score is a probability in [0, 1]:
//!
//! `score = sigmoid(log_odds(p_last detection) + hit_bonus + speed_prior)`,
//!
//! and a track is reported at all only once it is [`confirmed`]. Because every detector's scores
//! are calibrated first, the same settings mean the same thing for every detector.

use crate::calibration::{log_odds, sigmoid, TrackingAdjustment};
use crate::config::ClassConfig;
use crate::track::TrackOutput;

/// Hits a track needs before its estimated speed counts for the speed prior: with three matched
/// positions the constant-velocity filter's velocity is no longer a single pair of noisy
/// detections.
pub const SPEED_MIN_HITS: u32 = 3;

/// Log-odds of a detection with calibrated probability `p` (what a track stores).
pub fn detection_log_odds(p: f64) -> f64 {
    log_odds(p)
}

/// Confirmation bonus: `hit_log_odds` per matched frame, for at most `hit_cap` of them (causal:
/// only the hits so far count). A track that several detections agree on is likelier a real
/// object than one with the same last detection and a single hit.
pub fn hit_bonus(cfg: &ClassConfig, hits: u32) -> f64 {
    cfg.hit_log_odds * f64::from(hits.min(cfg.hit_cap))
}

/// Speed prior: the class's plausible speeds as evidence, for tracks with [`SPEED_MIN_HITS`] hits
/// or more. Faster than `max_mps` (no walker runs that fast): minus `overspeed_log_odds`; moving
/// faster than `moving_mps`: plus `moving_log_odds` (static clutter such as poles is the commonest
/// false pedestrian of lidar detectors). 0 without a prior.
pub fn speed_prior(cfg: &ClassConfig, hits: u32, speed_mps: f64) -> f64 {
    let Some(p) = &cfg.speed_prior else {
        return 0.0;
    };
    if hits < SPEED_MIN_HITS {
        0.0
    } else if speed_mps > p.max_mps {
        -p.overspeed_log_odds
    } else if speed_mps > p.moving_mps {
        p.moving_log_odds
    } else {
        0.0
    }
}

/// A track is reported only once one of its matched detections reached the probability
/// `confirm_min_probability` (the class's, or the detector profile's [`TrackingAdjustment`] where
/// it sets one): tracks built only from unlikely detections still associate (so those
/// detections birth no other tracks) but are never output.
pub fn confirmed(
    cfg: &ClassConfig,
    adjustment: &TrackingAdjustment,
    best_detection_log_odds: f64,
) -> bool {
    let p = adjustment
        .confirm_min_probability
        .unwrap_or(cfg.confirm_min_probability);
    p <= 0.0 || best_detection_log_odds >= log_odds(p)
}

/// A detection's log-odds as the track sees it: its calibrated probability's log-odds plus the
/// profile's range term (when the sensor position, hence `range_m`, is known).
pub fn detection_evidence(p: f64, adjustment: &TrackingAdjustment, range_m: Option<f64>) -> f64 {
    detection_log_odds(p) + range_m.map_or(0.0, |r| adjustment.range_log_odds_per_m * r)
}

/// The reported score of track `t`, whose `score` field holds its last detection's log-odds: its
/// evidence (that log-odds plus the hit bonus and the speed prior) divided by
/// `score_temperature`, through the logistic.
///
/// Why a temperature: strong detections are near-certain (calibrated PointRCNN cars reach
/// p = 0.9999), so with the bonuses most real tracks would report 0.99999...; an evaluation that
/// ranks tracks by the mean of their box scores (KITTI's, AB3DMOT's) then ranks them by their
/// single weakest box. Dividing the evidence keeps the top of the ranking apart. It also
/// reflects that consecutive detections of one object are not independent evidence.
pub fn reported_score(cfg: &ClassConfig, t: &TrackOutput) -> f64 {
    let speed = t.velocity.xy().norm();
    sigmoid(
        (t.score + hit_bonus(cfg, t.hits) + speed_prior(cfg, t.hits, speed))
            / cfg.score_temperature,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{SpeedPrior, TrackerConfig};
    use ppt_geometry::ObjectClass;

    #[test]
    fn each_rule_by_hand() {
        let mut c = TrackerConfig::ab3dmot()
            .unwrap()
            .class(ObjectClass::Pedestrian)
            .clone();
        (c.hit_log_odds, c.hit_cap, c.score_temperature) = (0.5, 4, 1.0);
        assert_eq!(
            (hit_bonus(&c, 1), hit_bonus(&c, 4), hit_bonus(&c, 9)),
            (0.5, 2.0, 2.0)
        );
        c.speed_prior = Some(SpeedPrior {
            moving_mps: 0.6,
            max_mps: 3.0,
            moving_log_odds: 1.0,
            overspeed_log_odds: 2.5,
        });
        let s = |hits, v| speed_prior(&c, hits, v);
        assert_eq!((s(3, 0.0), s(3, 0.6), s(3, 1.5)), (0.0, 0.0, 1.0));
        assert_eq!((s(3, 3.0), s(3, 3.1), s(2, 20.0)), (1.0, -2.5, 0.0));
        let mut adj = TrackingAdjustment {
            confirm_min_probability: None,
            range_log_odds_per_m: 0.1,
        };
        c.confirm_min_probability = 0.5;
        assert!(confirmed(&c, &adj, 0.0) && !confirmed(&c, &adj, -0.01));
        assert!((detection_evidence(0.5, &adj, Some(30.0)) - 3.0).abs() < 1e-12);
        assert_eq!(detection_evidence(0.5, &adj, None), 0.0);
        // The profile's threshold replaces the class's.
        adj.confirm_min_probability = Some(0.0);
        assert!(confirmed(&c, &adj, -20.0));
        adj.confirm_min_probability = Some(0.9);
        assert!(!confirmed(&c, &adj, 2.0) && confirmed(&c, &adj, 2.2));
        // p = 0.5 (log-odds 0), 2 hits: sigmoid(0 + 1.0) whatever the speed (below 3 hits).
        let mut t = crate::Tracker::new(
            TrackerConfig::ab3dmot().unwrap(),
            crate::DetectorCalibration::assume_probabilities(),
        )
        .unwrap()
        .step(
            0,
            &[ppt_geometry::Detection {
                bbox: ppt_geometry::Box3::new(
                    nalgebra::Point3::new(5.0, 0.0, 0.9),
                    nalgebra::Vector3::new(0.6, 0.6, 1.8),
                    0.0,
                ),
                class: ObjectClass::Pedestrian,
                score: 0.5,
            }],
        )
        .tracks
        .remove(0);
        t.hits = 2;
        t.score = detection_log_odds(0.5);
        assert!((reported_score(&c, &t) - sigmoid(1.0)).abs() < 1e-12);
        // The temperature divides the evidence.
        c.score_temperature = 4.0;
        assert!((reported_score(&c, &t) - sigmoid(0.25)).abs() < 1e-12);
    }
}
