//! `ppt calibrate`: fits a detector's score calibration (raw score, and range, to the probability
//! of a true positive) from labelled data: KITTI labels (`--kitti DATA`) or a bag with ground
//! truth (`--gt BAG`). Prints the reliability table measured out of sample (fitted on one half of
//! the sequences, or of the bag's frames, and measured on the other, both ways) and writes the fit
//! on all data as the `[calibration]` tables of a detector profile.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use ppt_geometry::{ObjectClass, StampNs};
use ppt_kitti::devkit::KittiClass;
use ppt_kitti::{KittiRoot, KittiType};
use ppt_msgs::tf2_msgs::TFMessage;
use ppt_msgs::vision_msgs::Detection3DArray;
use ppt_pipeline::bagio::decode;
use ppt_pipeline::convert::{pose_of_transform, stamp_of};
use ppt_pipeline::DetectionFrame;
use ppt_rosbag::BagReader;
use ppt_tracking::calibration::{
    fit_isotonic, fit_logistic, label_detections, reliability_of, Calibration, CalibrationSample,
    DetectorCalibration, LabelBox, Reliability,
};
use ppt_tracking::eval::{box2d_overlap_of_first, EvalRules};

use super::eval_tracking::read_bag_tracks;

/// Marks where `ppt calibrate` writes its tables in a profile; everything from it to the end of
/// the file is replaced on the next run.
const MARKER: &str = "# Score calibration, written by `ppt calibrate`";

/// Most points an isotonic table keeps.
const ISOTONIC_POINTS: usize = 24;

/// Calibration model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Method {
    /// Platt scaling with a range term: sigmoid(a * score + b * range + c).
    Logistic,
    /// Isotonic regression on the score alone (a monotone table).
    Isotonic,
}

/// Arguments of `ppt calibrate`.
#[derive(Args)]
pub struct CalibrateArgs {
    /// KITTI tracking data folder: its detections against the labels of the labelled sequences.
    #[arg(long, conflicts_with = "gt")]
    kitti: Option<PathBuf>,
    /// KITTI sequences (comma-separated); default: every labelled one.
    #[arg(long, value_delimiter = ',', requires = "kitti")]
    seqs: Vec<u32>,
    /// Bag(s) with ground truth, detections and /tf (e.g. from `ppt sim`), comma-separated; with
    /// several, each is one unit of the out-of-sample check, with one its two halves in time.
    #[arg(long, value_delimiter = ',')]
    gt: Vec<PathBuf>,
    /// Ground-truth topic of the bag (autoware TrackedObjects).
    #[arg(long, default_value = "/ground_truth")]
    gt_topic: String,
    /// Detections topic of the bag (vision_msgs Detection3DArray).
    #[arg(long, default_value = "/detections")]
    detections_topic: String,
    /// Transforms topic of the bag (map -> base_link).
    #[arg(long, default_value = "/tf")]
    tf_topic: String,
    /// Calibration model.
    #[arg(long, value_enum, default_value = "logistic")]
    method: Method,
    /// Logistic only: leave the range term out (for detectors whose confidence does not fall
    /// with range).
    #[arg(long)]
    no_range: bool,
    /// Minimum 3D IoU for a detection to be a true positive.
    #[arg(long, default_value_t = 0.25)]
    iou: f64,
    /// Reliability table bins.
    #[arg(long, default_value_t = 10)]
    bins: usize,
    /// Profile file to write the calibration into: its `[calibration]` tables (written last, after
    /// a marker line) are replaced and the rest is kept; a new file holds the tables only.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Also write the labelled detections as CSV (class, unit, score, range_m, tp) for a look
    /// of one's own.
    #[arg(long)]
    samples_csv: Option<PathBuf>,
}

/// Labelled samples of one class, per unit of data (sequence or half of a bag).
type Units = BTreeMap<ObjectClass, Vec<Vec<CalibrationSample>>>;

impl CalibrateArgs {
    /// Fits, prints the out-of-sample reliability tables and writes the profile.
    pub fn run(self) -> Result<()> {
        let samples_of = |bag: &Path| {
            bag_samples(
                bag,
                &self.gt_topic,
                &self.detections_topic,
                &self.tf_topic,
                self.iou,
            )
        };
        let (units, source) = match (&self.kitti, self.gt.as_slice()) {
            (Some(k), _) => kitti_samples(k, &self.seqs, self.iou)?,
            (None, []) => bail!("give --kitti DATA or --gt BAG[,BAG...]"),
            (None, [bag]) => {
                let (halves, source) = samples_of(bag)?;
                let mut units: Units = BTreeMap::new();
                for (class, [a, b]) in halves {
                    units.insert(class, vec![a, b]);
                }
                (units, source)
            }
            (None, bags) => {
                let mut units: Units = BTreeMap::new();
                for bag in bags {
                    let (halves, _) = samples_of(bag)?;
                    for (class, [a, b]) in halves {
                        let all = a.into_iter().chain(b).collect();
                        units.entry(class).or_default().push(all);
                    }
                }
                (
                    units,
                    format!(
                        "bags {} ({} against {})",
                        bags.iter()
                            .map(|b| b.display().to_string())
                            .collect::<Vec<_>>()
                            .join(", "),
                        self.detections_topic,
                        self.gt_topic
                    ),
                )
            }
        };
        let fit = |samples: &[CalibrationSample]| match self.method {
            Method::Logistic => fit_logistic(samples, !self.no_range),
            Method::Isotonic => fit_isotonic(samples, ISOTONIC_POINTS),
        };
        let mut out = DetectorCalibration {
            name: self
                .out
                .as_deref()
                .and_then(Path::file_stem)
                .map_or_else(|| "detector".into(), |s| s.to_string_lossy().into_owned()),
            classes: BTreeMap::new(),
            default: None,
            tracking: BTreeMap::new(),
            tracking_default: Default::default(),
        };
        if let Some(path) = &self.samples_csv {
            let mut csv = String::from("class,unit,score,range_m,tp\n");
            for (class, per_unit) in &units {
                for (u, samples) in per_unit.iter().enumerate() {
                    for s in samples {
                        csv.push_str(&format!(
                            "{},{u},{},{},{}\n",
                            class.name(),
                            s.score,
                            s.range_m,
                            u8::from(s.tp)
                        ));
                    }
                }
            }
            std::fs::write(path, csv).with_context(|| format!("writing {}", path.display()))?;
        }
        let mut summary = Vec::new();
        println!(
            "{source}; true positive: same class, 3D IoU >= {}",
            self.iou
        );
        for (class, per_unit) in &units {
            let all: Vec<CalibrationSample> = per_unit.iter().flatten().copied().collect();
            let n_tp = all.iter().filter(|s| s.tp).count();
            let Some(cal) = fit(&all) else {
                println!(
                    "{}: {} detections, {n_tp} true positives: too few of one kind to fit, left out",
                    class.name(),
                    all.len()
                );
                continue;
            };
            // Out of sample: each half predicted by the fit on the other half.
            let half = per_unit.len().div_ceil(2);
            let (a, b) = per_unit.split_at(half);
            let a: Vec<_> = a.iter().flatten().copied().collect();
            let b: Vec<_> = b.iter().flatten().copied().collect();
            let mut held_out = Vec::new();
            for (train, test) in [(&a, &b), (&b, &a)] {
                if let Some(c) = fit(train) {
                    held_out.extend(
                        test.iter()
                            .map(|s| (c.probability(s.score, Some(s.range_m)), s.tp)),
                    );
                }
            }
            let table = reliability_of(&held_out, self.bins);
            println!(
                "\n{}: {} detections, {n_tp} true positives; fit on all: {}",
                class.name(),
                all.len(),
                describe(&cal)
            );
            println!(
                "reliability out of sample (fitted on one half, measured on the other, both ways):"
            );
            print!("{}", format_reliability(&table));
            summary.push(format!("{} {:.3}", class.name(), table.ece));
            out.classes.insert(*class, cal);
        }
        if out.classes.is_empty() {
            bail!("nothing to calibrate: no class had both true and false positives");
        }
        // The catch-all for classes without their own fit (too few samples of one kind, or
        // none in this data): every class pooled.
        let pooled: Vec<CalibrationSample> = units.values().flatten().flatten().copied().collect();
        out.default = fit(&pooled);
        if let Some(d) = &out.default {
            println!(
                "\ndefault (all classes pooled, for the others): {}",
                describe(d)
            );
        }
        if let Some(path) = &self.out {
            let header = format!(
                "{MARKER}\n# from {source} (true positive: 3D IoU >= {}), method {:?};\n\
                 # out-of-sample expected calibration error: {}\n",
                self.iou,
                self.method,
                summary.join(", ")
            );
            write_profile(path, &header, &out.to_toml())?;
            println!("\nwrote the calibration into {}", path.display());
        }
        Ok(())
    }
}

/// One line on a fitted calibration.
fn describe(cal: &Calibration) -> String {
    match cal {
        Calibration::Identity => "identity".into(),
        Calibration::Logistic {
            score_weight,
            range_weight_per_m,
            bias,
        } => format!(
            "p = sigmoid({score_weight:.4} * score + {range_weight_per_m:.4} * range_m + {bias:.4})"
        ),
        Calibration::Isotonic { scores, .. } => {
            format!("isotonic table of {} points", scores.len())
        }
    }
}

/// The reliability table as text.
pub fn format_reliability(r: &Reliability) -> String {
    let mut s = format!(
        "{:>13}{:>9}{:>11}{:>10}\n",
        "predicted", "count", "mean pred", "observed"
    );
    for b in r.bins.iter().filter(|b| b.count > 0) {
        s.push_str(&format!(
            "{:>6.2}-{:<6.2}{:>9}{:>11.3}{:>10.3}\n",
            b.lo, b.hi, b.count, b.predicted, b.observed
        ));
    }
    s.push_str(&format!("ECE {:.4} over {} detections\n", r.ece, r.count));
    s
}

/// Writes `tables` after `header` into `path`: replaces what follows the marker of an earlier
/// run, or appends to a profile that has no `[calibration]` yet, or creates the file.
fn write_profile(path: &Path, header: &str, tables: &str) -> Result<()> {
    let kept = match std::fs::read_to_string(path) {
        Ok(text) => {
            if let Some(i) = text.find(MARKER) {
                text[..i].to_string()
            } else if text
                .lines()
                .any(|l| l.trim_start().starts_with("[calibration"))
            {
                bail!(
                    "{} has [calibration] tables that `ppt calibrate` did not write: remove them \
                     first",
                    path.display()
                );
            } else if text.is_empty() || text.ends_with("\n\n") {
                text
            } else if text.ends_with('\n') {
                format!("{text}\n")
            } else {
                format!("{text}\n\n")
            }
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
        Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
    };
    let text = format!("{kept}{header}{tables}");
    // The result must read back as a calibration (and as the rest of the profile it was).
    DetectorCalibration::from_profile_str(&text, "out", &path.display().to_string())
        .context("the written profile does not parse back")?;
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}

/// Labelled PointRCNN detections of the KITTI sequences, one unit per sequence. A detection on a
/// Van (for cars) or a sitting person (for pedestrians) is left out, as the KITTI evaluation
/// ignores those objects; so is one mostly inside a DontCare region.
fn kitti_samples(data: &Path, seqs: &[u32], iou: f64) -> Result<(Units, String)> {
    let root = KittiRoot::new(data);
    let seqs = if seqs.is_empty() {
        root.labeled_sequences()
            .with_context(|| format!("listing labelled sequences in {}", data.display()))?
    } else {
        seqs.to_vec()
    };
    let mut units: Units = BTreeMap::new();
    let mut n_frames = 0usize;
    for &id in &seqs {
        let seq = root
            .load_sequence(id)
            .with_context(|| format!("loading KITTI sequence {id:04}"))?;
        let labels = seq
            .labels
            .as_ref()
            .with_context(|| format!("sequence {id:04} has no labels"))?;
        let frames = seq.num_frames();
        n_frames += frames;
        let mut gt: Vec<Vec<LabelBox>> = vec![Vec::new(); frames];
        let mut dont_care: Vec<Vec<[f64; 4]>> = vec![Vec::new(); frames];
        for o in labels {
            let f = o.frame as usize;
            if o.kind == KittiType::DontCare {
                if let Some(d) = dont_care.get_mut(f) {
                    d.push(o.bbox2d);
                }
                continue;
            }
            let (Some(class), Some(g)) = (o.kind.object_class(), gt.get_mut(f)) else {
                continue;
            };
            g.push(LabelBox {
                class,
                bbox: seq.calib.cam_box_to_base(&o.cam),
                // The devkit's ignored labels (Van, Person_sitting, Person) give no sample.
                ignore: [KittiClass::Car, KittiClass::Pedestrian]
                    .iter()
                    .any(|c| c.ignored_kind(o.kind, EvalRules::Strict)),
            });
        }
        let mut dets: Vec<Vec<ppt_geometry::Detection>> = vec![Vec::new(); frames];
        for o in &seq.detections {
            let f = o.frame as usize;
            let in_dont_care = dont_care
                .get(f)
                .is_some_and(|d| d.iter().any(|r| box2d_overlap_of_first(&o.bbox2d, r) > 0.5));
            let (Some(class), Some(score), Some(list)) =
                (o.kind.object_class(), o.score, dets.get_mut(f))
            else {
                continue;
            };
            if !in_dont_care {
                list.push(ppt_geometry::Detection {
                    bbox: seq.calib.cam_box_to_base(&o.cam),
                    class,
                    score,
                });
            }
        }
        let mut per_class: BTreeMap<ObjectClass, Vec<CalibrationSample>> = BTreeMap::new();
        for (d, g) in dets.iter().zip(&gt) {
            for (class, s) in label_detections(d, g, [0.0, 0.0], iou) {
                per_class.entry(class).or_default().push(s);
            }
        }
        for (class, samples) in per_class {
            units.entry(class).or_default().push(samples);
        }
    }
    let names: Vec<String> = seqs.iter().map(|s| format!("{s:04}")).collect();
    Ok((
        units,
        format!(
            "KITTI {} ({} sequences {}, {n_frames} frames)",
            data.display(),
            seqs.len(),
            names.join(" ")
        ),
    ))
}

/// Labelled detections of a bag per class, its frames split into two halves by time.
type Halves = BTreeMap<ObjectClass, [Vec<CalibrationSample>; 2]>;

/// Labelled detections of a bag, its frames split into two halves by time.
fn bag_samples(
    bag: &Path,
    gt_topic: &str,
    detections_topic: &str,
    tf_topic: &str,
    iou: f64,
) -> Result<(Halves, String)> {
    let gt = read_bag_tracks(bag, gt_topic, false)?;
    let reader = BagReader::open(bag).with_context(|| format!("opening bag {}", bag.display()))?;
    let mut poses: BTreeMap<StampNs, ppt_geometry::Pose> = BTreeMap::new();
    let mut frames: Vec<DetectionFrame> = Vec::new();
    let mut dropped = 0usize;
    for raw in reader.messages(&[detections_topic, tf_topic]) {
        let raw = raw.with_context(|| format!("reading {}", bag.display()))?;
        if &*raw.topic == tf_topic {
            let tf: TFMessage = decode(&raw)?;
            for t in &tf.transforms {
                if t.header.frame_id.trim_start_matches('/') == gt.frame_id.trim_start_matches('/')
                {
                    if let Ok(p) = pose_of_transform(&t.transform) {
                        poses.insert(stamp_of(&t.header.stamp), p);
                    }
                }
            }
        } else {
            let msg: Detection3DArray = decode(&raw)?;
            let (frame, _) = DetectionFrame::from_msg("calibrate", &msg);
            dropped += msg.detections.len() - frame.detections.len();
            frames.push(frame);
        }
    }
    if frames.is_empty() {
        bail!("no messages on {detections_topic} in {}", bag.display());
    }
    frames.sort_by_key(|f| f.stamp);
    let half = frames.len().div_ceil(2);
    let mut units: Halves = BTreeMap::new();
    let (mut used, mut no_gt, mut no_pose) = (0usize, 0usize, 0usize);
    for (k, f) in frames.iter().enumerate() {
        let Some(objects) = gt.frames.get(&f.stamp) else {
            no_gt += 1;
            continue;
        };
        let in_map = f.frame_id.trim_start_matches('/') == gt.frame_id.trim_start_matches('/');
        let pose = if in_map {
            ppt_geometry::Pose::identity()
        } else if let Some(p) = poses.get(&f.stamp) {
            *p
        } else {
            no_pose += 1;
            continue;
        };
        used += 1;
        let dets: Vec<ppt_geometry::Detection> = f
            .detections
            .iter()
            .map(|d| ppt_geometry::Detection {
                bbox: d.bbox.transformed(&pose),
                ..*d
            })
            .collect();
        let labels: Vec<LabelBox> = objects
            .iter()
            .map(|o| LabelBox {
                class: o.class,
                bbox: o.bbox,
                ignore: false,
            })
            .collect();
        let sensor = [pose.translation.vector.x, pose.translation.vector.y];
        let unit = usize::from(k >= half);
        for (class, s) in label_detections(&dets, &labels, sensor, iou) {
            if let Some(u) = units.entry(class).or_default().get_mut(unit) {
                u.push(s);
            }
        }
    }
    if no_gt + no_pose > 0 {
        tracing::warn!(
            "{no_gt} detection frames without ground truth at their stamp and {no_pose} without \
             a transform were left out"
        );
    }
    if used == 0 {
        bail!(
            "no detection frame of {} has ground truth and a pose at its stamp",
            bag.display()
        );
    }
    Ok((
        units,
        format!(
            "bag {} ({used} frames of {detections_topic} against {gt_topic}{})",
            bag.display(),
            if dropped > 0 {
                format!(", {dropped} invalid detections dropped")
            } else {
                String::new()
            }
        ),
    ))
}
