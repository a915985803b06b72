//! Average precision from a ranked list of true/false positives, interpolated exactly as
//! `numpy.interp(numpy.linspace(0, 1, 101), recall, precision, right=0)` does in av2.

/// Recall samples av2 averages precision over (`NUM_RECALL_SAMPLES`).
pub const NUM_RECALL_SAMPLES: usize = 101;

/// `numpy.interp(x, xp, fp, right=right)` for non-decreasing `xp` (left value `fp[0]`):
/// the segment is the last `j` with `xp[j] <= x`, as numpy's binary search picks it.
pub fn interp(x: f64, xp: &[f64], fp: &[f64], right: f64) -> f64 {
    let (Some(&first), Some(&last)) = (xp.first(), xp.last()) else {
        return f64::NAN;
    };
    if x < first {
        return fp.first().copied().unwrap_or(f64::NAN);
    }
    if x > last {
        return right;
    }
    let j = xp.partition_point(|&v| v <= x).saturating_sub(1);
    match (xp.get(j), xp.get(j + 1), fp.get(j), fp.get(j + 1)) {
        (Some(&x0), Some(&x1), Some(&y0), Some(&y1)) if x0 != x => {
            let slope = (y1 - y0) / (x1 - x0);
            let y = slope * (x - x0) + y0;
            if y.is_nan() {
                let y = slope * (x - x1) + y1;
                if y.is_nan() && y0 == y1 {
                    y0
                } else {
                    y
                }
            } else {
                y
            }
        }
        (_, _, Some(&y0), _) => y0,
        _ => f64::NAN,
    }
}

/// AP of detections ranked by decreasing score: `tp[i]` says whether the i-th is a true
/// positive; `num_positives` is the number of ground-truth objects. 0 when nothing is a true
/// positive (av2 returns 0 there), NaN when there is no ground truth.
pub fn average_precision(tp: &[bool], num_positives: usize) -> f64 {
    if num_positives == 0 {
        return f64::NAN;
    }
    if !tp.iter().any(|t| *t) {
        return 0.0;
    }
    let (mut ctp, mut cfp) = (0.0f64, 0.0f64);
    let mut precision = Vec::with_capacity(tp.len());
    let mut recall = Vec::with_capacity(tp.len());
    for &t in tp {
        if t {
            ctp += 1.0;
        } else {
            cfp += 1.0;
        }
        precision.push(ctp / (cfp + ctp));
        recall.push(ctp / num_positives as f64);
    }
    let step = 1.0 / (NUM_RECALL_SAMPLES - 1) as f64;
    let sum: f64 = (0..NUM_RECALL_SAMPLES)
        .map(|i| {
            let r = if i + 1 == NUM_RECALL_SAMPLES {
                1.0
            } else {
                i as f64 * step
            };
            interp(r, &recall, &precision, 0.0)
        })
        .sum();
    sum / NUM_RECALL_SAMPLES as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interp_like_numpy() {
        let xp = [0.1, 0.1, 0.5, 1.0];
        let fp = [1.0, 0.5, 0.5, 0.25];
        assert_eq!(interp(0.0, &xp, &fp, 0.0), 1.0); // left of the range: fp[0]
        assert_eq!(interp(0.1, &xp, &fp, 0.0), 0.5); // duplicate xp: the last one wins
        assert!((interp(0.75, &xp, &fp, 0.0) - 0.375).abs() < 1e-15);
        assert_eq!(interp(1.0, &xp, &fp, 0.0), 0.25);
        assert_eq!(interp(1.5, &xp[..3], &fp[..3], 0.0), 0.0);
    }

    #[test]
    fn perfect_and_half_ranking() {
        // Two positives found first: precision 1 at every recall.
        assert!((average_precision(&[true, true], 2) - 1.0).abs() < 1e-12);
        // A trailing false positive still counts at recall 1 (numpy takes the last of equal
        // recalls): (100 + 2/3) / 101.
        let ap = average_precision(&[true, true, false], 2);
        assert!((ap - (100.0 + 2.0 / 3.0) / 101.0).abs() < 1e-12);
        // One of two positives, found first: precision 1 below recall 0.5 (50 samples), the
        // last precision (0.5) at exactly 0.5, and 0 beyond: 50.5 / 101 as numpy gives.
        assert!((average_precision(&[true, false], 2) - 0.5).abs() < 1e-12);
        assert_eq!(average_precision(&[false], 3), 0.0);
        assert!(average_precision(&[true], 0).is_nan());
    }
}
