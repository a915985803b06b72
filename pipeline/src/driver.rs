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
use crate::config::{ConfigError, DetectionsParams, PipelineConfig, StageParams};
use crate::convert::stamp_of;
use crate::error::{PipelineError, Result};
use crate::{
    DetectionFrame, DetectionsStage, ForecasterStage, InputFormat, RecorderStage, TrackerStage,
};

/// One detections input: topic, detector name and message type.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DetectionInput {
    /// Topic the detections are read from.
    pub topic: String,
    /// Detector name the frames are tagged with.
    pub detector: String,
    /// Message type of the topic.
    pub format: InputFormat,
}

/// The `detections` stage's inputs, checked: three lists of the same, non-zero length.
pub fn detection_inputs(p: &DetectionsParams) -> Result<Vec<DetectionInput>, ConfigError> {
    let (topics, detectors, formats) = (&p.input_topics, &p.input_detectors, &p.input_formats);
    if topics.len() != detectors.len() || topics.len() != formats.len() || topics.is_empty() {
        return Err(ConfigError::Invalid {
            stage: DetectionsParams::STAGE,
            name: "input_topics",
            value: format!(
                "{} topics, {} detectors, {} formats",
                topics.len(),
                detectors.len(),
                formats.len()
            ),
            problem: "input_topics, input_detectors and input_formats must have the same, \
                      non-zero length",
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
                    stage: DetectionsParams::STAGE,
                    name: "input_formats",
                    value: format.clone(),
                    problem: "unknown input format (vision or autoware)",
                })?,
            })
        })
        .collect()
}

/// What the driver hands its sink, in order: each frame of tracks, then its forecasts.
#[derive(Debug)]
pub enum Output<'a> {
    /// A frame of tracks, released by the message logged at `log_time_ns`.
    Tracks {
        /// Log time of the message that released the frame (the last message at the end).
        log_time_ns: u64,
        /// The tracks.
        tracks: &'a TrackedObjects,
        /// The `map <- base` pose the frame was tracked with, while it is known.
        map_from_base: Option<Pose>,
    },
    /// The forecasts of the frame of tracks just before.
    Predictions {
        /// As the tracks'.
        log_time_ns: u64,
        /// The forecasts.
        predictions: &'a PredictedObjects,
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

/// The stages of one bag.
pub struct BagDriver {
    inputs: Vec<DetectionInput>,
    tf_topic: String,
    /// Detector whose frames the tracker takes.
    tracked: String,
    detections: DetectionsStage,
    tracker: TrackerStage,
    forecaster: Option<ForecasterStage>,
    recorder: Option<RecorderStage>,
    /// Busy time and calls of detections, tracker, forecaster.
    busy: [(Duration, u64); 3],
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
            inputs: detection_inputs(&cfg.detections)?,
            tf_topic: cfg.tracker.tf_topic.clone(),
            tracked: cfg.tracker.detector.clone(),
            detections: DetectionsStage::new(cfg.detections.stage_config()?),
            tracker: TrackerStage::new(tracker, cfg.tracker.stage_config()).map_err(|source| {
                PipelineError::Tracker {
                    config: cfg.tracker.config.clone(),
                    source,
                }
            })?,
            forecaster,
            recorder,
            busy: [(Duration::ZERO, 0); 3],
            last_log_time: 0,
            messages: 0,
        })
    }

    /// The topics to read from the bag: the transforms, then every detections input.
    pub fn topics(&self) -> Vec<&str> {
        std::iter::once(self.tf_topic.as_str())
            .chain(self.inputs.iter().map(|i| i.topic.as_str()))
            .collect()
    }

    /// Feeds one message of [`BagDriver::topics`]; every frame it completes goes to `sink`.
    pub fn handle(
        &mut self,
        raw: &RawMessage,
        sink: &mut dyn FnMut(Output<'_>) -> Result<()>,
    ) -> Result<()> {
        self.messages += 1;
        self.last_log_time = raw.log_time_ns;
        let tracks = if *raw.topic == *self.tf_topic {
            let tf: TFMessage = decode(raw)?;
            self.timed(1, |d| d.tracker.handle_tf(&tf))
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
            let frames = match self.inputs[input].format {
                InputFormat::Vision => {
                    let msg: Detection3DArray = decode(raw)?;
                    let detector = self.inputs[input].detector.clone();
                    self.timed(0, |d| {
                        d.detections.handle_detection_array(&detector, &msg, now)
                    })
                }
                InputFormat::Autoware => {
                    let msg: DetectedObjects = decode(raw)?;
                    let detector = self.inputs[input].detector.clone();
                    self.timed(0, |d| {
                        d.detections.handle_detected_objects(&detector, &msg, now)
                    })
                }
            };
            let mut tracks = Vec::new();
            let tracked = self.tracked.clone();
            for f in frames.into_iter().filter(|f| f.detector == tracked) {
                // Through the normalised message, as the `detections` node publishes it.
                let (frame, _) = DetectionFrame::from_msg(&tracked, &f.to_msg());
                tracks.extend(self.timed(1, |d| d.tracker.handle_detections(frame)));
            }
            tracks
        };
        self.emit(raw.log_time_ns, tracks, sink)
    }

    /// Places the frames still waiting for a transform and returns what ran.
    pub fn finish(
        mut self,
        sink: &mut dyn FnMut(Output<'_>) -> Result<()>,
    ) -> Result<DriverSummary> {
        let rest = self.tracker.finish();
        self.emit(self.last_log_time, rest, sink)?;
        let mut reports = vec![
            StageReport {
                name: "detections",
                busy: self.busy[0].0,
                calls: self.busy[0].1,
                counters: self.detections.counters().to_string(),
            },
            StageReport {
                name: "tracker",
                busy: self.busy[1].0,
                calls: self.busy[1].1,
                counters: self.tracker.counters().to_string(),
            },
        ];
        if let Some(f) = &self.forecaster {
            reports.push(StageReport {
                name: "forecaster",
                busy: self.busy[2].0,
                calls: self.busy[2].1,
                counters: f.counters().to_string(),
            });
        }
        Ok(DriverSummary {
            messages: self.messages,
            reports,
            recorder: self.recorder,
        })
    }

    /// Runs `f` on the stages, adding its time to stage `i`'s busy time.
    fn timed<T>(&mut self, i: usize, f: impl FnOnce(&mut Self) -> T) -> T {
        let start = Instant::now();
        let out = f(self);
        self.busy[i].0 += start.elapsed();
        self.busy[i].1 += 1;
        out
    }

    /// Hands each frame of tracks to the sink, the recorder and the forecaster, in that order.
    fn emit(
        &mut self,
        log_time_ns: u64,
        tracks: Vec<TrackedObjects>,
        sink: &mut dyn FnMut(Output<'_>) -> Result<()>,
    ) -> Result<()> {
        for n in self.tracker.take_notices() {
            tracing::warn!("tracker: {n}");
        }
        for t in tracks {
            let map_from_base = self.tracker.map_from_base_at(stamp_of(&t.header.stamp));
            sink(Output::Tracks {
                log_time_ns,
                tracks: &t,
                map_from_base,
            })?;
            if let Some(r) = self.recorder.as_mut() {
                r.handle_tracks(&t)?;
            }
            if self.forecaster.is_some() {
                let predictions =
                    self.timed(2, |d| d.forecaster.as_mut().map(|f| f.handle_tracks(&t)));
                for p in predictions.into_iter().flatten() {
                    sink(Output::Predictions {
                        log_time_ns,
                        predictions: &p,
                    })?;
                }
            }
        }
        Ok(())
    }
}
