//! `ppt render BAG... --out FILE`: bird's-eye frames of one or more bags (typically the input
//! bag and the `bag/` of `ppt run`), drawn with `ppt-render`: the ego from `/tf`, detections of
//! every detector topic (outlined, a colour per topic), tracks (filled, class colour, id and
//! score), forecast modes (a line per mode, opacity its probability), ground truth (dashed),
//! a scale bar, the stamp and a legend; written as PNGs, an animated GIF or an MP4 (through
//! ffmpeg) by the output's extension.

use std::collections::{BTreeMap, BTreeSet};
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use nalgebra::Vector3;
use ppt_geometry::{yaw_of, ObjectClass, Pose, StampNs, DETECTOR_COLOURS};
use ppt_msgs::autoware_perception_msgs::{PredictedObjects, TrackedObjects};
use ppt_msgs::tf2_msgs::TFMessage;
use ppt_msgs::vision_msgs::Detection3DArray;
use ppt_msgs::RosMessage;
use ppt_pipeline::bagio::decode;
use ppt_pipeline::convert::{detection_of, pose_of_transform, stamp_of, tracked_state_of};
use ppt_pipeline::names::{BASE_FRAME, MAP_FRAME, TF_TOPIC};
use ppt_pipeline::tf::TfBuffer;
use ppt_render::{
    create_sink, BoxStyle, Ego, Frame, LegendEntry, LegendMark, Scene, SceneBox, ScenePath, View,
    EGO_COLOUR, INK,
};
use ppt_rosbag::BagReader;
use rayon::prelude::*;

/// The ego's footprint (m): a mid-size car, as the simulator drives it.
const EGO_SIZE: (f64, f64) = (4.6, 1.9);
/// How much older than a frame a message of another topic may be and still be drawn in it.
const MATCH_NS: i64 = 200_000_000;
/// View side with `--follow-ego` unless `--extent` says otherwise (m).
const FOLLOW_EXTENT_M: f64 = 80.0;
/// Margin around the ego's whole path for the fixed view (m).
const PATH_MARGIN_M: f64 = 30.0;
/// Frames rendered in parallel and handed to the writer at once.
const BATCH: usize = 16;

/// Arguments of `ppt render`.
#[derive(Args)]
pub struct RenderArgs {
    /// Bags to draw, merged by time: e.g. the input bag (/tf, /detections*, /ground_truth) and
    /// the `bag/` folder of `ppt run` (/tracks, /predictions).
    #[arg(required = true, value_name = "BAG")]
    bags: Vec<PathBuf>,
    /// Output file: `.gif` (animated GIF), `.mp4` (video, needs ffmpeg on the PATH) or `.png`
    /// (one PNG per frame, `STEM_NNNNNN.png` beside it; exactly FILE for a single frame).
    #[arg(long, value_name = "FILE")]
    out: PathBuf,
    /// First frame: seconds after the bags' start (their earliest message, the `Start` of
    /// `ppt bag info`), compared with the frames' header stamps.
    #[arg(long, value_name = "SECONDS")]
    from: Option<f64>,
    /// Last frame: seconds after the bags' start (inclusive).
    #[arg(long, value_name = "SECONDS")]
    to: Option<f64>,
    /// Centre the view on the ego in every frame (otherwise one fixed view around the ego's
    /// whole path in the chosen range, 30 m to spare).
    #[arg(long)]
    follow_ego: bool,
    /// Side of the square view, metres [default: 80 with --follow-ego, else what holds the
    /// ego's path].
    #[arg(long, value_name = "METRES")]
    extent: Option<f64>,
    /// Side of the frames, pixels.
    #[arg(long, value_name = "PIXELS", default_value_t = 800,
          value_parser = clap::value_parser!(u32).range(16..=4096))]
    size: u32,
    /// Frames per second of the GIF or MP4 [default: the frames' own rate].
    #[arg(long)]
    fps: Option<f64>,
    /// Leave out the legend (top right: the ego, track classes, ground truth, forecasts, each
    /// detections topic's colour).
    #[arg(long)]
    no_legend: bool,
    /// Topics to draw, comma-separated [default: every one present of /tf (the ego), every
    /// vision_msgs/Detection3DArray topic, TrackedObjects topics (tracks; ground truth when the
    /// name has `ground_truth`) and PredictedObjects topics].
    #[arg(long, value_delimiter = ',', value_name = "TOPIC,...")]
    topics: Vec<String>,
}

/// What a topic is drawn as.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Role {
    /// `/tf`: the ego.
    Ego,
    /// Detections (outline, a colour per topic).
    Detections,
    /// Tracks (filled, class colour, id and score).
    Tracks,
    /// Forecast modes.
    Predictions,
    /// Ground truth (dashed).
    GroundTruth,
}

fn role_of(name: &str, ros_type: &str) -> Option<Role> {
    if ros_type == TFMessage::ROS_TYPE {
        (name == TF_TOPIC).then_some(Role::Ego)
    } else if ros_type == Detection3DArray::ROS_TYPE {
        Some(Role::Detections)
    } else if ros_type == TrackedObjects::ROS_TYPE {
        Some(if name.contains("ground_truth") {
            Role::GroundTruth
        } else {
            Role::Tracks
        })
    } else if ros_type == PredictedObjects::ROS_TYPE {
        Some(Role::Predictions)
    } else {
        None
    }
}

/// A topic of the bags: its type and which bags hold it.
struct TopicAt {
    name: String,
    ros_type: String,
    bags: Vec<usize>,
}

/// Messages of one drawn topic, by header stamp.
enum Layer {
    Detections(BTreeMap<StampNs, Detection3DArray>),
    Tracked(BTreeMap<StampNs, TrackedObjects>),
    Predicted(BTreeMap<StampNs, PredictedObjects>),
}

impl Layer {
    fn stamps(&self) -> Vec<StampNs> {
        match self {
            Layer::Detections(m) => m.keys().copied().collect(),
            Layer::Tracked(m) => m.keys().copied().collect(),
            Layer::Predicted(m) => m.keys().copied().collect(),
        }
    }
}

/// The latest message at or before `t`, at most [`MATCH_NS`] older.
fn at<M>(m: &BTreeMap<StampNs, M>, t: StampNs) -> Option<&M> {
    m.range(..=t)
        .next_back()
        .filter(|(&s, _)| t - s <= MATCH_NS)
        .map(|(_, v)| v)
}

struct Drawn {
    topic: String,
    role: Role,
    colour: [u8; 3],
    layer: Layer,
}

/// Counts of objects not drawn, over every frame.
#[derive(Default)]
struct Skipped {
    /// A NaN or infinite number, a non-positive size, an unknown class (conversion or render).
    invalid: usize,
    /// Detections in a frame other than base_link or map.
    unplaced: usize,
    /// Duplicate messages (same topic and stamp in two bags), the later one ignored.
    duplicates: usize,
}

/// Log times of the messages worth decoding: the chosen `--from`/`--to` widened by
/// [`WINDOW_MARGIN_NS`] (a frame takes the latest message at or before it), so that rendering a
/// few seconds of a long bag does not hold all of it in memory.
#[derive(Debug, Clone, Copy)]
struct LogWindow {
    from_ns: Option<StampNs>,
    to_ns: Option<StampNs>,
}

/// How far outside `--from`/`--to` messages are still read (log and header times of a
/// recorded message can differ by the recorder's latency).
const WINDOW_MARGIN_NS: StampNs = 5_000_000_000;

impl LogWindow {
    fn holds(&self, log_time_ns: u64) -> bool {
        let t = log_time_ns as StampNs;
        self.from_ns.is_none_or(|f| t >= f - WINDOW_MARGIN_NS)
            && self.to_ns.is_none_or(|e| t <= e + WINDOW_MARGIN_NS)
    }
}

fn read_topic<M: RosMessage>(
    readers: &[BagReader],
    bags: &[PathBuf],
    topic: &TopicAt,
    window: LogWindow,
    stamp: impl Fn(&M) -> StampNs,
    skipped: &mut Skipped,
) -> Result<BTreeMap<StampNs, M>> {
    let mut out = BTreeMap::new();
    for &b in &topic.bags {
        for raw in readers[b].messages(&[topic.name.as_str()]) {
            let raw = raw.with_context(|| {
                format!("reading {} from bag {}", topic.name, bags[b].display())
            })?;
            if !window.holds(raw.log_time_ns) {
                continue;
            }
            let msg: M = decode(&raw).with_context(|| format!("bag {}", bags[b].display()))?;
            match out.entry(stamp(&msg)) {
                std::collections::btree_map::Entry::Occupied(_) => skipped.duplicates += 1,
                std::collections::btree_map::Entry::Vacant(v) => {
                    v.insert(msg);
                }
            }
        }
    }
    Ok(out)
}

fn topic_list(topics: &[TopicAt]) -> String {
    if topics.is_empty() {
        return "no topics".into();
    }
    topics
        .iter()
        .map(|t| format!("{} ({})", t.name, t.ros_type))
        .collect::<Vec<_>>()
        .join(", ")
}

fn short_id(id: u64) -> String {
    if id < 100_000 {
        id.to_string()
    } else {
        format!("{:04x}", id & 0xffff)
    }
}

fn class_of_label(label: Option<u8>) -> ObjectClass {
    label
        .and_then(|l| ObjectClass::from_label(l).ok())
        .unwrap_or(ObjectClass::Unknown)
}

/// The ego pose at `t`: interpolated, the oldest before the buffer, or the last after it.
fn pose_at(tf: &TfBuffer, t: StampNs) -> Option<Pose> {
    tf.lookup(t).map(|(p, _)| p).or(tf.last())
}

fn ego_of(pose: &Pose) -> Ego {
    let t = pose.translation.vector;
    Ego {
        x: t.x,
        y: t.y,
        yaw: yaw_of(&(pose.rotation * Vector3::x())),
        length: EGO_SIZE.0,
        width: EGO_SIZE.1,
    }
}

struct Renderer {
    layers: Vec<Drawn>,
    tf: Option<TfBuffer>,
    draw_ego: bool,
    title: String,
    start_ns: StampNs,
    mode_width_px: f32,
}

impl Renderer {
    /// The scene at frame stamp `t`, and the objects that could not be converted.
    fn scene(&self, t: StampNs, index: usize, total: usize) -> (Scene, Skipped) {
        let mut skipped = Skipped::default();
        let ego_pose = self.tf.as_ref().and_then(|tf| pose_at(tf, t));
        let mut scene = Scene {
            title: format!(
                "{}  +{:.2} s\nframe {}/{}, stamp {:.3} s",
                self.title,
                (t - self.start_ns) as f64 * 1e-9,
                index + 1,
                total,
                t as f64 * 1e-9,
            ),
            ego: ego_pose.filter(|_| self.draw_ego).map(|p| ego_of(&p)),
            ..Scene::default()
        };
        for d in &self.layers {
            match &d.layer {
                Layer::Detections(m) => {
                    let Some(msg) = at(m, t) else { continue };
                    let frame = msg.header.frame_id.trim_start_matches('/');
                    let pose = if frame == MAP_FRAME {
                        Some(Pose::identity())
                    } else if frame == BASE_FRAME {
                        let s = stamp_of(&msg.header.stamp);
                        self.tf.as_ref().and_then(|tf| pose_at(tf, s))
                    } else {
                        None
                    };
                    let Some(pose) = pose else {
                        skipped.unplaced += msg.detections.len();
                        continue;
                    };
                    for det in &msg.detections {
                        let Ok(det) = detection_of(det) else {
                            skipped.invalid += 1;
                            continue;
                        };
                        let b = det.bbox.transformed(&pose);
                        scene.boxes.push(SceneBox {
                            x: b.center.x,
                            y: b.center.y,
                            yaw: b.yaw,
                            length: b.size.x,
                            width: b.size.y,
                            colour: d.colour,
                            style: BoxStyle::Outline,
                            label: None,
                            velocity: None,
                        });
                    }
                }
                Layer::Tracked(m) => {
                    let Some(msg) = at(m, t) else { continue };
                    let gt = d.role == Role::GroundTruth;
                    for o in &msg.objects {
                        let Ok(s) = tracked_state_of(o) else {
                            skipped.invalid += 1;
                            continue;
                        };
                        scene.boxes.push(SceneBox {
                            x: s.bbox.center.x,
                            y: s.bbox.center.y,
                            yaw: s.bbox.yaw,
                            length: s.bbox.size.x,
                            width: s.bbox.size.y,
                            colour: s.class.colour(),
                            style: if gt {
                                BoxStyle::Dashed
                            } else {
                                BoxStyle::Filled
                            },
                            label: (!gt).then(|| format!("{} {:.2}", short_id(s.id), s.score)),
                            velocity: (!gt).then_some((s.velocity.x, s.velocity.y)),
                        });
                    }
                }
                Layer::Predicted(m) => {
                    let Some(msg) = at(m, t) else { continue };
                    for o in &msg.objects {
                        let best = o
                            .classification
                            .iter()
                            .max_by(|a, b| a.probability.total_cmp(&b.probability))
                            .map(|c| c.label);
                        let colour = class_of_label(best).colour();
                        let start = &o.kinematics.initial_pose_with_covariance.pose.position;
                        let mut paths: Vec<_> = o.kinematics.predicted_paths.iter().collect();
                        paths.sort_by(|a, b| b.confidence.total_cmp(&a.confidence));
                        for (k, p) in paths.iter().enumerate() {
                            let points = std::iter::once((start.x, start.y))
                                .chain(p.path.iter().map(|q| (q.position.x, q.position.y)))
                                .collect();
                            scene.paths.push(ScenePath {
                                points,
                                colour,
                                alpha: 0.15 + 0.85 * p.confidence.clamp(0.0, 1.0),
                                width_px: self.mode_width_px,
                                label: (k == 0).then(|| format!("{:.2}", p.confidence)),
                            });
                        }
                    }
                }
            }
        }
        (scene, skipped)
    }
}

impl RenderArgs {
    /// Reads the bags, renders the chosen frames and writes them.
    pub fn run(self) -> Result<()> {
        let started = Instant::now();
        let readers = self
            .bags
            .iter()
            .map(|b| BagReader::open(b).with_context(|| format!("cannot read bag {}", b.display())))
            .collect::<Result<Vec<_>>>()?;
        for (r, b) in readers.iter().zip(&self.bags) {
            for problem in r.problems() {
                eprintln!("warning: {}: {problem}", b.display());
            }
        }
        let mut topics: Vec<TopicAt> = Vec::new();
        for (i, r) in readers.iter().enumerate() {
            for t in r.topics() {
                match topics.iter_mut().find(|x| x.name == t.name) {
                    Some(x) => x.bags.push(i),
                    None => topics.push(TopicAt {
                        name: t.name,
                        ros_type: t.ros_type,
                        bags: vec![i],
                    }),
                }
            }
        }
        let bag_names = self
            .bags
            .iter()
            .map(|b| b.display().to_string())
            .collect::<Vec<_>>()
            .join(", ");

        // Which topics to draw, and as what.
        let mut chosen: Vec<(&TopicAt, Role)> = Vec::new();
        if self.topics.is_empty() {
            for t in &topics {
                if let Some(role) = role_of(&t.name, &t.ros_type) {
                    chosen.push((t, role));
                }
            }
        } else {
            for name in &self.topics {
                let Some(t) = topics.iter().find(|t| t.name == *name) else {
                    bail!(
                        "topic {name} is in none of the bags ({bag_names}); they have: {}",
                        topic_list(&topics)
                    );
                };
                let Some(role) = role_of(&t.name, &t.ros_type) else {
                    bail!(
                        "cannot draw {name} ({}): ppt render draws {TF_TOPIC} (the ego), \
                         vision_msgs/msg/Detection3DArray, TrackedObjects and PredictedObjects \
                         topics",
                        t.ros_type
                    );
                };
                if !chosen.iter().any(|(c, _)| c.name == t.name) {
                    chosen.push((t, role));
                }
            }
        }
        if chosen.is_empty() {
            bail!(
                "nothing to draw in {bag_names}: no {TF_TOPIC}, detections, tracks, \
                 predictions or ground truth; the bags have: {}",
                topic_list(&topics)
            );
        }
        let tf_topic = topics
            .iter()
            .find(|t| t.name == TF_TOPIC && t.ros_type == TFMessage::ROS_TYPE);
        let needs_tf: Vec<&str> = [
            chosen
                .iter()
                .any(|(_, r)| *r == Role::Detections)
                .then_some("the detections (in base_link)"),
            self.follow_ego.then_some("the ego (--follow-ego)"),
        ]
        .into_iter()
        .flatten()
        .collect();
        if tf_topic.is_none() && !needs_tf.is_empty() {
            bail!(
                "no {TF_TOPIC} (map -> base_link) in {bag_names}: it places {}; the bags have: {}",
                needs_tf.join(" and "),
                topic_list(&topics)
            );
        }

        // Read everything drawn (tracked objects and forecasts only around --from/--to).
        let info_start = readers
            .iter()
            .filter_map(|r| r.info().start_ns)
            .min()
            .map(|s| s as StampNs);
        let window = match info_start {
            Some(start) if self.from.iter().chain(&self.to).all(|v| v.is_finite()) => LogWindow {
                from_ns: self.from.map(|s| start + (s * 1e9).round() as StampNs),
                to_ns: self.to.map(|s| start + (s * 1e9).round() as StampNs),
            },
            _ => LogWindow {
                from_ns: None,
                to_ns: None,
            },
        };
        let mut skipped = Skipped::default();
        let tf = match tf_topic {
            Some(t) => Some(self.read_tf(&readers, t, &mut skipped)?),
            None => None,
        };
        let mut layers = Vec::new();
        let mut detector = 0usize;
        for (t, role) in &chosen {
            let layer = match role {
                Role::Ego => continue,
                Role::Detections => Layer::Detections(read_topic(
                    &readers,
                    &self.bags,
                    t,
                    window,
                    |m: &Detection3DArray| stamp_of(&m.header.stamp),
                    &mut skipped,
                )?),
                Role::Tracks | Role::GroundTruth => Layer::Tracked(read_topic(
                    &readers,
                    &self.bags,
                    t,
                    window,
                    |m: &TrackedObjects| stamp_of(&m.header.stamp),
                    &mut skipped,
                )?),
                Role::Predictions => Layer::Predicted(read_topic(
                    &readers,
                    &self.bags,
                    t,
                    window,
                    |m: &PredictedObjects| stamp_of(&m.header.stamp),
                    &mut skipped,
                )?),
            };
            let colour = if *role == Role::Detections {
                detector += 1;
                DETECTOR_COLOURS[(detector - 1) % DETECTOR_COLOURS.len()]
            } else {
                INK
            };
            layers.push(Drawn {
                topic: t.name.clone(),
                role: *role,
                colour,
                layer,
            });
        }

        // Frames: the stamps of the tracks, else of the detections, else of whatever is drawn.
        let frame_role = [
            Role::Tracks,
            Role::Detections,
            Role::Predictions,
            Role::GroundTruth,
        ]
        .into_iter()
        .find(|r| layers.iter().any(|d| d.role == *r));
        let all_stamps: BTreeSet<StampNs> = match frame_role {
            Some(r) => layers
                .iter()
                .filter(|d| d.role == r)
                .flat_map(|d| d.layer.stamps())
                .collect(),
            // Only the ego: a frame per transform.
            None if tf.is_some() => tf_stamps(&readers, &self.bags)?,
            None => BTreeSet::new(),
        };
        let start_ns = info_start
            .or_else(|| all_stamps.first().copied())
            .unwrap_or(0);
        let secs = |s: StampNs| (s - start_ns) as f64 * 1e-9;
        for (flag, v) in [("--from", self.from), ("--to", self.to)] {
            if let Some(v) = v {
                if !v.is_finite() {
                    bail!("{flag} must be a finite number of seconds, not {v}");
                }
            }
        }
        let from_ns = self.from.map(|s| start_ns + (s * 1e9).round() as StampNs);
        let to_ns = self.to.map(|s| start_ns + (s * 1e9).round() as StampNs);
        if let (Some(a), Some(b)) = (from_ns, to_ns) {
            if b < a {
                bail!("--to ({} s) is before --from ({} s)", secs(b), secs(a));
            }
        }
        let stamps: Vec<StampNs> = all_stamps
            .iter()
            .copied()
            .filter(|&s| from_ns.is_none_or(|f| s >= f) && to_ns.is_none_or(|t| s <= t))
            .collect();
        if stamps.is_empty() {
            match (all_stamps.first(), all_stamps.last()) {
                (Some(&a), Some(&b)) => bail!(
                    "no frames between --from {} s and --to {} s: the frames run from {:.3} s to {:.3} s after the bags' start",
                    self.from.map_or("start".into(), |v| v.to_string()),
                    self.to.map_or("end".into(), |v| v.to_string()),
                    secs(a),
                    secs(b)
                ),
                // Read around --from/--to only: say where the bags' messages are.
                _ if self.from.is_some() || self.to.is_some() => {
                    let end = readers.iter().filter_map(|r| r.info().end_ns).max();
                    bail!(
                        "no frames between --from {} s and --to {} s: the bags run from 0 s to {:.3} s after their start",
                        self.from.map_or("start".into(), |v| v.to_string()),
                        self.to.map_or("end".into(), |v| v.to_string()),
                        end.map_or(0.0, |e| secs(e as StampNs)),
                    )
                }
                _ => bail!("no frames to draw: the chosen topics of {bag_names} have no messages"),
            }
        }

        // The view.
        if let Some(e) = self.extent {
            if !(e.is_finite() && e > 0.0) {
                bail!("--extent must be a positive number of metres, not {e}");
            }
        }
        let fps = match self.fps {
            Some(f) if f.is_finite() && f > 0.0 && f <= 100.0 => f,
            Some(f) => bail!("--fps must be in (0, 100], not {f}"),
            None => own_rate(&stamps),
        };
        let ego_path: Vec<(f64, f64)> = tf
            .as_ref()
            .map(|tf| {
                stamps
                    .iter()
                    .filter_map(|&s| pose_at(tf, s))
                    .map(|p| (p.translation.x, p.translation.y))
                    .collect()
            })
            .unwrap_or_default();
        let draw_ego = chosen.iter().any(|(_, r)| *r == Role::Ego);
        let renderer = Renderer {
            layers,
            tf,
            draw_ego,
            title: self
                .bags
                .first()
                .and_then(|b| b.file_name())
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
            start_ns,
            mode_width_px: 2.0 * (self.size as f32 / 800.0).max(0.75),
        };
        let fixed_view = if self.follow_ego {
            None
        } else {
            let around =
                View::around(ego_path.iter().copied(), PATH_MARGIN_M, self.size).or_else(|| {
                    // No ego: frame what the frames show.
                    let centres = stamps.iter().flat_map(|&s| {
                        let (scene, _) = renderer.scene(s, 0, 1);
                        scene.boxes.iter().map(|b| (b.x, b.y)).collect::<Vec<_>>()
                    });
                    View::around(centres, 10.0, self.size)
                });
            let mut v = around.unwrap_or(View::new((0.0, 0.0), View::FALLBACK_EXTENT_M, self.size));
            if let Some(e) = self.extent {
                v.extent_m = e;
            }
            Some(v)
        };
        let legend = if self.no_legend {
            Vec::new()
        } else {
            legend(&renderer)
        };

        // Render and write.
        if let Some(dir) = self.out.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        let mut sink = create_sink(&self.out, self.size, self.size, fps)
            .with_context(|| format!("writing {}", self.out.display()))?;
        let bar = ProgressBar::new(stamps.len() as u64).with_style(
            ProgressStyle::with_template("{bar:30} {pos}/{len} frames {elapsed}")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        let total = stamps.len();
        let extent = self.extent.unwrap_or(FOLLOW_EXTENT_M);
        for (chunk_index, chunk) in stamps.chunks(BATCH).enumerate() {
            let first = chunk_index * BATCH;
            let rendered: Vec<(Frame, Skipped)> = chunk
                .par_iter()
                .enumerate()
                .map(|(k, &t)| {
                    let (scene, skipped) = renderer.scene(t, first + k, total);
                    let view = fixed_view.unwrap_or_else(|| {
                        let c = scene.ego.map_or_else(
                            || {
                                renderer
                                    .tf
                                    .as_ref()
                                    .and_then(|tf| pose_at(tf, t))
                                    .map_or((0.0, 0.0), |p| (p.translation.x, p.translation.y))
                            },
                            |e| (e.x, e.y),
                        );
                        View::new(c, extent, self.size)
                    });
                    let mut frame = ppt_render::render(&scene, &view);
                    frame.draw_legend(&legend);
                    (frame, skipped)
                })
                .collect();
            let mut frames = Vec::with_capacity(rendered.len());
            for (f, s) in rendered {
                skipped.invalid += s.invalid + f.skipped;
                skipped.unplaced += s.unplaced;
                frames.push(f);
            }
            sink.push_batch(&frames)
                .with_context(|| format!("writing {}", self.out.display()))?;
            bar.inc(frames.len() as u64);
        }
        let summary = sink
            .finish()
            .with_context(|| format!("writing {}", self.out.display()))?;
        bar.finish_and_clear();
        let written = match summary.files.as_slice() {
            [one] => one.display().to_string(),
            [first, .., last] => format!("{} ... {}", first.display(), last.display()),
            [] => self.out.display().to_string(),
        };
        let drawn: Vec<&str> = chosen.iter().map(|(t, _)| t.name.as_str()).collect();
        println!("topics: {}", drawn.join(", "));
        let mut notes = vec![format!(
            "{} objects skipped as non-finite or invalid",
            skipped.invalid
        )];
        if skipped.unplaced > 0 {
            notes.push(format!(
                "{} detections in a frame other than {BASE_FRAME} or {MAP_FRAME} not drawn",
                skipped.unplaced
            ));
        }
        if skipped.duplicates > 0 {
            notes.push(format!(
                "{} messages of a topic and stamp already read from another bag ignored",
                skipped.duplicates
            ));
        }
        println!(
            "rendered {} frames ({}x{} px, {fps} fps, {}) to {written} in {:.2} s; {}",
            summary.frames,
            self.size,
            self.size,
            match fixed_view {
                Some(v) => format!("fixed view of {:.0} m", v.extent_m),
                None => format!("{extent} m around the ego"),
            },
            started.elapsed().as_secs_f64(),
            notes.join(", ")
        );
        Ok(())
    }

    /// Every `map -> base_link` transform of `/tf`, in stamp order; invalid ones are counted.
    fn read_tf(
        &self,
        readers: &[BagReader],
        topic: &TopicAt,
        skipped: &mut Skipped,
    ) -> Result<TfBuffer> {
        let mut poses: BTreeMap<StampNs, Pose> = BTreeMap::new();
        for &b in &topic.bags {
            for raw in readers[b].messages(&[TF_TOPIC]) {
                let raw = raw.with_context(|| {
                    format!("reading {TF_TOPIC} from bag {}", self.bags[b].display())
                })?;
                let msg: TFMessage =
                    decode(&raw).with_context(|| format!("bag {}", self.bags[b].display()))?;
                for t in &msg.transforms {
                    if t.header.frame_id.trim_start_matches('/') != MAP_FRAME
                        || t.child_frame_id.trim_start_matches('/') != BASE_FRAME
                    {
                        continue;
                    }
                    match pose_of_transform(&t.transform) {
                        Ok(p) => {
                            poses.entry(stamp_of(&t.header.stamp)).or_insert(p);
                        }
                        Err(_) => skipped.invalid += 1,
                    }
                }
            }
        }
        let mut tf = TfBuffer::new(poses.len());
        for (s, p) in poses {
            tf.insert(s, p);
        }
        Ok(tf)
    }
}

/// Frame stamps when only the ego is drawn: those of `/tf`.
fn tf_stamps(readers: &[BagReader], bags: &[PathBuf]) -> Result<BTreeSet<StampNs>> {
    let mut out = BTreeSet::new();
    for (r, b) in readers.iter().zip(bags) {
        for raw in r.messages(&[TF_TOPIC]) {
            let raw =
                raw.with_context(|| format!("reading {TF_TOPIC} from bag {}", b.display()))?;
            let msg: TFMessage = decode(&raw).with_context(|| format!("bag {}", b.display()))?;
            out.extend(msg.transforms.iter().map(|t| stamp_of(&t.header.stamp)));
        }
    }
    Ok(out)
}

/// Frames per second of the frames themselves: one over their median interval, within
/// [1, 50]; 10 with fewer than two frames.
fn own_rate(stamps: &[StampNs]) -> f64 {
    let mut dts: Vec<i64> = stamps.windows(2).map(|w| w[1] - w[0]).collect();
    if dts.is_empty() {
        return 10.0;
    }
    dts.sort_unstable();
    let median = dts[dts.len() / 2] as f64 * 1e-9;
    let fps = (1.0 / median).clamp(1.0, 50.0);
    (fps * 10.0).round() / 10.0
}

/// The legend: the ego, each class the tracks and ground truth hold, ground truth, forecast
/// modes, each detector topic.
fn legend(r: &Renderer) -> Vec<LegendEntry> {
    let mut out = Vec::new();
    if r.draw_ego {
        out.push(LegendEntry {
            label: "ego".into(),
            colour: EGO_COLOUR,
            mark: LegendMark::Box(BoxStyle::Filled),
        });
    }
    let mut classes = BTreeSet::new();
    for d in r.layers.iter().filter(|d| d.role == Role::Tracks) {
        if let Layer::Tracked(m) = &d.layer {
            for msg in m.values() {
                for o in &msg.objects {
                    let best = o
                        .classification
                        .iter()
                        .max_by(|a, b| a.probability.total_cmp(&b.probability))
                        .map(|c| c.label);
                    classes.insert(class_of_label(best));
                }
            }
        }
    }
    let has = |role| r.layers.iter().any(|d| d.role == role);
    if has(Role::Tracks) {
        for c in &classes {
            out.push(LegendEntry {
                label: format!("track: {c}"),
                colour: c.colour(),
                mark: LegendMark::Box(BoxStyle::Filled),
            });
        }
    }
    if has(Role::GroundTruth) {
        out.push(LegendEntry {
            label: "ground truth".into(),
            colour: INK,
            mark: LegendMark::Box(BoxStyle::Dashed),
        });
    }
    if has(Role::Predictions) {
        out.push(LegendEntry {
            label: "forecast modes".into(),
            colour: ObjectClass::Car.colour(),
            mark: LegendMark::Line,
        });
    }
    for d in r.layers.iter().filter(|d| d.role == Role::Detections) {
        out.push(LegendEntry {
            label: d.topic.clone(),
            colour: d.colour,
            mark: LegendMark::Box(BoxStyle::Outline),
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roles_rates_and_ids() {
        assert_eq!(
            role_of("/ground_truth", TrackedObjects::ROS_TYPE),
            Some(Role::GroundTruth)
        );
        assert_eq!(
            role_of("/tracks", TrackedObjects::ROS_TYPE),
            Some(Role::Tracks)
        );
        assert_eq!(role_of("/tf_static", TFMessage::ROS_TYPE), None);
        assert_eq!(role_of(TF_TOPIC, TFMessage::ROS_TYPE), Some(Role::Ego));
        assert_eq!(role_of("/x", "std_msgs/msg/String"), None);
        assert_eq!(own_rate(&[0, 100_000_000, 200_000_000]), 10.0);
        assert_eq!(own_rate(&[5]), 10.0);
        assert_eq!(short_id(42), "42");
        assert_eq!(short_id(0xdead_beef_1234), "1234");
    }
}
