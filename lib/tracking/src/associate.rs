//! Pairwise association cost between predicted tracks and detections of one class, with cheap
//! proofs that far-apart pairs fail the gate so large scenes stay fast.

use ppt_geometry::Box3;

use crate::assignment::{greedy, hungarian_gated, CostMatrix};
use crate::config::{ClassConfig, KalmanConfig, Matcher, Metric};
use crate::iou::{giou_3d, iou_3d};
use crate::track::Track;

/// True when the pair can be shown to fail an IoU/GIoU gate without computing the overlap.
fn surely_below_overlap_gate(a: &Box3, b: &Box3, metric: Metric, threshold: f64) -> bool {
    let d = ((a.center.x - b.center.x).powi(2) + (a.center.y - b.center.y).powi(2)).sqrt();
    let half_diag = |x: &Box3| 0.5 * (x.size.x.hypot(x.size.y));
    if d <= half_diag(a) + half_diag(b) {
        return false; // footprints may overlap
    }
    match metric {
        Metric::Iou3d => threshold > 0.0,
        _ => {
            // Disjoint footprints: GIoU = U/C - 1. The hull contains a strip of width
            // 2*r (r the smaller inscribed radius) and length d, so C >= 2 r d h_union.
            let r = 0.5 * a.size.x.min(a.size.y).min(b.size.x.min(b.size.y));
            let (a0, a1) = a.z_range();
            let (b0, b1) = b.z_range();
            let h_union = a1.max(b1) - a0.min(b0);
            let c_lower = 2.0 * r * d * h_union;
            c_lower > 0.0 && (a.volume() + b.volume()) / c_lower - 1.0 < threshold
        }
    }
}

/// Matches `tracks` (indices into `all_tracks`) to `dets`; returns (track index, det index)
/// pairs into the given slices, all satisfying the gate.
pub(crate) fn associate(
    all_tracks: &[Track],
    tracks: &[usize],
    dets: &[Box3],
    cfg: &ClassConfig,
    kalman: &KalmanConfig,
) -> Vec<(usize, usize)> {
    if tracks.is_empty() || dets.is_empty() {
        return Vec::new();
    }
    let predicted: Vec<Box3> = tracks
        .iter()
        .filter_map(|&i| all_tracks.get(i).map(Track::bbox))
        .collect();
    let similarity = cfg.metric.is_similarity();
    // Cost: negative similarity or distance; NaN marks pairs that fail the gate.
    let cost = CostMatrix::from_fn(predicted.len(), dets.len(), |r, c| {
        let (Some(t), Some(d)) = (predicted.get(r), dets.get(c)) else {
            return f64::NAN;
        };
        let value = match cfg.metric {
            Metric::Iou3d | Metric::Giou3d => {
                if surely_below_overlap_gate(t, d, cfg.metric, cfg.threshold) {
                    return f64::NAN;
                }
                if cfg.metric == Metric::Iou3d {
                    iou_3d(t, d)
                } else {
                    giou_3d(t, d)
                }
            }
            Metric::Dist3d => (t.center - d.center).norm(),
            Metric::DistBev => (t.center.x - d.center.x).hypot(t.center.y - d.center.y),
            Metric::Mahalanobis => match tracks.get(r).and_then(|&i| all_tracks.get(i)) {
                Some(track) => track.mahalanobis(d, kalman),
                None => return f64::NAN,
            },
        };
        let passes = if similarity {
            value >= cfg.threshold
        } else {
            value <= cfg.threshold
        };
        match (passes, similarity) {
            (false, _) => f64::NAN,
            (true, true) => -value,
            (true, false) => value,
        }
    });
    let allowed = |r: usize, c: usize| cost.get(r, c).is_some_and(f64::is_finite);
    let pairs = match cfg.matcher {
        Matcher::Hungarian => hungarian_gated(&cost, allowed),
        Matcher::Greedy => greedy(&cost, allowed),
    };
    pairs
        .into_iter()
        .filter_map(|(r, c)| tracks.get(r).map(|&t| (t, c)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Vector3};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn overlap_prefilter_never_rejects_a_passing_pair() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..20000 {
            let mut mk = || {
                Box3::new(
                    Point3::new(
                        rng.random_range(-6.0..6.0),
                        rng.random_range(-6.0..6.0),
                        rng.random_range(-1.0..1.0),
                    ),
                    Vector3::new(
                        rng.random_range(0.3..5.0),
                        rng.random_range(0.3..3.0),
                        rng.random_range(0.5..2.5),
                    ),
                    rng.random_range(-3.2..3.2),
                )
            };
            let (a, b) = (mk(), mk());
            for t in [-0.6, -0.4, -0.2, 0.0, 0.1] {
                if surely_below_overlap_gate(&a, &b, Metric::Giou3d, t) {
                    assert!(giou_3d(&a, &b) < t);
                }
                if surely_below_overlap_gate(&a, &b, Metric::Iou3d, t) {
                    assert!(iou_3d(&a, &b) < t);
                }
            }
        }
    }
}
