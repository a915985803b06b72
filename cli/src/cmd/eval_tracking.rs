//! `ppt eval tracking`: the KITTI 3D MOT evaluation (AB3DMOT protocol: 3D IoU matching, whole
//! tracks thresholded on their mean score, CLEAR MOT at the best-MOTA threshold, sAMOTA/AMOTA,
//! HOTA) of KITTI tracking result files against KITTI labels, or of `TrackedObjects` in a bag
//! against ground truth in a bag. Frames come from `ppt_kitti::devkit::kitti_frames` or [`bag_frames`], the only
//! places that know the input formats.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::Args;
use ppt_geometry::{ObjectClass, StampNs};
use ppt_kitti::devkit::{kitti_frames, KittiClass};
use ppt_kitti::{parse_tracking_file, KittiObject};
use ppt_msgs::autoware_perception_msgs::TrackedObjects;
use ppt_rosbag::BagReader;
use ppt_tracking::eval::{
    evaluate, EvalConfig, EvalFrame, EvalGt, EvalSequence, EvalSummary, EvalTrack,
};

use ppt_pipeline::bagio::decode;
use ppt_pipeline::convert::{stamp_of, tracked_state_of, TrackedState};

/// Arguments of `ppt eval tracking`.
#[derive(Args)]
pub struct EvalTrackingArgs {
    /// KITTI label folder (`NNNN.txt`) or one label file, or a bag (folder with `metadata.yaml`
    /// or `.mcap` files, or one `.mcap` file) with ground-truth `TrackedObjects`;
    /// default: `<data>/labels`.
    #[arg(long)]
    pub gt: Option<PathBuf>,
    /// KITTI tracking result folder (`NNNN.txt`) or one result file, or a bag with tracker
    /// `TrackedObjects` (then `--gt` must be a bag too).
    #[arg(long)]
    pub tracks: PathBuf,
    /// Ground-truth topic when `--gt` is a bag.
    #[arg(long, default_value = "/ground_truth")]
    pub gt_topic: String,
    /// Tracks topic when `--tracks` is a bag.
    #[arg(long, default_value = "/tracks")]
    pub tracks_topic: String,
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

/// True when `path` is a rosbag2 bag: one `.mcap` file, or a folder with `metadata.yaml` or
/// `.mcap` files (a KITTI folder holds `.txt` files only).
pub fn is_bag(path: &Path) -> bool {
    if path.is_file() {
        return path.extension().is_some_and(|e| e == "mcap");
    }
    if path.join("metadata.yaml").is_file() {
        return true;
    }
    std::fs::read_dir(path).is_ok_and(|entries| {
        entries
            .filter_map(|e| e.ok())
            .any(|e| e.path().extension().is_some_and(|x| x == "mcap"))
    })
}

/// One topic of `TrackedObjects` read from a bag, keyed by header stamp.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BagTracks {
    /// Frame id of the messages (all must agree).
    pub frame_id: String,
    /// Objects per header stamp.
    pub frames: BTreeMap<StampNs, Vec<TrackedState>>,
    /// Objects that could not be converted (bad box, unknown class, ...), skipped.
    pub skipped_objects: usize,
}

/// Reads every `TrackedObjects` message on `topic`; objects that do not convert are counted and
/// skipped, messages in another frame than the first one are an error.
pub fn read_bag_tracks(path: &Path, topic: &str) -> Result<BagTracks> {
    let reader =
        BagReader::open(path).with_context(|| format!("opening bag {}", path.display()))?;
    let mut out = BagTracks::default();
    let mut messages = 0usize;
    for raw in reader.messages(&[topic]) {
        let raw = raw.with_context(|| format!("reading {topic} from {}", path.display()))?;
        let msg: TrackedObjects = decode(&raw)?;
        if messages == 0 {
            out.frame_id = msg.header.frame_id.clone();
        } else if msg.header.frame_id != out.frame_id {
            bail!(
                "{topic} in {} mixes frames {:?} and {:?}",
                path.display(),
                out.frame_id,
                msg.header.frame_id
            );
        }
        messages += 1;
        let frame = out.frames.entry(stamp_of(&msg.header.stamp)).or_default();
        for o in &msg.objects {
            match tracked_state_of(o) {
                Ok(state) => frame.push(state),
                Err(e) => {
                    tracing::warn!("{topic}: skipped an object: {e}");
                    out.skipped_objects += 1;
                }
            }
        }
    }
    if messages == 0 {
        bail!("no messages on {topic} in {}", path.display());
    }
    Ok(out)
}

/// Evaluation frames of one class from bag ground truth and tracks, one frame per ground-truth
/// stamp; tracks are matched to frames by exact stamp. Nothing is ignored (no DontCare regions,
/// no neighbouring classes in bags). Track messages at stamps without ground truth are left out.
pub fn bag_frames(gt: &BagTracks, tracks: &BagTracks, class: ObjectClass) -> EvalSequence {
    gt.frames
        .iter()
        .map(|(stamp, objects)| EvalFrame {
            gt: objects
                .iter()
                .filter(|o| o.class == class)
                .map(|o| EvalGt {
                    id: o.id as i64,
                    bbox: o.bbox,
                    bbox2d: [0.0; 4],
                    ignore: false,
                })
                .collect(),
            tracks: tracks
                .frames
                .get(stamp)
                .into_iter()
                .flatten()
                .filter(|o| o.class == class)
                .map(|o| EvalTrack {
                    id: o.id as i64,
                    bbox: o.bbox,
                    bbox2d: [0.0; 4],
                    score: o.score,
                })
                .collect(),
            dont_care: Vec::new(),
        })
        .collect()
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
            .map(|c| c.parse::<KittiClass>().map_err(anyhow::Error::msg))
            .collect::<Result<_>>()?;
        match (is_bag(&gt_path), is_bag(&self.tracks)) {
            (true, true) => return self.run_bags(&gt_path, &classes),
            (false, false) => {}
            _ => bail!("--gt and --tracks must both be bags or both be KITTI files/folders"),
        }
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
        self.report(&results)
    }

    /// Bag against bag: same protocol on 3D boxes in the bags' frame, without image-based rules.
    fn run_bags(&self, gt_path: &Path, classes: &[KittiClass]) -> Result<()> {
        let gt = read_bag_tracks(gt_path, &self.gt_topic)?;
        let tracks = read_bag_tracks(&self.tracks, &self.tracks_topic)?;
        if gt.frame_id != tracks.frame_id {
            bail!(
                "ground truth is in frame {:?} but tracks are in {:?}",
                gt.frame_id,
                tracks.frame_id
            );
        }
        // No image boxes in bags: no tracker box is ignored for its height.
        let cfg = EvalConfig {
            iou_threshold: self.iou,
            min_height_px: f64::NEG_INFINITY,
            ..EvalConfig::default()
        };
        let mut results: BTreeMap<&str, EvalSummary> = BTreeMap::new();
        for class in classes {
            let frames = bag_frames(&gt, &tracks, class.object_class());
            results.insert(class.name(), evaluate(&[frames], &cfg));
        }
        let unmatched = tracks
            .frames
            .keys()
            .filter(|s| !gt.frames.contains_key(s))
            .count();
        if unmatched > 0 {
            tracing::warn!(
                "{unmatched} track messages have a stamp without ground truth; left out"
            );
        }
        println!(
            "3D MOT, 3D IoU >= {}, {} ({}) against {} ({}), {} frames in {:?}{}",
            self.iou,
            self.tracks.display(),
            self.tracks_topic,
            gt_path.display(),
            self.gt_topic,
            gt.frames.len(),
            gt.frame_id,
            if gt.skipped_objects + tracks.skipped_objects > 0 {
                format!(
                    ", {} objects skipped",
                    gt.skipped_objects + tracks.skipped_objects
                )
            } else {
                String::new()
            }
        );
        self.report(&results)
    }

    /// Prints the table and writes the JSON if asked.
    fn report(&self, results: &BTreeMap<&str, EvalSummary>) -> Result<()> {
        print!("{}", format_table(results));
        if let Some(path) = &self.json {
            let text = serde_json::to_string_pretty(results)?;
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
