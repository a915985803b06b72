//! `ppt track BAG --out DIR` (bag mode): replays `/detections` and `/tf` of a bag in log-time
//! order through the in-process driver with the `detections` and `tracker` stages (as `ppt
//! run`, without the forecaster and the recorder), and writes the
//! tracks as `/tracks` (autoware TrackedObjects in `map`) into a new bag. `--all BAGS...` runs
//! bags in parallel, one output bag per input under `--out`. `--kitti-out DIR` also writes each
//! bag's tracks in KITTI tracking result format, back in the camera frame of each frame, as
//! `DIR/NNNN.txt` (NNNN from the bag's name, e.g. `kitti_0003`), projected with the bag's
//! `/camera_info` and its `/tf_static` base_link -> camera transform.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use ppt_geometry::{Pose, StampNs};
use ppt_kitti::{write_tracking_results, Calib, KittiObject};
use ppt_msgs::autoware_perception_msgs::TrackedObjects;
use ppt_msgs::sensor_msgs::CameraInfo;
use ppt_msgs::tf2_msgs::TFMessage;
use ppt_msgs::vision_msgs::Detection3DArray;
use ppt_pipeline::config::PipelineConfig;
use ppt_pipeline::driver::{BagDriver, Output};
use ppt_pipeline::markers::BagMarkers;
use ppt_rosbag::BagReader;
use ppt_tracking::TrackerConfig;
use rayon::prelude::*;

use ppt_pipeline::bagio::{decode, offline_options, TypedBagWriter};
use ppt_pipeline::convert::{pose_of_transform, projection_of, stamp_of, tracked_state_of};
use ppt_pipeline::names::{CAMERA_INFO_TOPIC, TF_STATIC_TOPIC};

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

/// KITTI result objects of one bag (`--kitti-out`), gathered as its tracks come out.
struct KittiResults {
    /// Sequence number, from the bag's name.
    seq: u32,
    /// The bag's camera.
    calib: Calib,
    /// Frame index (order in the bag) of each `/detections` stamp.
    frames: BTreeMap<StampNs, u32>,
    objects: Vec<KittiObject>,
}

impl KittiResults {
    /// Reads what projecting needs from `bag`: `/camera_info` and `/tf_static`.
    fn open(bag: &Path, reader: &BagReader, base_frame: &str) -> Result<Self> {
        let mut camera: Option<CameraInfo> = None;
        let mut statics = Vec::new();
        for raw in reader.messages(&[CAMERA_INFO_TOPIC, TF_STATIC_TOPIC]) {
            let raw = raw.with_context(|| format!("reading {}", bag.display()))?;
            if &*raw.topic == CAMERA_INFO_TOPIC {
                camera.get_or_insert(decode::<CameraInfo>(&raw)?);
            } else {
                statics.extend(decode::<TFMessage>(&raw)?.transforms);
            }
        }
        let camera = camera.with_context(|| {
            format!(
                "{}: no {CAMERA_INFO_TOPIC}: --kitti-out needs the camera's projection \
                 (`ppt import kitti` bags have it)",
                bag.display()
            )
        })?;
        let frame = camera.header.frame_id.trim_start_matches('/');
        let cam_to_base = statics
            .iter()
            .find(|t| {
                t.header.frame_id.trim_start_matches('/') == base_frame
                    && t.child_frame_id.trim_start_matches('/') == frame
            })
            .with_context(|| {
                format!(
                    "{}: no {base_frame} -> {frame} transform on {TF_STATIC_TOPIC}",
                    bag.display()
                )
            })?;
        let cam_to_base = pose_of_transform(&cam_to_base.transform)
            .with_context(|| format!("{}: {base_frame} -> {frame}", bag.display()))?;
        let p = projection_of(&camera).with_context(|| {
            format!(
                "{}: {CAMERA_INFO_TOPIC} has no usable projection P (non-finite or all zeros)",
                bag.display()
            )
        })?;
        Ok(Self {
            seq: sequence_of(bag)?,
            calib: Calib::from_parts(cam_to_base, p),
            frames: BTreeMap::new(),
            objects: Vec::new(),
        })
    }

    /// Numbers a `/detections` frame: KITTI frames are the bag's detection messages in order.
    fn frame_seen(&mut self, stamp: StampNs) {
        let next = u32::try_from(self.frames.len()).unwrap_or(u32::MAX);
        self.frames.entry(stamp).or_insert(next);
    }

    /// Adds the tracks of one frame, computed with the ego pose `map_from_base`.
    fn add(&mut self, tracks: &TrackedObjects, map_from_base: &Pose) {
        let Some(&frame) = self.frames.get(&stamp_of(&tracks.header.stamp)) else {
            return;
        };
        let base_from_map = map_from_base.inverse();
        self.objects.extend(tracks.objects.iter().filter_map(|o| {
            let s = tracked_state_of(o).ok()?;
            KittiObject::from_map_box(
                &self.calib,
                frame,
                &base_from_map,
                s.id,
                s.class,
                &s.bbox,
                s.score,
            )
        }));
    }

    /// Writes `dir/NNNN.txt`.
    fn write(&self, dir: &Path) -> Result<PathBuf> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let path = dir.join(format!("{:04}.txt", self.seq));
        std::fs::write(&path, write_tracking_results(&self.objects))
            .with_context(|| format!("writing {}", path.display()))?;
        Ok(path)
    }
}

/// The KITTI sequence number of a bag: the digits its name ends with (`kitti_0003` -> 3).
fn sequence_of(bag: &Path) -> Result<u32> {
    let name = bag
        .file_stem()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let stem = name.trim_end_matches(|c: char| c.is_ascii_digit());
    name[stem.len()..].parse().map_err(|_| {
        anyhow::anyhow!(
            "{}: --kitti-out names result files by sequence, and this bag's name does not end \
             in its number (e.g. kitti_0003)",
            bag.display()
        )
    })
}

/// Tracks one bag into the bag directory `out`, and with `kitti_out` also into
/// `kitti_out/NNNN.txt` (KITTI tracking results): the in-process driver with the detections
/// and tracker stages, as `ppt node` configures them by default.
pub fn track_bag(
    bag: &Path,
    out: &Path,
    pipeline: &PipelineConfig,
    cfg: &TrackerConfig,
    kitti_out: Option<&Path>,
    strict: bool,
) -> Result<TrackBagSummary> {
    let reader = BagReader::open(bag).with_context(|| format!("opening bag {}", bag.display()))?;
    let mut kitti = kitti_out
        .map(|_| KittiResults::open(bag, &reader, &pipeline.tracker.base_frame))
        .transpose()?;
    let mut driver = BagDriver::new(pipeline, cfg.clone(), None, None)?;
    let topics = driver.topics();
    if let Some(k) = kitti.as_mut() {
        // KITTI frames are the bag's detection messages in order (the driver's first input,
        // after the transforms).
        let detections = topics.get(1).map(String::as_str).unwrap_or_default();
        for raw in reader.messages(&[detections]) {
            let raw = raw.with_context(|| format!("reading {}", bag.display()))?;
            k.frame_seen(stamp_of(&decode::<Detection3DArray>(&raw)?.header.stamp));
        }
    }
    let mut writer = TypedBagWriter::create(out, offline_options())?;
    let mut markers = BagMarkers::new(pipeline, false)?;
    let (mut frames, mut boxes) = (0u64, 0u64);
    let tracks_topic = pipeline.tracker.output_topic.as_str();
    // The driver's frames are collected per message, then written with their markers.
    let mut pending: Vec<Output> = Vec::new();
    let mut write_pending = |pending: &mut Vec<Output>,
                             writer: &mut TypedBagWriter,
                             markers: &mut BagMarkers|
     -> Result<()> {
        for o in pending.drain(..) {
            let Output::Tracks {
                log_time_ns,
                tracks,
                map_from_base,
            } = o
            else {
                continue;
            };
            if let (Some(k), Some(pose)) = (kitti.as_mut(), &map_from_base) {
                k.add(&tracks, pose);
            }
            frames += 1;
            boxes += tracks.objects.len() as u64;
            let stamp = i64::try_from(log_time_ns)
                .map_err(|_| anyhow::anyhow!("log time {log_time_ns} overflows i64"))?;
            writer.write(tracks_topic, stamp, &tracks)?;
            markers.write_tracks(writer, stamp, &tracks, map_from_base.as_ref())?;
        }
        Ok(())
    };
    let present: Vec<String> = reader.topics().iter().map(|t| t.name.to_string()).collect();
    let extra = markers.extra_input_topics(&present);
    let all: Vec<&str> = topics.iter().chain(&extra).map(String::as_str).collect();
    let mut input = super::recover::Recovering::new(reader.messages(&all), strict);
    for raw in &mut input {
        if super::interrupt::received().is_some() {
            break;
        }
        let raw = raw.with_context(|| format!("reading {}", bag.display()))?;
        markers.write_input(&mut writer, &raw)?;
        if topics.iter().any(|t| **t == *raw.topic) {
            driver.handle(&raw, &mut |o| {
                pending.push(o);
                Ok(())
            })?;
            write_pending(&mut pending, &mut writer, &mut markers)?;
        }
    }
    let summary = driver.finish(&mut |o| {
        pending.push(o);
        Ok(())
    })?;
    write_pending(&mut pending, &mut writer, &mut markers)?;
    writer.finish()?;
    let mut counters: Vec<String> = summary
        .reports
        .iter()
        .map(|r| format!("{}: {}", r.name, r.counters))
        .collect();
    if markers.drops != Default::default() {
        counters.push(format!("markers: {}", markers.drops));
    }
    if let Some(lost) = input.summary() {
        counters.push(format!("input: {lost}"));
    }
    if let (Some(k), Some(dir)) = (&kitti, kitti_out) {
        let path = k.write(dir)?;
        tracing::info!(bag = %bag.display(), "KITTI results -> {}", path.display());
    }
    Ok(TrackBagSummary {
        frames,
        boxes,
        counters: counters.join("; "),
    })
}

/// `ppt track BAG --out DIR` or `ppt track --all BAGS... --out DIR` (`args`' bag mode), with
/// the stage parameters of its params file (the nodes'), its tracker configuration (else the
/// params file's, else the shipped default) and its detector profile (else the params file's
/// `detector_profile`).
pub fn run(args: &super::kitti_tracking::TrackArgs, out: &Path) -> Result<()> {
    let (bags, all, strict) = (args.bags.as_slice(), args.all, args.strict);
    let (params_file, config, detector, kitti_out) = (
        args.params_file.as_deref(),
        args.config.as_deref(),
        args.detector.as_deref(),
        args.kitti_out.as_deref(),
    );
    super::interrupt::install();
    super::fresh::ensure_fresh(out, "--out")?;
    if let Some(k) = kitti_out {
        super::fresh::ensure_fresh(k, "--kitti-out")?;
    }
    let mut pipeline = ppt_nodes::pipeline_config(params_file)?;
    if let Some(c) = config {
        pipeline.tracker.config = c.display().to_string();
    }
    if let Some(d) = detector {
        pipeline.tracker.detector_profile = d.to_string();
    }
    let config = (!pipeline.tracker.config.is_empty()).then(|| Path::new(&pipeline.tracker.config));
    let cfg = ppt_pipeline::load_tracker_config(config)?;
    if !all {
        let [bag] = bags else {
            bail!("ppt track takes one BAG (use --all for several)");
        };
        let s = track_bag(bag, out, &pipeline, &cfg, kitti_out, strict)?;
        println!(
            "{}: {} frames, {} track boxes -> {} ({})",
            bag.display(),
            s.frames,
            s.boxes,
            out.display(),
            s.counters
        );
        return match super::interrupt::received() {
            Some(stop) => Err(stop.into()),
            None => Ok(()),
        };
    }
    if kitti_out.is_some() {
        // One result file per sequence: two bags of the same number would overwrite each other.
        let mut seen = BTreeMap::new();
        for bag in bags {
            if let Some(other) = seen.insert(sequence_of(bag)?, bag) {
                bail!(
                    "{} and {} would both write the same KITTI result file",
                    other.display(),
                    bag.display()
                );
            }
        }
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
            if let Some(stop) = super::interrupt::received() {
                return Err(stop.into());
            }
            let name = bag
                .file_name()
                .with_context(|| format!("{} has no file name", bag.display()))?;
            let dest = out.join(name);
            let r = track_bag(bag, &dest, &pipeline, &cfg, kitti_out, strict).map(|s| (dest, s));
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
    if let Some(stop) = super::interrupt::received() {
        return Err(stop.into());
    }
    if failed > 0 {
        bail!("{failed} of {} bags failed", bags.len());
    }
    Ok(())
}
