//! Detector error profiles: the TOML files in `profiles/detectors/` that say how a simulated
//! detector sees the world (coverage, recall, noise, false positives, scores, latency).

use std::collections::BTreeMap;
use std::path::Path;

use ppt_geometry::ObjectClass;
use serde::{Deserialize, Serialize};

use crate::SimError;

/// The profiles shipped with the project, compiled in so the binary works from any directory:
/// one list for the simulator and the tracker, which reads the same files' `[calibration]`.
const BUILTIN: [(&str, &str); 5] = ppt_tracking::calibration::BUILTIN_DETECTORS;

/// How one class of object is detected.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClassProfile {
    /// Class reported for detections of this class (e.g. trucks reported as cars); same class
    /// when absent.
    #[serde(default)]
    pub detect_as: Option<ObjectClass>,
    /// Detection probability of a near, unoccluded object.
    pub recall_max: f64,
    /// Range (m) at which the detection probability falls to half of `recall_max`.
    pub recall_range_half_m: f64,
    /// Width (m) of the logistic fall-off with range.
    pub recall_range_width_m: f64,
    /// Occluded fraction of the bearing interval at which detection probability halves.
    pub occlusion_half: f64,
    /// Width of the logistic fall-off with occlusion.
    pub occlusion_width: f64,
    /// Position noise standard deviation (per axis) at zero range, m.
    pub pos_sigma_m: f64,
    /// Growth of the position noise standard deviation per metre of range.
    pub pos_sigma_per_m: f64,
    /// Probability that a detection's position noise is scaled by `pos_outlier_scale`.
    pub pos_outlier_prob: f64,
    /// Noise scale of position outliers.
    pub pos_outlier_scale: f64,
    /// Yaw noise standard deviation, degrees.
    pub yaw_sigma_deg: f64,
    /// Probability of reporting the heading reversed (180-degree flip).
    pub flip_prob: f64,
    /// Relative (log-normal) size noise for length, width and height.
    pub size_sigma_frac: [f64; 3],
    /// Probability that a detection comes with a ghost copy nearby.
    pub ghost_prob: f64,
    /// Typical distance of a ghost from the true object, m.
    pub ghost_offset_m: f64,
    /// Score of a perfect, near, unoccluded detection.
    pub score_max: f64,
    /// Score lost per metre of range.
    pub score_per_m: f64,
    /// Score lost at full occlusion (linear in the occluded fraction).
    pub score_per_occlusion: f64,
    /// Score lost per unit of normalised position error (error / nominal sigma).
    pub score_per_error: f64,
    /// Standard deviation of the score noise.
    pub score_sigma: f64,
    /// Score offset of ghosts relative to the detection they copy.
    pub ghost_score_offset: f64,
}

/// False positives at random places, independent of any object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClutterProfile {
    /// Mean number of clutter detections per frame (Poisson).
    pub rate_per_frame: f64,
    /// Relative frequency of each reported class.
    pub classes: BTreeMap<ObjectClass, f64>,
    /// Mean clutter score.
    pub score_mean: f64,
    /// Standard deviation of clutter scores.
    pub score_sigma: f64,
}

/// A complete detector error profile, as stored in `profiles/detectors/<name>.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DetectorProfile {
    /// What this detector stands for.
    pub description: String,
    /// Horizontal field of view centred on base_link +x, degrees (360 for all around).
    pub fov_deg: f64,
    /// Maximum detection range, m.
    pub max_range_m: f64,
    /// Frames between the sensor time of a detection list and its output.
    #[serde(default)]
    pub latency_frames: u32,
    /// Per-class behaviour; classes not listed are never detected.
    pub classes: BTreeMap<ObjectClass, ClassProfile>,
    /// Clutter false positives.
    pub clutter: ClutterProfile,
    /// The detector's score calibration (`[calibration.CLASS]` tables), read by the tracker
    /// (`ppt_tracking::DetectorCalibration`), not by the simulator: kept here as it is.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub calibration: Option<toml::Table>,
    /// The detector's tracking adjustments (`[tracking.CLASS]`), read by the tracker as well.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tracking: Option<toml::Table>,
}

fn check(
    origin: &str,
    field: String,
    value: f64,
    ok: bool,
    expected: &'static str,
) -> Result<(), SimError> {
    if ok && value.is_finite() {
        Ok(())
    } else {
        Err(SimError::InvalidField {
            origin: origin.to_string(),
            field,
            value,
            expected,
        })
    }
}

fn prob(origin: &str, field: String, v: f64) -> Result<(), SimError> {
    check(origin, field, v, (0.0..=1.0).contains(&v), "0 to 1")
}

fn non_neg(origin: &str, field: String, v: f64) -> Result<(), SimError> {
    check(origin, field, v, v >= 0.0, ">= 0")
}

fn positive(origin: &str, field: String, v: f64) -> Result<(), SimError> {
    check(origin, field, v, v > 0.0, "> 0")
}

impl ClassProfile {
    fn validate(&self, origin: &str, prefix: &str) -> Result<(), SimError> {
        let f = |name: &str| format!("{prefix}.{name}");
        prob(origin, f("recall_max"), self.recall_max)?;
        positive(origin, f("recall_range_half_m"), self.recall_range_half_m)?;
        positive(origin, f("recall_range_width_m"), self.recall_range_width_m)?;
        positive(origin, f("occlusion_half"), self.occlusion_half)?;
        positive(origin, f("occlusion_width"), self.occlusion_width)?;
        non_neg(origin, f("pos_sigma_m"), self.pos_sigma_m)?;
        non_neg(origin, f("pos_sigma_per_m"), self.pos_sigma_per_m)?;
        prob(origin, f("pos_outlier_prob"), self.pos_outlier_prob)?;
        check(
            origin,
            f("pos_outlier_scale"),
            self.pos_outlier_scale,
            self.pos_outlier_scale >= 1.0,
            ">= 1",
        )?;
        non_neg(origin, f("yaw_sigma_deg"), self.yaw_sigma_deg)?;
        prob(origin, f("flip_prob"), self.flip_prob)?;
        for (k, v) in self.size_sigma_frac.iter().enumerate() {
            check(
                origin,
                format!("{prefix}.size_sigma_frac[{k}]"),
                *v,
                (0.0..1.0).contains(v),
                "0 to 1",
            )?;
        }
        prob(origin, f("ghost_prob"), self.ghost_prob)?;
        non_neg(origin, f("ghost_offset_m"), self.ghost_offset_m)?;
        for (name, v) in [
            ("score_max", self.score_max),
            ("score_per_m", self.score_per_m),
            ("score_per_occlusion", self.score_per_occlusion),
            ("score_per_error", self.score_per_error),
            ("ghost_score_offset", self.ghost_score_offset),
        ] {
            check(origin, f(name), v, true, "a finite number")?;
        }
        non_neg(origin, f("score_sigma"), self.score_sigma)
    }
}

impl DetectorProfile {
    /// Parses and validates a profile; `origin` (file or built-in name) goes into errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, SimError> {
        let profile: DetectorProfile =
            toml::from_str(text).map_err(|e| SimError::ParseProfile {
                origin: origin.to_string(),
                message: e.message().to_string(),
            })?;
        profile.validate(origin)?;
        Ok(profile)
    }

    /// Loads and validates a profile file.
    pub fn load(path: &Path) -> Result<Self, SimError> {
        let text = std::fs::read_to_string(path).map_err(|source| SimError::ReadProfile {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml(&text, &path.display().to_string())
    }

    /// A built-in profile by name.
    pub fn builtin(name: &str) -> Result<Self, SimError> {
        let (_, text) =
            BUILTIN
                .iter()
                .find(|(n, _)| *n == name)
                .ok_or_else(|| SimError::UnknownDetector {
                    name: name.to_string(),
                    valid: builtin_names().join(", "),
                })?;
        Self::from_toml(text, name)
    }

    /// Checks every range constraint, naming the first bad field.
    pub fn validate(&self, origin: &str) -> Result<(), SimError> {
        check(
            origin,
            "fov_deg".into(),
            self.fov_deg,
            self.fov_deg > 0.0 && self.fov_deg <= 360.0,
            "0 to 360",
        )?;
        positive(origin, "max_range_m".into(), self.max_range_m)?;
        check(
            origin,
            "latency_frames".into(),
            f64::from(self.latency_frames),
            self.latency_frames <= 100,
            "<= 100",
        )?;
        for (class, p) in &self.classes {
            p.validate(origin, &format!("classes.{class}"))?;
        }
        non_neg(
            origin,
            "clutter.rate_per_frame".into(),
            self.clutter.rate_per_frame,
        )?;
        for (class, w) in &self.clutter.classes {
            non_neg(origin, format!("clutter.classes.{class}"), *w)?;
        }
        if self.clutter.rate_per_frame > 0.0 {
            let total: f64 = self.clutter.classes.values().sum();
            positive(origin, "clutter.classes".into(), total)?;
        }
        check(
            origin,
            "clutter.score_mean".into(),
            self.clutter.score_mean,
            true,
            "a finite number",
        )?;
        non_neg(
            origin,
            "clutter.score_sigma".into(),
            self.clutter.score_sigma,
        )
    }
}

/// Names of the built-in profiles, in a fixed order.
pub fn builtin_names() -> Vec<&'static str> {
    BUILTIN.iter().map(|(n, _)| *n).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_builtin_profile_is_valid() {
        for name in builtin_names() {
            let p = DetectorProfile::builtin(name).unwrap();
            assert!(!p.classes.is_empty(), "{name}");
        }
    }

    #[test]
    fn unknown_detector_lists_valid_ones() {
        let msg = DetectorProfile::builtin("sonar").unwrap_err().to_string();
        assert!(
            msg.contains("sonar") && msg.contains("lidar_good") && msg.contains("pointrcnn_kitti"),
            "{msg}"
        );
    }
}
