//! `ppt run BAG --out DIR`: the whole pipeline in one process over a bag, as fast as the data
//! allows. The four stages are the same code `ppt node` runs, each on its own thread, joined by
//! bounded channels instead of DDS; frames keep their order, so the output is deterministic
//! and two runs can be compared byte for byte.

use std::path::{Path, PathBuf};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender};
use std::thread;
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};
use clap::Args;
use ppt_msgs::autoware_perception_msgs::{DetectedObjects, PredictedObjects, TrackedObjects};
use ppt_msgs::tf2_msgs::TFMessage;
use ppt_msgs::vision_msgs::Detection3DArray;
use ppt_pipeline::bagio::{decode, TypedBagWriter};
use ppt_pipeline::config::{DetectionsParams, PipelineConfig};
use ppt_pipeline::{
    DetectionFrame, DetectionsStage, ForecasterStage, InputFormat, RecorderConfig, RecorderStage,
    TrackerStage,
};
use ppt_rosbag::{BagReader, WriterOptions};

/// Arguments of `ppt run`.
#[derive(Args)]
pub struct RunArgs {
    /// Input bag with the detections (`/detections`) and `/tf`.
    bag: PathBuf,
    /// Output folder: `bag/` (with /tracks and /predictions) and `dataset/` (trajectory shards).
    #[arg(long)]
    out: PathBuf,
    /// The nodes' params file (`launch_scripts/params.yaml` layout): every stage parameter a
    /// node takes (topics, frames, tracker config, model, modes, horizon, shard length, ...);
    /// the options below override it. Node-only parameters (QoS, sim time, the recorder's bag
    /// and idle timeout) are ignored, the recorder's `output` and `log` are `--out`/dataset and
    /// the bag's name, and `every_frame` is implied: every frame is forecast.
    #[arg(long)]
    params_file: Option<PathBuf>,
    /// Forecaster model folder (from `ppt train`); default: constant velocity.
    #[arg(long)]
    model: Option<PathBuf>,
    /// Tracker configuration TOML; default: the shipped AB3DMOT one.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Seconds of stamps per committed dataset shard (default 60).
    #[arg(long)]
    shard_seconds: Option<f64>,
}

/// Input of the detections stage.
enum Raw {
    Tf(TFMessage),
    /// One detections message, its detector and input format, and its log time.
    Detections(ppt_rosbag::RawMessage, usize, i64),
}

/// Input of the tracker stage.
enum ForTracker {
    Tf(TFMessage),
    Frame(Detection3DArray),
}

/// Busy time and a counter line of one stage, for the summary.
struct StageReport {
    name: &'static str,
    busy: Duration,
    calls: u64,
    counters: String,
}

fn send<T>(tx: &SyncSender<T>, v: T) -> Result<()> {
    tx.send(v)
        .map_err(|_| anyhow!("a downstream stage stopped"))
}

/// Parameters that only a node over DDS has (the `/**` section and transport settings), and
/// the recorder's output and log column, which `ppt run` derives from `--out` and the bag.
fn node_only(stage: &str, name: &str) -> bool {
    const RECORDER: [&str; 5] = ["bag", "detections_topic", "idle_timeout_s", "output", "log"];
    ppt_ros::node::builtin_params()
        .iter()
        .any(|d| d.name == name)
        || (stage == "recorder" && RECORDER.contains(&name))
}

/// The pipeline configuration: defaults, then the stages' sections of `params_file`.
pub fn pipeline_config(params_file: Option<&Path>) -> Result<PipelineConfig> {
    let mut cfg = PipelineConfig::default();
    let Some(path) = params_file else {
        return Ok(cfg);
    };
    for stage in PipelineConfig::STAGES {
        let values = ppt_ros::params::params_from_file(path, &format!("/{stage}"))
            .with_context(|| format!("reading {}", path.display()))?;
        for (name, yaml) in values {
            if node_only(stage, &name) {
                continue;
            }
            let v = ppt_ros::params::value_of_yaml(&yaml)
                .with_context(|| format!("{}: {stage}.{name}: unsupported value", path.display()))
                .and_then(|v| ppt_nodes::param_value(&v))?;
            cfg.set(stage, &name, &v)
                .with_context(|| format!("{}", path.display()))?;
        }
    }
    Ok(cfg)
}

impl RunArgs {
    /// Runs the pipeline and prints a summary.
    pub fn run(self) -> Result<()> {
        let start = Instant::now();
        let mut cfg = pipeline_config(self.params_file.as_deref())?;
        if let Some(m) = &self.model {
            cfg.forecaster.model = m.display().to_string();
        }
        if let Some(c) = &self.config {
            cfg.tracker.config = c.display().to_string();
        }
        if let Some(s) = self.shard_seconds {
            cfg.recorder.shard_seconds = s;
        }
        let inputs = detection_inputs(&cfg.detections)?;
        let reader = BagReader::open(&self.bag)
            .with_context(|| format!("opening bag {}", self.bag.display()))?;
        let tracker_cfg = ppt_pipeline::load_tracker_config(
            (!cfg.tracker.config.is_empty()).then(|| Path::new(&cfg.tracker.config)),
        )?;
        let forecaster = ForecasterStage::from_params(&cfg.forecaster)?;
        cfg.recorder.log = self
            .bag
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "bag".into());
        let recorder = RecorderStage::open(RecorderConfig::new(
            self.out.join("dataset"),
            &cfg.recorder,
            &tracker_cfg,
            &self.bag.display().to_string(),
        )?)?;
        let mut writer = TypedBagWriter::create(&self.out.join("bag"), WriterOptions::default())?;
        let detections_cfg = cfg.detections.stage_config()?;
        let tracker_stage_cfg = cfg.tracker.stage_config();
        let detector = cfg.tracker.detector.clone();
        let (tracks_topic, predictions_topic) = (
            cfg.tracker.output_topic.clone(),
            cfg.forecaster.output_topic.clone(),
        );
        let tracker = TrackerStage::new(tracker_cfg, tracker_stage_cfg)?;

        let (raw_tx, raw_rx) = sync_channel::<Raw>(64);
        let (det_tx, det_rx) = sync_channel::<ForTracker>(64);
        let (trk_tx, trk_rx) = sync_channel::<TrackedObjects>(64);
        let (out_tx, out_rx) = sync_channel::<(TrackedObjects, Vec<PredictedObjects>)>(64);

        let stage_inputs = inputs.clone();
        let tracked = detector.clone();
        let detections = thread::spawn(move || {
            detections_stage(detections_cfg, &stage_inputs, &tracked, raw_rx, det_tx)
        });
        let tracking = thread::spawn(move || tracker_stage(tracker, &detector, det_rx, trk_tx));
        let forecasting = thread::spawn(move || forecaster_stage(forecaster, trk_rx, out_tx));
        let sink = thread::spawn(
            move || -> Result<(u64, u64, RecorderStage, TypedBagWriter)> {
                let mut recorder = recorder;
                let (mut tracks, mut forecasts) = (0u64, 0u64);
                for (t, predictions) in out_rx {
                    let stamp = ppt_pipeline::convert::stamp_of(&t.header.stamp);
                    tracks += t.objects.len() as u64;
                    writer.write(&tracks_topic, stamp, &t)?;
                    recorder.handle_tracks(&t)?;
                    for p in predictions {
                        forecasts += p.objects.len() as u64;
                        writer.write(&predictions_topic, stamp, &p)?;
                    }
                }
                Ok((tracks, forecasts, recorder, writer))
            },
        );

        let mut messages = 0u64;
        let read_result: Result<()> = (|| {
            let tf_topic = cfg.tracker.tf_topic.as_str();
            let topics: Vec<&str> = std::iter::once(tf_topic)
                .chain(inputs.iter().map(|i| i.topic.as_str()))
                .collect();
            for raw in reader.messages(&topics) {
                let raw = raw.with_context(|| format!("reading {}", self.bag.display()))?;
                messages += 1;
                let item = if &*raw.topic == tf_topic {
                    Raw::Tf(decode(&raw)?)
                } else {
                    let input = inputs
                        .iter()
                        .position(|i| *i.topic == *raw.topic)
                        .context("a message of a topic that was not asked for")?;
                    let now = i64::try_from(raw.log_time_ns)?;
                    Raw::Detections(raw, input, now)
                };
                send(&raw_tx, item)?;
            }
            Ok(())
        })();
        drop(raw_tx);
        let join = |h: thread::JoinHandle<Result<StageReport>>| {
            h.join().map_err(|_| anyhow!("stage thread panicked"))?
        };
        let reports = [join(detections)?, join(tracking)?, join(forecasting)?];
        let (tracks, forecasts, recorder, writer) =
            sink.join().map_err(|_| anyhow!("sink thread panicked"))??;
        read_result?;
        let recorder_counters = recorder.counters().to_string();
        let shards = recorder.finish()?;
        writer.finish()?;

        let elapsed = start.elapsed();
        println!("ppt run {} -> {}", self.bag.display(), self.out.display());
        println!("  input messages:        {messages}");
        println!("  track boxes:           {tracks} (/tracks)");
        println!("  forecasts:             {forecasts} objects x K paths (/predictions)");
        println!(
            "  trajectories recorded: {} shard(s) in {} ({recorder_counters})",
            shards.len(),
            self.out.join("dataset").display()
        );
        for r in &reports {
            let per_call = r.busy.as_secs_f64() * 1e3 / r.calls.max(1) as f64;
            println!(
                "  {:<12} {:>8.1} ms busy, {per_call:.3} ms per message; {}",
                r.name,
                r.busy.as_secs_f64() * 1e3,
                r.counters
            );
        }
        println!(
            "  wall time:             {:.1} ms",
            elapsed.as_secs_f64() * 1e3
        );
        Ok(())
    }
}

/// One detections input of the bag: topic, detector name and message type.
#[derive(Debug, Clone)]
struct DetectionInput {
    topic: String,
    detector: String,
    format: InputFormat,
}

/// The `detections` stage's inputs, checked.
fn detection_inputs(p: &DetectionsParams) -> Result<Vec<DetectionInput>> {
    let (topics, detectors, formats) = (&p.input_topics, &p.input_detectors, &p.input_formats);
    if topics.len() != detectors.len() || topics.len() != formats.len() || topics.is_empty() {
        bail!(
            "detections: input_topics, input_detectors and input_formats must have the same, \
             non-zero length ({}, {}, {})",
            topics.len(),
            detectors.len(),
            formats.len()
        );
    }
    topics
        .iter()
        .zip(detectors)
        .zip(formats)
        .map(|((topic, detector), format)| {
            Ok(DetectionInput {
                topic: topic.clone(),
                detector: detector.clone(),
                format: format.parse().map_err(anyhow::Error::msg)?,
            })
        })
        .collect()
}

/// Validates the detections of every input; the frames of the tracker's detector go on.
fn detections_stage(
    cfg: ppt_pipeline::DetectionsConfig,
    inputs: &[DetectionInput],
    tracked: &str,
    rx: Receiver<Raw>,
    tx: SyncSender<ForTracker>,
) -> Result<StageReport> {
    let mut stage = DetectionsStage::new(cfg);
    let (mut busy, mut calls) = (Duration::ZERO, 0u64);
    for item in rx {
        match item {
            Raw::Tf(tf) => send(&tx, ForTracker::Tf(tf))?,
            Raw::Detections(raw, i, now) => {
                let input = &inputs[i];
                let t = Instant::now();
                let frames = match input.format {
                    InputFormat::Vision => stage.handle_detection_array(
                        &input.detector,
                        &decode::<Detection3DArray>(&raw)?,
                        Some(now),
                    ),
                    InputFormat::Autoware => stage.handle_detected_objects(
                        &input.detector,
                        &decode::<DetectedObjects>(&raw)?,
                        Some(now),
                    ),
                };
                busy += t.elapsed();
                calls += 1;
                for f in frames.into_iter().filter(|f| f.detector == tracked) {
                    send(&tx, ForTracker::Frame(f.to_msg()))?;
                }
            }
        }
    }
    Ok(StageReport {
        name: "detections",
        busy,
        calls,
        counters: stage.counters().to_string(),
    })
}

fn tracker_stage(
    mut stage: TrackerStage,
    detector: &str,
    rx: Receiver<ForTracker>,
    tx: SyncSender<TrackedObjects>,
) -> Result<StageReport> {
    let (mut busy, mut calls) = (Duration::ZERO, 0u64);
    for item in rx {
        let t = Instant::now();
        let out = match item {
            ForTracker::Tf(tf) => stage.handle_tf(&tf),
            ForTracker::Frame(msg) => {
                stage.handle_detections(DetectionFrame::from_msg(detector, &msg).0)
            }
        };
        busy += t.elapsed();
        calls += 1;
        for n in stage.take_notices() {
            tracing::warn!("tracker: {n}");
        }
        for o in out {
            send(&tx, o)?;
        }
    }
    for o in stage.finish() {
        send(&tx, o)?;
    }
    Ok(StageReport {
        name: "tracker",
        busy,
        calls,
        counters: stage.counters().to_string(),
    })
}

fn forecaster_stage(
    mut stage: ForecasterStage,
    rx: Receiver<TrackedObjects>,
    tx: SyncSender<(TrackedObjects, Vec<PredictedObjects>)>,
) -> Result<StageReport> {
    let (mut busy, mut calls) = (Duration::ZERO, 0u64);
    for tracks in rx {
        let t = Instant::now();
        let predictions = stage.handle_tracks(&tracks);
        busy += t.elapsed();
        calls += 1;
        send(&tx, (tracks, predictions))?;
    }
    Ok(StageReport {
        name: "forecaster",
        busy,
        calls,
        counters: stage.counters().to_string(),
    })
}
