//! `ppt eval tracking`: the KITTI 3D MOT evaluation (AB3DMOT protocol: 3D IoU matching, CLEAR
//! MOT at the best-MOTA score threshold, sAMOTA/AMOTA, HOTA) of KITTI tracking result files
//! against KITTI labels. Frames come from [`kitti_frames`], the one place that knows the file
//! format, so other sources (bags) only need another frame builder.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::Args;
use nalgebra::{Point3, Vector3};
use ppt_geometry::Box3;
use ppt_kitti::{parse_tracking_file, CamBox, KittiObject, KittiType};
use ppt_tracking::eval::{
    evaluate, EvalConfig, EvalFrame, EvalGt, EvalSequence, EvalSummary, EvalTrack,
};

/// Ground truth with more truncation than this is ignored (KITTI devkit `max_truncation`).
const MAX_TRUNCATION: f64 = 0.0;
/// Ground truth with more occlusion than this is ignored (KITTI devkit `max_occlusion`).
const MAX_OCCLUSION: i32 = 2;

/// Arguments of `ppt eval tracking`.
#[derive(Args)]
pub struct EvalTrackingArgs {
    /// KITTI label folder (`NNNN.txt`) or one label file; default: `<data>/labels`.
    #[arg(long)]
    pub gt: Option<PathBuf>,
    /// KITTI tracking result folder (`NNNN.txt`) or one result file.
    #[arg(long)]
    pub tracks: PathBuf,
    /// KITTI data folder, used for the default label folder.
    #[arg(long, default_value = "../shared/data/kitti")]
    pub data: PathBuf,
    /// Sequences (comma-separated); default: every label file that has a result file.
    #[arg(long, value_delimiter = ',')]
    pub seqs: Vec<u32>,
    /// Classes to evaluate (comma-separated): car, pedestrian.
    #[arg(long, value_delimiter = ',', default_value = "car,pedestrian")]
    pub classes: Vec<String>,
    /// Minimum 3D IoU of a true positive.
    #[arg(long, default_value_t = 0.25)]
    pub iou: f64,
    /// Also write the results as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// A KITTI evaluation class with its neighbouring (ignored) class.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KittiClass {
    /// Car; Van is ignored.
    Car,
    /// Pedestrian; Person_sitting is ignored.
    Pedestrian,
}

impl KittiClass {
    fn parse(s: &str) -> Result<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "car" => Ok(Self::Car),
            "pedestrian" => Ok(Self::Pedestrian),
            other => bail!("unknown KITTI evaluation class {other:?} (car, pedestrian)"),
        }
    }

    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Car => "car",
            Self::Pedestrian => "pedestrian",
        }
    }

    fn own(self) -> KittiType {
        match self {
            Self::Car => KittiType::Car,
            Self::Pedestrian => KittiType::Pedestrian,
        }
    }

    fn neighbour(self) -> KittiType {
        match self {
            Self::Car => KittiType::Van,
            Self::Pedestrian => KittiType::PersonSitting,
        }
    }
}

/// A camera-frame KITTI box as an upright box in a rigidly rotated copy of the camera frame
/// (x = z_cam, y = -x_cam, z = -y_cam): overlaps are exactly the devkit's, no calibration needed.
pub fn cam_box_upright(b: &CamBox) -> Box3 {
    Box3::new(
        Point3::new(b.z, -b.x, -(b.y - b.h / 2.0)),
        Vector3::new(b.l, b.w, b.h),
        ppt_geometry::wrap_angle(-b.ry - std::f64::consts::FRAC_PI_2),
    )
}

/// Builds the evaluation frames of one sequence and class from KITTI labels and results.
pub fn kitti_frames(gt: &[KittiObject], tracks: &[KittiObject], class: KittiClass) -> EvalSequence {
    let mut frames: BTreeMap<u32, EvalFrame> = BTreeMap::new();
    let last = gt.iter().chain(tracks).map(|o| o.frame).max();
    if let Some(last) = last {
        for f in 0..=last {
            frames.insert(f, EvalFrame::default());
        }
    }
    for o in gt {
        let Some(frame) = frames.get_mut(&o.frame) else {
            continue;
        };
        if o.kind == KittiType::DontCare {
            frame.dont_care.push(o.bbox2d);
        } else if o.kind == class.own() || o.kind == class.neighbour() {
            let ignore = o.kind == class.neighbour()
                || o.truncated > MAX_TRUNCATION
                || o.occluded > MAX_OCCLUSION;
            frame.gt.push(EvalGt {
                id: o.track_id.unwrap_or(-1),
                bbox: cam_box_upright(&o.cam),
                bbox2d: o.bbox2d,
                ignore,
            });
        }
    }
    for o in tracks.iter().filter(|o| o.kind == class.own()) {
        if let Some(frame) = frames.get_mut(&o.frame) {
            frame.tracks.push(EvalTrack {
                id: o.track_id.unwrap_or(-1),
                bbox: cam_box_upright(&o.cam),
                bbox2d: o.bbox2d,
                score: o.score.unwrap_or(1.0),
            });
        }
    }
    frames.into_values().collect()
}

fn seq_file(path: &Path, seq: u32) -> PathBuf {
    if path.is_dir() {
        path.join(format!("{seq:04}.txt"))
    } else {
        path.to_path_buf()
    }
}

fn load(path: &Path) -> Result<Vec<KittiObject>> {
    let parsed =
        parse_tracking_file(path).with_context(|| format!("reading {}", path.display()))?;
    for s in &parsed.skipped {
        tracing::warn!("skipped {s}");
    }
    Ok(parsed.items)
}

fn list_seqs(dir: &Path) -> Result<Vec<u32>> {
    let mut seqs: Vec<u32> = std::fs::read_dir(dir)
        .with_context(|| format!("listing {}", dir.display()))?
        .filter_map(|e| e.ok())
        .filter_map(|e| e.file_name().into_string().ok())
        .filter_map(|n| n.strip_suffix(".txt").and_then(|s| s.parse().ok()))
        .collect();
    seqs.sort_unstable();
    Ok(seqs)
}

impl EvalTrackingArgs {
    /// Evaluates and prints one table row per class.
    pub fn run(self) -> Result<()> {
        let gt_path = self.gt.clone().unwrap_or_else(|| self.data.join("labels"));
        let classes: Vec<KittiClass> = self
            .classes
            .iter()
            .map(|c| KittiClass::parse(c))
            .collect::<Result<_>>()?;
        let seqs = if !self.seqs.is_empty() {
            self.seqs.clone()
        } else if gt_path.is_dir() && self.tracks.is_dir() {
            list_seqs(&gt_path)?
                .into_iter()
                .filter(|&s| seq_file(&self.tracks, s).exists())
                .collect()
        } else {
            vec![0]
        };
        if gt_path.is_file() != self.tracks.is_file() || (gt_path.is_file() && seqs.len() != 1) {
            bail!("--gt and --tracks must both be folders, or both files of one sequence");
        }
        let mut loaded = Vec::new();
        for &s in &seqs {
            loaded.push((
                load(&seq_file(&gt_path, s))?,
                load(&seq_file(&self.tracks, s))?,
            ));
        }
        let cfg = EvalConfig {
            iou_threshold: self.iou,
            ..EvalConfig::default()
        };
        let mut results: BTreeMap<&str, EvalSummary> = BTreeMap::new();
        for class in &classes {
            let frames: Vec<EvalSequence> = loaded
                .iter()
                .map(|(g, t)| kitti_frames(g, t, *class))
                .collect();
            results.insert(class.name(), evaluate(&frames, &cfg));
        }
        let seq_list: Vec<String> = seqs.iter().map(|s| format!("{s:04}")).collect();
        println!(
            "KITTI 3D MOT, 3D IoU >= {}, sequences {}",
            self.iou,
            seq_list.join(" ")
        );
        print!("{}", format_table(&results));
        if let Some(path) = &self.json {
            let text = serde_json::to_string_pretty(&results)?;
            std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))?;
        }
        Ok(())
    }
}

/// The results table, percentages as AB3DMOT prints them.
pub fn format_table(results: &BTreeMap<&str, EvalSummary>) -> String {
    let mut s = format!(
        "{:<11}{:>7}{:>7}{:>7}{:>7}{:>7}{:>6}{:>6}{:>7}{:>7}{:>7}{:>7}{:>6}{:>6}{:>7}{:>7}{:>7}{:>8}\n",
        "class", "sAMOTA", "AMOTA", "AMOTP", "MOTA", "MOTP", "IDS", "FRAG", "FP", "FN", "Rec",
        "Prec", "MT", "ML", "HOTA", "DetA", "AssA", "thresh"
    );
    for (name, r) in results {
        let c = &r.clear;
        s.push_str(&format!(
            "{:<11}{:>7.2}{:>7.2}{:>7.2}{:>7.2}{:>7.2}{:>6}{:>6}{:>7}{:>7}{:>7.2}{:>7.2}{:>6}{:>6}{:>7.2}{:>7.2}{:>7.2}{:>8.3}\n",
            name,
            100.0 * r.samota,
            100.0 * r.amota,
            100.0 * r.amotp,
            100.0 * c.mota(),
            100.0 * c.motp(),
            c.id_switches,
            c.fragments,
            c.fp,
            c.fn_,
            100.0 * c.recall(),
            100.0 * c.precision(),
            c.mostly_tracked,
            c.mostly_lost,
            100.0 * r.hota.hota,
            100.0 * r.hota.deta,
            100.0 * r.hota.assa,
            r.best_threshold,
        ));
    }
    s
}
