//! `ppt track BAG --out DIR` (bag mode): replays `/detections` and `/tf` of a bag in log-time
//! order through the same `detections` and `tracker` stages as `ppt node`, and writes the
//! tracks as `/tracks` (autoware TrackedObjects in `map`) into a new bag. `--all BAGS...` runs
//! bags in parallel, one output bag per input under `--out`.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use ppt_msgs::autoware_perception_msgs::TrackedObjects;
use ppt_msgs::tf2_msgs::TFMessage;
use ppt_msgs::vision_msgs::Detection3DArray;
use ppt_rosbag::{BagReader, WriterOptions};
use ppt_tracking::TrackerConfig;
use rayon::prelude::*;

use crate::bagio::{decode, TypedBagWriter};
use crate::stages::{
    DetectionFrame, DetectionsConfig, DetectionsStage, TrackerStage, TrackerStageConfig,
};

/// Topic the detections are read from.
pub const DETECTIONS_TOPIC: &str = "/detections";
/// Topic the ego transforms are read from.
pub const TF_TOPIC: &str = "/tf";
/// Topic the tracks are written to.
pub const TRACKS_TOPIC: &str = "/tracks";
/// Detector name bag-mode detections are tagged with (the `detections` node's default).
pub const DEFAULT_DETECTOR: &str = "primary";

/// What one bag gave.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TrackBagSummary {
    /// Frames of tracks written.
    pub frames: u64,
    /// Track boxes written over all frames.
    pub boxes: u64,
    /// Counters of both stages, `detections: ...; tracker: ...`.
    pub counters: String,
}

/// The tracker configuration from `--config`, or the shipped AB3DMOT one.
pub fn load_config(config: Option<&Path>) -> Result<TrackerConfig> {
    Ok(match config {
        Some(p) => TrackerConfig::from_file(p)
            .with_context(|| format!("loading tracker config {}", p.display()))?,
        None => TrackerConfig::ab3dmot()?,
    })
}

/// Tracks one bag into the bag directory `out`.
pub fn track_bag(bag: &Path, out: &Path, cfg: &TrackerConfig) -> Result<TrackBagSummary> {
    let reader = BagReader::open(bag).with_context(|| format!("opening bag {}", bag.display()))?;
    let mut detections = DetectionsStage::new(DetectionsConfig::default());
    let mut tracker = TrackerStage::new(cfg.clone(), TrackerStageConfig::default())?;
    let mut writer = TypedBagWriter::create(out, WriterOptions::default())?;
    let mut summary = TrackBagSummary {
        frames: 0,
        boxes: 0,
        counters: String::new(),
    };
    let mut write = |log_time: u64, tracks: Vec<TrackedObjects>| -> Result<()> {
        let stamp = i64::try_from(log_time).context("log time overflows i64")?;
        for t in tracks {
            summary.frames += 1;
            summary.boxes += t.objects.len() as u64;
            writer.write(TRACKS_TOPIC, stamp, &t)?;
        }
        Ok(())
    };
    let mut last_time = 0u64;
    for raw in reader.messages(&[DETECTIONS_TOPIC, TF_TOPIC]) {
        let raw = raw.with_context(|| format!("reading {}", bag.display()))?;
        last_time = raw.log_time_ns;
        let out = if &*raw.topic == TF_TOPIC {
            tracker.handle_tf(&decode::<TFMessage>(&raw)?)
        } else {
            let msg = decode::<Detection3DArray>(&raw)?;
            let now = i64::try_from(raw.log_time_ns).ok();
            // Through the normalised message, exactly as `ppt node detections` hands frames
            // to `ppt node tracker`, so offline and live tracks agree bit for bit.
            detections
                .handle_detection_array(DEFAULT_DETECTOR, &msg, now)
                .into_iter()
                .flat_map(|f| {
                    tracker.handle_detections(DetectionFrame::from_msg(&f.detector, &f.to_msg()).0)
                })
                .collect()
        };
        for n in tracker.take_notices() {
            tracing::warn!(bag = %bag.display(), "{n}");
        }
        write(raw.log_time_ns, out)?;
    }
    let rest = tracker.finish();
    write(last_time, rest)?;
    for n in tracker.take_notices() {
        tracing::warn!(bag = %bag.display(), "{n}");
    }
    writer.finish()?;
    summary.counters = format!(
        "detections: {}; tracker: {}",
        detections.counters(),
        tracker.counters()
    );
    Ok(summary)
}

/// `ppt track BAG --out DIR` or `ppt track --all BAGS... --out DIR`.
pub fn run(bags: &[PathBuf], out: &Path, config: Option<&Path>, all: bool) -> Result<()> {
    let cfg = load_config(config)?;
    if !all {
        let [bag] = bags else {
            bail!("ppt track takes one BAG (use --all for several)");
        };
        let s = track_bag(bag, out, &cfg)?;
        println!(
            "{}: {} frames, {} track boxes -> {} ({})",
            bag.display(),
            s.frames,
            s.boxes,
            out.display(),
            s.counters
        );
        return Ok(());
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let bar = ProgressBar::new(bags.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} bags {elapsed}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let results: Vec<Result<(PathBuf, TrackBagSummary)>> = bags
        .par_iter()
        .map(|bag| {
            let name = bag
                .file_name()
                .with_context(|| format!("{} has no file name", bag.display()))?;
            let dest = out.join(name);
            let r = track_bag(bag, &dest, &cfg).map(|s| (dest, s));
            bar.inc(1);
            r
        })
        .collect();
    bar.finish_and_clear();
    let mut failed = 0usize;
    for (bag, r) in bags.iter().zip(results) {
        match r {
            Ok((dest, s)) => println!(
                "{}: {} frames, {} track boxes -> {}",
                bag.display(),
                s.frames,
                s.boxes,
                dest.display()
            ),
            Err(e) => {
                failed += 1;
                eprintln!("{}: {e:#}", bag.display());
            }
        }
    }
    if failed > 0 {
        bail!("{failed} of {} bags failed", bags.len());
    }
    Ok(())
}
