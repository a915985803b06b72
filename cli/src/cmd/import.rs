//! `ppt import ...`: turn datasets into standard rosbag2 bags.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use clap::{Args, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use nalgebra::Vector3;
use ppt_geometry::{Box3, Detection, Pose, StampNs};
use ppt_kitti::{KittiRoot, Sequence, FRAME_PERIOD_NS, IMAGE_HEIGHT, IMAGE_WIDTH};
use ppt_msgs::autoware_perception_msgs::TrackedObjects;
use ppt_msgs::sensor_msgs::CameraInfo;
use ppt_msgs::tf2_msgs::TFMessage;
use ppt_msgs::vision_msgs::Detection3DArray;
use ppt_rosbag::WriterOptions;
use rayon::prelude::*;

use ppt_pipeline::bagio::{latched_qos_yaml, TypedBagWriter};
use ppt_pipeline::convert::{
    camera_info_msg, detection_array_msg, tracked_objects_msg, transform_msg, TrackedState,
};
use ppt_pipeline::names::{
    BASE_FRAME, CAMERA_FRAME, CAMERA_INFO_TOPIC, DETECTIONS_TOPIC, GROUND_TRUTH_TOPIC, MAP_FRAME,
    TF_STATIC_TOPIC, TF_TOPIC,
};

/// Which dataset to import.
#[derive(Subcommand)]
pub enum ImportCommand {
    /// KITTI tracking sequences: ego poses, PointRCNN detections and labels, one bag per sequence.
    Kitti(KittiArgs),
}

impl ImportCommand {
    /// Runs the chosen import.
    pub fn run(self) -> anyhow::Result<()> {
        match self {
            ImportCommand::Kitti(args) => args.run(),
        }
    }
}

/// Arguments of `ppt import kitti`.
#[derive(Args)]
pub struct KittiArgs {
    /// KITTI data folder (calib/, oxts/, detections/, labels/), e.g. ../shared/data/kitti.
    #[arg(long)]
    data: PathBuf,
    /// Sequences to import, e.g. `3` or `0,2,3`.
    #[arg(
        long,
        value_delimiter = ',',
        required_unless_present = "all",
        conflicts_with = "all"
    )]
    seq: Vec<u32>,
    /// Import every sequence found.
    #[arg(long)]
    all: bool,
    /// Output folder; each sequence becomes the bag `OUT/kitti_NNNN`.
    #[arg(long)]
    out: PathBuf,
}

/// Stamp of frame 0 of every KITTI bag: 2011-09-26T00:00:00Z, the first KITTI recording day.
/// Sequences carry no absolute times in this layout; frames follow at exactly 10 Hz.
pub const KITTI_EPOCH_NS: StampNs = 1_316_995_200 * 1_000_000_000;

/// What one imported sequence contains, for the summary line.
struct Imported {
    seq: u32,
    frames: usize,
    detections: usize,
    labels: usize,
    dropped: usize,
}

impl KittiArgs {
    fn run(self) -> anyhow::Result<()> {
        let root = KittiRoot::new(&self.data);
        let seqs = if self.all {
            root.sequences()?
        } else {
            self.seq.clone()
        };
        if seqs.is_empty() {
            bail!("no sequences found in {}", self.data.join("oxts").display());
        }
        std::fs::create_dir_all(&self.out)
            .with_context(|| format!("creating {}", self.out.display()))?;
        let bar = ProgressBar::new(seqs.len() as u64).with_style(
            ProgressStyle::with_template("{bar:30} {pos}/{len} sequences {elapsed}")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        super::interrupt::install();
        let results: Vec<anyhow::Result<Imported>> = seqs
            .par_iter()
            .map(|&seq| {
                if let Some(stop) = super::interrupt::received() {
                    return Err(stop.into());
                }
                let r = import_sequence(&root, seq, &self.out.join(format!("kitti_{seq:04}")));
                bar.inc(1);
                r.with_context(|| format!("sequence {seq:04}"))
            })
            .collect();
        bar.finish_and_clear();
        let mut failed = 0;
        for r in results {
            match r {
                Ok(i) => println!(
                    "kitti_{:04}: {} frames, {} detections, {} labels, {} dropped",
                    i.seq, i.frames, i.detections, i.labels, i.dropped
                ),
                // Not started because of a signal: said once below.
                Err(e) if e.downcast_ref::<super::interrupt::Interrupted>().is_some() => {}
                Err(e) => {
                    eprintln!("error: {e:#}");
                    failed += 1;
                }
            }
        }
        if let Some(stop) = super::interrupt::received() {
            return Err(stop.into());
        }
        if failed > 0 {
            bail!("{failed} of {} sequences failed", seqs.len());
        }
        Ok(())
    }
}

/// Stamp of frame `f` of a KITTI bag.
pub fn frame_stamp(frame: usize) -> StampNs {
    KITTI_EPOCH_NS + frame as StampNs * FRAME_PERIOD_NS
}

fn import_sequence(root: &KittiRoot, seq: u32, out: &Path) -> anyhow::Result<Imported> {
    let sequence = root.load_sequence(seq)?;
    let mut dropped = sequence.skipped.len();
    for line in &sequence.skipped {
        tracing::warn!("skipped {line}");
    }
    for n in &sequence.notes {
        tracing::warn!("{n}");
    }
    let frames = sequence.num_frames();
    let mut detections: Vec<Vec<Detection>> = vec![Vec::new(); frames];
    for d in &sequence.detections {
        let Some(class) = d.kind.object_class() else {
            continue;
        };
        let bbox = sequence.calib.cam_box_to_base(&d.cam);
        let Some(slot) = detections.get_mut(d.frame as usize) else {
            // Past the last pose: counted, and said once in the sequence's notes.
            dropped += 1;
            continue;
        };
        if let Err(e) = bbox.validate() {
            tracing::warn!(
                "sequence {seq:04} frame {}: detection dropped: {e}",
                d.frame
            );
            dropped += 1;
            continue;
        }
        slot.push(Detection {
            bbox,
            class,
            score: d.score.unwrap_or(0.0),
        });
    }
    let ground_truth = sequence
        .labels
        .as_ref()
        .map(|_| ground_truth_states(&sequence));

    let mut bag = TypedBagWriter::create(out, WriterOptions::default())?;
    bag.add_topic_with_qos::<TFMessage>(TF_STATIC_TOPIC, &latched_qos_yaml())?;
    bag.write(
        TF_STATIC_TOPIC,
        frame_stamp(0),
        &TFMessage {
            transforms: vec![transform_msg(
                frame_stamp(0),
                BASE_FRAME,
                CAMERA_FRAME,
                &sequence.calib.cam_to_base,
            )],
        },
    )?;
    bag.add_topic_with_qos::<CameraInfo>(CAMERA_INFO_TOPIC, &latched_qos_yaml())?;
    bag.write(
        CAMERA_INFO_TOPIC,
        frame_stamp(0),
        &camera_info_msg(
            frame_stamp(0),
            CAMERA_FRAME,
            &sequence.calib.p2,
            IMAGE_WIDTH as u32,
            IMAGE_HEIGHT as u32,
        ),
    )?;
    let mut n_labels = 0;
    for (f, pose) in sequence.poses.iter().enumerate() {
        // Stopped: the frames so far make a complete, shorter bag.
        if super::interrupt::received().is_some() {
            break;
        }
        let stamp = frame_stamp(f);
        bag.write(
            TF_TOPIC,
            stamp,
            &TFMessage {
                transforms: vec![transform_msg(stamp, MAP_FRAME, BASE_FRAME, pose)],
            },
        )?;
        let msg: Detection3DArray = detection_array_msg(stamp, BASE_FRAME, &detections[f]);
        bag.write(DETECTIONS_TOPIC, stamp, &msg)?;
        if let Some(gt) = &ground_truth {
            let states = gt.get(&f).map(Vec::as_slice).unwrap_or_default();
            n_labels += states.len();
            let msg: TrackedObjects = tracked_objects_msg(stamp, MAP_FRAME, states);
            bag.write(GROUND_TRUTH_TOPIC, stamp, &msg)?;
        }
    }
    bag.finish()?;
    Ok(Imported {
        seq,
        frames,
        detections: detections.iter().map(Vec::len).sum(),
        labels: n_labels,
        dropped,
    })
}

/// Labels of a sequence as map-frame states per frame, with velocities from central differences
/// of each track's positions (ground truth is offline, so using the next frame is fair here).
fn ground_truth_states(seq: &Sequence) -> BTreeMap<usize, Vec<TrackedState>> {
    let mut tracks: BTreeMap<i64, Vec<(usize, ppt_geometry::ObjectClass, Box3)>> = BTreeMap::new();
    for l in seq.labels.iter().flatten() {
        let (Some(id), Some(class)) = (l.track_id, l.kind.object_class()) else {
            continue;
        };
        let Some(pose): Option<&Pose> = seq.poses.get(l.frame as usize) else {
            continue;
        };
        let bbox = seq.calib.cam_box_to_base(&l.cam).transformed(pose);
        if bbox.validate().is_ok() {
            tracks
                .entry(id)
                .or_default()
                .push((l.frame as usize, class, bbox));
        }
    }
    let period = FRAME_PERIOD_NS as f64 * 1e-9;
    let mut frames: BTreeMap<usize, Vec<TrackedState>> = BTreeMap::new();
    for (id, mut states) in tracks {
        states.sort_by_key(|s| s.0);
        for i in 0..states.len() {
            let (f, class, bbox) = states[i];
            let prev = i.checked_sub(1).map(|j| states[j]).filter(|s| s.0 + 1 == f);
            let next = states.get(i + 1).copied().filter(|s| s.0 == f + 1);
            let velocity = match (prev, next) {
                (Some(p), Some(n)) => (n.2.center - p.2.center) / (2.0 * period),
                (Some(p), None) => (bbox.center - p.2.center) / period,
                (None, Some(n)) => (n.2.center - bbox.center) / period,
                (None, None) => Vector3::zeros(),
            };
            frames.entry(f).or_default().push(TrackedState {
                id: id as u64,
                class,
                bbox,
                velocity,
                score: 1.0,
                pose_covariance: [0.0; 36],
                twist_covariance: [0.0; 36],
            });
        }
    }
    frames
}
