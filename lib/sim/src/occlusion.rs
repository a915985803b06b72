//! Occlusion as seen from the sensor: objects are processed nearest first and each one covers
//! its bearing interval; an object's occluded fraction is how much of its interval closer
//! objects already cover. Cost is O(n log n) for the sort plus the bins each object spans.

use ppt_geometry::{angle_diff, Box3};

/// Angular resolution of the coverage map.
const BINS: usize = 1440;

/// Bearing interval of a box seen from the origin: (centre bearing, min offset, max offset).
pub(crate) fn bearing_interval(b: &Box3) -> (f64, f64, f64) {
    let bearing = b.center.y.atan2(b.center.x);
    let (mut lo, mut hi) = (0.0f64, 0.0f64);
    for [x, y] in b.bev_corners() {
        let d = angle_diff(y.atan2(x), bearing);
        lo = lo.min(d);
        hi = hi.max(d);
    }
    (bearing, lo, hi)
}

fn bin_range(bearing: f64, lo: f64, hi: f64) -> impl Iterator<Item = usize> {
    let to_bin = |a: f64| {
        ((a + std::f64::consts::PI) / (2.0 * std::f64::consts::PI) * BINS as f64).floor() as i64
    };
    let (first, last) = (to_bin(bearing + lo), to_bin(bearing + hi));
    (first..=last.max(first)).map(|b| b.rem_euclid(BINS as i64) as usize)
}

/// Occluded fraction (0 = fully visible, 1 = hidden) of each box, seen from the origin.
/// Boxes containing the origin count as unoccluded and occlude nothing.
pub(crate) fn occluded_fractions(boxes: &[Box3]) -> Vec<f64> {
    let mut order: Vec<(f64, usize)> = boxes
        .iter()
        .enumerate()
        .map(|(i, b)| (b.center.x.hypot(b.center.y), i))
        .collect();
    order.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let mut covered = vec![false; BINS];
    let mut out = vec![0.0; boxes.len()];
    for (range, i) in order {
        let Some(b) = boxes.get(i) else { continue };
        if range < b.size.x.max(b.size.y) / 2.0 {
            continue;
        }
        let (bearing, lo, hi) = bearing_interval(b);
        let (mut n, mut hit) = (0usize, 0usize);
        for k in bin_range(bearing, lo, hi) {
            n += 1;
            if covered[k] {
                hit += 1;
            } else {
                covered[k] = true;
            }
        }
        if let Some(o) = out.get_mut(i) {
            *o = hit as f64 / n.max(1) as f64;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Vector3};

    fn car(x: f64, y: f64) -> Box3 {
        Box3::new(Point3::new(x, y, 0.8), Vector3::new(4.5, 1.8, 1.6), 0.0)
    }

    #[test]
    fn hidden_behind_partly_behind_and_visible() {
        let boxes = [
            car(10.0, 0.0),
            car(30.0, 0.0),
            car(30.0, 3.0),
            car(30.0, -20.0),
        ];
        let occ = occluded_fractions(&boxes);
        assert_eq!(occ[0], 0.0);
        assert!(occ[1] > 0.99, "{}", occ[1]);
        assert!(occ[2] > 0.1 && occ[2] < 0.9, "{}", occ[2]);
        assert_eq!(occ[3], 0.0);
    }
}
