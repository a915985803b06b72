//! Pairwise association cost between predicted tracks and detections of one class, with cheap
//! proofs that far-apart pairs fail the gate so large scenes stay fast.

use ppt_geometry::Box3;

use crate::assignment::{greedy, hungarian_gated, CostMatrix};
use crate::config::{ClassConfig, KalmanConfig, Matcher, Metric};
use crate::iou::{giou_3d, iou_3d};
use crate::track::Track;

/// Per-box quantities the gate proof needs, computed once per box rather than once per pair.
#[derive(Debug, Clone, Copy)]
struct Footprint {
    x: f64,
    y: f64,
    half_diag: f64,
    inscribed: f64,
    z0: f64,
    z1: f64,
    volume: f64,
}

impl Footprint {
    fn of(b: &Box3) -> Self {
        let (z0, z1) = b.z_range();
        Self {
            x: b.center.x,
            y: b.center.y,
            half_diag: 0.5 * (b.size.x * b.size.x + b.size.y * b.size.y).sqrt(),
            inscribed: 0.5 * b.size.x.min(b.size.y),
            z0,
            z1,
            volume: b.volume(),
        }
    }
}

/// True when the pair can be shown to fail an IoU/GIoU gate without computing the overlap.
fn surely_below_overlap_gate(a: &Footprint, b: &Footprint, metric: Metric, threshold: f64) -> bool {
    let d2 = (a.x - b.x).powi(2) + (a.y - b.y).powi(2);
    let reach = a.half_diag + b.half_diag;
    if d2 <= reach * reach {
        return false; // footprints may overlap
    }
    match metric {
        Metric::Iou3d => threshold > 0.0,
        _ => {
            // Disjoint footprints: GIoU = U/C - 1. The hull contains a strip of width
            // 2*r (r the smaller inscribed radius) and length d, so C >= 2 r d h_union.
            let r = a.inscribed.min(b.inscribed);
            let h_union = a.z1.max(b.z1) - a.z0.min(b.z0);
            let c_lower = 2.0 * r * d2.sqrt() * h_union;
            c_lower > 0.0 && a.volume + b.volume < (1.0 + threshold) * c_lower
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
    let pred_fp: Vec<Footprint> = predicted.iter().map(Footprint::of).collect();
    let det_fp: Vec<Footprint> = dets.iter().map(Footprint::of).collect();
    // Cost: negative similarity or distance; NaN marks pairs that fail the gate.
    let cost = CostMatrix::from_fn(predicted.len(), dets.len(), |r, c| {
        let (Some(t), Some(d)) = (predicted.get(r), dets.get(c)) else {
            return f64::NAN;
        };
        let value = match cfg.metric {
            Metric::Iou3d | Metric::Giou3d => {
                if let (Some(ft), Some(fd)) = (pred_fp.get(r), det_fp.get(c)) {
                    if surely_below_overlap_gate(ft, fd, cfg.metric, cfg.threshold) {
                        return f64::NAN;
                    }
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
                let (fa, fb) = (Footprint::of(&a), Footprint::of(&b));
                if surely_below_overlap_gate(&fa, &fb, Metric::Giou3d, t) {
                    assert!(giou_3d(&a, &b) < t);
                }
                if surely_below_overlap_gate(&fa, &fb, Metric::Iou3d, t) {
                    assert!(iou_3d(&a, &b) < t);
                }
            }
        }
    }
}
