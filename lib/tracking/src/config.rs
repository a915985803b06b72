//! Tracker configuration: per-class association, gating, birth/death and motion settings, parsed
//! from TOML so experiments are files, not code. A stable hash of the parsed configuration goes
//! into dataset provenance.

use std::collections::BTreeMap;
use std::path::Path;

use ppt_geometry::ObjectClass;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

/// Why a configuration could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("reading tracker config {path}: {source}")]
    Io {
        /// File that failed.
        path: String,
        /// Underlying error.
        source: std::io::Error,
    },
    /// The TOML did not parse into a configuration.
    #[error("parsing tracker config {origin}: {source}")]
    Parse {
        /// File name or `<string>`.
        origin: String,
        /// Underlying error.
        source: Box<toml::de::Error>,
    },
    /// A name (a file's `base`, or [`TrackerConfig::builtin`]'s) names no shipped configuration.
    #[error(
        "{origin}: unknown tracker config {name:?} (shipped: {})",
        builtin_names()
    )]
    UnknownBuiltin {
        /// File name, `<string>` or `builtin`.
        origin: String,
        /// The name given.
        name: String,
    },
    /// A value is out of its valid range.
    #[error("invalid tracker config ({class}): {what}")]
    Invalid {
        /// Class block (or `kalman`) that is wrong.
        class: String,
        /// What is wrong.
        what: String,
    },
}

/// How detections are assigned to tracks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Matcher {
    /// Optimal assignment (Kuhn-Munkres), then pairs failing the gate are dropped (AB3DMOT).
    Hungarian,
    /// Best pair first.
    Greedy,
}

/// The pairwise measure used to associate and gate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Metric {
    /// 3D IoU; pairs need `iou >= threshold`.
    #[serde(rename = "iou_3d")]
    Iou3d,
    /// AB3DMOT 3D GIoU; pairs need `giou >= threshold`.
    #[serde(rename = "giou_3d")]
    Giou3d,
    /// Euclidean 3D centre distance in metres; pairs need `d <= threshold`.
    #[serde(rename = "dist_3d")]
    Dist3d,
    /// Bird's-eye-view centre distance in metres; pairs need `d <= threshold`.
    DistBev,
    /// Mahalanobis distance of the detection to the predicted measurement; `d <= threshold`.
    Mahalanobis,
}

impl Metric {
    /// True when larger values mean a better match (IoU-like), false for distances.
    pub fn is_similarity(self) -> bool {
        matches!(self, Metric::Iou3d | Metric::Giou3d)
    }
}

/// How a track's state is predicted between frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MotionModel {
    /// Constant-velocity Kalman filter over (x, y, z, yaw, l, w, h, vx, vy, vz) (AB3DMOT).
    Kalman,
    /// CenterPoint: the box is the last matched detection moved by a velocity estimated from
    /// consecutive matched centres.
    Velocity,
}

/// Settings for one object class.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClassConfig {
    /// Assignment algorithm.
    pub matcher: Matcher,
    /// Association measure.
    pub metric: Metric,
    /// Gate on the measure (minimum for IoU-like, maximum for distances).
    pub threshold: f64,
    /// Hits (matched frames including the birth) before a track is output.
    pub min_hits: u32,
    /// A track is deleted after this many consecutive frames without a match.
    pub max_age: u32,
    /// Frames a track may go unmatched and still be output with its predicted box
    /// (0 = only tracks updated this frame; AB3DMOT v1 and v2 output every live track, i.e.
    /// `max_age - 1`).
    #[serde(default)]
    pub max_coast_output: u32,
    /// Hits a track needs before its predicted box is output in frames without a match (0 = any
    /// live track coasts, as in AB3DMOT v2): one stray detection then does not leave a trail of
    /// `max_coast_output` predicted boxes behind.
    #[serde(default)]
    pub coast_min_hits: u32,
    /// Unmatched tracks closer than this (metres, horizontal) to the sensor are not output: a
    /// near object the detector misses has usually left the field of view, so its predicted box
    /// is more likely a false positive than a gap filled. Needs the sensor position
    /// ([`crate::Tracker::step_with_sensor`]); 0 (the default) turns it off.
    #[serde(default)]
    pub coast_min_range_m: f64,
    /// Second association stage: tracks and detections the first stage left unmatched are paired
    /// by horizontal centre distance up to this many metres (greedy, closest first). Overlap
    /// gates fail on far objects whose position noise is comparable to their size (long-range
    /// lidar): without this stage each such miss births a duplicate track beside the coasting
    /// one. 0 (the default) turns it off.
    #[serde(default)]
    pub second_stage_distance_m: f64,
    /// Prediction model.
    pub motion: MotionModel,
    /// Confirmation bonus in log-odds per hit, for at most `hit_cap` hits
    /// ([`crate::score::hit_bonus`]). 0 (the default) turns it off.
    #[serde(default)]
    pub hit_log_odds: f64,
    /// Hits beyond this many no longer raise the score.
    #[serde(default)]
    pub hit_cap: u32,
    /// A track is output only once one of its matched detections had at least this calibrated
    /// probability ([`crate::score::confirmed`]; a detector profile may set its own). 0 (the
    /// default) outputs every track.
    #[serde(default)]
    pub confirm_min_probability: f64,
    /// The track's evidence (log-odds) is divided by this before the logistic that makes it the
    /// reported score ([`crate::score::reported_score`]); 1 (the default) reports the evidence
    /// as a probability unchanged.
    #[serde(default = "one")]
    pub score_temperature: f64,
    /// Score prior on the track's speed; none by default.
    #[serde(default)]
    pub speed_prior: Option<SpeedPrior>,
}

/// A class's plausible speeds as evidence on the track score, in log-odds
/// ([`crate::score::speed_prior`]; horizontal speed from the motion model, in m/s).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpeedPrior {
    /// Tracks faster than this (and not above `max_mps`) are moving as the class does.
    pub moving_mps: f64,
    /// Tracks faster than this are implausible for the class.
    pub max_mps: f64,
    /// Log-odds added for moving tracks.
    pub moving_log_odds: f64,
    /// Log-odds subtracted for implausibly fast tracks.
    pub overspeed_log_odds: f64,
}

impl SpeedPrior {
    fn validate(&self) -> Result<(), String> {
        if !finite_non_negative(&[
            self.moving_mps,
            self.max_mps,
            self.moving_log_odds,
            self.overspeed_log_odds,
        ]) {
            return Err("speed_prior values must be finite and >= 0".into());
        }
        if self.moving_mps >= self.max_mps {
            return Err("speed_prior moving_mps must be below max_mps".into());
        }
        Ok(())
    }
}

fn one() -> f64 {
    1.0
}

/// True when every value is finite and at least 0 (gains, penalties, ranges).
fn finite_non_negative(values: &[f64]) -> bool {
    values.iter().all(|v| v.is_finite() && *v >= 0.0)
}

/// Noise settings of the constant-velocity Kalman filter, per step of `nominal_dt_s`.
///
/// State order: x, y, z, yaw, l, w, h, vx, vy, vz (metres, radians, metres per second).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KalmanConfig {
    /// Frame period the process noise is given for; noise scales with `dt / nominal_dt_s`.
    pub nominal_dt_s: f64,
    /// Diagonal process noise variances per nominal step.
    pub process_noise: [f64; 10],
    /// Diagonal measurement noise variances of (x, y, z, yaw, l, w, h).
    pub measurement_noise: [f64; 7],
    /// Diagonal initial state variances.
    pub initial_variance: [f64; 10],
}

/// Settings of the velocity (CenterPoint) motion model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VelocityConfig {
    /// Weight of the newest finite-difference velocity in its moving average, in (0, 1].
    pub smoothing: f64,
    /// Position variance reported for tracks of this model (m^2).
    pub position_variance: f64,
    /// Yaw variance reported (rad^2).
    pub yaw_variance: f64,
    /// Velocity variance reported ((m/s)^2).
    pub velocity_variance: f64,
}

/// A whole tracker configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrackerConfig {
    /// Human-readable name, written into provenance.
    pub name: String,
    /// Settings for classes without their own block.
    pub default: ClassConfig,
    /// Per-class overrides, keyed by lower-case class name.
    #[serde(default)]
    pub classes: BTreeMap<ObjectClass, ClassConfig>,
    /// Kalman filter noise.
    pub kalman: KalmanConfig,
    /// Velocity model settings.
    pub velocity: VelocityConfig,
}

/// The shipped default configuration (`configs/tracker/ab3dmot.toml`).
pub const AB3DMOT_TOML: &str = include_str!("../../../configs/tracker/ab3dmot.toml");
/// The shipped CenterPoint-style configuration (`configs/tracker/centerpoint.toml`).
pub const CENTERPOINT_TOML: &str = include_str!("../../../configs/tracker/centerpoint.toml");
/// The shipped configurations by name (usable as a file's `base`), with their TOML text.
pub const BUILTINS: [(&str, &str); 2] =
    [("ab3dmot", AB3DMOT_TOML), ("centerpoint", CENTERPOINT_TOML)];

/// The TOML text of a shipped configuration.
fn builtin_toml(name: &str) -> Option<&'static str> {
    BUILTINS.iter().find(|(n, _)| *n == name).map(|(_, t)| *t)
}

/// The shipped names, comma-separated, for error messages.
fn builtin_names() -> String {
    BUILTINS.map(|(n, _)| n).join(", ")
}

/// Merges `over` into `base`: tables merge key by key, recursively; any other value replaces.
fn merge_toml(base: &mut toml::Table, over: toml::Table) {
    for (key, value) in over {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge_toml(b, o),
            (_, value) => {
                base.insert(key, value);
            }
        }
    }
}

impl TrackerConfig {
    /// Parses and validates a TOML configuration; `origin` names it in errors.
    ///
    /// A top-level `base = "NAME"` starts from the shipped configuration NAME (see
    /// [`BUILTINS`]) and overrides only the keys the text sets, so that a variant states
    /// what it changes instead of copying the whole file.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, ConfigError> {
        let parse_error = |e| ConfigError::Parse {
            origin: origin.to_string(),
            source: Box::new(e),
        };
        let mut table: toml::Table = toml::from_str(text).map_err(parse_error)?;
        let cfg: TrackerConfig = match table.remove("base") {
            // Straight from the text, so that errors keep their line and column.
            None => toml::from_str(text).map_err(parse_error)?,
            Some(base) => Self::onto_base(base, table, origin)?
                .try_into()
                .map_err(parse_error)?,
        };
        cfg.validate()?;
        Ok(cfg)
    }

    /// `over` merged onto the shipped configuration named by `base`, whose own base is merged
    /// in first (bases are shipped files, so the chain is finite).
    fn onto_base(
        base: toml::Value,
        over: toml::Table,
        origin: &str,
    ) -> Result<toml::Table, ConfigError> {
        let name = match base {
            toml::Value::String(name) => name,
            other => other.to_string(),
        };
        let Some(text) = builtin_toml(&name) else {
            return Err(ConfigError::UnknownBuiltin {
                origin: origin.to_string(),
                name,
            });
        };
        let shipped = format!("configs/tracker/{name}.toml");
        let mut merged: toml::Table = toml::from_str(text).map_err(|e| ConfigError::Parse {
            origin: shipped.clone(),
            source: Box::new(e),
        })?;
        if let Some(next) = merged.remove("base") {
            merged = Self::onto_base(next, merged, &shipped)?;
        }
        merge_toml(&mut merged, over);
        Ok(merged)
    }

    /// Reads, parses and validates a TOML file.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// The shipped configuration `name` (one of [`BUILTINS`]).
    pub fn builtin(name: &str) -> Result<Self, ConfigError> {
        let text = builtin_toml(name).ok_or_else(|| ConfigError::UnknownBuiltin {
            origin: "builtin".into(),
            name: name.to_string(),
        })?;
        Self::from_toml_str(text, &format!("configs/tracker/{name}.toml"))
    }

    /// The AB3DMOT default shipped with the project.
    pub fn ab3dmot() -> Result<Self, ConfigError> {
        Self::builtin("ab3dmot")
    }

    /// The CenterPoint-style configuration shipped with the project.
    pub fn centerpoint() -> Result<Self, ConfigError> {
        Self::builtin("centerpoint")
    }

    /// Settings that apply to `class`.
    pub fn class(&self, class: ObjectClass) -> &ClassConfig {
        self.classes.get(&class).unwrap_or(&self.default)
    }

    /// Checks every value is in range, so the tracker never sees a nonsensical setting.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |class: &str, what: String| ConfigError::Invalid {
            class: class.to_string(),
            what,
        };
        let blocks = std::iter::once(("default".to_string(), &self.default))
            .chain(self.classes.iter().map(|(k, v)| (k.name().to_string(), v)));
        for (name, c) in blocks {
            if !c.threshold.is_finite() {
                return Err(bad(&name, "threshold must be finite".into()));
            }
            if c.max_age == 0 {
                return Err(bad(&name, "max_age must be at least 1".into()));
            }
            if c.min_hits == 0 {
                return Err(bad(&name, "min_hits must be at least 1".into()));
            }
            if !(0.0..1.0).contains(&c.confirm_min_probability) {
                return Err(bad(
                    &name,
                    "confirm_min_probability must be in [0, 1)".into(),
                ));
            }
            if !(c.score_temperature.is_finite() && c.score_temperature > 0.0) {
                return Err(bad(
                    &name,
                    "score_temperature must be finite and > 0".into(),
                ));
            }
            if let Some(p) = &c.speed_prior {
                p.validate().map_err(|e| bad(&name, e))?;
            }
            if c.max_coast_output >= c.max_age {
                return Err(bad(&name, "max_coast_output must be below max_age".into()));
            }
            if !finite_non_negative(&[
                c.hit_log_odds,
                c.coast_min_range_m,
                c.second_stage_distance_m,
            ]) {
                return Err(bad(
                    &name,
                    "hit_log_odds, coast_min_range_m and second_stage_distance_m must be finite \
                     and >= 0"
                        .into(),
                ));
            }
        }
        let k = &self.kalman;
        let positive = k.process_noise.iter().all(|v| v.is_finite() && *v >= 0.0)
            && k.measurement_noise
                .iter()
                .all(|v| v.is_finite() && *v > 0.0)
            && k.initial_variance.iter().all(|v| v.is_finite() && *v > 0.0)
            && k.nominal_dt_s.is_finite()
            && k.nominal_dt_s > 0.0;
        if !positive {
            return Err(bad(
                "kalman",
                "noise must be finite, measurement/initial variances and nominal_dt_s positive"
                    .into(),
            ));
        }
        let v = &self.velocity;
        if !(v.smoothing > 0.0 && v.smoothing <= 1.0) {
            return Err(bad("velocity", "smoothing must be in (0, 1]".into()));
        }
        if ![v.position_variance, v.yaw_variance, v.velocity_variance]
            .iter()
            .all(|x| x.is_finite() && *x > 0.0)
        {
            return Err(bad("velocity", "variances must be positive".into()));
        }
        Ok(())
    }

    /// Canonical TOML of the parsed configuration (independent of comments and key order).
    pub fn canonical_toml(&self) -> String {
        // Serialising plain data with string keys cannot fail; fall back to Debug just in case.
        toml::to_string(self).unwrap_or_else(|_| format!("{self:?}"))
    }

    /// SHA-256 (hex) of the canonical TOML: identical settings give the identical hash.
    pub fn stable_hash(&self) -> String {
        let digest = Sha256::digest(self.canonical_toml().as_bytes());
        digest.iter().map(|b| format!("{b:02x}")).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_configs_parse_with_their_values() {
        let ab = TrackerConfig::ab3dmot().unwrap();
        let car = ab.class(ObjectClass::Car);
        assert_eq!(car.matcher, Matcher::Hungarian);
        assert_eq!(car.metric, Metric::Giou3d);
        assert_eq!((car.threshold, car.min_hits, car.max_age), (-0.2, 1, 10));
        assert_eq!(car.max_coast_output, 4);
        assert_eq!((car.hit_log_odds, car.hit_cap), (1.0, 5));
        assert_eq!((car.score_temperature, car.coast_min_range_m), (4.0, 20.0));
        let ped = ab.class(ObjectClass::Pedestrian);
        assert_eq!(ped.matcher, Matcher::Greedy);
        assert_eq!((ped.threshold, ped.min_hits, ped.max_age), (-0.4, 1, 12));
        assert_eq!((ped.max_coast_output, ped.coast_min_hits), (5, 2));
        assert_eq!((ped.hit_log_odds, ped.hit_cap), (1.3, 4));
        assert!(ped.speed_prior.is_some());
        let cp = TrackerConfig::centerpoint().unwrap();
        assert_eq!(cp.class(ObjectClass::Car).motion, MotionModel::Velocity);
        // Files without the score rules' keys get them switched off.
        let cpc = cp.class(ObjectClass::Car);
        assert_eq!(
            (cpc.hit_log_odds, cpc.score_temperature, cpc.coast_min_hits),
            (0.0, 1.0, 0)
        );
        assert!(cpc.speed_prior.is_none());
        assert_ne!(ab.stable_hash(), cp.stable_hash());
    }

    #[test]
    fn hash_ignores_formatting_but_not_values() {
        let ab = TrackerConfig::ab3dmot().unwrap();
        let reformatted = format!("# a comment\n{}", ab.canonical_toml());
        let again = TrackerConfig::from_toml_str(&reformatted, "test").unwrap();
        assert_eq!(ab.stable_hash(), again.stable_hash());
        assert_eq!(ab.stable_hash().len(), 64);
        let mut changed = ab.clone();
        changed.default.min_hits += 1;
        assert_ne!(ab.stable_hash(), changed.stable_hash());
    }

    #[test]
    fn rejects_invalid_values() {
        let mut text = AB3DMOT_TOML.replace("max_age = 10", "max_age = 0");
        assert!(TrackerConfig::from_toml_str(&text, "t").is_err());
        text = AB3DMOT_TOML.replace("[classes.car]", "[classes.spaceship]");
        assert!(TrackerConfig::from_toml_str(&text, "t").is_err());
        // A typo in a file without a base is reported with its line.
        text = AB3DMOT_TOML.replace("max_age = 10", "max_agee = 10");
        let err = TrackerConfig::from_toml_str(&text, "t").unwrap_err();
        assert!(err.to_string().contains("line"), "{err}");
        for (from, to) in [
            ("hit_log_odds = 1.0", "hit_log_odds = -1.0"),
            ("moving_mps = 0.6", "moving_mps = 3.0"),
            ("overspeed_log_odds = 6.5", "overspeed_log_odds = nan"),
            ("score_temperature = 4.0", "score_temperature = 0.0"),
            ("score_temperature = 4.0", "score_temperature = inf"),
        ] {
            assert!(AB3DMOT_TOML.contains(from), "{from}");
            let text = AB3DMOT_TOML.replacen(from, to, 2);
            assert!(TrackerConfig::from_toml_str(&text, "t").is_err(), "{to}");
        }
    }

    #[test]
    fn the_original_ab3dmot_file_has_the_papers_values() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../configs/tracker/ab3dmot_original.toml");
        let cfg = TrackerConfig::from_file(&path).unwrap();
        let car = cfg.class(ObjectClass::Car);
        assert_eq!(
            (car.matcher, car.metric),
            (Matcher::Hungarian, Metric::Giou3d)
        );
        assert_eq!((car.threshold, car.min_hits, car.max_age), (-0.2, 3, 2));
        let ped = cfg.class(ObjectClass::Pedestrian);
        assert_eq!((ped.matcher, ped.metric), (Matcher::Greedy, Metric::Giou3d));
        assert_eq!((ped.threshold, ped.min_hits, ped.max_age), (-0.4, 1, 4));
        for c in [car, ped] {
            // Every live track output (v2), no score rules, no second stage.
            assert_eq!(c.max_coast_output, c.max_age - 1);
            assert_eq!((c.hit_log_odds, c.score_temperature), (0.0, 1.0));
            assert_eq!((c.second_stage_distance_m, c.coast_min_hits), (0.0, 0));
            assert_eq!(c.coast_min_range_m, 0.0);
            assert!(c.speed_prior.is_none());
        }
    }

    #[test]
    fn a_base_is_overridden_only_where_the_file_says() {
        let ab = TrackerConfig::ab3dmot().unwrap();
        let text = "base = \"ab3dmot\"\nname = \"mine\"\n[classes.car]\nmax_age = 7\n";
        let mine = TrackerConfig::from_toml_str(text, "mine").unwrap();
        let mut expected = ab.clone();
        expected.name = "mine".into();
        if let Some(c) = expected.classes.get_mut(&ObjectClass::Car) {
            c.max_age = 7;
        }
        assert_eq!(mine, expected);
        // Unknown bases and unknown keys are errors, not silently ignored.
        let err = TrackerConfig::from_toml_str("base = \"nope\"", "t").unwrap_err();
        assert!(
            err.to_string().contains("unknown tracker config \"nope\""),
            "{err}"
        );
        assert!(TrackerConfig::builtin("nope").is_err());
        let text = "base = \"ab3dmot\"\n[classes.car]\nmax_agee = 7\n";
        assert!(TrackerConfig::from_toml_str(text, "t").is_err());
    }
}
