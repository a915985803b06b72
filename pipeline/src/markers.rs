//! `visualization_msgs/MarkerArray` views of the tracks and the forecasts, so that RViz and
//! Foxglove show the scene with stock displays (`/tracks/markers`, `/predictions/markers`).
//!
//! Each array starts with a `DELETEALL` marker, so nothing from the previous frame stays on
//! screen, and every marker carries a lifetime, so the scene clears when the stream stops.
//! Colours are [`ObjectClass::colour`], the palette `ppt render` and the study reports use.
//! Objects with non-finite values are never drawn: they are skipped and counted.

use ppt_geometry::{ObjectClass, Pose};
use ppt_msgs::autoware_perception_msgs::{PredictedObject, PredictedObjects, TrackedObjects};
use ppt_msgs::builtin_interfaces::Duration;
use ppt_msgs::geometry_msgs::{Point, Quaternion, Vector3};
use ppt_msgs::std_msgs::{ColorRGBA, Header};
use ppt_msgs::visualization_msgs::{Marker, MarkerArray};
use ppt_msgs::RosMessage;

use ppt_geometry::Box3;
use ppt_msgs::autoware_perception_msgs::DetectedObjects;
use ppt_msgs::tf2_msgs::TFMessage;
use ppt_msgs::vision_msgs::Detection3DArray;
use ppt_rosbag::RawMessage;

use crate::bagio::{decode, latched_qos_yaml, TypedBagWriter};
use crate::config::{MarkerOutput, PipelineConfig};
use crate::convert::{detection_of, pose_msg, pose_of, tracked_state_of};
use crate::detections::detected_object;
use crate::names::{GROUND_TRUTH_TOPIC, TF_STATIC_TOPIC};
use crate::{Counters, Result};

/// Marker namespaces, one per kind of marker, so a display can hide any of them.
pub mod ns {
    /// The ego vehicle (a box at `map <- base_link`).
    pub const EGO: &str = "ego";
    /// One box per track.
    pub const TRACKS: &str = "tracks";
    /// Id and score of each track, above its box.
    pub const LABELS: &str = "track_labels";
    /// Velocity arrows (the displacement in one second).
    pub const VELOCITY: &str = "velocity";
    /// One line strip per forecast mode.
    pub const MODES: &str = "forecast_modes";
    /// Probability of each object's most likely mode, at its end.
    pub const PROBABILITIES: &str = "forecast_probabilities";
    /// Box outlines of one detector's detections.
    pub const DETECTIONS: &str = "detections";
    /// Box outlines of the ground-truth objects.
    pub const GROUND_TRUTH: &str = "ground_truth";
}

/// Length, width and height of the ego box: the ego's size is not on `/tf`, so a mid-size car.
const EGO_SIZE: [f64; 3] = [4.5, 1.9, 1.6];
/// Height of the label text (m).
const TEXT_HEIGHT: f64 = 0.8;

/// A marker's lifetime: `seconds`, or 0 for "until deleted" (negative and non-finite values
/// are taken as 0).
fn lifetime(seconds: f64) -> Duration {
    if !(seconds.is_finite() && seconds > 0.0) {
        return Duration::default();
    }
    let seconds = seconds.min(i32::MAX as f64);
    Duration {
        sec: seconds.trunc() as i32,
        nanosec: ((seconds.fract() * 1e9) as u32).min(999_999_999),
    }
}

fn colour(class: ObjectClass, alpha: f32) -> ColorRGBA {
    let [r, g, b] = class.colour();
    ColorRGBA {
        r: r as f32 / 255.0,
        g: g as f32 / 255.0,
        b: b as f32 / 255.0,
        a: alpha,
    }
}

fn point(x: f64, y: f64, z: f64) -> Point {
    Point { x, y, z }
}

/// Builds one frame's markers: the header, lifetime and running ids they share.
struct Frame {
    header: Header,
    lifetime: Duration,
    markers: Vec<Marker>,
}

impl Frame {
    fn new(header: &Header, lifetime_s: f64) -> Self {
        let clear = Marker {
            header: header.clone(),
            action: Marker::DELETEALL,
            ..Default::default()
        };
        Self {
            header: header.clone(),
            lifetime: lifetime(lifetime_s),
            markers: vec![clear],
        }
    }

    /// Adds a marker of type `kind` in namespace `ns` with the next id.
    fn add(&mut self, ns: &str, kind: i32, fill: impl FnOnce(&mut Marker)) {
        let mut m = Marker {
            header: self.header.clone(),
            ns: ns.to_string(),
            id: self.markers.len() as i32,
            r#type: kind,
            action: Marker::ADD,
            lifetime: self.lifetime.clone(),
            ..Default::default()
        };
        fill(&mut m);
        self.markers.push(m);
    }

    fn text(&mut self, ns: &str, at: Point, text: String) {
        self.add(ns, Marker::TEXT_VIEW_FACING, |m| {
            m.pose.position = at;
            m.scale.z = TEXT_HEIGHT;
            m.color = ColorRGBA {
                r: 0.1,
                g: 0.1,
                b: 0.1,
                a: 1.0,
            };
            m.text = text;
        });
    }

    fn finish(self) -> MarkerArray {
        MarkerArray {
            markers: self.markers,
        }
    }
}

/// The markers of a frame of tracks: the ego box at `map_from_base` when it is known, and per
/// track its box in the class colour, its id and score, and its velocity arrow. Tracks that do
/// not convert (non-finite values, no or unknown class) are skipped and counted in `drops` as
/// `marker_invalid`.
pub fn track_markers(
    tracks: &TrackedObjects,
    map_from_base: Option<&Pose>,
    lifetime_s: f64,
    drops: &mut Counters,
) -> MarkerArray {
    let mut frame = Frame::new(&tracks.header, lifetime_s);
    if let Some(ego) = map_from_base.filter(|p| p.translation.vector.iter().all(|v| v.is_finite()))
    {
        frame.add(ns::EGO, Marker::CUBE, |m| {
            m.pose = pose_msg(ego);
            m.pose.position.z += EGO_SIZE[2] / 2.0;
            m.scale = Vector3 {
                x: EGO_SIZE[0],
                y: EGO_SIZE[1],
                z: EGO_SIZE[2],
            };
            m.color = ColorRGBA {
                r: 0.95,
                g: 0.95,
                b: 0.95,
                a: 0.9,
            };
        });
    }
    for object in &tracks.objects {
        let Ok(s) = tracked_state_of(object) else {
            drops.inc("marker_invalid");
            continue;
        };
        if !s.score.is_finite() {
            drops.inc("marker_invalid");
            continue;
        }
        let c = s.bbox.center;
        frame.add(ns::TRACKS, Marker::CUBE, |m| {
            m.pose = object.kinematics.pose_with_covariance.pose.clone();
            m.scale = Vector3 {
                x: s.bbox.size.x,
                y: s.bbox.size.y,
                z: s.bbox.size.z,
            };
            m.color = colour(s.class, 0.6);
        });
        frame.text(
            ns::LABELS,
            point(c.x, c.y, c.z + s.bbox.size.z / 2.0 + TEXT_HEIGHT),
            format!("{} {:.2}", s.id, s.score),
        );
        let v = s.velocity;
        if v.x.hypot(v.y) > 0.1 {
            frame.add(ns::VELOCITY, Marker::ARROW, |m| {
                m.pose.orientation = Quaternion::default();
                m.points = vec![point(c.x, c.y, c.z), point(c.x + v.x, c.y + v.y, c.z + v.z)];
                // Shaft diameter, head diameter, head length.
                m.scale = Vector3 {
                    x: 0.15,
                    y: 0.35,
                    z: 0.35,
                };
                m.color = colour(s.class, 1.0);
            });
        }
    }
    frame.finish()
}

/// The markers of a frame of boxes as outlines (the 12 edges, one `LINE_LIST` per box) in the
/// frame of `header`: detections in their detector's colour, ground truth in the class colour.
/// `None` items (objects that did not convert) are counted in `drops` as `marker_invalid`.
pub fn outline_markers(
    header: &Header,
    ns: &str,
    boxes: impl IntoIterator<Item = Option<(Box3, [u8; 3])>>,
    lifetime_s: f64,
    drops: &mut Counters,
) -> MarkerArray {
    let mut frame = Frame::new(header, lifetime_s);
    for item in boxes {
        let Some((b, [r, g, bl])) = item else {
            drops.inc("marker_invalid");
            continue;
        };
        let corners = b.bev_corners();
        let (z0, z1) = b.z_range();
        let at = |i: usize, z: f64| point(corners[i % 4][0], corners[i % 4][1], z);
        let mut points = Vec::with_capacity(24);
        for i in 0..4 {
            points.extend([at(i, z0), at(i + 1, z0), at(i, z1), at(i + 1, z1)]);
            points.extend([at(i, z0), at(i, z1)]);
        }
        frame.add(ns, Marker::LINE_LIST, |m| {
            m.pose.orientation = Quaternion::default();
            m.points = points;
            m.scale.x = 0.06;
            m.color = ColorRGBA {
                r: r as f32 / 255.0,
                g: g as f32 / 255.0,
                b: bl as f32 / 255.0,
                a: 1.0,
            };
        });
    }
    frame.finish()
}

/// A forecast mode: its probability and its points, from the object's current position on.
type Mode = (f32, Vec<Point>);

/// The class and the modes of a forecast object, or `None` when any value is not finite or
/// the class is unknown.
fn forecast_paths(object: &PredictedObject) -> Option<(ObjectClass, Vec<Mode>)> {
    let best = object
        .classification
        .iter()
        .max_by(|a, b| a.probability.total_cmp(&b.probability))?;
    let class = ObjectClass::from_label(best.label).ok()?;
    let start = pose_of(&object.kinematics.initial_pose_with_covariance.pose).ok()?;
    let s = start.translation.vector;
    let mut paths = Vec::new();
    for p in &object.kinematics.predicted_paths {
        if !p.confidence.is_finite() {
            return None;
        }
        let mut points = vec![point(s.x, s.y, s.z)];
        for pose in &p.path {
            let q = &pose.position;
            if ![q.x, q.y, q.z].iter().all(|v| v.is_finite()) {
                return None;
            }
            points.push(q.clone());
        }
        paths.push((p.confidence, points));
    }
    Some((class, paths))
}

/// The markers of a frame of forecasts: one line strip per mode in the object's class colour,
/// its width and opacity growing with the mode's probability, and the most likely mode's
/// probability at its end. Objects with a non-finite value or an unknown class are skipped and
/// counted in `drops` as `marker_invalid`.
pub fn prediction_markers(
    predictions: &PredictedObjects,
    lifetime_s: f64,
    drops: &mut Counters,
) -> MarkerArray {
    let mut frame = Frame::new(&predictions.header, lifetime_s);
    for object in &predictions.objects {
        let Some((class, paths)) = forecast_paths(object) else {
            drops.inc("marker_invalid");
            continue;
        };
        let top = paths.iter().map(|(p, _)| *p).fold(0.0f32, f32::max);
        // The most likely mode's probability, placed at its end.
        let label = paths
            .iter()
            .max_by(|a, b| a.0.total_cmp(&b.0))
            .and_then(|(p, points)| Some((*p, points.last()?.clone())));
        for (p, points) in paths {
            let p = p.clamp(0.0, 1.0);
            let relative = if top > 0.0 { p / top } else { 1.0 };
            frame.add(ns::MODES, Marker::LINE_STRIP, |m| {
                m.pose.orientation = Quaternion::default();
                m.points = points;
                m.scale.x = 0.05 + 0.25 * p as f64;
                m.color = colour(class, 0.2 + 0.8 * relative);
            });
        }
        if let Some((p, end)) = label {
            let at = point(end.x, end.y, end.z + TEXT_HEIGHT);
            frame.text(ns::PROBABILITIES, at, format!("{p:.2}"));
        }
    }
    frame.finish()
}

/// What the offline drivers (`ppt run`, `ppt track`) add to their output bag so that a viewer
/// opening it alone shows the scene: the markers of the tracks and forecasts, as the nodes
/// publish them, and, from the input bag, the transforms (`/tf`, `/tf_static`, copied) and
/// outlines of the tracked detections (`TOPIC/markers` per detections input, in the
/// detections' frame) and of the ground truth (`/ground_truth/markers`). Turned off with the
/// tracker's `markers` parameter, as the tracks' markers are.
#[derive(Debug)]
pub struct BagMarkers {
    tracks: Option<MarkerOutput>,
    predictions: Option<MarkerOutput>,
    /// Detections inputs (topic, format, colour).
    inputs: Vec<(String, crate::InputFormat, [u8; 3])>,
    tf_topic: String,
    /// Objects left out of the markers, by reason.
    pub drops: Counters,
}

impl BagMarkers {
    /// The markers `cfg`'s tracker and forecaster parameters ask for (the forecaster's only
    /// `with_forecasts`).
    pub fn new(cfg: &PipelineConfig, with_forecasts: bool) -> Result<Self> {
        let inputs = cfg
            .detections
            .inputs()?
            .into_iter()
            .enumerate()
            .map(|(i, d)| {
                let colour =
                    ppt_geometry::DETECTOR_COLOURS[i % ppt_geometry::DETECTOR_COLOURS.len()];
                (d.topic, d.format, colour)
            })
            .collect();
        Ok(Self {
            tracks: cfg.tracker.markers_output()?,
            predictions: if with_forecasts {
                cfg.forecaster.markers_output()?
            } else {
                None
            },
            inputs,
            tf_topic: cfg.tracker.tf_topic.clone(),
            drops: Counters::default(),
        })
    }

    /// Whether [`BagMarkers::write_input`] adds anything: the tracks' markers are on.
    pub fn takes_inputs(&self) -> bool {
        self.tracks.is_some()
    }

    /// The input topics besides the driver's that [`BagMarkers::write_input`] takes, among
    /// those `present` in the input bag: the static transforms and the ground truth.
    pub fn extra_input_topics(&self, present: &[String]) -> Vec<String> {
        if !self.takes_inputs() {
            return Vec::new();
        }
        [TF_STATIC_TOPIC, GROUND_TRUTH_TOPIC]
            .into_iter()
            .filter(|t| present.iter().any(|p| p == t))
            .map(str::to_string)
            .collect()
    }

    /// Adds what a message of the input bag shows: a transform is copied, a frame of
    /// detections or ground truth becomes outline markers. Other topics are left out.
    pub fn write_input(&mut self, writer: &mut TypedBagWriter, raw: &RawMessage) -> Result<()> {
        let Some(out) = &self.tracks else {
            return Ok(());
        };
        let lifetime_s = out.lifetime_s;
        let Ok(stamp) = ppt_geometry::StampNs::try_from(raw.log_time_ns) else {
            return Ok(());
        };
        let topic = &*raw.topic;
        if topic == self.tf_topic || topic == TF_STATIC_TOPIC {
            // Copied as they are: checked to be transforms, not decoded again.
            if *raw.ros_type != *TFMessage::ROS_TYPE {
                return Err(crate::PipelineError::Message(format!(
                    "{topic} holds {}, expected {}",
                    raw.ros_type,
                    TFMessage::ROS_TYPE
                )));
            }
            if topic == TF_STATIC_TOPIC {
                writer.add_topic_with_qos::<TFMessage>(topic, &latched_qos_yaml())?;
            }
            writer.write_cdr::<TFMessage>(topic, stamp, &raw.data)
        } else if topic == GROUND_TRUTH_TOPIC {
            let gt: TrackedObjects = decode(raw)?;
            let boxes = gt
                .objects
                .iter()
                .map(|o| tracked_state_of(o).ok().map(|s| (s.bbox, s.class.colour())));
            let markers = outline_markers(
                &gt.header,
                ns::GROUND_TRUTH,
                boxes,
                lifetime_s,
                &mut self.drops,
            );
            writer.write(&format!("{topic}/markers"), stamp, &markers)
        } else if let Some((_, format, colour)) = self.inputs.iter().find(|i| i.0 == topic) {
            let (header, boxes): (Header, Vec<Option<Box3>>) = match format {
                crate::InputFormat::Vision => {
                    let d: Detection3DArray = decode(raw)?;
                    let boxes = d
                        .detections
                        .iter()
                        .map(|x| detection_of(x).ok().map(|d| d.bbox))
                        .collect();
                    (d.header, boxes)
                }
                crate::InputFormat::Autoware => {
                    let d: DetectedObjects = decode(raw)?;
                    let boxes = d
                        .objects
                        .iter()
                        .map(|x| detected_object(x).ok().map(|d| d.bbox))
                        .collect();
                    (d.header, boxes)
                }
            };
            let boxes = boxes.into_iter().map(|b| b.map(|b| (b, *colour)));
            let markers =
                outline_markers(&header, ns::DETECTIONS, boxes, lifetime_s, &mut self.drops);
            writer.write(&format!("{topic}/markers"), stamp, &markers)
        } else {
            Ok(())
        }
    }

    /// Writes the markers of a frame of tracks logged at `stamp`.
    pub fn write_tracks(
        &mut self,
        writer: &mut TypedBagWriter,
        stamp: ppt_geometry::StampNs,
        tracks: &TrackedObjects,
        map_from_base: Option<&Pose>,
    ) -> Result<()> {
        match &self.tracks {
            Some(out) => writer.write(
                &out.topic,
                stamp,
                &track_markers(tracks, map_from_base, out.lifetime_s, &mut self.drops),
            ),
            None => Ok(()),
        }
    }

    /// Writes the markers of a frame of forecasts logged at `stamp`.
    pub fn write_predictions(
        &mut self,
        writer: &mut TypedBagWriter,
        stamp: ppt_geometry::StampNs,
        predictions: &PredictedObjects,
    ) -> Result<()> {
        match &self.predictions {
            Some(out) => writer.write(
                &out.topic,
                stamp,
                &prediction_markers(predictions, out.lifetime_s, &mut self.drops),
            ),
            None => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::convert::{test_car, tracked_objects_msg};
    use nalgebra::Point3;

    fn kinds(a: &MarkerArray, ns: &str) -> usize {
        a.markers.iter().filter(|m| m.ns == ns).count()
    }

    #[test]
    fn a_track_frame_clears_then_draws_ego_box_label_and_arrow() {
        let tracks = tracked_objects_msg(
            1_000_000_000,
            "map",
            &[test_car(7, Point3::new(10.0, 2.0, 0.8))],
        );
        let ego = ppt_geometry::pose_from_xyz_yaw(1.0, 2.0, 0.0, 0.3);
        let mut drops = Counters::default();
        let a = track_markers(&tracks, Some(&ego), 0.5, &mut drops);
        assert_eq!(a.markers[0].action, Marker::DELETEALL);
        assert_eq!(kinds(&a, ns::EGO), 1);
        assert_eq!(kinds(&a, ns::TRACKS), 1);
        assert_eq!(kinds(&a, ns::VELOCITY), 1);
        let car = a.markers.iter().find(|m| m.ns == ns::TRACKS).unwrap();
        assert_eq!(car.r#type, Marker::CUBE);
        assert_eq!((car.pose.position.x, car.pose.position.y), (10.0, 2.0));
        let [r, g, b] = ObjectClass::Car.colour();
        assert_eq!(
            (car.color.r, car.color.g, car.color.b),
            (r as f32 / 255.0, g as f32 / 255.0, b as f32 / 255.0)
        );
        assert_eq!((car.lifetime.sec, car.lifetime.nanosec), (0, 500_000_000));
        assert_eq!(car.header.frame_id, "map");
        let label = a.markers.iter().find(|m| m.ns == ns::LABELS).unwrap();
        assert!(label.text.starts_with("7 "), "{}", label.text);
        let arrow = a.markers.iter().find(|m| m.ns == ns::VELOCITY).unwrap();
        // test_car drives along x at 10 m/s: the arrow ends one second ahead.
        assert!((arrow.points[1].x - arrow.points[0].x - 10.0).abs() < 1e-9);
        let ids: std::collections::BTreeSet<_> = a.markers.iter().map(|m| m.id).collect();
        assert_eq!(ids.len(), a.markers.len(), "ids are unique");
        assert_eq!(drops, Counters::default());
    }

    #[test]
    fn non_finite_tracks_are_skipped_and_counted() {
        let car = test_car(1, Point3::new(0.0, 0.0, 0.0));
        let mut tracks = tracked_objects_msg(0, "map", &[car.clone(), car]);
        tracks.objects[1]
            .kinematics
            .pose_with_covariance
            .pose
            .position
            .x = f64::NAN;
        let mut drops = Counters::default();
        let a = track_markers(&tracks, None, 1.0, &mut drops);
        assert_eq!(kinds(&a, ns::TRACKS), 1);
        assert_eq!(drops.get("marker_invalid"), 1);
        for m in &a.markers {
            for p in std::iter::once(&m.pose.position).chain(&m.points) {
                assert!(p.x.is_finite() && p.y.is_finite() && p.z.is_finite());
            }
        }
    }

    fn forecast(confidences: &[f32]) -> PredictedObject {
        use ppt_msgs::autoware_perception_msgs::{ObjectClassification, PredictedPath};
        let mut o = PredictedObject {
            classification: vec![ObjectClassification {
                label: ObjectClass::Pedestrian.label(),
                probability: 1.0,
            }],
            ..Default::default()
        };
        for (k, &c) in confidences.iter().enumerate() {
            o.kinematics.predicted_paths.push(PredictedPath {
                path: (1..=3)
                    .map(|t| ppt_msgs::geometry_msgs::Pose {
                        position: point(t as f64, k as f64 * t as f64, 0.0),
                        ..Default::default()
                    })
                    .collect(),
                confidence: c,
                ..Default::default()
            });
        }
        o
    }

    #[test]
    fn modes_are_strips_from_the_object_whose_width_follows_probability() {
        let predictions = PredictedObjects {
            header: Default::default(),
            objects: vec![forecast(&[0.7, 0.2, 0.1])],
        };
        let mut drops = Counters::default();
        let a = prediction_markers(&predictions, 1.0, &mut drops);
        assert_eq!(a.markers[0].action, Marker::DELETEALL);
        let strips: Vec<_> = a.markers.iter().filter(|m| m.ns == ns::MODES).collect();
        assert_eq!(strips.len(), 3);
        assert!(strips.iter().all(|m| m.r#type == Marker::LINE_STRIP));
        assert!(strips.iter().all(|m| m.points.len() == 4));
        assert!(strips[0].scale.x > strips[1].scale.x && strips[1].scale.x > strips[2].scale.x);
        assert!(strips[0].color.a > strips[2].color.a);
        assert_eq!((strips[1].points[3].x, strips[1].points[3].y), (3.0, 3.0));
        let text = a
            .markers
            .iter()
            .find(|m| m.ns == ns::PROBABILITIES)
            .unwrap();
        assert_eq!(text.text, "0.70");
        assert_eq!(text.pose.position.x, 3.0);
    }

    #[test]
    fn a_forecast_with_a_nan_point_is_skipped_and_counted() {
        let mut bad = forecast(&[0.5, 0.5]);
        bad.kinematics.predicted_paths[1].path[2].position.y = f64::INFINITY;
        let predictions = PredictedObjects {
            header: Default::default(),
            objects: vec![forecast(&[1.0]), bad],
        };
        let mut drops = Counters::default();
        let a = prediction_markers(&predictions, 1.0, &mut drops);
        assert_eq!(a.markers.iter().filter(|m| m.ns == ns::MODES).count(), 1);
        assert_eq!(drops.get("marker_invalid"), 1);
    }

    #[test]
    fn an_outline_is_the_twelve_edges_of_the_box() {
        let b = Box3::new(
            Point3::new(10.0, 5.0, 1.0),
            nalgebra::Vector3::new(4.0, 2.0, 2.0),
            0.0,
        );
        let mut drops = Counters::default();
        let header = Header {
            frame_id: "base_link".into(),
            ..Default::default()
        };
        let a = outline_markers(
            &header,
            ns::DETECTIONS,
            [Some((b, [1, 2, 3])), None],
            1.0,
            &mut drops,
        );
        assert_eq!(drops.get("marker_invalid"), 1);
        assert_eq!(a.markers.len(), 2);
        let m = &a.markers[1];
        assert_eq!(
            (m.r#type, m.header.frame_id.as_str()),
            (Marker::LINE_LIST, "base_link")
        );
        assert_eq!(m.points.len(), 24);
        let xs: std::collections::BTreeSet<i64> = m.points.iter().map(|p| p.x as i64).collect();
        let ys: std::collections::BTreeSet<i64> = m.points.iter().map(|p| p.y as i64).collect();
        let zs: std::collections::BTreeSet<i64> = m.points.iter().map(|p| p.z as i64).collect();
        assert_eq!(xs.into_iter().collect::<Vec<_>>(), [8, 12]);
        assert_eq!(ys.into_iter().collect::<Vec<_>>(), [4, 6]);
        assert_eq!(zs.into_iter().collect::<Vec<_>>(), [0, 2]);
        // Every edge joins two corners that differ in exactly one coordinate.
        for e in m.points.chunks(2) {
            let d = [e[0].x != e[1].x, e[0].y != e[1].y, e[0].z != e[1].z];
            assert_eq!(d.iter().filter(|x| **x).count(), 1, "{e:?}");
        }
    }

    #[test]
    fn lifetimes_split_into_seconds_and_nanoseconds() {
        assert_eq!(lifetime(1.25).sec, 1);
        assert_eq!(lifetime(1.25).nanosec, 250_000_000);
        assert_eq!(lifetime(0.0), Duration::default());
        assert_eq!(lifetime(f64::NAN), Duration::default());
        assert_eq!(lifetime(-3.0), Duration::default());
    }
}
