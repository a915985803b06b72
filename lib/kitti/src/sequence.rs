use std::path::{Path, PathBuf};

use ppt_geometry::{Detection, Pose, StampNs};

use crate::calib::Calib;
use crate::error::{KittiError, SkippedLine};
use crate::objects::{parse_detections, parse_tracking_file, KittiObject};
use crate::oxts::{parse_oxts, poses_from_oxts, OxtsRecord};

/// The train-split sequences whose labels are available (the others are held out).
pub const LABELED_SEQUENCES: [u32; 10] = [0, 2, 3, 4, 5, 7, 9, 11, 17, 20];

/// The root of a KITTI tracking data folder laid out as `../shared/data/kitti`.
#[derive(Debug, Clone)]
pub struct KittiRoot {
    root: PathBuf,
}

/// Everything known about one sequence, in KITTI's own terms plus ego poses.
#[derive(Debug, Clone)]
pub struct Sequence {
    /// Sequence number (`0000` is 0).
    pub id: u32,
    /// The sequence's camera calibration.
    pub calib: Calib,
    /// Raw oxts records, one per frame.
    pub oxts: Vec<OxtsRecord>,
    /// `map <- base_link` for each frame.
    pub poses: Vec<Pose>,
    /// PointRCNN detections of every class file found (Car, Pedestrian, ...), sorted by frame.
    pub detections: Vec<KittiObject>,
    /// Human labels, for the train split.
    pub labels: Option<Vec<KittiObject>>,
    /// PC3T tracker results (Car), where present.
    pub pc3t: Option<Vec<KittiObject>>,
    /// Lines of any file that could not be parsed and were skipped.
    pub skipped: Vec<SkippedLine>,
    /// What of the sequence cannot be used, for the reader to warn about: a detection class
    /// file missing beside the other sequences' (that class is not tracked), detections past
    /// the last pose.
    pub notes: Vec<String>,
}

/// One frame of a sequence as a tracker takes it: the scored detections of every class the
/// pipeline knows, in the `map` frame, with the ego pose and a stamp at KITTI's 10 Hz.
#[derive(Debug, Clone)]
pub struct MapFrame<'a> {
    /// Frame index.
    pub frame: u32,
    /// `frame * FRAME_PERIOD_NS` (sequences carry no absolute times).
    pub stamp: StampNs,
    /// `map <- base_link` of the frame.
    pub pose: &'a Pose,
    /// Detections of the frame in `map`; those without a pipeline class or a score are left out.
    pub detections: Vec<Detection>,
}

impl Sequence {
    /// Number of frames (one per oxts line).
    pub fn num_frames(&self) -> usize {
        self.poses.len()
    }

    /// The frames of the sequence in order, one per ego pose, each with its detections moved
    /// from the camera into the `map` frame. Detections of frames without a pose are left out.
    pub fn map_frames(&self) -> impl Iterator<Item = MapFrame<'_>> + '_ {
        let mut next = 0usize;
        (0u32..).zip(&self.poses).map(move |(frame, pose)| {
            let mut detections = Vec::new();
            while let Some(o) = self.detections.get(next).filter(|o| o.frame <= frame) {
                next += 1;
                if o.frame != frame {
                    continue;
                }
                if let (Some(class), Some(score)) = (o.kind.object_class(), o.score) {
                    detections.push(Detection {
                        bbox: self.calib.cam_box_to_base(&o.cam).transformed(pose),
                        class,
                        score,
                    });
                }
            }
            MapFrame {
                frame,
                stamp: StampNs::from(frame) * crate::FRAME_PERIOD_NS,
                pose,
                detections,
            }
        })
    }
}

impl KittiRoot {
    /// Wraps a data folder; nothing is read until a sequence is loaded.
    pub fn new(root: impl Into<PathBuf>) -> Self {
        Self { root: root.into() }
    }

    /// The folder this reads from.
    pub fn path(&self) -> &Path {
        &self.root
    }

    fn seq_file(&self, dir: &str, seq: u32) -> PathBuf {
        self.root.join(dir).join(format!("{seq:04}.txt"))
    }

    /// Sequences that have an oxts file, in order.
    pub fn sequences(&self) -> Result<Vec<u32>, KittiError> {
        let dir = self.root.join("oxts");
        let entries = std::fs::read_dir(&dir).map_err(|e| KittiError::io(&dir, e))?;
        let mut seqs: Vec<u32> = entries
            .filter_map(|e| e.ok())
            .filter_map(|e| {
                let name = e.file_name().into_string().ok()?;
                name.strip_suffix(".txt")?.parse().ok()
            })
            .collect();
        seqs.sort_unstable();
        Ok(seqs)
    }

    /// Sequences that have a label file.
    pub fn labeled_sequences(&self) -> Result<Vec<u32>, KittiError> {
        Ok(self
            .sequences()?
            .into_iter()
            .filter(|&s| self.seq_file("labels", s).exists())
            .collect())
    }

    /// Loads calib, poses, detections and, where present, labels and PC3T tracks of a sequence.
    /// A missing calib or oxts file is an error naming it; missing labels or tracks are `None`.
    pub fn load_sequence(&self, seq: u32) -> Result<Sequence, KittiError> {
        let calib = Calib::load(&self.seq_file("calib", seq))?;
        let oxts_path = self.seq_file("oxts", seq);
        let oxts = parse_oxts(&oxts_path)?;
        if !oxts.skipped.is_empty() {
            // A frame without a pose would shift every later frame: refuse rather than guess.
            return Err(KittiError::invalid(
                &oxts_path,
                format!(
                    "{} unreadable pose line(s), first: {}",
                    oxts.skipped.len(),
                    oxts.skipped[0]
                ),
            ));
        }
        let mut skipped = Vec::new();
        let mut notes = Vec::new();
        let mut detections = Vec::new();
        let det_root = self.root.join("detections").join("pointrcnn");
        let mut found = 0;
        for class_dir in ["Car", "Pedestrian", "Cyclist"] {
            let path = det_root.join(class_dir).join(format!("{seq:04}.txt"));
            if !path.exists() {
                // A class the dataset has no detections of at all (no folder) is no news.
                if !det_root.join(class_dir).is_dir() {
                    continue;
                }
                notes.push(format!(
                    "sequence {seq:04}: no {class_dir} detections ({} is missing): no {class_dir} \
                     is tracked",
                    path.display()
                ));
                continue;
            }
            found += 1;
            let parsed = parse_detections(&path)?;
            detections.extend(parsed.items);
            skipped.extend(parsed.skipped);
        }
        if found == 0 {
            return Err(KittiError::invalid(
                &det_root,
                format!(
                    "no PointRCNN detection file of sequence {seq:04} (Car, Pedestrian, Cyclist)"
                ),
            ));
        }
        detections.sort_by_key(|d| d.frame);
        let poses = oxts.items.len();
        let past = detections
            .iter()
            .filter(|d| d.frame as usize >= poses)
            .count();
        if past > 0 {
            notes.push(format!(
                "sequence {seq:04}: {past} detection(s) in frames past the last pose ({} has {poses} \
                 poses): not used",
                oxts_path.display()
            ));
        }
        let mut optional = |path: PathBuf| -> Result<Option<Vec<KittiObject>>, KittiError> {
            if !path.exists() {
                return Ok(None);
            }
            let parsed = parse_tracking_file(&path)?;
            skipped.extend(parsed.skipped);
            Ok(Some(parsed.items))
        };
        let labels = optional(self.seq_file("labels", seq))?;
        let pc3t = optional(
            self.root
                .join("tracks/pc3t/Car")
                .join(format!("{seq:04}.txt")),
        )?;
        Ok(Sequence {
            id: seq,
            calib,
            poses: poses_from_oxts(&oxts.items),
            oxts: oxts.items,
            detections,
            labels,
            pc3t,
            skipped,
            notes,
        })
    }
}
