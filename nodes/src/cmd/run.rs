//! `ppt run BAG --out DIR`: the whole pipeline in one process over a bag, as fast as the data
//! allows. The four stages are the same code `ppt node` runs, each on its own thread, joined by
//! bounded channels instead of DDS; frames keep their order, so the output is deterministic
//! and two runs can be compared byte for byte.

use std::path::PathBuf;
use std::sync::mpsc::{sync_channel, Receiver, SyncSender};
use std::thread;
use std::time::{Duration, Instant};

use anyhow::{anyhow, Context, Result};
use clap::Args;
use ppt_dataset::Provenance;
use ppt_msgs::autoware_perception_msgs::{PredictedObjects, TrackedObjects};
use ppt_msgs::tf2_msgs::TFMessage;
use ppt_msgs::vision_msgs::Detection3DArray;
use ppt_rosbag::{BagReader, WriterOptions};

use crate::bagio::{decode, TypedBagWriter};
use crate::cmd::track_bag::{
    load_config, DEFAULT_DETECTOR, DETECTIONS_TOPIC, TF_TOPIC, TRACKS_TOPIC,
};
use crate::stages::forecaster::ForecasterStage;
use crate::stages::recorder::{RecorderConfig, RecorderStage};
use crate::stages::{
    DetectionFrame, DetectionsConfig, DetectionsStage, TrackerStage, TrackerStageConfig,
};

/// Topic the forecasts are written to.
pub const PREDICTIONS_TOPIC: &str = "/predictions";

/// Arguments of `ppt run`.
#[derive(Args)]
pub struct RunArgs {
    /// Input bag with `/detections` and `/tf`.
    bag: PathBuf,
    /// Output folder: `bag/` (with /tracks and /predictions) and `dataset/` (trajectory shards).
    #[arg(long)]
    out: PathBuf,
    /// Forecaster model folder (from `ppt train`); default: constant velocity.
    #[arg(long)]
    model: Option<PathBuf>,
    /// Tracker configuration TOML; default: the shipped AB3DMOT one.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Seconds of stamps per committed dataset shard.
    #[arg(long, default_value_t = 60.0)]
    shard_seconds: f64,
}

/// Input of the detections stage.
enum Raw {
    Tf(TFMessage),
    Detections(Detection3DArray, i64),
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

impl RunArgs {
    /// Runs the pipeline and prints a summary.
    pub fn run(self) -> Result<()> {
        let start = Instant::now();
        let tracker_cfg = load_config(self.config.as_deref())?;
        let forecaster = match &self.model {
            Some(dir) => ForecasterStage::from_model_dir(dir)
                .with_context(|| format!("loading model {}", dir.display()))?,
            None => ForecasterStage::constant_velocity(),
        };
        let log = self
            .bag
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "bag".into());
        let recorder = RecorderStage::open(RecorderConfig {
            out: self.out.join("dataset"),
            shard_ns: (self.shard_seconds * 1e9) as i64,
            source: format!("{}+{}", DEFAULT_DETECTOR, tracker_cfg.name),
            log: log.clone(),
            provenance: Provenance {
                detector: DEFAULT_DETECTOR.into(),
                tracker: tracker_cfg.name.clone(),
                tracker_config_hash: tracker_cfg.stable_hash(),
                source_bag: self.bag.display().to_string(),
                source_bag_sha256: String::new(),
                software_version: env!("CARGO_PKG_VERSION").into(),
            },
        })?;
        let mut writer = TypedBagWriter::create(&self.out.join("bag"), WriterOptions::default())?;
        let reader = BagReader::open(&self.bag)
            .with_context(|| format!("opening bag {}", self.bag.display()))?;

        let (raw_tx, raw_rx) = sync_channel::<Raw>(64);
        let (det_tx, det_rx) = sync_channel::<ForTracker>(64);
        let (trk_tx, trk_rx) = sync_channel::<TrackedObjects>(64);
        let (out_tx, out_rx) = sync_channel::<(TrackedObjects, Vec<PredictedObjects>)>(64);

        let detections = thread::spawn(move || detections_stage(raw_rx, det_tx));
        let tracking = thread::spawn(move || tracker_stage(tracker_cfg, det_rx, trk_tx));
        let forecasting = thread::spawn(move || forecaster_stage(forecaster, trk_rx, out_tx));
        let sink = thread::spawn(
            move || -> Result<(u64, u64, RecorderStage, TypedBagWriter)> {
                let mut recorder = recorder;
                let (mut tracks, mut forecasts) = (0u64, 0u64);
                for (t, predictions) in out_rx {
                    let stamp = crate::convert::stamp_of(&t.header.stamp);
                    tracks += t.objects.len() as u64;
                    writer.write(TRACKS_TOPIC, stamp, &t)?;
                    recorder.handle_tracks(&t)?;
                    for p in predictions {
                        forecasts += p.objects.len() as u64;
                        writer.write(PREDICTIONS_TOPIC, stamp, &p)?;
                    }
                }
                Ok((tracks, forecasts, recorder, writer))
            },
        );

        let mut messages = 0u64;
        let read_result: Result<()> = (|| {
            for raw in reader.messages(&[DETECTIONS_TOPIC, TF_TOPIC]) {
                let raw = raw.with_context(|| format!("reading {}", self.bag.display()))?;
                messages += 1;
                let item = if &*raw.topic == TF_TOPIC {
                    Raw::Tf(decode(&raw)?)
                } else {
                    Raw::Detections(decode(&raw)?, i64::try_from(raw.log_time_ns)?)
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

fn detections_stage(rx: Receiver<Raw>, tx: SyncSender<ForTracker>) -> Result<StageReport> {
    let mut stage = DetectionsStage::new(DetectionsConfig::default());
    let (mut busy, mut calls) = (Duration::ZERO, 0u64);
    for item in rx {
        match item {
            Raw::Tf(tf) => send(&tx, ForTracker::Tf(tf))?,
            Raw::Detections(msg, now) => {
                let t = Instant::now();
                let frames = stage.handle_detection_array(DEFAULT_DETECTOR, &msg, Some(now));
                busy += t.elapsed();
                calls += 1;
                for f in frames {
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
    cfg: ppt_tracking::TrackerConfig,
    rx: Receiver<ForTracker>,
    tx: SyncSender<TrackedObjects>,
) -> Result<StageReport> {
    let mut stage = TrackerStage::new(cfg, TrackerStageConfig::default())?;
    let (mut busy, mut calls) = (Duration::ZERO, 0u64);
    for item in rx {
        let t = Instant::now();
        let out = match item {
            ForTracker::Tf(tf) => stage.handle_tf(&tf),
            ForTracker::Frame(msg) => {
                stage.handle_detections(DetectionFrame::from_msg(DEFAULT_DETECTOR, &msg).0)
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
