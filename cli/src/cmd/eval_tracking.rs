//! `ppt eval tracking`: the KITTI 3D MOT evaluation (AB3DMOT protocol: 3D IoU matching, whole
//! tracks thresholded on their mean score, CLEAR MOT at the best-MOTA threshold, sAMOTA/AMOTA,
//! HOTA) of KITTI tracking result files against KITTI labels, or of `TrackedObjects` in a bag
//! against ground truth in a bag. Frames come from `ppt_kitti::devkit::kitti_frames` or [`bag_frames`], the only
//! places that know the input formats.
//!
//! `--rules reference` (the default on KITTI files) reproduces AB3DMOT's
//! `scripts/KITTI/evaluate.py` exactly, quirks included, so the figures compare with published
//! ones; `--rules strict` (the default on bags, so that their figures stay what they were)
//! applies the devkit's ignore rules consistently. The four differences are listed in
//! `ppt_tracking::eval` and in `--help`.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::Args;
use ppt_geometry::{ObjectClass, StampNs};
use ppt_kitti::devkit::{kitti_frames, KittiClass, KittiFrames};
use ppt_kitti::{parse_tracking_file, KittiObject};
use ppt_msgs::autoware_perception_msgs::TrackedObjects;
use ppt_msgs::ppt_msgs::GroundTruthVisibility;
use ppt_msgs::std_msgs::Header;
use ppt_msgs::RosMessage;
use ppt_rosbag::BagReader;
use ppt_tracking::eval::{
    evaluate, EvalConfig, EvalFrame, EvalGt, EvalRules, EvalSequence, EvalSummary, EvalTrack,
};

use ppt_pipeline::bagio::decode;
use ppt_pipeline::convert::{id_of_uuid, stamp_of, tracked_state_of, TrackedState};
use ppt_pipeline::names::GROUND_TRUTH_TOPIC;

use super::recover::Recovering;
use super::sim::GROUND_TRUTH_VISIBILITY_TOPIC;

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
    /// Visibility topic of a ground-truth bag (`ppt sim` writes it): ground truth the ego's
    /// sensor could not see is don't-care. Without it in the bag, every object is scored.
    #[arg(long, default_value = GROUND_TRUTH_VISIBILITY_TOPIC)]
    pub visibility_topic: String,
    /// Score every ground-truth object of a bag, visible to the ego's sensor or not.
    #[arg(long)]
    pub whole_world: bool,
    /// Bags: fail on the first damaged part of either bag. By default damaged chunks are
    /// skipped, what was lost is printed, and the ground-truth frames in the tracks' lost
    /// stamp ranges are not scored. (Not the scoring rules: see --rules.)
    #[arg(long)]
    pub strict: bool,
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
    /// Evaluation rules: `reference` or `strict`; default `reference` on KITTI files, `strict`
    /// on bags.
    ///
    /// `reference` reproduces AB3DMOT's `scripts/KITTI/evaluate.py` (the script behind published
    /// KITTI 3D MOT sAMOTA figures) exactly; `strict` applies the devkit's ignore rules
    /// consistently. They differ in four ways:
    /// (1) reference samples the 40 recall thresholds from the scores of all matches, matches to
    /// ignored ground truth (Van, Person_sitting, truncated or heavily occluded labels)
    /// included, and counts those matches in the ground-truth total of the recalls; strict uses
    /// matches to scored ground truth only.
    /// (2) reference replaces each box's score by its track's mean after every pass and averages
    /// those means again in the next one (as the script does to its objects), so a track whose
    /// mean is itself a threshold can fall one floating-point step below it and be dropped; a
    /// box matched in one pass is also never again ignored for its height or a DontCare region.
    /// Strict averages the boxes' own scores in every pass.
    /// (3) reference does not load `Person` labels (neither Pedestrian nor Person_sitting), so
    /// tracker boxes on them are false positives; strict ignores them like Person_sitting.
    /// (4) reference counts matches to ignored ground truth in TP, recall, precision, MOTP and
    /// AMOTP; strict does not.
    /// MOTA, FP, FN, IDS, FRAG, MT and ML count scored ground truth only under both.
    #[arg(long, verbatim_doc_comment)]
    pub rules: Option<EvalRules>,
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
    /// Stamp ranges lost to damaged parts of the bag.
    pub gaps: Gaps,
}

/// Header-stamp ranges of a bag topic that damaged parts of the bag took away. Each lies
/// strictly between the stamps of the messages read before and after the damage (`None`: the
/// damage is at that end of the bag), so it holds exactly the stamps whose messages may have
/// been lost.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Gaps {
    /// `(after, before)` stamps of each gap.
    pub ranges: Vec<(Option<StampNs>, Option<StampNs>)>,
    /// The reader's account of what was lost (causes and log times), when something was.
    pub summary: Option<String>,
}

impl Gaps {
    /// Whether `stamp` lies in a gap.
    pub fn contains(&self, stamp: StampNs) -> bool {
        self.ranges
            .iter()
            .any(|(a, b)| a.is_none_or(|a| stamp > a) && b.is_none_or(|b| stamp < b))
    }
}

/// Every message of type `M` on `topic`, in bag order, with the frame id they all share (`header`
/// gives a message's header): messages in another frame than the first one, or no message at
/// all, are an error. Damaged parts of the bag are skipped, and their stamp ranges returned,
/// unless `strict` makes the first one an error.
pub fn read_topic_in_one_frame<M: RosMessage>(
    path: &Path,
    topic: &str,
    header: impl Fn(&M) -> &Header,
    strict: bool,
) -> Result<(String, Vec<M>, Gaps)> {
    let reader =
        BagReader::open(path).with_context(|| format!("opening bag {}", path.display()))?;
    read_opened_topic(&reader, path, topic, header, strict)
}

/// [`read_topic_in_one_frame`] on a bag already open (`path` names it in errors).
fn read_opened_topic<M: RosMessage>(
    reader: &BagReader,
    path: &Path,
    topic: &str,
    header: impl Fn(&M) -> &Header,
    strict: bool,
) -> Result<(String, Vec<M>, Gaps)> {
    let mut frame_id: Option<String> = None;
    let mut out = Vec::new();
    let mut input = Recovering::new(reader.messages(&[topic]), strict);
    let mut gaps = Gaps::default();
    let mut last: Option<StampNs> = None;
    while let Some(raw) = input.next() {
        let raw = raw.with_context(|| format!("reading {topic} from {}", path.display()))?;
        let msg: M = decode(&raw)?;
        let stamp = stamp_of(&header(&msg).stamp);
        while gaps.ranges.len() < input.skipped.len() {
            gaps.ranges.push((last, Some(stamp)));
        }
        last = Some(stamp);
        let this = &header(&msg).frame_id;
        match &frame_id {
            None => frame_id = Some(this.clone()),
            Some(first) if first != this => bail!(
                "{topic} in {} mixes frames {first:?} and {this:?}",
                path.display()
            ),
            Some(_) => {}
        }
        out.push(msg);
    }
    while gaps.ranges.len() < input.skipped.len() {
        gaps.ranges.push((last, None));
    }
    gaps.summary = input
        .summary()
        .map(|s| format!("{} ({topic}): {s}", path.display()));
    match frame_id {
        Some(f) => Ok((f, out, gaps)),
        None => bail!("no messages on {topic} in {}", path.display()),
    }
}

/// Reads every `TrackedObjects` message on `topic`; objects that do not convert are counted and
/// skipped, messages in another frame than the first one are an error; damaged parts of the
/// bag are skipped into [`BagTracks::gaps`] unless `strict`.
pub fn read_bag_tracks(path: &Path, topic: &str, strict: bool) -> Result<BagTracks> {
    let (frame_id, messages, gaps) =
        read_topic_in_one_frame(path, topic, |m: &TrackedObjects| &m.header, strict)?;
    let mut out = BagTracks {
        frame_id,
        gaps,
        ..BagTracks::default()
    };
    for msg in messages {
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
    Ok(out)
}

/// Visibility of ground-truth objects read from a bag's visibility topic
/// (`ppt_msgs/GroundTruthVisibility`, written by `ppt sim`): per stamp, object id -> visible.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BagVisibility {
    /// Visible flag of each object id, per header stamp.
    pub frames: BTreeMap<StampNs, HashMap<u64, bool>>,
    /// Ground-truth objects without a visibility entry at their stamp (scored as visible);
    /// set by [`bag_frames`].
    pub missing: usize,
    /// Stamp ranges lost to damaged parts of the bag.
    pub gaps: Gaps,
}

/// Reads the visibility topic of the ground-truth bag; `None` when the bag has no such topic
/// (an older simulated bag or a recorded one). Damaged parts are skipped unless `strict`.
pub fn read_bag_visibility(
    path: &Path,
    topic: &str,
    strict: bool,
) -> Result<Option<BagVisibility>> {
    let reader =
        BagReader::open(path).with_context(|| format!("opening bag {}", path.display()))?;
    if !reader.topics().iter().any(|t| t.name == topic) {
        return Ok(None);
    }
    let (_, messages, gaps) = read_opened_topic(
        &reader,
        path,
        topic,
        |m: &GroundTruthVisibility| &m.header,
        strict,
    )?;
    let mut out = BagVisibility {
        gaps,
        ..BagVisibility::default()
    };
    for msg in messages {
        let frame = out.frames.entry(stamp_of(&msg.header.stamp)).or_default();
        for o in &msg.objects {
            frame.insert(id_of_uuid(&o.object_id), o.visible);
        }
    }
    Ok(Some(out))
}

/// Warning lines: what each bag's reader skipped (`damage`), and how many `what` were left out
/// of the scores for it.
pub fn damage_lines(damage: &[String], left_out: usize, what: &str) -> String {
    let mut lines: String = damage.iter().map(|d| format!("warning: {d}\n")).collect();
    if left_out > 0 {
        lines.push_str(&format!("warning: {left_out} {what} are not scored\n"));
    }
    lines
}

/// Leaves out of `gt` the frames whose stamp lies in one of `gaps` (the other bags' stamp
/// ranges lost to damage: their tracks, forecasts or visibility may be missing, which would
/// score as misses); returns how many were left out.
pub fn drop_frames_in_gaps(gt: &mut BagTracks, gaps: &[&Gaps]) -> usize {
    let before = gt.frames.len();
    gt.frames
        .retain(|s, _| !gaps.iter().any(|g| g.contains(*s)));
    before - gt.frames.len()
}

/// Evaluation frames of one class from bag ground truth and tracks, one frame per ground-truth
/// stamp; tracks are matched to frames by exact stamp. With `visibility`, ground truth the ego's
/// sensor could not see is don't-care (`EvalGt::ignore`, as the KITTI devkit treats its ignored
/// labels); objects without a visibility entry are scored and counted in `visibility.missing`.
/// There are no DontCare regions or neighbouring classes in bags. Track messages at stamps
/// without ground truth are left out.
pub fn bag_frames(
    gt: &BagTracks,
    tracks: &BagTracks,
    class: ObjectClass,
    mut visibility: Option<&mut BagVisibility>,
) -> EvalSequence {
    gt.frames
        .iter()
        .map(|(stamp, objects)| EvalFrame {
            gt: objects
                .iter()
                .filter(|o| o.class == class)
                .map(|o| {
                    let ignore = match visibility.as_deref_mut() {
                        None => false,
                        Some(v) => match v.frames.get(stamp).and_then(|f| f.get(&o.id)) {
                            Some(visible) => !visible,
                            None => {
                                v.missing += 1;
                                false
                            }
                        },
                    };
                    EvalGt {
                        id: o.id as i64,
                        bbox: o.bbox,
                        bbox2d: [0.0; 4],
                        ignore,
                    }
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

/// Distinct scored ground-truth and tracker identities of one class's frames. A tracker identity
/// most of whose boxes overlap don't-care ground truth (3D IoU >= `iou`) follows an object the
/// ego could not see: it is counted apart, as the scoring ignores it.
fn track_counts(frames: &EvalSequence, iou: f64) -> TrackCounts {
    let gt: BTreeSet<i64> = frames
        .iter()
        .flat_map(|f| f.gt.iter().filter(|g| !g.ignore).map(|g| g.id))
        .collect();
    // Per tracker identity: (boxes, boxes on don't-care ground truth).
    let mut tracker: BTreeMap<i64, (usize, usize)> = BTreeMap::new();
    for f in frames {
        for t in &f.tracks {
            let on_dont_care =
                f.gt.iter()
                    .filter(|g| g.ignore)
                    .any(|g| ppt_tracking::iou::iou_3d(&t.bbox, &g.bbox) >= iou);
            let e = tracker.entry(t.id).or_default();
            e.0 += 1;
            e.1 += usize::from(on_dont_care);
        }
    }
    let dont_care = tracker.values().filter(|(n, d)| 2 * d > *n).count();
    TrackCounts {
        gt_tracks: gt.len(),
        tracker_tracks: tracker.len() - dont_care,
        dont_care_tracks: dont_care,
    }
}

/// What [`evaluate_bags`] reads and how it scores.
#[derive(Debug, Clone)]
pub struct BagEvalOptions {
    /// Ground-truth topic (`TrackedObjects`).
    pub gt_topic: String,
    /// Visibility topic of the ground-truth bag (`ppt_msgs/GroundTruthVisibility`).
    pub visibility_topic: String,
    /// Tracks topic (`TrackedObjects`).
    pub tracks_topic: String,
    /// Minimum 3D IoU of a true positive.
    pub iou: f64,
    /// Score every ground-truth object, visible or not.
    pub whole_world: bool,
    /// Evaluation rules (default strict, what bags were always scored with; bags have no Van,
    /// `Person` or DontCare, so the reference rules differ there by the re-averaged track
    /// scores and, with don't-care ground truth, by counting its matches).
    pub rules: EvalRules,
    /// Fail on the first damaged part of either bag instead of skipping it.
    pub strict: bool,
}

impl Default for BagEvalOptions {
    fn default() -> Self {
        Self {
            gt_topic: GROUND_TRUTH_TOPIC.into(),
            visibility_topic: GROUND_TRUTH_VISIBILITY_TOPIC.into(),
            tracks_topic: "/tracks".into(),
            iou: 0.25,
            whole_world: false,
            rules: EvalRules::Strict,
            strict: false,
        }
    }
}

/// Which ground truth a bag evaluation scored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GtScope {
    /// Objects visible to the ego's sensor; the rest are don't-care.
    Visible,
    /// Every object, because `--whole-world` asked.
    WholeWorld,
    /// Every object, because the ground-truth bag has no visibility topic.
    WholeWorldNoVisibility,
}

/// Distinct identities on either side of a bag evaluation.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TrackCounts {
    /// Ground-truth objects scored (not don't-care) in at least one frame.
    pub gt_tracks: usize,
    /// Tracker identities at ground-truth stamps, those on don't-care ground truth left out.
    pub tracker_tracks: usize,
    /// Tracker identities most of whose boxes are on don't-care ground truth (objects the ego
    /// could not see, tracked all the same).
    pub dont_care_tracks: usize,
}

impl TrackCounts {
    /// Tracker identities per scored ground-truth object (NaN without ground truth).
    pub fn tracks_per_gt(&self) -> f64 {
        self.tracker_tracks as f64 / self.gt_tracks as f64
    }
}

/// The result of [`evaluate_bags`].
#[derive(Debug, Clone)]
pub struct BagEvaluation {
    /// Summary per class name.
    pub results: BTreeMap<&'static str, EvalSummary>,
    /// Identities per class name, and over all classes (`"all"`, every class of either bag).
    pub counts: BTreeMap<&'static str, TrackCounts>,
    /// Which ground truth was scored.
    pub scope: GtScope,
    /// Ground-truth frames.
    pub frames: usize,
    /// Frame id of the ground truth (and tracks).
    pub frame_id: String,
    /// Objects of either bag that could not be converted.
    pub skipped_objects: usize,
    /// Ground-truth objects of the evaluated classes without a visibility entry (scored).
    pub missing_visibility: usize,
    /// Ground-truth frames not scored because they lie in a range lost to a damaged part of
    /// the tracks or visibility (ground-truth frames lost to damage are simply absent).
    pub frames_in_gaps: usize,
    /// What each bag's reader skipped, one line per bag topic with damage.
    pub damage: Vec<String>,
}

impl BagEvaluation {
    /// What was damaged and left out, one line saying what was scored, and a warning line when
    /// visibility was wanted but absent.
    pub fn scope_lines(&self, visibility_topic: &str) -> String {
        damage_lines(
            &self.damage,
            self.frames_in_gaps,
            "ground-truth frames in those ranges",
        ) + &match self.scope {
            GtScope::Visible => {
                let mut s = format!(
                    "scored: ground truth visible to the ego's sensor ({visibility_topic}); the rest is don't-care\n"
                );
                if self.missing_visibility > 0 {
                    s.push_str(&format!(
                        "warning: {} ground-truth objects have no {visibility_topic} entry; scored as visible\n",
                        self.missing_visibility
                    ));
                }
                s
            }
            GtScope::WholeWorld => "scored: every ground-truth object (--whole-world)\n".into(),
            GtScope::WholeWorldNoVisibility => format!(
                "warning: the ground-truth bag has no {visibility_topic}: scoring every ground-truth object (whole world)\n"
            ),
        }
    }
}

impl BagEvaluation {
    /// `identities: car 34 tracks / 20 GT (1.70), ...`: tracker identities per scored
    /// ground-truth object, per class and over all classes.
    pub fn counts_line(&self) -> String {
        let parts: Vec<String> = self
            .counts
            .iter()
            .map(|(class, c)| {
                format!(
                    "{class} {} tracks / {} GT ({:.2}; {} more on don't-care)",
                    c.tracker_tracks,
                    c.gt_tracks,
                    c.tracks_per_gt(),
                    c.dont_care_tracks
                )
            })
            .collect();
        format!("identities: {}\n", parts.join(", "))
    }
}

/// Bag against bag: the tracking evaluation of `tracks` against `gt` per class, on 3D boxes in
/// the bags' frame, without image-based rules; ground truth the ego's sensor could not see is
/// don't-care unless `whole_world` or the ground-truth bag has no visibility topic. Shared by
/// `ppt eval tracking` and `ppt run`.
pub fn evaluate_bags(
    gt_path: &Path,
    tracks_path: &Path,
    classes: &[KittiClass],
    opts: &BagEvalOptions,
) -> Result<BagEvaluation> {
    let mut gt = read_bag_tracks(gt_path, &opts.gt_topic, opts.strict)?;
    let tracks = read_bag_tracks(tracks_path, &opts.tracks_topic, opts.strict)?;
    if gt.frame_id != tracks.frame_id {
        bail!(
            "ground truth is in frame {:?} but tracks are in {:?}",
            gt.frame_id,
            tracks.frame_id
        );
    }
    let (mut visibility, scope) = if opts.whole_world {
        (None, GtScope::WholeWorld)
    } else {
        match read_bag_visibility(gt_path, &opts.visibility_topic, opts.strict)? {
            Some(v) => (Some(v), GtScope::Visible),
            None => (None, GtScope::WholeWorldNoVisibility),
        }
    };
    let mut gaps = vec![&tracks.gaps];
    gaps.extend(visibility.as_ref().map(|v| &v.gaps));
    let damage: Vec<String> = std::iter::once(&gt.gaps)
        .chain(gaps.iter().copied())
        .filter_map(|g| g.summary.clone())
        .collect();
    let frames_in_gaps = drop_frames_in_gaps(&mut gt, &gaps);
    // No image boxes in bags: no tracker box is ignored for its height.
    let cfg = EvalConfig {
        iou_threshold: opts.iou,
        min_height_px: f64::NEG_INFINITY,
        rules: opts.rules,
        ..EvalConfig::default()
    };
    let mut results = BTreeMap::new();
    let mut counts = BTreeMap::new();
    let mut all = TrackCounts::default();
    for class in ObjectClass::ALL {
        let scored = classes.iter().find(|c| c.object_class() == class);
        // Each object is of one class: its missing visibility entry is counted once.
        let frames = bag_frames(&gt, &tracks, class, visibility.as_mut());
        let c = track_counts(&frames, opts.iou);
        all.gt_tracks += c.gt_tracks;
        all.tracker_tracks += c.tracker_tracks;
        all.dont_care_tracks += c.dont_care_tracks;
        if let Some(kc) = scored {
            counts.insert(kc.name(), c);
            results.insert(kc.name(), evaluate(&[frames], &cfg));
        }
    }
    counts.insert("all", all);
    let unmatched_track_messages = tracks
        .frames
        .keys()
        .filter(|s| !gt.frames.contains_key(s))
        .count();
    if unmatched_track_messages > 0 {
        tracing::warn!(
            "{unmatched_track_messages} track messages have a stamp without ground truth; left out"
        );
    }
    Ok(BagEvaluation {
        results,
        counts,
        scope,
        frames: gt.frames.len(),
        frame_id: gt.frame_id,
        skipped_objects: gt.skipped_objects + tracks.skipped_objects,
        missing_visibility: visibility.map_or(0, |v| v.missing),
        frames_in_gaps,
        damage,
    })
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
        let rules = self.rules.unwrap_or(EvalRules::Reference);
        let cfg = EvalConfig {
            iou_threshold: self.iou,
            rules,
            ..EvalConfig::default()
        };
        let mut results: BTreeMap<&str, EvalSummary> = BTreeMap::new();
        for class in &classes {
            let mut frames: Vec<EvalSequence> = Vec::with_capacity(loaded.len());
            for (&seq, (g, t)) in seqs.iter().zip(&loaded) {
                let KittiFrames {
                    frames: f,
                    dropped_tracks,
                } = kitti_frames(g, t, *class, rules);
                if dropped_tracks > 0 {
                    tracing::warn!(
                        "{seq:04} {}: {dropped_tracks} tracker boxes after the last labelled \
                         frame are not scored (evaluate.py would still average their scores \
                         into their tracks' means)",
                        class.name()
                    );
                }
                frames.push(f);
            }
            results.insert(class.name(), evaluate(&frames, &cfg));
        }
        let seq_list: Vec<String> = seqs.iter().map(|s| format!("{s:04}")).collect();
        println!(
            "KITTI 3D MOT, 3D IoU >= {}, {} rules, sequences {}",
            self.iou,
            rules,
            seq_list.join(" ")
        );
        self.report(&results)
    }

    /// Bag against bag ([`evaluate_bags`]).
    fn run_bags(&self, gt_path: &Path, classes: &[KittiClass]) -> Result<()> {
        let opts = BagEvalOptions {
            gt_topic: self.gt_topic.clone(),
            visibility_topic: self.visibility_topic.clone(),
            tracks_topic: self.tracks_topic.clone(),
            iou: self.iou,
            whole_world: self.whole_world,
            rules: self.rules.unwrap_or(EvalRules::Strict),
            strict: self.strict,
        };
        let e = evaluate_bags(gt_path, &self.tracks, classes, &opts)?;
        println!(
            "3D MOT, 3D IoU >= {}, {} ({}) against {} ({}), {} frames in {:?}{}",
            self.iou,
            self.tracks.display(),
            self.tracks_topic,
            gt_path.display(),
            self.gt_topic,
            e.frames,
            e.frame_id,
            if e.skipped_objects > 0 {
                format!(", {} objects skipped", e.skipped_objects)
            } else {
                String::new()
            }
        );
        print!("{}", e.scope_lines(&self.visibility_topic));
        self.report(&e.results)?;
        print!("{}", e.counts_line());
        Ok(())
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

/// The results table, percentages as AB3DMOT prints them (MT and ML as shares of the
/// ground-truth trajectories).
pub fn format_table(results: &BTreeMap<&str, EvalSummary>) -> String {
    let mut s = format!(
        "{:<11}{:>7}{:>7}{:>7}{:>7}{:>7}{:>6}{:>6}{:>7}{:>7}{:>7}{:>7}{:>7}{:>7}{:>7}{:>7}{:>7}{:>7}{:>8}\n",
        "class", "sAMOTA", "AMOTA", "AMOTP", "MOTA", "MOTP", "IDS", "FRAG", "TP", "FP", "FN",
        "Rec", "Prec", "MT", "ML", "HOTA", "DetA", "AssA", "thresh"
    );
    for (name, r) in results {
        let c = &r.clear;
        s.push_str(&format!(
            "{:<11}{:>7.2}{:>7.2}{:>7.2}{:>7.2}{:>7.2}{:>6}{:>6}{:>7}{:>7}{:>7}{:>7.2}{:>7.2}{:>7.2}{:>7.2}{:>7.2}{:>7.2}{:>7.2}{:>8.3}\n",
            name,
            100.0 * r.samota,
            100.0 * r.amota,
            100.0 * r.amotp,
            100.0 * c.mota(),
            100.0 * c.motp(),
            c.id_switches,
            c.fragments,
            c.tp,
            c.fp,
            c.fn_,
            100.0 * c.recall(),
            100.0 * c.precision(),
            100.0 * c.mostly_tracked_ratio(),
            100.0 * c.mostly_lost_ratio(),
            100.0 * r.hota.hota,
            100.0 * r.hota.deta,
            100.0 * r.hota.assa,
            r.best_threshold,
        ));
    }
    s
}
