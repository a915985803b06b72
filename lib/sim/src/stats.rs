//! Detector statistics: how a detector's output compares with ground truth, per class. The same
//! measurement runs on real detections (KITTI) and on simulated ones, so the two can be compared
//! figure by figure.

use std::collections::BTreeMap;

use ppt_geometry::{angle_diff, Box3, Detection, ObjectClass};
use serde::Serialize;

/// One frame to measure: ground truth and detections, both in `base_link`.
#[derive(Debug, Clone, Default)]
pub struct StatsFrame {
    /// Ground-truth boxes with their classes.
    pub ground_truth: Vec<(ObjectClass, Box3)>,
    /// The detector's output.
    pub detections: Vec<Detection>,
}

/// Where and how to measure.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StatsConfig {
    /// Evaluated field of view centred on base_link +x, degrees.
    pub fov_deg: f64,
    /// Evaluated BEV range, m.
    pub max_range_m: f64,
    /// Edges of the range bins for per-range figures, m (ascending).
    pub range_bins: Vec<f64>,
}

impl Default for StatsConfig {
    fn default() -> Self {
        Self {
            fov_deg: 360.0,
            max_range_m: 80.0,
            range_bins: vec![0.0, 10.0, 20.0, 30.0, 40.0, 60.0, 80.0],
        }
    }
}

impl StatsConfig {
    /// The region KITTI labels cover: the left colour camera's field of view (about 81 degrees),
    /// out to 70 m.
    pub fn kitti_camera() -> Self {
        Self {
            fov_deg: 80.0,
            max_range_m: 70.0,
            range_bins: vec![0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 70.0],
        }
    }

    fn contains(&self, b: &Box3) -> bool {
        let range = b.center.x.hypot(b.center.y);
        range <= self.max_range_m
            && b.center.y.atan2(b.center.x).abs().to_degrees() <= self.fov_deg / 2.0
    }
}

/// BEV centre distance within which a detection can match a ground-truth object of `class`.
pub fn match_radius(class: ObjectClass) -> f64 {
    match class {
        ObjectClass::Pedestrian => 1.0,
        ObjectClass::Bicycle | ObjectClass::Motorcycle => 1.5,
        _ => 2.0,
    }
}

/// Summary of a set of values.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Summary {
    /// Number of values.
    pub n: usize,
    /// Mean (NaN when empty).
    pub mean: f64,
    /// 10th percentile.
    pub p10: f64,
    /// Median.
    pub p50: f64,
    /// 90th percentile.
    pub p90: f64,
}

impl Summary {
    /// Summarises `values` (order does not matter).
    pub fn of(mut values: Vec<f64>) -> Self {
        values.sort_unstable_by(f64::total_cmp);
        let n = values.len();
        if n == 0 {
            return Self {
                n,
                mean: f64::NAN,
                p10: f64::NAN,
                p50: f64::NAN,
                p90: f64::NAN,
            };
        }
        let q = |p: f64| {
            let pos = p * (n - 1) as f64;
            let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
            let (a, b) = (values[lo], values[hi.min(n - 1)]);
            a + (b - a) * (pos - lo as f64)
        };
        Self {
            n,
            mean: values.iter().sum::<f64>() / n as f64,
            p10: q(0.1),
            p50: q(0.5),
            p90: q(0.9),
        }
    }
}

/// Figures of one range bin.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RangeBin {
    /// Lower edge, m.
    pub lo: f64,
    /// Upper edge, m.
    pub hi: f64,
    /// Ground-truth objects in the bin.
    pub gt: usize,
    /// Recall in the bin.
    pub recall: f64,
    /// Position error of the bin's true positives.
    pub pos_err: Summary,
}

/// Figures of one class.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClassStats {
    /// The class.
    pub class: ObjectClass,
    /// Ground-truth objects in the evaluated region.
    pub gt: usize,
    /// Detections in the evaluated region (not counting those matched to objects outside it).
    pub detections: usize,
    /// Matched pairs.
    pub tp: usize,
    /// Unmatched detections in the region.
    pub fp: usize,
    /// tp / gt.
    pub recall: f64,
    /// tp / (tp + fp).
    pub precision: f64,
    /// fp / frames.
    pub fp_per_frame: f64,
    /// BEV centre distance of true positives, m.
    pub pos_err: Summary,
    /// Per-range recall and position error.
    pub by_range: Vec<RangeBin>,
    /// Absolute yaw error of true positives that are not flips, degrees.
    pub yaw_err_deg: Summary,
    /// Fraction of true positives whose heading is off by more than 90 degrees.
    pub flip_rate: f64,
    /// Mean absolute error of length, width and height, m.
    pub size_err: [f64; 3],
    /// Scores of true positives.
    pub score_tp: Summary,
    /// Scores of false positives.
    pub score_fp: Summary,
}

/// Figures of a whole run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DetectorStats {
    /// Frames measured.
    pub frames: usize,
    /// The region and bins used.
    pub config: StatsConfig,
    /// Per class, in class order.
    pub classes: Vec<ClassStats>,
}

impl DetectorStats {
    /// The figures of `class`, if it occurred.
    pub fn class(&self, class: ObjectClass) -> Option<&ClassStats> {
        self.classes.iter().find(|c| c.class == class)
    }
}

#[derive(Default)]
struct Acc {
    gt: usize,
    fp: usize,
    tp: usize,
    detections: usize,
    pos: Vec<f64>,
    bins: Vec<(usize, Vec<f64>)>,
    yaw: Vec<f64>,
    flips: usize,
    size: [f64; 3],
    score_tp: Vec<f64>,
    score_fp: Vec<f64>,
}

fn ratio(a: usize, b: usize) -> f64 {
    if b == 0 {
        f64::NAN
    } else {
        a as f64 / b as f64
    }
}

/// Greedy matching by BEV centre distance within `radius`: closest pairs first.
/// Returns, per ground-truth index, the matched detection index.
fn greedy_match(gt: &[&Box3], det: &[&Detection], radius: f64) -> Vec<Option<usize>> {
    let mut pairs = Vec::new();
    for (i, g) in gt.iter().enumerate() {
        for (j, d) in det.iter().enumerate() {
            let dist = (g.center.x - d.bbox.center.x).hypot(g.center.y - d.bbox.center.y);
            if dist <= radius {
                pairs.push((dist, i, j));
            }
        }
    }
    pairs.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let mut gt_match = vec![None; gt.len()];
    let mut det_used = vec![false; det.len()];
    for (_, i, j) in pairs {
        if gt_match[i].is_none() && !det_used[j] {
            gt_match[i] = Some(j);
            det_used[j] = true;
        }
    }
    gt_match
}

/// Measures a detector over `frames`, per class.
///
/// Ground truth and detections of the same class are matched by BEV centre distance
/// ([`match_radius`]) over the whole frame; recall counts ground truth inside the region of
/// `config`, false positives count unmatched detections inside it, and detections matched to
/// objects outside the region are ignored.
pub fn detector_stats<'a>(
    frames: impl IntoIterator<Item = &'a StatsFrame>,
    config: &StatsConfig,
) -> DetectorStats {
    let mut acc: BTreeMap<ObjectClass, Acc> = BTreeMap::new();
    let nbins = config.range_bins.len().saturating_sub(1);
    let bin_of = |r: f64| {
        config
            .range_bins
            .windows(2)
            .position(|w| r >= w[0] && r < w[1])
    };
    let mut count = 0usize;
    for frame in frames {
        count += 1;
        let mut classes: Vec<ObjectClass> = frame
            .ground_truth
            .iter()
            .map(|g| g.0)
            .chain(frame.detections.iter().map(|d| d.class))
            .collect();
        classes.sort_unstable();
        classes.dedup();
        for class in classes {
            let gt: Vec<&Box3> = frame
                .ground_truth
                .iter()
                .filter(|g| g.0 == class)
                .map(|g| &g.1)
                .collect();
            let det: Vec<&Detection> = frame
                .detections
                .iter()
                .filter(|d| d.class == class)
                .collect();
            let m = greedy_match(&gt, &det, match_radius(class));
            let a = acc.entry(class).or_insert_with(|| Acc {
                bins: vec![(0, Vec::new()); nbins],
                ..Acc::default()
            });
            let mut det_matched = vec![false; det.len()];
            for (g, mj) in gt.iter().zip(&m) {
                if let Some(j) = mj {
                    det_matched[*j] = true;
                }
                if !config.contains(g) {
                    continue;
                }
                a.gt += 1;
                let range = g.center.x.hypot(g.center.y);
                let bin = bin_of(range);
                if let Some(b) = bin.and_then(|b| a.bins.get_mut(b)) {
                    b.0 += 1;
                }
                let Some(d) = mj.and_then(|j| det.get(j)) else {
                    continue;
                };
                a.tp += 1;
                a.detections += 1;
                let err = (g.center.x - d.bbox.center.x).hypot(g.center.y - d.bbox.center.y);
                a.pos.push(err);
                if let Some(b) = bin.and_then(|b| a.bins.get_mut(b)) {
                    b.1.push(err);
                }
                let yaw = angle_diff(d.bbox.yaw, g.yaw).abs();
                if yaw > std::f64::consts::FRAC_PI_2 {
                    a.flips += 1;
                } else {
                    a.yaw.push(yaw.to_degrees());
                }
                for (k, s) in a.size.iter_mut().enumerate() {
                    *s += (d.bbox.size[k] - g.size[k]).abs();
                }
                a.score_tp.push(d.score);
            }
            for (d, matched) in det.iter().zip(det_matched) {
                if !matched && config.contains(&d.bbox) {
                    a.fp += 1;
                    a.detections += 1;
                    a.score_fp.push(d.score);
                }
            }
        }
    }
    let classes = acc
        .into_iter()
        .map(|(class, a)| ClassStats {
            class,
            gt: a.gt,
            detections: a.detections,
            tp: a.tp,
            fp: a.fp,
            recall: ratio(a.tp, a.gt),
            precision: ratio(a.tp, a.tp + a.fp),
            fp_per_frame: ratio(a.fp, count),
            pos_err: Summary::of(a.pos),
            by_range: config
                .range_bins
                .windows(2)
                .zip(a.bins)
                .map(|(w, (gt, errs))| RangeBin {
                    lo: w[0],
                    hi: w[1],
                    gt,
                    recall: ratio(errs.len(), gt),
                    pos_err: Summary::of(errs),
                })
                .collect(),
            yaw_err_deg: Summary::of(a.yaw),
            flip_rate: ratio(a.flips, a.tp),
            size_err: a.size.map(|s| s / a.tp.max(1) as f64),
            score_tp: Summary::of(a.score_tp),
            score_fp: Summary::of(a.score_fp),
        })
        .collect();
    DetectorStats {
        frames: count,
        config: config.clone(),
        classes,
    }
}

/// A plain-text table of the figures, one row per class, then per-range rows.
pub fn format_table(stats: &DetectorStats) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "frames: {}  region: fov {:.0} deg, range {:.0} m",
        stats.frames, stats.config.fov_deg, stats.config.max_range_m
    );
    let _ = writeln!(
        s,
        "{:<11} {:>6} {:>6} {:>7} {:>6} {:>7} {:>8} {:>8} {:>8} {:>6} {:>17} {:>12} {:>12}",
        "class",
        "gt",
        "tp",
        "recall",
        "prec",
        "fp/frm",
        "pos_mean",
        "pos_med",
        "yaw_med",
        "flip",
        "size_err l/w/h",
        "score_tp",
        "score_fp"
    );
    for c in &stats.classes {
        let _ = writeln!(
            s,
            "{:<11} {:>6} {:>6} {:>7.3} {:>6.3} {:>7.3} {:>8.3} {:>8.3} {:>8.2} {:>6.3} {:>5.2}/{:>5.2}/{:>5.2} {:>5.2}±{:<6.2} {:>5.2}±{:<6.2}",
            c.class.name(),
            c.gt,
            c.tp,
            c.recall,
            c.precision,
            c.fp_per_frame,
            c.pos_err.mean,
            c.pos_err.p50,
            c.yaw_err_deg.p50,
            c.flip_rate,
            c.size_err[0],
            c.size_err[1],
            c.size_err[2],
            c.score_tp.p50,
            (c.score_tp.p90 - c.score_tp.p10) / 2.0,
            c.score_fp.p50,
            (c.score_fp.p90 - c.score_fp.p10) / 2.0,
        );
    }
    let _ = writeln!(
        s,
        "\nper range bin: gt / recall / median position error (m)"
    );
    for c in &stats.classes {
        let _ = write!(s, "{:<11}", c.class.name());
        for b in &c.by_range {
            let _ = write!(
                s,
                " [{:>3.0}-{:<3.0}) {:>5} {:>5.2} {:>5.2} ",
                b.lo, b.hi, b.gt, b.recall, b.pos_err.p50
            );
        }
        let _ = writeln!(s);
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Vector3};

    fn b(x: f64, y: f64, yaw: f64) -> Box3 {
        Box3::new(Point3::new(x, y, 0.8), Vector3::new(4.0, 2.0, 1.5), yaw)
    }

    #[test]
    fn counts_matches_misses_flips_and_false_positives() {
        let frame = StatsFrame {
            ground_truth: vec![
                (ObjectClass::Car, b(10.0, 0.0, 0.0)),
                (ObjectClass::Car, b(20.0, 5.0, 0.0)),
                (ObjectClass::Car, b(30.0, -5.0, 0.0)),
                // Behind the evaluated 90-degree field of view: neither counted nor an FP source.
                (ObjectClass::Car, b(-10.0, 0.0, 0.0)),
            ],
            detections: vec![
                Detection {
                    bbox: b(10.3, 0.4, 0.1),
                    class: ObjectClass::Car,
                    score: 9.0,
                },
                Detection {
                    bbox: b(20.0, 5.0, 3.0),
                    class: ObjectClass::Car,
                    score: 8.0,
                },
                Detection {
                    bbox: b(40.0, 10.0, 0.0),
                    class: ObjectClass::Car,
                    score: 1.0,
                },
                Detection {
                    bbox: b(-10.2, 0.0, 0.0),
                    class: ObjectClass::Car,
                    score: 7.0,
                },
                // Wrong class: cannot match the car at 30 m.
                Detection {
                    bbox: b(30.0, -5.0, 0.0),
                    class: ObjectClass::Pedestrian,
                    score: 2.0,
                },
            ],
        };
        let config = StatsConfig {
            fov_deg: 90.0,
            ..StatsConfig::default()
        };
        let s = detector_stats([&frame, &frame], &config);
        let car = s.class(ObjectClass::Car).unwrap();
        assert_eq!((car.gt, car.tp, car.fp), (6, 4, 2));
        assert!((car.recall - 4.0 / 6.0).abs() < 1e-12);
        assert!((car.fp_per_frame - 1.0).abs() < 1e-12);
        assert!((car.flip_rate - 0.5).abs() < 1e-12);
        assert!((car.pos_err.p50 - 0.25).abs() < 1e-12);
        assert!((car.yaw_err_deg.p50 - 0.1f64.to_degrees()).abs() < 1e-9);
        let ped = s.class(ObjectClass::Pedestrian).unwrap();
        assert_eq!((ped.gt, ped.fp), (0, 2));
        assert_eq!(car.by_range[0].gt, 0);
        assert_eq!(car.by_range[1].gt, 2);
        assert!((car.by_range[1].recall - 1.0).abs() < 1e-12);
    }
}

/// One figure of a class in a reference measurement and a candidate one.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FigureComparison {
    /// The class.
    pub class: ObjectClass,
    /// Figure name (`recall`, `fp_per_frame`, `pos_err_mean`, ...).
    pub figure: &'static str,
    /// Value in the reference (e.g. real data).
    pub reference: f64,
    /// Value in the candidate (e.g. simulation).
    pub candidate: f64,
    /// (candidate - reference) / reference.
    pub relative_diff: f64,
}

fn figures(c: &ClassStats) -> [(&'static str, f64); 10] {
    [
        ("recall", c.recall),
        ("fp_per_frame", c.fp_per_frame),
        ("pos_err_mean", c.pos_err.mean),
        ("pos_err_median", c.pos_err.p50),
        ("yaw_err_median", c.yaw_err_deg.p50),
        ("flip_rate", c.flip_rate),
        ("size_err_l", c.size_err[0]),
        ("size_err_w", c.size_err[1]),
        ("size_err_h", c.size_err[2]),
        ("precision", c.precision),
    ]
}

/// Compares the headline figures of `classes` between two measurements (a class missing from
/// the candidate compares as NaN, which fails any tolerance).
pub fn compare_stats(
    reference: &DetectorStats,
    candidate: &DetectorStats,
    classes: &[ObjectClass],
) -> Vec<FigureComparison> {
    let mut out = Vec::new();
    for &class in classes {
        let Some(r) = reference.class(class) else {
            continue;
        };
        let cand = candidate.class(class).map(figures);
        for (k, (figure, rv)) in figures(r).into_iter().enumerate() {
            let cv = cand.and_then(|c| c.get(k).map(|f| f.1)).unwrap_or(f64::NAN);
            out.push(FigureComparison {
                class,
                figure,
                reference: rv,
                candidate: cv,
                relative_diff: (cv - rv) / rv,
            });
        }
    }
    out
}
