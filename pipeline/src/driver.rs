//! The in-process driver: the stages over a bag's messages, in log-time order, with no
//! middleware between them. `ppt run` drives every stage, `ppt track BAG` the detections and
//! tracker only; `ppt-nodes` runs the same stages one per process over DDS. Each frame passes
//! between the detections and tracker stages as the normalised message the `detections` node
//! publishes, so offline and live tracks agree bit for bit.

use std::time::{Duration, Instant};

use ppt_geometry::Pose;
use ppt_msgs::autoware_perception_msgs::{DetectedObjects, PredictedObjects, TrackedObjects};
use ppt_msgs::tf2_msgs::TFMessage;
use ppt_msgs::vision_msgs::Detection3DArray;
use ppt_rosbag::RawMessage;

use crate::bagio::decode;
use crate::config::{ConfigError, DetectionInput, DetectionsParams, PipelineConfig, StageParams};
use crate::convert::stamp_of;
use crate::error::{PipelineError, Result};
use crate::{
    DetectionFrame, DetectionsStage, ForecasterStage, InputFormat, RecorderStage, TrackerStage,
};

/// What the driver hands its sink, in order: each frame of tracks, then its forecasts. The
/// sink owns them: the recorder and the forecaster have had the tracks already.
#[derive(Debug)]
pub enum Output {
    /// A frame of tracks, released by the message logged at `log_time_ns`.
    Tracks {
        /// Log time of the message that released the frame (the last message at the end).
        log_time_ns: u64,
        /// The tracks.
        tracks: TrackedObjects,
        /// The `map <- base` pose the frame was tracked with, while it is known.
        map_from_base: Option<Pose>,
    },
    /// The forecasts of the frame of tracks just before.
    Predictions {
        /// As the tracks'.
        log_time_ns: u64,
        /// The forecasts.
        predictions: PredictedObjects,
        /// The model version that made them (as the forecaster node publishes it), unless the
        /// forecaster's `model_topic` is empty.
        version: Option<ppt_msgs::ppt_msgs::ModelVersion>,
    },
}

/// Busy time, calls and counters of one stage, for a summary.
#[derive(Debug, Clone, PartialEq)]
pub struct StageReport {
    /// Stage name.
    pub name: &'static str,
    /// Time spent inside the stage.
    pub busy: Duration,
    /// Messages handed to the stage.
    pub calls: u64,
    /// The stage's counters.
    pub counters: String,
}

/// Time spent in one stage and the calls it took.
#[derive(Debug, Clone, Copy, Default)]
struct Busy {
    time: Duration,
    calls: u64,
}

impl Busy {
    /// Counts one call that began at `start`.
    fn add(&mut self, start: Instant) {
        self.time += start.elapsed();
        self.calls += 1;
    }
}

/// The stages of one bag.
pub struct BagDriver {
    inputs: Vec<DetectionInput>,
    tf_topic: String,
    /// Detector whose frames the tracker takes.
    tracked: String,
    detections: DetectionsStage,
    tracker: TrackerStage,
    forecaster: Option<ForecasterStage>,
    /// Whether frames of forecasts come with their version message (the forecaster's
    /// `model_topic` is set).
    versions: bool,
    recorder: Option<RecorderStage>,
    /// Busy time and calls of detections, tracker, forecaster.
    busy: [Busy; 3],
    last_log_time: u64,
    messages: u64,
}

/// What a driven bag gave.
pub struct DriverSummary {
    /// Messages read from the bag.
    pub messages: u64,
    /// One report per stage that ran.
    pub reports: Vec<StageReport>,
    /// The recorder, finished by the caller (so its counters can be read first).
    pub recorder: Option<RecorderStage>,
}

impl BagDriver {
    /// The detections and tracker stages of `cfg` with `tracker` (the tracker configuration
    /// `cfg.tracker.config` names), and optionally a forecaster and a recorder.
    pub fn new(
        cfg: &PipelineConfig,
        tracker: ppt_tracking::TrackerConfig,
        forecaster: Option<ForecasterStage>,
        recorder: Option<RecorderStage>,
    ) -> Result<Self> {
        Ok(Self {
            inputs: nonempty_inputs(&cfg.detections)?,
            tf_topic: cfg.tracker.tf_topic.clone(),
            tracked: cfg.tracker.detector.clone(),
            detections: DetectionsStage::new(cfg.detections.stage_config()?),
            tracker: TrackerStage::new(
                tracker,
                crate::load_calibration(&cfg.tracker.detector_profile)?,
                cfg.tracker.stage_config(),
            )
            .map_err(|source| PipelineError::Tracker {
                config: cfg.tracker.config.clone(),
                source,
            })?,
            forecaster,
            versions: !cfg.forecaster.model_topic.is_empty(),
            recorder,
            busy: [Busy::default(); 3],
            last_log_time: 0,
            messages: 0,
        })
    }

    /// The topics to read from the bag: the transforms, then every detections input.
    pub fn topics(&self) -> Vec<String> {
        std::iter::once(&self.tf_topic)
            .chain(self.inputs.iter().map(|i| &i.topic))
            .cloned()
            .collect()
    }

    /// Feeds one message of [`BagDriver::topics`]; every frame it completes goes to `sink`.
    pub fn handle(
        &mut self,
        raw: &RawMessage,
        sink: &mut dyn FnMut(Output) -> Result<()>,
    ) -> Result<()> {
        self.messages += 1;
        self.last_log_time = raw.log_time_ns;
        let tracks = if *raw.topic == *self.tf_topic {
            let tf: TFMessage = decode(raw)?;
            let start = Instant::now();
            let tracks = self.tracker.handle_tf(&tf);
            self.busy[1].add(start);
            tracks
        } else {
            let input = self
                .inputs
                .iter()
                .position(|i| *i.topic == *raw.topic)
                .ok_or_else(|| {
                    PipelineError::Message(format!(
                        "a message on {}, which is no input of the driver",
                        raw.topic
                    ))
                })?;
            let now = i64::try_from(raw.log_time_ns).ok();
            let input = &self.inputs[input];
            let frames = match input.format {
                InputFormat::Vision => {
                    let msg: Detection3DArray = decode(raw)?;
                    let start = Instant::now();
                    let frames = self
                        .detections
                        .handle_detection_array(&input.detector, &msg, now);
                    self.busy[0].add(start);
                    frames
                }
                InputFormat::Autoware => {
                    let msg: DetectedObjects = decode(raw)?;
                    let start = Instant::now();
                    let frames =
                        self.detections
                            .handle_detected_objects(&input.detector, &msg, now);
                    self.busy[0].add(start);
                    frames
                }
            };
            let mut tracks = Vec::new();
            for f in frames.into_iter().filter(|f| f.detector == self.tracked) {
                // Through the normalised message, as the `detections` node publishes it.
                let (frame, _) = DetectionFrame::from_msg(&self.tracked, &f.to_msg());
                let start = Instant::now();
                tracks.extend(self.tracker.handle_detections(frame));
                self.busy[1].add(start);
            }
            tracks
        };
        self.emit(raw.log_time_ns, tracks, sink)
    }

    /// Places the frames still waiting for a transform and returns what ran.
    pub fn finish(mut self, sink: &mut dyn FnMut(Output) -> Result<()>) -> Result<DriverSummary> {
        let rest = self.tracker.finish();
        self.emit(self.last_log_time, rest, sink)?;
        let mut reports = vec![
            StageReport {
                name: "detections",
                busy: self.busy[0].time,
                calls: self.busy[0].calls,
                counters: self.detections.counters().to_string(),
            },
            StageReport {
                name: "tracker",
                busy: self.busy[1].time,
                calls: self.busy[1].calls,
                counters: self.tracker.counters().to_string(),
            },
        ];
        if let Some(f) = &self.forecaster {
            reports.push(StageReport {
                name: "forecaster",
                busy: self.busy[2].time,
                calls: self.busy[2].calls,
                counters: f.counters().to_string(),
            });
        }
        Ok(DriverSummary {
            messages: self.messages,
            reports,
            recorder: self.recorder,
        })
    }

    /// Hands each frame of tracks to the recorder and the forecaster, then the tracks and their
    /// forecasts to the sink.
    fn emit(
        &mut self,
        log_time_ns: u64,
        tracks: Vec<TrackedObjects>,
        sink: &mut dyn FnMut(Output) -> Result<()>,
    ) -> Result<()> {
        for n in self.tracker.take_notices() {
            tracing::warn!("tracker: {n}");
        }
        for t in tracks {
            let map_from_base = self.tracker.map_from_base_at(stamp_of(&t.header.stamp));
            if let Some(r) = self.recorder.as_mut() {
                r.handle_tracks(&t)?;
            }
            let predictions = match self.forecaster.as_mut() {
                Some(f) => {
                    let start = Instant::now();
                    let p = f.handle_tracks(&t);
                    self.busy[2].add(start);
                    p.into_iter()
                        .map(|p| {
                            let v = self.versions.then(|| f.version_msg(&p));
                            (p, v)
                        })
                        .collect()
                }
                None => Vec::new(),
            };
            sink(Output::Tracks {
                log_time_ns,
                tracks: t,
                map_from_base,
            })?;
            for (p, version) in predictions {
                sink(Output::Predictions {
                    log_time_ns,
                    predictions: p,
                    version,
                })?;
            }
        }
        Ok(())
    }
}

/// The detections inputs; the driver needs at least one.
fn nonempty_inputs(p: &DetectionsParams) -> Result<Vec<DetectionInput>> {
    let inputs = p.inputs()?;
    if inputs.is_empty() {
        return Err(ConfigError::Invalid {
            stage: DetectionsParams::STAGE,
            name: "input_topics",
            value: "[]".into(),
            problem: "the driver needs at least one detections topic",
        }
        .into());
    }
    Ok(inputs)
}
