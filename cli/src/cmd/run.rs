//! `ppt run BAG --out DIR`: the whole pipeline in one process over a bag, as fast as the data
//! allows: the in-process driver (`ppt_pipeline::driver`) over the four stages `ppt node`
//! runs, with the configuration the nodes take. Frames keep their order, so the output is
//! deterministic and two runs can be compared byte for byte.

use std::path::{Path, PathBuf};
use std::sync::mpsc::sync_channel;
use std::thread;
use std::time::Instant;

use anyhow::{anyhow, Context, Result};
use clap::Args;
use ppt_geometry::Pose;
use ppt_kitti::devkit::KittiClass;
use ppt_msgs::autoware_perception_msgs::{PredictedObjects, TrackedObjects};
use ppt_msgs::ppt_msgs::ModelVersion;
use ppt_pipeline::bagio::{offline_options, TypedBagWriter};
use ppt_pipeline::convert::stamp_of;
use ppt_pipeline::driver::{BagDriver, Output};
use ppt_pipeline::markers::BagMarkers;
use ppt_pipeline::{ForecasterStage, PipelineError, RecorderConfig, RecorderStage};
use ppt_rosbag::{BagReader, RawMessage};

use super::e2e_forecast::{evaluate_forecast_bags, E2eBagOptions};
use super::eval_tracking::{evaluate_bags, BagEvalOptions};
use super::interrupt;
use super::recover::Recovering;

/// Arguments of `ppt run`.
#[derive(Args)]
pub struct RunArgs {
    /// Input bag with the detections (`/detections`) and `/tf`.
    bag: PathBuf,
    /// Output folder: `bag/` (with /tracks and /predictions) and `dataset/` (the trajectories, a
    /// Hive tree `source=S/log=L/part-N.parquet`).
    #[arg(long)]
    out: PathBuf,
    /// The nodes' params file (`launch_scripts/params.yaml` layout): every stage parameter a
    /// node takes (topics, frames, tracker config, model, modes, horizon, shard length, ...);
    /// the options below override it. Node-only parameters (QoS, sim time, the recorder's bag
    /// and idle timeout) are ignored, the recorder's `output` and `log` are `--out`/dataset and
    /// the bag's name, and `every_frame` is implied: every frame is forecast.
    #[arg(long)]
    params_file: Option<PathBuf>,
    /// Forecaster: `default` (the model shipped in the binary, trained on simulated drives),
    /// `cv` (constant velocity) or a model folder from `ppt train` [default: the params file's
    /// `forecaster.model`, else `default`].
    #[arg(long, value_name = "default|cv|DIR")]
    model: Option<String>,
    /// Tracker configuration TOML; default: the shipped AB3DMOT one.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Detector profile whose `[calibration]` turns the detection scores into probabilities (a
    /// shipped name in profiles/detectors, or a TOML file); default: the params file's
    /// `detector_profile`, else scores are taken as probabilities (with a warning).
    #[arg(long, value_name = "NAME|FILE")]
    detector: Option<String>,
    /// Seconds of stamps per committed dataset part (default 60).
    #[arg(long)]
    shard_seconds: Option<f64>,
    /// Fail on the first damaged part of the input bag; by default damaged chunks are skipped
    /// (warned about, and what was lost is summarised) and every intact message is used.
    #[arg(long)]
    strict: bool,
}

/// A message for the bag-writing thread.
enum ToBag {
    /// A message of the input bag, for the transforms and outlines the bag shows.
    Input(RawMessage),
    Tracks(TrackedObjects, Option<Pose>),
    /// A frame of forecasts and the model version that made it (unless not recorded).
    Predictions(PredictedObjects, Option<ModelVersion>),
}

impl RunArgs {
    /// Runs the pipeline and prints a summary.
    pub fn run(self) -> Result<()> {
        let start = Instant::now();
        interrupt::install();
        for part in ["bag", "dataset"] {
            super::fresh::ensure_fresh(&self.out.join(part), "--out")?;
        }
        let mut cfg = ppt_nodes::pipeline_config(self.params_file.as_deref())?;
        if let Some(m) = &self.model {
            cfg.forecaster.model = m.clone();
        }
        if let Some(c) = &self.config {
            cfg.tracker.config = c.display().to_string();
        }
        if let Some(d) = &self.detector {
            cfg.tracker.detector_profile = d.clone();
        }
        // The rows' source and the provenance name the detector whose profile calibrated the
        // scores, unless the params file names one.
        if cfg.recorder.detector == ppt_pipeline::names::DEFAULT_DETECTOR
            && !cfg.tracker.detector_profile.is_empty()
        {
            let profile = Path::new(&cfg.tracker.detector_profile);
            if let Some(stem) = profile.file_stem().and_then(|s| s.to_str()) {
                cfg.recorder.detector = stem.to_string();
            }
        }
        if let Some(s) = self.shard_seconds {
            cfg.recorder.shard_seconds = s;
        }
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
        let mut driver = BagDriver::new(&cfg, tracker_cfg, Some(forecaster), Some(recorder))?;
        let writer = TypedBagWriter::create(&self.out.join("bag"), offline_options())?;
        let mut markers = BagMarkers::new(&cfg, true)?;
        let present: Vec<String> = reader.topics().iter().map(|t| t.name.to_string()).collect();
        let extra = markers.extra_input_topics(&present);
        let with_markers = markers.takes_inputs();
        let (tracks_topic, predictions_topic) = (
            cfg.tracker.output_topic.clone(),
            cfg.forecaster.output_topic.clone(),
        );
        // The bag (with the markers) is encoded, compressed and written on its own thread,
        // beside the stages.
        let (tx, rx) = sync_channel::<ToBag>(64);
        let input_tx = tx.clone();
        let bag_thread = {
            let (tracks_topic, predictions_topic) =
                (tracks_topic.clone(), predictions_topic.clone());
            let model_topic = cfg.forecaster.model_topic.clone();
            thread::spawn(move || -> Result<(TypedBagWriter, BagMarkers)> {
                let mut writer = writer;
                for m in rx {
                    match m {
                        ToBag::Input(raw) => markers.write_input(&mut writer, &raw)?,
                        ToBag::Tracks(t, ego) => {
                            let stamp = stamp_of(&t.header.stamp);
                            writer.write(&tracks_topic, stamp, &t)?;
                            markers.write_tracks(&mut writer, stamp, &t, ego.as_ref())?;
                        }
                        ToBag::Predictions(p, v) => {
                            let stamp = stamp_of(&p.header.stamp);
                            writer.write(&predictions_topic, stamp, &p)?;
                            if let Some(v) = &v {
                                writer.write(&model_topic, stamp, v)?;
                            }
                            markers.write_predictions(&mut writer, stamp, &p)?;
                        }
                    }
                }
                Ok((writer, markers))
            })
        };
        let (mut tracks, mut forecasts) = (0u64, 0u64);
        let mut sink = |o: Output| -> ppt_pipeline::Result<()> {
            let m = match o {
                Output::Tracks {
                    tracks: t,
                    map_from_base,
                    ..
                } => {
                    tracks += t.objects.len() as u64;
                    ToBag::Tracks(t, map_from_base)
                }
                Output::Predictions {
                    predictions: p,
                    version,
                    ..
                } => {
                    forecasts += p.objects.len() as u64;
                    ToBag::Predictions(p, version)
                }
            };
            tx.send(m)
                .map_err(|_| PipelineError::sink("the bag writer stopped"))
        };
        let driven_topics = driver.topics();
        let topics: Vec<&str> = driven_topics
            .iter()
            .chain(&extra)
            .map(String::as_str)
            .collect();
        let mut input = Recovering::new(reader.messages(&topics), self.strict);
        let driven: Result<_> = (|| {
            for raw in &mut input {
                if interrupt::received().is_some() {
                    break;
                }
                let raw = raw.with_context(|| format!("reading {}", self.bag.display()))?;
                if driven_topics.iter().any(|t| **t == *raw.topic) {
                    driver.handle(&raw, &mut sink)?;
                }
                // Then moved, not copied, to the bag thread for what the bag shows of it.
                if with_markers {
                    input_tx
                        .send(ToBag::Input(raw))
                        .map_err(|_| PipelineError::sink("the bag writer stopped"))?;
                }
            }
            Ok(driver.finish(&mut sink)?)
        })();
        drop((tx, input_tx));
        // The writer's own error, if it stopped, explains a failed send best.
        let (writer, markers) = bag_thread
            .join()
            .map_err(|_| anyhow!("the bag writer panicked"))??;
        let summary = driven?;
        let recorder = summary
            .recorder
            .context("the driver gave no recorder back")?;
        let recorder_counters = recorder.counters().to_string();
        let shards = recorder.finish()?;
        writer.finish()?;

        let elapsed = start.elapsed();
        println!("ppt run {} -> {}", self.bag.display(), self.out.display());
        println!("  input messages:        {}", summary.messages);
        println!("  track boxes:           {tracks} ({tracks_topic})");
        println!("  forecasts:             {forecasts} objects x K paths ({predictions_topic})");
        println!(
            "  trajectories recorded: {} part(s) in {} ({recorder_counters})",
            shards.len(),
            self.out.join("dataset").display()
        );
        if markers.drops != Default::default() {
            println!("  markers:               left out {}", markers.drops);
        }
        if let Some(lost) = input.summary() {
            println!("  input:                 {lost}");
        }
        for r in &summary.reports {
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
        if let Some(stop) = interrupt::received() {
            return Err(stop.into());
        }
        print_tracking_quality(&self.bag, &self.out.join("bag"), &tracks_topic);
        print_forecast_quality(&self.bag, &self.out.join("bag"), &predictions_topic);
        Ok(())
    }
}

/// When the input bag has ground truth (a simulated drive), the tracking quality of the run:
/// `ppt eval tracking`'s bag evaluation ([`evaluate_bags`]) of the tracks just written, per
/// class. Nothing when there is no ground truth; a line saying why when the evaluation fails.
fn print_tracking_quality(input: &Path, output: &Path, tracks_topic: &str) {
    let opts = BagEvalOptions {
        tracks_topic: tracks_topic.to_string(),
        ..BagEvalOptions::default()
    };
    let has_gt =
        BagReader::open(input).is_ok_and(|r| r.topics().iter().any(|t| t.name == opts.gt_topic));
    if !has_gt {
        return;
    }
    let start = Instant::now();
    match evaluate_bags(
        input,
        output,
        &[KittiClass::Car, KittiClass::Pedestrian],
        &opts,
    ) {
        Ok(e) => {
            println!(
                "  tracking quality against {} (3D IoU >= {}, as ppt eval tracking), {:.1} ms:",
                opts.gt_topic,
                opts.iou,
                start.elapsed().as_secs_f64() * 1e3
            );
            for line in e.scope_lines(&opts.visibility_topic).lines() {
                println!("    {line}");
            }
            for (class, r) in &e.results {
                println!(
                    "    {class:<11} sAMOTA {:.3}  MOTA {:.3}  IDS {}  (GT boxes {}, recall {:.3}, precision {:.3})",
                    r.samota,
                    r.clear.mota(),
                    r.clear.id_switches,
                    r.clear.num_gt,
                    r.clear.recall(),
                    r.clear.precision(),
                );
            }
        }
        Err(e) => println!("  tracking quality: not evaluated: {e:#}"),
    }
}

/// When the input bag has ground truth, the forecast quality of the run: the forecasts just
/// written scored end to end ([`evaluate_forecast_bags`]: matched to visible ground truth, then
/// minADE6, minFDE6 and MR@2m against the matched agent's future), per class. Nothing when there
/// is no ground truth; a line saying why when the evaluation fails.
fn print_forecast_quality(input: &Path, output: &Path, predictions_topic: &str) {
    let opts = E2eBagOptions {
        predictions_topic: predictions_topic.to_string(),
        ..E2eBagOptions::default()
    };
    let has_gt =
        BagReader::open(input).is_ok_and(|r| r.topics().iter().any(|t| t.name == opts.gt_topic));
    if !has_gt {
        return;
    }
    let start = Instant::now();
    match evaluate_forecast_bags(input, output, &opts) {
        Ok(e) => {
            println!(
                "  forecast quality against {} (end to end, as ppt eval forecast --gt --predictions), {:.1} ms:",
                opts.gt_topic,
                start.elapsed().as_secs_f64() * 1e3
            );
            for line in e.lines(&opts).lines() {
                println!("    {line}");
            }
        }
        Err(e) => println!("  forecast quality: not evaluated: {e:#}"),
    }
}
