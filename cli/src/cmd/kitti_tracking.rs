//! `ppt track --kitti DATA --kitti-out DIR`: runs the tracker over KITTI sequences of PointRCNN
//! detections in the `map` frame (ego motion compensated with the oxts poses) and writes KITTI
//! tracking result files, boxes back in each frame's camera frame with their image boxes.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use nalgebra::Point3;
use ppt_kitti::{write_tracking_results, KittiObject, KittiRoot, Sequence};
use ppt_tracking::{DetectorCalibration, Tracker, TrackerConfig};
use rayon::prelude::*;

/// Arguments of `ppt track` in KITTI mode.
#[derive(Args)]
pub struct TrackArgs {
    /// Bag mode: bag(s) with /detections and /tf to track into --out (see `track_bag`).
    #[arg(conflicts_with = "kitti")]
    pub bags: Vec<PathBuf>,
    /// Bag mode: output bag directory (a folder of bags with --all).
    #[arg(long, requires = "bags")]
    pub out: Option<PathBuf>,
    /// Bag mode: track several bags in parallel, one output bag per input under --out.
    #[arg(long, requires = "bags")]
    pub all: bool,
    /// KITTI tracking data folder (detections, calib, oxts), e.g. ../shared/data/kitti.
    #[arg(long, required_unless_present = "bags")]
    pub kitti: Option<PathBuf>,
    /// Sequences to track (comma-separated); default: every sequence with detections.
    #[arg(long, value_delimiter = ',')]
    pub seqs: Vec<u32>,
    /// Folder for the KITTI result files (`NNNN.txt`, one per sequence). In bag mode: one per
    /// bag, NNNN from the bag's name, projected with its /camera_info and /tf_static.
    #[arg(long, required_unless_present = "bags")]
    pub kitti_out: Option<PathBuf>,
    /// Tracker configuration TOML; default: the shipped configs/tracker/ab3dmot.toml.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Detector profile whose `[calibration]` turns the detection scores into probabilities: a
    /// shipped name (profiles/detectors/NAME.toml: lidar_good, pointrcnn_kitti, ...) or a TOML
    /// file. Default: pointrcnn_kitti with --kitti (the data's detections are PointRCNN's);
    /// for bags the params file's `detector_profile`, else scores are taken as probabilities
    /// (with a warning).
    #[arg(long, value_name = "NAME|FILE")]
    pub detector: Option<String>,
    /// Bag mode: the nodes' params file (`launch_scripts/params.yaml` layout), for the
    /// detections and tracker stage parameters (input topics, frames, tracker config, ...).
    #[arg(long, requires = "bags")]
    pub params_file: Option<PathBuf>,
    /// Bag mode: fail on the first damaged part of a bag; by default damaged chunks are
    /// skipped (warned about, what was lost summarised) and every intact message is used.
    #[arg(long, requires = "bags")]
    pub strict: bool,
}

impl TrackArgs {
    /// Tracks the sequences in parallel (one tracker per sequence) and writes the results.
    pub fn run(self) -> Result<()> {
        let Some(kitti) = &self.kitti else {
            let out = self.out.as_deref().context("bag mode needs --out DIR")?;
            return super::track_bag::run(&self, out);
        };
        let kitti_out = self
            .kitti_out
            .as_deref()
            .context("--kitti needs --kitti-out DIR")?;
        super::fresh::ensure_fresh(kitti_out, "--kitti-out")?;
        let cfg = match &self.config {
            Some(p) => TrackerConfig::from_file(p)?,
            None => TrackerConfig::ab3dmot()?,
        };
        let detector = self
            .detector
            .as_deref()
            .unwrap_or(ppt_kitti::DETECTOR_PROFILE);
        let calibration = DetectorCalibration::resolve(detector)
            .with_context(|| format!("detector profile {detector}"))?;
        let root = KittiRoot::new(kitti);
        let seqs = if self.seqs.is_empty() {
            root.sequences()
                .with_context(|| format!("listing sequences in {}", kitti.display()))?
        } else {
            self.seqs.clone()
        };
        std::fs::create_dir_all(kitti_out)
            .with_context(|| format!("creating {}", kitti_out.display()))?;
        tracing::info!(config = %cfg.name, hash = %cfg.stable_hash(), detector = %calibration.name, "tracking {} sequences", seqs.len());
        let bar = ProgressBar::new(seqs.len() as u64);
        bar.set_style(
            ProgressStyle::with_template("{bar:40} {pos}/{len} sequences {elapsed}")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        let results: Vec<Result<(u32, usize)>> = seqs
            .par_iter()
            .map(|&seq| {
                let r = track_one(&root, seq, &cfg, &calibration, kitti_out);
                bar.inc(1);
                r.map(|n| (seq, n))
            })
            .collect();
        bar.finish_and_clear();
        for r in results {
            let (seq, n) = r?;
            tracing::info!("sequence {seq:04}: {n} track boxes written");
        }
        Ok(())
    }
}

fn track_one(
    root: &KittiRoot,
    seq: u32,
    cfg: &TrackerConfig,
    calibration: &DetectorCalibration,
    out: &Path,
) -> Result<usize> {
    let sequence = root
        .load_sequence(seq)
        .with_context(|| format!("loading KITTI sequence {seq:04}"))?;
    for s in &sequence.skipped {
        tracing::warn!("skipped {s}");
    }
    for n in &sequence.notes {
        tracing::warn!("{n}");
    }
    let objects = track_sequence(&sequence, cfg, calibration)?;
    let path = out.join(format!("{seq:04}.txt"));
    std::fs::write(&path, write_tracking_results(&objects))
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(objects.len())
}

/// Tracks one loaded sequence and returns the tracks as KITTI result objects (camera frame).
///
/// Track boxes that do not project into image 2 are left out: KITTI scores only what the
/// camera sees.
pub fn track_sequence(
    seq: &Sequence,
    cfg: &TrackerConfig,
    calibration: &DetectorCalibration,
) -> Result<Vec<KittiObject>> {
    let mut tracker = Tracker::new(cfg.clone(), calibration.clone())?;
    let mut out = Vec::new();
    for f in seq.map_frames() {
        let sensor = Point3::from(f.pose.translation.vector);
        let step = tracker.step_with_sensor(f.stamp, Some(sensor), &f.detections);
        let base_from_map = f.pose.inverse();
        out.extend(step.tracks.iter().filter_map(|t| {
            KittiObject::from_map_box(
                &seq.calib,
                f.frame,
                &base_from_map,
                t.id,
                t.class,
                &t.bbox,
                t.score,
            )
        }));
    }
    let stats = tracker.stats();
    if stats.dropped_invalid > 0 || stats.time_resets > 0 {
        tracing::warn!(
            seq = seq.id,
            dropped = stats.dropped_invalid,
            resets = stats.time_resets,
            "tracker input problems"
        );
    }
    Ok(out)
}
