//! Detector score calibration: what a detection source's scores mean.
//!
//! Detectors report scores in their own units (PointRCNN: raw logits, about -5 to 15; CenterPoint
//! and most others: values in [0, 1] that are not probabilities either). A [`DetectorCalibration`]
//! maps, per class, a raw score (and the detection's horizontal range from the sensor, where the
//! detector's confidence falls with range) to the probability that the detection is a true
//! positive, so that one tracker configuration in probability units serves every detector.
//!
//! Calibrations live in the detector's profile (`profiles/detectors/NAME.toml`, the same file the
//! simulator reads), under `[calibration.CLASS]` tables, and are fitted from labelled data by
//! `ppt calibrate` ([`fit_logistic`], [`fit_isotonic`]; quality in [`reliability`]). A profile
//! may also hold `[tracking.CLASS]` tables ([`TrackingAdjustment`]): what a detector needs from
//! the tracker that the calibration of single detections does not capture, set by hand and
//! measured (docs/tracker.md).

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::{Matrix3, Vector3};
use ppt_geometry::{Box3, Detection, ObjectClass};
use serde::{Deserialize, Serialize};

use crate::iou::iou_3d;

/// Probabilities are kept in `[PROB_EPS, 1 - PROB_EPS]` so that their log-odds stay finite.
pub const PROB_EPS: f64 = 1e-9;

/// The shipped detector profiles (`profiles/detectors/NAME.toml`) by name, with their text.
pub const BUILTIN_DETECTORS: [(&str, &str); 5] = [
    (
        "lidar_good",
        include_str!("../../../profiles/detectors/lidar_good.toml"),
    ),
    (
        "lidar_medium",
        include_str!("../../../profiles/detectors/lidar_medium.toml"),
    ),
    (
        "camera_poor",
        include_str!("../../../profiles/detectors/camera_poor.toml"),
    ),
    (
        "radar_noisy",
        include_str!("../../../profiles/detectors/radar_noisy.toml"),
    ),
    (
        "pointrcnn_kitti",
        include_str!("../../../profiles/detectors/pointrcnn_kitti.toml"),
    ),
];

/// Why a calibration could not be read or used.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    /// The profile file could not be read.
    #[error("reading detector profile {path}")]
    Io {
        /// File that failed.
        path: String,
        /// Underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The TOML did not parse.
    #[error("parsing detector profile {origin}")]
    Parse {
        /// File name.
        origin: String,
        /// Underlying error.
        #[source]
        source: Box<toml::de::Error>,
    },
    /// A name given as `--detector` is neither a shipped profile nor a file.
    #[error(
        "unknown detector {0:?}: neither a shipped profile ({names}) nor a file",
        names = builtin_detector_names()
    )]
    UnknownDetector(String),
    /// The profile has no `[calibration]` table.
    #[error("{origin}: no [calibration] table (fit one with `ppt calibrate`)")]
    Missing {
        /// File name.
        origin: String,
    },
    /// A value is wrong; `key` names it (`calibration.car.bias`, ...).
    #[error("{origin}: {key}: {what}")]
    Invalid {
        /// File name.
        origin: String,
        /// The offending key.
        key: String,
        /// What is wrong.
        what: String,
    },
}

/// The shipped profile names, comma-separated.
pub fn builtin_detector_names() -> String {
    BUILTIN_DETECTORS.map(|(n, _)| n).join(", ")
}

/// How one class's raw scores map to the probability of a true positive.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "method", rename_all = "snake_case", deny_unknown_fields)]
pub enum Calibration {
    /// The scores already are probabilities (clamped into [0, 1]).
    Identity,
    /// Platt scaling with a range term:
    /// `p = 1 / (1 + exp(-(score_weight * score + range_weight_per_m * range + bias)))`.
    Logistic {
        /// Weight of the raw score.
        score_weight: f64,
        /// Weight of the horizontal range from the sensor, per metre (0 when the detector's
        /// confidence does not depend on range, or the range is unknown).
        range_weight_per_m: f64,
        /// Constant term.
        bias: f64,
    },
    /// Isotonic regression: a non-decreasing table, interpolated linearly between its points and
    /// held constant beyond them.
    Isotonic {
        /// Raw scores, strictly increasing.
        scores: Vec<f64>,
        /// Probability at each score, non-decreasing, in [0, 1].
        probabilities: Vec<f64>,
    },
}

impl Calibration {
    /// The probability of a true positive for a detection with raw `score` at `range_m` metres
    /// (horizontal) from the sensor; without a range (`None`) a logistic calibration's range term
    /// is left out. Always in `[PROB_EPS, 1 - PROB_EPS]`; NaN only for a NaN score.
    pub fn probability(&self, score: f64, range_m: Option<f64>) -> f64 {
        let p = match self {
            Self::Identity => score,
            Self::Logistic {
                score_weight,
                range_weight_per_m,
                bias,
            } => sigmoid(score_weight * score + range_weight_per_m * range_m.unwrap_or(0.0) + bias),
            Self::Isotonic {
                scores,
                probabilities,
            } => interpolate(scores, probabilities, score),
        };
        if p.is_nan() {
            p
        } else {
            p.clamp(PROB_EPS, 1.0 - PROB_EPS)
        }
    }

    /// Checks the parameters; `key` is the table's name for errors.
    fn validate(&self, key: &str) -> Result<(), (String, String)> {
        match self {
            Self::Identity => Ok(()),
            Self::Logistic {
                score_weight,
                range_weight_per_m,
                bias,
            } => {
                for (name, v) in [
                    ("score_weight", score_weight),
                    ("range_weight_per_m", range_weight_per_m),
                    ("bias", bias),
                ] {
                    if !v.is_finite() {
                        return Err((format!("{key}.{name}"), format!("must be finite, is {v}")));
                    }
                }
                if *score_weight <= 0.0 {
                    return Err((
                        format!("{key}.score_weight"),
                        "must be positive (a higher score must mean a likelier object)".into(),
                    ));
                }
                Ok(())
            }
            Self::Isotonic {
                scores,
                probabilities,
            } => {
                if scores.is_empty() || scores.len() != probabilities.len() {
                    return Err((
                        format!("{key}.scores"),
                        format!(
                            "needs as many entries as probabilities, at least one ({} and {})",
                            scores.len(),
                            probabilities.len()
                        ),
                    ));
                }
                if let Some(i) = scores.iter().position(|v| !v.is_finite()) {
                    return Err((format!("{key}.scores"), format!("entry {i} is not finite")));
                }
                if let Some(i) = probabilities.iter().position(|v| !(0.0..=1.0).contains(v)) {
                    return Err((
                        format!("{key}.probabilities"),
                        format!("entry {i} is not in [0, 1]"),
                    ));
                }
                if let Some(i) = scores.windows(2).position(|w| w[1] <= w[0]) {
                    return Err((
                        format!("{key}.scores"),
                        format!("not strictly increasing at entry {}", i + 1),
                    ));
                }
                if let Some(i) = probabilities.windows(2).position(|w| w[1] < w[0]) {
                    return Err((
                        format!("{key}.probabilities"),
                        format!("not monotonic: decreases at entry {}", i + 1),
                    ));
                }
                Ok(())
            }
        }
    }
}

/// The logistic function.
pub fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

/// Log-odds of a probability, clamped into `[PROB_EPS, 1 - PROB_EPS]` first.
pub fn log_odds(p: f64) -> f64 {
    let p = p.clamp(PROB_EPS, 1.0 - PROB_EPS);
    (p / (1.0 - p)).ln()
}

/// Linear interpolation in a table sorted by `xs`, constant beyond its ends.
fn interpolate(xs: &[f64], ys: &[f64], x: f64) -> f64 {
    if x.is_nan() {
        return f64::NAN;
    }
    let i = xs.partition_point(|&v| v <= x);
    match (
        i.checked_sub(1).and_then(|j| xs.get(j).zip(ys.get(j))),
        xs.get(i).zip(ys.get(i)),
    ) {
        (Some((&x0, &y0)), Some((&x1, &y1))) => y0 + (y1 - y0) * (x - x0) / (x1 - x0),
        (Some((_, &y0)), None) => y0,
        (None, Some((_, &y1))) => y1,
        (None, None) => f64::NAN,
    }
}

/// A detector's tracking adjustments for one class (`[tracking.CLASS]` of its profile): rules
/// for what the tracker should do with its detections beyond their calibrated probability.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrackingAdjustment {
    /// Log-odds added to each detection per metre of horizontal range from the sensor (needs the
    /// sensor position): for a detector whose far tracks are real more often than its far
    /// detections' calibrated probabilities say. 0: none.
    #[serde(default)]
    pub range_log_odds_per_m: f64,
    /// Replaces the tracker configuration's `confirm_min_probability` for this detector's
    /// detections of the class ([`crate::score::confirmed`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub confirm_min_probability: Option<f64>,
}

impl TrackingAdjustment {
    fn validate(&self, key: &str) -> Result<(), (String, String)> {
        if !self.range_log_odds_per_m.is_finite() {
            return Err((
                format!("{key}.range_log_odds_per_m"),
                "must be finite".into(),
            ));
        }
        if self
            .confirm_min_probability
            .is_some_and(|p| !(0.0..1.0).contains(&p))
        {
            return Err((
                format!("{key}.confirm_min_probability"),
                "must be in [0, 1)".into(),
            ));
        }
        Ok(())
    }
}

/// A detection source's score semantics: a calibration per class, plus the tracking
/// adjustments its profile declares.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DetectorCalibration {
    /// Profile name (file stem or shipped name), for logs and provenance.
    pub name: String,
    /// Per-class calibrations.
    pub classes: BTreeMap<ObjectClass, Calibration>,
    /// For classes without their own entry (`[calibration.default]`); without it, detections of
    /// such classes cannot be used (the tracker drops and counts them).
    pub default: Option<Calibration>,
    /// Per-class tracking adjustments (`[tracking.CLASS]`; `[tracking.default]` for the classes
    /// not listed, none without it).
    pub tracking: BTreeMap<ObjectClass, TrackingAdjustment>,
    /// The adjustment of classes without their own (`[tracking.default]`).
    pub tracking_default: TrackingAdjustment,
}

impl DetectorCalibration {
    /// The documented default for a source without a profile: scores are taken to be
    /// probabilities already, for every class. Callers warn when they fall back to it.
    pub fn assume_probabilities() -> Self {
        Self {
            name: "scores-as-probabilities".into(),
            classes: BTreeMap::new(),
            default: Some(Calibration::Identity),
            tracking: BTreeMap::new(),
            tracking_default: TrackingAdjustment::default(),
        }
    }

    /// True for [`DetectorCalibration::assume_probabilities`].
    pub fn is_assumed(&self) -> bool {
        self.classes.is_empty() && self.default == Some(Calibration::Identity)
    }

    /// The calibration used for `class`, if any.
    pub fn for_class(&self, class: ObjectClass) -> Option<&Calibration> {
        self.classes.get(&class).or(self.default.as_ref())
    }

    /// The tracking adjustment of `class` (its own, else `[tracking.default]`).
    pub fn tracking_for(&self, class: ObjectClass) -> TrackingAdjustment {
        self.tracking
            .get(&class)
            .copied()
            .unwrap_or(self.tracking_default)
    }

    /// A shipped profile by name, or a profile file when `name_or_path` is not one.
    pub fn resolve(name_or_path: &str) -> Result<Self, CalibrationError> {
        if let Some((name, text)) = BUILTIN_DETECTORS.iter().find(|(n, _)| *n == name_or_path) {
            return Self::from_profile_str(text, name, &format!("profiles/detectors/{name}.toml"));
        }
        let path = Path::new(name_or_path);
        if path.is_file() {
            return Self::from_file(path);
        }
        Err(CalibrationError::UnknownDetector(name_or_path.to_string()))
    }

    /// Reads the `[calibration]` tables of a profile file.
    pub fn from_file(path: &Path) -> Result<Self, CalibrationError> {
        let text = std::fs::read_to_string(path).map_err(|source| CalibrationError::Io {
            path: path.display().to_string(),
            source,
        })?;
        let name = path
            .file_stem()
            .map_or_else(|| "detector".into(), |s| s.to_string_lossy().into_owned());
        Self::from_profile_str(&text, &name, &path.display().to_string())
    }

    /// Parses the `[calibration]` tables of a profile's text (other keys, the simulator's, are
    /// not read here); `origin` names the file in errors.
    pub fn from_profile_str(
        text: &str,
        name: &str,
        origin: &str,
    ) -> Result<Self, CalibrationError> {
        let mut table: toml::Table = toml::from_str(text).map_err(|e| CalibrationError::Parse {
            origin: origin.to_string(),
            source: Box::new(e),
        })?;
        let Some(section) = table.remove("calibration") else {
            return Err(CalibrationError::Missing {
                origin: origin.to_string(),
            });
        };
        let invalid = |key: String, what: String| CalibrationError::Invalid {
            origin: origin.to_string(),
            key,
            what,
        };
        let toml::Value::Table(section) = section else {
            return Err(invalid("calibration".into(), "must be a table".into()));
        };
        let mut out = Self {
            name: name.to_string(),
            classes: BTreeMap::new(),
            default: None,
            tracking: BTreeMap::new(),
            tracking_default: TrackingAdjustment::default(),
        };
        let class_of = |key: &str, class: &str| {
            toml::Value::String(class.to_string())
                .try_into::<ObjectClass>()
                .map_err(|_| invalid(key.to_string(), format!("unknown class {class:?}")))
        };
        if let Some(tracking) = table.remove("tracking") {
            let toml::Value::Table(tracking) = tracking else {
                return Err(invalid("tracking".into(), "must be a table".into()));
            };
            for (class, value) in tracking {
                let key = format!("tracking.{class}");
                let adj: TrackingAdjustment = value
                    .try_into()
                    .map_err(|e: toml::de::Error| invalid(key.clone(), e.message().to_string()))?;
                adj.validate(&key).map_err(|(k, w)| invalid(k, w))?;
                if class == "default" {
                    out.tracking_default = adj;
                } else {
                    out.tracking.insert(class_of(&key, &class)?, adj);
                }
            }
        }
        for (class, value) in section {
            let key = format!("calibration.{class}");
            let cal: Calibration = value
                .try_into()
                .map_err(|e: toml::de::Error| invalid(key.clone(), e.message().to_string()))?;
            cal.validate(&key).map_err(|(k, w)| invalid(k, w))?;
            if class == "default" {
                out.default = Some(cal);
            } else {
                out.classes.insert(class_of(&key, &class)?, cal);
            }
        }
        Ok(out)
    }

    /// The `[calibration.*]` tables as TOML text (what `ppt calibrate` writes; the tracking
    /// adjustments are not part of it).
    pub fn to_toml(&self) -> String {
        let mut root = toml::Table::new();
        let mut section = toml::Table::new();
        let entries = self
            .classes
            .iter()
            .map(|(c, cal)| (c.name().to_string(), cal))
            .chain(self.default.iter().map(|cal| ("default".to_string(), cal)));
        for (key, cal) in entries {
            if let Ok(toml::Value::Table(t)) = toml::Value::try_from(cal) {
                section.insert(key, toml::Value::Table(t));
            }
        }
        root.insert("calibration".into(), toml::Value::Table(section));
        toml::to_string(&root).unwrap_or_default()
    }
}

/// One labelled detection for fitting: its raw score, horizontal range and whether it matched a
/// ground-truth object of its class.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrationSample {
    /// Raw detector score.
    pub score: f64,
    /// Horizontal range from the sensor, metres.
    pub range_m: f64,
    /// True positive.
    pub tp: bool,
}

/// A ground-truth object for [`label_detections`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LabelBox {
    /// Class.
    pub class: ObjectClass,
    /// Box, in the frame of the detections.
    pub bbox: Box3,
    /// Matches to it are neither true nor false positives (the sample is left out): KITTI's
    /// DontCare-like and neighbouring-class objects.
    pub ignore: bool,
}

/// Labels one frame's detections (boxes with the sensor at `sensor_xy` in their frame): in order
/// of falling score, each detection takes the unmatched ground-truth object of its class with the
/// highest 3D IoU of at least `min_iou` (one object per detection, as detection AP does). A
/// detection on an ignored object gives no sample; non-finite detections give none either.
pub fn label_detections(
    detections: &[Detection],
    gt: &[LabelBox],
    sensor_xy: [f64; 2],
    min_iou: f64,
) -> Vec<(ObjectClass, CalibrationSample)> {
    let mut order: Vec<&Detection> = detections
        .iter()
        .filter(|d| d.score.is_finite() && d.bbox.validate().is_ok())
        .collect();
    order.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut taken = vec![false; gt.len()];
    let mut out = Vec::with_capacity(order.len());
    for d in order {
        let best = gt
            .iter()
            .enumerate()
            .filter(|(i, g)| g.class == d.class && !taken.get(*i).copied().unwrap_or(true))
            .map(|(i, g)| (i, iou_3d(&d.bbox, &g.bbox)))
            .filter(|(_, iou)| *iou >= min_iou)
            .max_by(|a, b| a.1.total_cmp(&b.1));
        let range_m = (d.bbox.center.x - sensor_xy[0]).hypot(d.bbox.center.y - sensor_xy[1]);
        let tp = match best {
            Some((i, _)) => {
                if let Some(t) = taken.get_mut(i) {
                    *t = true;
                }
                if gt.get(i).is_some_and(|g| g.ignore) {
                    continue;
                }
                true
            }
            None => false,
        };
        out.push((
            d.class,
            CalibrationSample {
                score: d.score,
                range_m,
                tp,
            },
        ));
    }
    out
}

/// Fits Platt scaling with a range term by Newton's method on the log-likelihood, with Platt's
/// smoothed targets (`(n+ + 1) / (n+ + 2)` and `1 / (n- + 2)`) so that separable data still give
/// finite weights. `use_range` false fits the score alone. `None` with fewer than two samples or
/// only one label.
pub fn fit_logistic(samples: &[CalibrationSample], use_range: bool) -> Option<Calibration> {
    let n_pos = samples.iter().filter(|s| s.tp).count();
    let n_neg = samples.len() - n_pos;
    if n_pos == 0 || n_neg == 0 {
        return None;
    }
    let t_pos = (n_pos as f64 + 1.0) / (n_pos as f64 + 2.0);
    let t_neg = 1.0 / (n_neg as f64 + 2.0);
    // Standardised features for a well-conditioned Hessian.
    let stats = |f: &dyn Fn(&CalibrationSample) -> f64| {
        let n = samples.len() as f64;
        let mean = samples.iter().map(f).sum::<f64>() / n;
        let var = samples.iter().map(|s| (f(s) - mean).powi(2)).sum::<f64>() / n;
        (mean, var.sqrt().max(1e-9))
    };
    let (ms, ss) = stats(&|s| s.score);
    let (mr, sr) = if use_range {
        stats(&|s| s.range_m)
    } else {
        (0.0, 1.0)
    };
    let feature = |s: &CalibrationSample| {
        let r = if use_range {
            (s.range_m - mr) / sr
        } else {
            0.0
        };
        Vector3::new((s.score - ms) / ss, r, 1.0)
    };
    let ridge = 1e-6;
    let mut w = Vector3::zeros();
    for _ in 0..100 {
        let mut grad = Vector3::zeros();
        let mut hess = Matrix3::identity() * ridge;
        for s in samples {
            let x = feature(s);
            let p = sigmoid(w.dot(&x));
            let t = if s.tp { t_pos } else { t_neg };
            grad += x * (p - t);
            hess += x * x.transpose() * (p * (1.0 - p)).max(1e-12);
        }
        grad += w * ridge;
        if !use_range {
            // Keep the range weight at exactly 0.
            grad.y = 0.0;
            hess.row_mut(1).fill(0.0);
            hess.column_mut(1).fill(0.0);
            hess[(1, 1)] = 1.0;
        }
        let Some(step) = hess.lu().solve(&grad) else {
            break;
        };
        w -= step;
        if step.norm() < 1e-10 {
            break;
        }
    }
    let score_weight = w.x / ss;
    let range_weight_per_m = if use_range { w.y / sr } else { 0.0 };
    let bias = w.z - score_weight * ms - range_weight_per_m * mr;
    let cal = Calibration::Logistic {
        score_weight,
        range_weight_per_m,
        bias,
    };
    cal.validate("fit").ok().map(|_| cal)
}

/// Fits isotonic regression of the labels on the scores (pool adjacent violators), as a table of
/// at most `max_points` points (neighbouring blocks merged by weight beyond that). `None` without
/// samples.
pub fn fit_isotonic(samples: &[CalibrationSample], max_points: usize) -> Option<Calibration> {
    let mut sorted: Vec<(f64, f64)> = samples
        .iter()
        .filter(|s| s.score.is_finite())
        .map(|s| (s.score, if s.tp { 1.0 } else { 0.0 }))
        .collect();
    if sorted.is_empty() {
        return None;
    }
    sorted.sort_by(|a, b| a.0.total_cmp(&b.0));
    // Blocks of (weight, sum of scores, sum of labels); equal scores share a block.
    let mut blocks: Vec<(f64, f64, f64)> = Vec::new();
    for (s, y) in sorted {
        match blocks.last_mut() {
            Some(b) if b.1 / b.0 == s => {
                b.0 += 1.0;
                b.1 += s;
                b.2 += y;
            }
            _ => blocks.push((1.0, s, y)),
        }
        while blocks.len() >= 2 {
            let n = blocks.len();
            let (Some(&a), Some(&b)) = (blocks.get(n - 2), blocks.get(n - 1)) else {
                break;
            };
            if a.2 / a.0 <= b.2 / b.0 {
                break;
            }
            blocks.truncate(n - 2);
            blocks.push((a.0 + b.0, a.1 + b.1, a.2 + b.2));
        }
    }
    // Thin the table: merge the lightest adjacent pair until it fits (keeps monotonicity).
    while blocks.len() > max_points.max(2) {
        let Some(i) = (0..blocks.len() - 1).min_by(|&i, &j| {
            let w = |k: usize| {
                blocks.get(k).map_or(0.0, |b| b.0) + blocks.get(k + 1).map_or(0.0, |b| b.0)
            };
            w(i).total_cmp(&w(j))
        }) else {
            break;
        };
        let (Some(&a), Some(&b)) = (blocks.get(i), blocks.get(i + 1)) else {
            break;
        };
        blocks.splice(i..=i + 1, [(a.0 + b.0, a.1 + b.1, a.2 + b.2)]);
    }
    let cal = Calibration::Isotonic {
        scores: blocks.iter().map(|b| b.1 / b.0).collect(),
        probabilities: blocks.iter().map(|b| b.2 / b.0).collect(),
    };
    cal.validate("fit").ok().map(|_| cal)
}

/// One bin of a reliability table.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ReliabilityBin {
    /// Lower edge of the predicted-probability bin.
    pub lo: f64,
    /// Upper edge.
    pub hi: f64,
    /// Samples in the bin.
    pub count: usize,
    /// Mean predicted probability.
    pub predicted: f64,
    /// Share of true positives.
    pub observed: f64,
}

/// A reliability table and its expected calibration error.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Reliability {
    /// Equal-width bins over [0, 1]; empty bins included.
    pub bins: Vec<ReliabilityBin>,
    /// Expected calibration error: the count-weighted mean of |observed - predicted|.
    pub ece: f64,
    /// Samples.
    pub count: usize,
}

/// Reliability of `cal` on `samples` with `num_bins` equal-width bins.
pub fn reliability(
    cal: &Calibration,
    samples: &[CalibrationSample],
    num_bins: usize,
) -> Reliability {
    let predictions: Vec<(f64, bool)> = samples
        .iter()
        .map(|s| (cal.probability(s.score, Some(s.range_m)), s.tp))
        .collect();
    reliability_of(&predictions, num_bins)
}

/// Reliability of (predicted probability, true positive) pairs with `num_bins` equal-width bins;
/// NaN predictions are left out.
pub fn reliability_of(predictions: &[(f64, bool)], num_bins: usize) -> Reliability {
    let num_bins = num_bins.max(1);
    let mut acc = vec![(0usize, 0.0, 0.0); num_bins];
    for &(p, tp) in predictions {
        if p.is_nan() {
            continue;
        }
        let k = ((p.clamp(0.0, 1.0) * num_bins as f64) as usize).min(num_bins - 1);
        if let Some(a) = acc.get_mut(k) {
            a.0 += 1;
            a.1 += p;
            a.2 += if tp { 1.0 } else { 0.0 };
        }
    }
    let count: usize = acc.iter().map(|a| a.0).sum();
    let mut ece = 0.0;
    let bins = acc
        .iter()
        .enumerate()
        .map(|(k, &(n, sp, sy))| {
            let (predicted, observed) = if n > 0 {
                (sp / n as f64, sy / n as f64)
            } else {
                (0.0, 0.0)
            };
            if count > 0 {
                ece += n as f64 / count as f64 * (observed - predicted).abs();
            }
            ReliabilityBin {
                lo: k as f64 / num_bins as f64,
                hi: (k + 1) as f64 / num_bins as f64,
                count: n,
                predicted,
                observed,
            }
        })
        .collect();
    Reliability { bins, ece, count }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Vector3 as V3};

    fn sample(score: f64, range_m: f64, tp: bool) -> CalibrationSample {
        CalibrationSample { score, range_m, tp }
    }

    #[test]
    fn logistic_fit_recovers_the_generating_model() {
        // Labels drawn from p = sigmoid(0.8 s - 0.05 r + 1): a deterministic low-discrepancy
        // sequence stands in for random draws.
        let truth = |s: f64, r: f64| sigmoid(0.8 * s - 0.05 * r + 1.0);
        let mut samples = Vec::new();
        let mut u = 0.5f64;
        for i in 0..20_000 {
            let s = -6.0 + 12.0 * ((i * 7919) % 10_007) as f64 / 10_007.0;
            let r = 80.0 * ((i * 104_729) % 9_973) as f64 / 9_973.0;
            u = (u + 0.618_033_988_749_895) % 1.0;
            samples.push(sample(s, r, u < truth(s, r)));
        }
        let Some(Calibration::Logistic {
            score_weight,
            range_weight_per_m,
            bias,
        }) = fit_logistic(&samples, true)
        else {
            panic!("no fit");
        };
        assert!((score_weight - 0.8).abs() < 0.05, "{score_weight}");
        assert!(
            (range_weight_per_m + 0.05).abs() < 0.005,
            "{range_weight_per_m}"
        );
        assert!((bias - 1.0).abs() < 0.15, "{bias}");
        let cal = fit_logistic(&samples, true).unwrap();
        assert!(reliability(&cal, &samples, 10).ece < 0.02);
    }

    #[test]
    fn isotonic_fit_pools_violators_by_hand() {
        // Scores 1..6 with labels 0 1 0 1 1 1: (1: 0) (2,3: 1,0 pooled -> 0.5 at 2.5) (4: 1)
        // (5: 1) (6: 1); equal neighbours are no violation and stay apart.
        let labels = [false, true, false, true, true, true];
        let samples: Vec<_> = labels
            .iter()
            .enumerate()
            .map(|(i, &t)| sample(i as f64 + 1.0, 0.0, t))
            .collect();
        let Some(Calibration::Isotonic {
            scores,
            probabilities,
        }) = fit_isotonic(&samples, 100)
        else {
            panic!("no fit");
        };
        assert_eq!(scores, vec![1.0, 2.5, 4.0, 5.0, 6.0]);
        assert_eq!(probabilities, vec![0.0, 0.5, 1.0, 1.0, 1.0]);
        let cal = fit_isotonic(&samples, 100).unwrap();
        // Interpolated between points, constant beyond them (then clamped).
        assert!((cal.probability(3.25, None) - 0.75).abs() < 1e-12);
        // Thinned to three points, the lightest neighbours merge first: (4, 5) -> 4.5.
        let Some(Calibration::Isotonic { scores, .. }) = fit_isotonic(&samples, 3) else {
            panic!("no fit");
        };
        assert_eq!(scores.len(), 3);
        assert_eq!(cal.probability(-10.0, None), PROB_EPS);
        assert_eq!(cal.probability(10.0, None), 1.0 - PROB_EPS);
    }

    #[test]
    fn reliability_table_by_hand() {
        // Identity: predictions 0.15 (x2, one TP) and 0.85 (x2, both TP).
        let samples = [
            sample(0.15, 0.0, true),
            sample(0.15, 0.0, false),
            sample(0.85, 0.0, true),
            sample(0.85, 0.0, true),
        ];
        let r = reliability(&Calibration::Identity, &samples, 10);
        assert_eq!(r.bins.len(), 10);
        assert_eq!((r.bins[1].count, r.bins[8].count), (2, 2));
        assert!((r.bins[1].observed - 0.5).abs() < 1e-12);
        // |0.5 - 0.15| and |1 - 0.85|, each with weight 1/2.
        assert!((r.ece - (0.35 + 0.15) / 2.0).abs() < 1e-12, "{}", r.ece);
    }

    #[test]
    fn labels_take_each_object_once_best_score_first() {
        let b = |x: f64| Box3::new(Point3::new(x, 0.0, 0.8), V3::new(4.0, 1.8, 1.6), 0.0);
        let det = |x: f64, score: f64| Detection {
            bbox: b(x),
            class: ObjectClass::Car,
            score,
        };
        let gt = [
            LabelBox {
                class: ObjectClass::Car,
                bbox: b(10.0),
                ignore: false,
            },
            LabelBox {
                class: ObjectClass::Car,
                bbox: b(30.0),
                ignore: true,
            },
        ];
        // Two detections on the first object: the higher score is the TP, the other an FP; the
        // one on the ignored object gives no sample; one on nothing is an FP.
        let out = label_detections(
            &[
                det(10.2, 1.0),
                det(10.0, 5.0),
                det(30.0, 3.0),
                det(50.0, 2.0),
                det(f64::NAN, 9.0),
            ],
            &gt,
            [0.0, 0.0],
            0.25,
        );
        let got: Vec<(f64, bool)> = out.iter().map(|(_, s)| (s.score, s.tp)).collect();
        assert_eq!(got, vec![(5.0, true), (2.0, false), (1.0, false)]);
        assert!((out[0].1.range_m - 10.0).abs() < 1e-12);
    }

    #[test]
    fn profiles_parse_and_bad_ones_name_file_and_key() {
        let good = "[calibration.car]\nmethod = \"logistic\"\nscore_weight = 0.5\n\
                    range_weight_per_m = 0.1\nbias = -2.0\n\
                    [calibration.default]\nmethod = \"identity\"\n";
        let cal = DetectorCalibration::from_profile_str(good, "mine", "mine.toml").unwrap();
        let p = cal
            .for_class(ObjectClass::Car)
            .unwrap()
            .probability(4.0, Some(10.0));
        assert!((p - sigmoid(0.5 * 4.0 + 1.0 - 2.0)).abs() < 1e-12);
        assert_eq!(
            cal.for_class(ObjectClass::Bus),
            Some(&Calibration::Identity)
        );
        let again =
            DetectorCalibration::from_profile_str(&cal.to_toml(), "mine", "again.toml").unwrap();
        assert_eq!(again, cal);
        let with_tracking = format!(
            "{good}[tracking.car]\nrange_log_odds_per_m = 0.1\nconfirm_min_probability = 0.8\n"
        );
        let cal = DetectorCalibration::from_profile_str(&with_tracking, "m", "m.toml").unwrap();
        assert_eq!(
            cal.tracking_for(ObjectClass::Car),
            TrackingAdjustment {
                range_log_odds_per_m: 0.1,
                confirm_min_probability: Some(0.8)
            }
        );
        assert_eq!(
            cal.tracking_for(ObjectClass::Bus),
            TrackingAdjustment::default()
        );
        // `[tracking.default]` covers the classes without their own table.
        let with_default =
            format!("{with_tracking}[tracking.default]\nconfirm_min_probability = 0.0\n");
        let cal = DetectorCalibration::from_profile_str(&with_default, "m", "m.toml").unwrap();
        let confirm = |c| cal.tracking_for(c).confirm_min_probability;
        assert_eq!(confirm(ObjectClass::Bus), Some(0.0));
        assert_eq!(confirm(ObjectClass::Car), Some(0.8));
        let bad = [
            (
                "[calibration.car]\nmethod = \"isotonic\"\nscores = [0.0, 1.0, 2.0]\n\
                 probabilities = [0.1, 0.5, 0.3]\n",
                "calibration.car.probabilities",
                "not monotonic",
            ),
            (
                "[calibration.car]\nmethod = \"logistic\"\nscore_weight = nan\n\
                 range_weight_per_m = 0.0\nbias = 0.0\n",
                "calibration.car.score_weight",
                "finite",
            ),
            (
                "[calibration.spaceship]\nmethod = \"identity\"\n",
                "calibration.spaceship",
                "unknown class",
            ),
            (
                "[calibration.car]\nmethod = \"platt\"\n",
                "calibration.car",
                "platt",
            ),
            ("description = \"x\"\n", "no [calibration]", ""),
            (
                "[calibration.car]\nmethod = \"identity\"\n[tracking.car]\n\
                 confirm_min_probability = 1.0\n",
                "tracking.car.confirm_min_probability",
                "[0, 1)",
            ),
        ];
        for (text, key, what) in bad {
            let err = DetectorCalibration::from_profile_str(text, "p", "p.toml")
                .unwrap_err()
                .to_string();
            assert!(
                err.contains("p.toml") && err.contains(key) && err.contains(what),
                "{err}"
            );
        }
        let err = DetectorCalibration::resolve("/no/such/profile.toml").unwrap_err();
        assert!(err.to_string().contains("unknown detector"), "{err}");
    }
}
