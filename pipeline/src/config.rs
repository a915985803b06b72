//! One configuration of the whole pipeline: each stage's parameters with their defaults and
//! documentation, declared once here. The nodes' ROS parameters (`ppt node NAME
//! --help-params`), the shipped `launch_scripts/params.yaml` and `ppt run --params-file FILE`
//! are all derived from these types, so everything a node can be told, `ppt run` can too.

use std::fmt;

/// A parameter value, as ROS 2 parameters and YAML params files carry them.
#[derive(Debug, Clone, PartialEq)]
pub enum ParamValue {
    /// `true` / `false`.
    Bool(bool),
    /// A signed integer.
    Int(i64),
    /// A float.
    Double(f64),
    /// A string.
    String(String),
    /// A list of strings.
    Strings(Vec<String>),
}

impl fmt::Display for ParamValue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Bool(v) => write!(f, "{v}"),
            Self::Int(v) => write!(f, "{v}"),
            Self::Double(v) => write!(f, "{v:?}"),
            Self::String(v) => write!(f, "{v:?}"),
            Self::Strings(v) => write!(f, "{v:?}"),
        }
    }
}

/// A type a parameter can have, with its conversion to and from [`ParamValue`].
pub trait Param: Sized {
    /// The value as a parameter.
    fn to_value(&self) -> ParamValue;
    /// The parameter as this type, or `None` when it has another type or is out of range.
    fn from_value(v: &ParamValue) -> Option<Self>;
}

impl Param for bool {
    fn to_value(&self) -> ParamValue {
        ParamValue::Bool(*self)
    }
    fn from_value(v: &ParamValue) -> Option<Self> {
        match v {
            ParamValue::Bool(b) => Some(*b),
            _ => None,
        }
    }
}

impl Param for usize {
    fn to_value(&self) -> ParamValue {
        ParamValue::Int(i64::try_from(*self).unwrap_or(i64::MAX))
    }
    fn from_value(v: &ParamValue) -> Option<Self> {
        match v {
            ParamValue::Int(i) => usize::try_from(*i).ok(),
            _ => None,
        }
    }
}

impl Param for f64 {
    fn to_value(&self) -> ParamValue {
        ParamValue::Double(*self)
    }
    fn from_value(v: &ParamValue) -> Option<Self> {
        match v {
            ParamValue::Double(d) => Some(*d),
            // YAML and `-p` write whole numbers without a point.
            ParamValue::Int(i) => Some(*i as f64),
            _ => None,
        }
    }
}

impl Param for String {
    fn to_value(&self) -> ParamValue {
        ParamValue::String(self.clone())
    }
    fn from_value(v: &ParamValue) -> Option<Self> {
        match v {
            ParamValue::String(s) => Some(s.clone()),
            _ => None,
        }
    }
}

impl Param for Vec<String> {
    fn to_value(&self) -> ParamValue {
        ParamValue::Strings(self.clone())
    }
    fn from_value(v: &ParamValue) -> Option<Self> {
        match v {
            ParamValue::Strings(s) => Some(s.clone()),
            _ => None,
        }
    }
}

/// One parameter of a stage: name, current value and documentation.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamField {
    /// Name, as in the params file and `-p NAME:=VALUE`.
    pub name: &'static str,
    /// Value (the default, for a default configuration).
    pub value: ParamValue,
    /// What it does, one line.
    pub doc: String,
}

/// A parameter that cannot be set.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// No stage has this parameter.
    #[error("{stage}: unknown parameter {name:?} (known: {known})")]
    Unknown {
        /// Stage (node) name.
        stage: &'static str,
        /// The parameter given.
        name: String,
        /// The stage's parameters, comma-separated.
        known: String,
    },
    /// The value has the wrong type or is out of range.
    #[error("{stage}: parameter {name} = {value}: expected {expected}")]
    Type {
        /// Stage (node) name.
        stage: &'static str,
        /// Parameter name.
        name: &'static str,
        /// The value given.
        value: String,
        /// The type it must have.
        expected: &'static str,
    },
    /// The value has the right type but cannot be used.
    #[error("{stage}: parameter {name} = {value}: {problem}")]
    Invalid {
        /// Stage (node) name.
        stage: &'static str,
        /// Parameter name.
        name: &'static str,
        /// The value given.
        value: String,
        /// What is wrong with it.
        problem: &'static str,
    },
    /// No stage has this name.
    #[error("unknown stage {0:?} (detections, tracker, forecaster, recorder)")]
    Stage(String),
}

/// The parameters of one stage.
pub trait StageParams: Default {
    /// The stage's node name (the section of the params file).
    const STAGE: &'static str;
    /// Every parameter with its current value, in declaration order.
    fn fields(&self) -> Vec<ParamField>;
    /// Sets one parameter.
    fn set(&mut self, name: &str, value: &ParamValue) -> Result<(), ConfigError>;
}

/// What a Rust parameter type is called in errors.
fn type_name<T: 'static>() -> &'static str {
    let t = std::any::TypeId::of::<T>();
    if t == std::any::TypeId::of::<bool>() {
        "a bool"
    } else if t == std::any::TypeId::of::<usize>() {
        "a non-negative integer"
    } else if t == std::any::TypeId::of::<f64>() {
        "a number"
    } else if t == std::any::TypeId::of::<String>() {
        "a string"
    } else {
        "a list of strings"
    }
}

/// Declares a stage's parameter struct: fields with docs and defaults, its `Default`, and its
/// [`StageParams`] impl.
macro_rules! stage_params {
    (
        $(#[doc = $sdoc:literal])*
        $name:ident = $stage:literal {
            $( $(#[doc = $doc:literal])+ $field:ident : $ty:ty = $default:expr, )*
        }
    ) => {
        $(#[doc = $sdoc])*
        #[derive(Debug, Clone, PartialEq)]
        pub struct $name {
            $( $(#[doc = $doc])+ pub $field: $ty, )*
        }

        impl Default for $name {
            fn default() -> Self {
                Self { $( $field: $default, )* }
            }
        }

        impl StageParams for $name {
            const STAGE: &'static str = $stage;

            fn fields(&self) -> Vec<ParamField> {
                vec![$(
                    ParamField {
                        name: stringify!($field),
                        value: Param::to_value(&self.$field),
                        doc: [$($doc),+].iter().map(|l| l.trim()).collect::<Vec<_>>().join(" "),
                    },
                )*]
            }

            fn set(&mut self, name: &str, value: &ParamValue) -> Result<(), ConfigError> {
                match name {
                    $( stringify!($field) => {
                        self.$field = Param::from_value(value).ok_or_else(|| ConfigError::Type {
                            stage: $stage,
                            name: stringify!($field),
                            value: value.to_string(),
                            expected: type_name::<$ty>(),
                        })?;
                    } )*
                    _ => {
                        return Err(ConfigError::Unknown {
                            stage: $stage,
                            name: name.to_string(),
                            known: [$(stringify!($field)),*].join(", "),
                        })
                    }
                }
                Ok(())
            }
        }
    };
}

fn strings(v: &[&str]) -> Vec<String> {
    v.iter().map(|s| s.to_string()).collect()
}

stage_params! {
    /// The `detections` stage: validates raw detections and republishes them per detector.
    DetectionsParams = "detections" {
        /// Detection topics to validate.
        input_topics: Vec<String> = strings(&[crate::names::DETECTIONS_TOPIC]),
        /// Detector name of each input topic.
        input_detectors: Vec<String> = strings(&[crate::names::DEFAULT_DETECTOR]),
        /// Message type of each input: vision (Detection3DArray) or autoware (DetectedObjects).
        input_formats: Vec<String> = strings(&["vision"]),
        /// Valid detections of detector D are published on PREFIX/D (Detection3DArray).
        output_prefix: String = "/detections/valid".into(),
        /// Drop frames stamped more than this before the receive time (0: no limit).
        max_age_s: f64 = 2.0,
        /// Drop frames stamped further ahead of the receive time than this.
        max_future_s: f64 = 0.5,
        /// Keep class `unknown` detections.
        keep_unknown_class: bool = false,
    }
}

stage_params! {
    /// The `tracker` stage: detections in the vehicle frame plus `/tf` in, tracks in the world
    /// frame out.
    TrackerParams = "tracker" {
        /// Normalised detections (Detection3DArray).
        input_topic: String = "/detections/valid/primary".into(),
        /// Detector name of the input, for logs.
        detector: String = crate::names::DEFAULT_DETECTOR.into(),
        /// Transforms (tf2_msgs/TFMessage).
        tf_topic: String = crate::names::TF_TOPIC.into(),
        /// Tracks (autoware TrackedObjects in map_frame).
        output_topic: String = crate::names::TRACKS_TOPIC.into(),
        /// Tracker TOML (empty: the shipped configs/tracker/ab3dmot.toml).
        config: String = String::new(),
        /// Detector profile whose `[calibration]` turns the input's scores into probabilities:
        /// a shipped name (profiles/detectors/NAME.toml) or a TOML file. Empty: the scores are
        /// taken as probabilities already, with a warning.
        detector_profile: String = String::new(),
        /// World frame of the tracks.
        map_frame: String = crate::names::MAP_FRAME.into(),
        /// Vehicle frame of the detections.
        base_frame: String = crate::names::BASE_FRAME.into(),
        /// Frames that may wait for their transform before the last known pose is used.
        max_pending: usize = 10,
        /// Transforms kept for lookup by stamp.
        tf_buffer: usize = 200,
        /// Also publish the tracks as markers (visualization_msgs/MarkerArray) on markers_topic:
        /// boxes in the class colour, ids and scores, velocity arrows and the ego.
        markers: bool = true,
        /// Markers of the tracks, for RViz and Foxglove.
        markers_topic: String = crate::names::TRACK_MARKERS_TOPIC.into(),
        /// Seconds a marker stays on screen unless a newer frame replaces it (0: until replaced).
        marker_lifetime_s: f64 = 1.0,
    }
}

stage_params! {
    /// The `forecaster` stage: tracks in, K futures per object with probabilities out.
    ForecasterParams = "forecaster" {
        /// Tracks (autoware TrackedObjects in map).
        input_topic: String = crate::names::TRACKS_TOPIC.into(),
        /// Forecasts (autoware PredictedObjects).
        output_topic: String = crate::names::PREDICTIONS_TOPIC.into(),
        /// Forecaster: `default` (the model shipped in the binary), `cv` (constant velocity) or
        /// a model folder from `ppt train`.
        model: String = ppt_forecast::SHIPPED.into(),
        /// The model version that forecast each frame (ppt_msgs/ModelVersion, one message per
        /// output frame with its header; empty: not published).
        model_topic: String = crate::names::MODEL_VERSION_TOPIC.into(),
        /// K: most paths per object, most probable first (0: every mode of the model, 1 for
        /// constant velocity).
        modes: usize = 0,
        /// Seconds of each path (0: the model's horizon, 3 s for constant velocity).
        horizon_s: f64 = 0.0,
        /// Most objects in one scene; frames with more are split into scenes of nearby objects.
        max_agents: usize = 64,
        /// Scenes per forward pass of the model.
        scenes_per_batch: usize = ppt_forecast::LIVE_SCENES_PER_BATCH,
        /// Forecast every /tracks frame even when newer ones are waiting (replays that must
        /// match `ppt run`); by default a burst's superseded frames only extend the pasts.
        every_frame: bool = false,
        /// Threads forecasting a frame, this node's own included (0: every core); forecasts do
        /// not depend on it.
        threads: usize = 0,
        /// Also publish the forecasts as markers (visualization_msgs/MarkerArray) on
        /// markers_topic: a line strip per mode, wider and more opaque the more probable.
        markers: bool = true,
        /// Markers of the forecast modes, for RViz and Foxglove.
        markers_topic: String = crate::names::PREDICTION_MARKERS_TOPIC.into(),
        /// Seconds a marker stays on screen unless a newer frame replaces it (0: until replaced).
        marker_lifetime_s: f64 = 1.0,
    }
}

stage_params! {
    /// The `recorder` stage: tracks in, the pseudo-labeled trajectory dataset out.
    RecorderParams = "recorder" {
        /// Tracks to record (autoware TrackedObjects in map).
        input_topic: String = crate::names::TRACKS_TOPIC.into(),
        /// Dataset folder, a Hive tree: the parts go to `source=S/log=L/` (required by the node;
        /// a partition that exists is resumed).
        output: String = String::new(),
        /// Seconds of stamps per committed part.
        shard_seconds: f64 = 60.0,
        /// Detector name of the tracks, for the rows' source and the provenance (`ppt run`
        /// takes its `--detector` profile's name when this is left at the default).
        detector: String = crate::names::DEFAULT_DETECTOR.into(),
        /// The rows' `source` column (empty: `DETECTOR+TRACKER`, e.g. `primary+ab3dmot`);
        /// ppt-fleet sets it to the source's name, the name of its `source=` partition.
        source: String = String::new(),
        /// Tracker TOML the tracks came from, for the provenance (empty: the shipped
        /// configs/tracker/ab3dmot.toml).
        tracker_config: String = String::new(),
        /// Log column of the rows (ppt run writes the bag's name).
        log: String = "live".into(),
        /// Also write what was received to this rosbag2 folder (empty: no bag).
        bag: String = String::new(),
        /// Raw detections (vision_msgs/Detection3DArray) to add to the bag (empty: none).
        detections_topic: String = String::new(),
        /// Stop after this long without messages once one arrived (0: run until signalled).
        idle_timeout_s: f64 = 0.0,
    }
}

stage_params! {
    /// The `trainer` node (`ppt node trainer`): finetunes the live forecaster on the recorder's
    /// newly committed parts and makes a candidate the next version of a model registry only
    /// when it beats the live one on the newest parts it did not train on.
    TrainerParams = "trainer" {
        /// The recorder's dataset folder (or `s3://BUCKET/PREFIX`) to watch for committed parts.
        dataset: String = String::new(),
        /// The model registry: its live version is finetuned, accepted candidates become its
        /// next versions (the forecaster's `model` parameter names the same folder to follow it).
        models: String = String::new(),
        /// Version 1 of a registry that does not exist yet: `default` (the shipped model) or a
        /// model folder.
        init_model: String = ppt_forecast::SHIPPED.into(),
        /// New committed parts that start a round.
        every_parts: usize = 4,
        /// Minutes after which a round starts with fewer new parts (at least two; 0: never).
        every_minutes: f64 = 0.0,
        /// Newest new parts held back to score the candidate against the live model (never
        /// trained on).
        held_out_parts: usize = 1,
        /// Older parts trained on again beside the new ones (replay, against forgetting).
        replay_parts: usize = 4,
        /// Epochs of each finetuning (at the live model's learning rate x0.1, as `ppt train
        /// --init`).
        epochs: usize = 3,
        /// Peak learning rate before the x0.1 of finetuning.
        lr: f64 = 1e-3,
        /// A candidate becomes a version when its held-out minADE6 is below (1 - margin) times
        /// the live model's.
        margin: f64 = 0.02,
        /// Score candidates (false: every trained candidate becomes a version; for tests and
        /// bootstrapping).
        gate: bool = true,
        /// Niceness of the training process (0-19), below the live nodes.
        nice: usize = 19,
        /// Also run the training process under the idle scheduling class (`chrt --idle`, where
        /// util-linux's chrt is installed): it then runs only on cycles the live nodes leave.
        /// The trainer itself stays in the normal class (niced), so that it wakes at once to
        /// pause the training when a frame starts.
        idle_class: bool = true,
        /// Threads of the training process.
        threads: usize = 1,
        /// Memory budget of the training process: rows of tracks it holds at once
        /// (`ppt train --window-rows`).
        window_rows: usize = 200_000,
        /// Seconds between looks at the dataset.
        poll_s: f64 = 2.0,
        /// A live frame's first topic: a message on it stops the training process (SIGSTOP)
        /// until the frame is out on `resume_topic` (or `max_pause_ms` passed), so the training
        /// runs only between frames and never beside one (empty: never paused).
        pause_topic: String = crate::names::DETECTIONS_TOPIC.into(),
        /// Message type of `pause_topic`.
        pause_type: String = "vision_msgs/msg/Detection3DArray".into(),
        /// A live frame's last topic: the forecaster's model version of each frame
        /// (ppt_msgs/ModelVersion, published right after its /predictions: a few bytes, where
        /// the forecasts would cost the forecaster a large send to one more reader).
        resume_topic: String = crate::names::MODEL_VERSION_TOPIC.into(),
        /// Longest pause for one frame, milliseconds (a frame whose forecasts never come). It
        /// is checked on the node's 100 ms tick: such a pause ends up to 100 ms after it.
        max_pause_ms: f64 = 50.0,
    }
}

/// The whole pipeline's configuration, one section per stage.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PipelineConfig {
    /// The `detections` stage.
    pub detections: DetectionsParams,
    /// The `tracker` stage.
    pub tracker: TrackerParams,
    /// The `forecaster` stage.
    pub forecaster: ForecasterParams,
    /// The `recorder` stage.
    pub recorder: RecorderParams,
}

impl PipelineConfig {
    /// The stage names, in pipeline order.
    pub const STAGES: [&'static str; 4] = [
        DetectionsParams::STAGE,
        TrackerParams::STAGE,
        ForecasterParams::STAGE,
        RecorderParams::STAGE,
    ];

    /// The parameters of stage `stage`.
    pub fn fields(&self, stage: &str) -> Result<Vec<ParamField>, ConfigError> {
        Ok(match stage {
            DetectionsParams::STAGE => self.detections.fields(),
            TrackerParams::STAGE => self.tracker.fields(),
            ForecasterParams::STAGE => self.forecaster.fields(),
            RecorderParams::STAGE => self.recorder.fields(),
            other => return Err(ConfigError::Stage(other.to_string())),
        })
    }

    /// Sets parameter `name` of stage `stage`.
    pub fn set(&mut self, stage: &str, name: &str, value: &ParamValue) -> Result<(), ConfigError> {
        match stage {
            DetectionsParams::STAGE => self.detections.set(name, value),
            TrackerParams::STAGE => self.tracker.set(name, value),
            ForecasterParams::STAGE => self.forecaster.set(name, value),
            RecorderParams::STAGE => self.recorder.set(name, value),
            other => Err(ConfigError::Stage(other.to_string())),
        }
    }
}

/// One detections input: topic, detector name and message type.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DetectionInput {
    /// Topic the detections are read from.
    pub topic: String,
    /// Detector name the frames are tagged with.
    pub detector: String,
    /// Message type of the topic.
    pub format: crate::InputFormat,
}

impl DetectionsParams {
    /// The inputs these parameters list: `input_topics`, `input_detectors` and `input_formats`
    /// of the same length, each format known.
    pub fn inputs(&self) -> Result<Vec<DetectionInput>, ConfigError> {
        let (topics, detectors, formats) = (
            &self.input_topics,
            &self.input_detectors,
            &self.input_formats,
        );
        if topics.len() != detectors.len() || topics.len() != formats.len() {
            return Err(ConfigError::Invalid {
                stage: Self::STAGE,
                name: "input_topics",
                value: format!(
                    "{} topics, {} detectors, {} formats",
                    topics.len(),
                    detectors.len(),
                    formats.len()
                ),
                problem: "input_topics, input_detectors and input_formats must have the same \
                          length",
            });
        }
        topics
            .iter()
            .zip(detectors)
            .zip(formats)
            .map(|((topic, detector), format)| {
                Ok(DetectionInput {
                    topic: topic.clone(),
                    detector: detector.clone(),
                    format: format.parse().map_err(|_| ConfigError::Invalid {
                        stage: Self::STAGE,
                        name: "input_formats",
                        value: format.clone(),
                        problem: "unknown input format (vision or autoware)",
                    })?,
                })
            })
            .collect()
    }

    /// The stage limits these parameters give.
    pub fn stage_config(&self) -> Result<crate::DetectionsConfig, ConfigError> {
        Ok(crate::DetectionsConfig {
            max_age_ns: seconds_ns(Self::STAGE, "max_age_s", self.max_age_s, true)?,
            max_future_ns: seconds_ns(Self::STAGE, "max_future_s", self.max_future_s, true)?,
            keep_unknown_class: self.keep_unknown_class,
        })
    }
}

/// Where a stage publishes its markers, and how long they stay on screen.
#[derive(Debug, Clone, PartialEq)]
pub struct MarkerOutput {
    /// The `visualization_msgs/MarkerArray` topic.
    pub topic: String,
    /// Lifetime of each marker in seconds (0: until replaced).
    pub lifetime_s: f64,
}

/// The markers output of a stage's `markers`, `markers_topic` and `marker_lifetime_s`: `None`
/// when turned off or the topic is empty, an error for a negative or non-finite lifetime.
fn marker_output(
    stage: &'static str,
    on: bool,
    topic: &str,
    lifetime_s: f64,
) -> Result<Option<MarkerOutput>, ConfigError> {
    seconds_ns(stage, "marker_lifetime_s", lifetime_s, true)?;
    Ok((on && !topic.is_empty()).then(|| MarkerOutput {
        topic: topic.to_string(),
        lifetime_s,
    }))
}

impl TrackerParams {
    /// The markers these parameters ask for (see [`MarkerOutput`]).
    pub fn markers_output(&self) -> Result<Option<MarkerOutput>, ConfigError> {
        marker_output(
            Self::STAGE,
            self.markers,
            &self.markers_topic,
            self.marker_lifetime_s,
        )
    }

    /// The stage frames and buffering these parameters give.
    pub fn stage_config(&self) -> crate::TrackerStageConfig {
        crate::TrackerStageConfig {
            map_frame: self.map_frame.clone(),
            base_frame: self.base_frame.clone(),
            max_pending: self.max_pending,
            tf_buffer: self.tf_buffer,
        }
    }
}

impl ForecasterParams {
    /// The markers these parameters ask for (see [`MarkerOutput`]).
    pub fn markers_output(&self) -> Result<Option<MarkerOutput>, ConfigError> {
        marker_output(
            Self::STAGE,
            self.markers,
            &self.markers_topic,
            self.marker_lifetime_s,
        )
    }

    /// `horizon_s`, checked: finite and not negative.
    pub fn horizon(&self) -> Result<f64, ConfigError> {
        seconds_ns(Self::STAGE, "horizon_s", self.horizon_s, true).map(|_| self.horizon_s)
    }
}

impl RecorderParams {
    /// `shard_seconds` in nanoseconds, checked: a positive number of at most a year.
    pub fn shard_ns(&self) -> Result<i64, ConfigError> {
        let ns = seconds_ns(Self::STAGE, "shard_seconds", self.shard_seconds, false)?;
        if self.shard_seconds > 365.0 * 86_400.0 {
            return Err(ConfigError::Invalid {
                stage: Self::STAGE,
                name: "shard_seconds",
                value: self.shard_seconds.to_string(),
                problem: "more than a year",
            });
        }
        Ok(ns)
    }

    /// `idle_timeout_s` as a duration (`None`: no timeout), checked: finite and not negative.
    pub fn idle_timeout(&self) -> Result<Option<std::time::Duration>, ConfigError> {
        seconds_ns(Self::STAGE, "idle_timeout_s", self.idle_timeout_s, true)?;
        Ok((self.idle_timeout_s > 0.0)
            .then(|| std::time::Duration::from_secs_f64(self.idle_timeout_s)))
    }
}

/// Seconds as nanoseconds: finite, positive (or zero where `zero_ok`), at most `i64::MAX` ns.
fn seconds_ns(
    stage: &'static str,
    name: &'static str,
    s: f64,
    zero_ok: bool,
) -> Result<i64, ConfigError> {
    let ok = s.is_finite() && (s > 0.0 || (zero_ok && s == 0.0)) && s * 1e9 < i64::MAX as f64;
    if !ok {
        return Err(ConfigError::Invalid {
            stage,
            name,
            value: s.to_string(),
            problem: if zero_ok {
                "must be a non-negative number of seconds"
            } else {
                "must be a positive number of seconds"
            },
        });
    }
    Ok((s * 1e9) as i64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_durations_convert_to_the_stage_defaults() {
        let d = PipelineConfig::default().detections.stage_config().unwrap();
        assert_eq!(
            (d.max_age_ns, d.max_future_ns),
            (2_000_000_000, 500_000_000)
        );
    }

    #[test]
    fn set_checks_names_and_types() {
        let mut c = PipelineConfig::default();
        c.set("tracker", "max_pending", &ParamValue::Int(3))
            .unwrap();
        assert_eq!(c.tracker.max_pending, 3);
        c.set("forecaster", "horizon_s", &ParamValue::Int(2))
            .unwrap();
        assert_eq!(c.forecaster.horizon_s, 2.0);
        let e = c
            .set("tracker", "max_pending", &ParamValue::Int(-1))
            .unwrap_err();
        assert!(e.to_string().contains("non-negative integer"), "{e}");
        let e = c
            .set("tracker", "map", &ParamValue::String("x".into()))
            .unwrap_err();
        assert!(e.to_string().contains("unknown parameter \"map\""), "{e}");
        assert!(e.to_string().contains("map_frame"), "{e}");
        assert!(matches!(
            c.set("planner", "x", &ParamValue::Bool(true)),
            Err(ConfigError::Stage(_))
        ));
    }

    #[test]
    fn durations_are_checked() {
        let mut c = PipelineConfig::default();
        assert_eq!(c.recorder.shard_ns().unwrap(), 60_000_000_000);
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY, 1e12] {
            c.recorder.shard_seconds = bad;
            assert!(c.recorder.shard_ns().is_err(), "shard_seconds {bad}");
        }
        c.detections.max_age_s = -0.5;
        let e = c.detections.stage_config().unwrap_err().to_string();
        assert!(e.contains("max_age_s") && e.contains("non-negative"), "{e}");
        c.forecaster.horizon_s = f64::NAN;
        assert!(c.forecaster.horizon().is_err());
    }

    #[test]
    fn fields_carry_docs_and_defaults() {
        let f = PipelineConfig::default().fields("forecaster").unwrap();
        let modes = f.iter().find(|f| f.name == "modes").unwrap();
        assert_eq!(modes.value, ParamValue::Int(0));
        assert!(
            modes.doc.starts_with("K: most paths per object") && modes.doc.ends_with("velocity)."),
            "{}",
            modes.doc
        );
        assert!(
            !modes.doc.contains("  "),
            "doc lines are joined with one space"
        );
    }
}
