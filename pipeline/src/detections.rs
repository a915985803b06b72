//! The `detections` stage: validates and normalises detections from several inputs, each
//! tagged with a detector name, so downstream stages only ever see finite, positive-size,
//! known-class boxes with plausible stamps.

use nalgebra::{Point3, Vector3};
use ppt_geometry::{Box3, Detection, ObjectClass, StampNs};
use ppt_msgs::autoware_perception_msgs::{DetectedObject, DetectedObjects};
use ppt_msgs::std_msgs::Header;
use ppt_msgs::vision_msgs::{Detection3D, Detection3DArray};

use crate::convert::{self, detection_array_msg, ConvertError};
use crate::Counters;

/// Message type of one input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InputFormat {
    /// `vision_msgs/Detection3DArray`.
    Vision,
    /// `autoware_perception_msgs/DetectedObjects`.
    Autoware,
}

impl std::str::FromStr for InputFormat {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "vision" | "vision_msgs" => Ok(Self::Vision),
            "autoware" | "autoware_perception_msgs" => Ok(Self::Autoware),
            other => Err(format!(
                "unknown input format {other:?} (vision or autoware)"
            )),
        }
    }
}

/// Limits of the stage.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectionsConfig {
    /// Frames stamped more than this before "now" are dropped (`stamp_past`); 0 disables.
    pub max_age_ns: i64,
    /// Frames stamped more than this after "now" are dropped (`stamp_future`).
    pub max_future_ns: i64,
    /// Keep detections of class `unknown` (otherwise dropped as `unknown_class`).
    pub keep_unknown_class: bool,
}

impl Default for DetectionsConfig {
    /// The `detections` parameters' defaults (declared once, in [`crate::config`]).
    fn default() -> Self {
        let p = crate::config::DetectionsParams::default();
        Self {
            max_age_ns: (p.max_age_s * 1e9) as i64,
            max_future_ns: (p.max_future_s * 1e9) as i64,
            keep_unknown_class: p.keep_unknown_class,
        }
    }
}

/// One frame of valid detections of one detector.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectionFrame {
    /// Detector name the input was tagged with.
    pub detector: String,
    /// Header stamp.
    pub stamp: StampNs,
    /// Frame the boxes are in (`base_link` for sensor detections).
    pub frame_id: String,
    /// The detections that passed.
    pub detections: Vec<Detection>,
}

impl DetectionFrame {
    /// The frame as the normalised `Detection3DArray` the node publishes: one hypothesis per
    /// detection with the canonical lower-case class name.
    pub fn to_msg(&self) -> Detection3DArray {
        detection_array_msg(self.stamp, &self.frame_id, &self.detections)
    }

    /// Reads a normalised `Detection3DArray` back (what the tracker node receives); objects
    /// that fail conversion are returned as counts by reason.
    pub fn from_msg(detector: &str, msg: &Detection3DArray) -> (Self, Counters) {
        let mut counters = Counters::default();
        let detections = msg
            .detections
            .iter()
            .filter_map(|d| match convert::detection_of(d) {
                Ok(det) => Some(det),
                Err(e) => {
                    counters.inc(reason_of(&e));
                    None
                }
            })
            .collect();
        let frame = Self {
            detector: detector.to_string(),
            stamp: convert::stamp_of(&msg.header.stamp),
            frame_id: msg.header.frame_id.clone(),
            detections,
        };
        (frame, counters)
    }
}

/// The drop-reason name of a conversion error.
pub fn reason_of(e: &ConvertError) -> &'static str {
    match e {
        ConvertError::NonFinite(_) => "non_finite",
        ConvertError::BadQuaternion => "bad_orientation",
        ConvertError::UnknownClass(_) => "unrecognised_class",
        ConvertError::NoClass => "no_class",
        ConvertError::BadBox(ppt_geometry::GeometryError::NonFinite) => "non_finite",
        ConvertError::BadBox(ppt_geometry::GeometryError::NonPositiveSize) => "zero_size",
    }
}

/// The stage.
#[derive(Debug, Clone)]
pub struct DetectionsStage {
    cfg: DetectionsConfig,
    counters: Counters,
}

impl DetectionsStage {
    /// A stage with limits `cfg`.
    pub fn new(cfg: DetectionsConfig) -> Self {
        Self {
            cfg,
            counters: Counters::default(),
        }
    }

    /// Frames in/out and drops by reason so far.
    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// Checks the header stamp against `now` (when known); `None` if the frame is dropped.
    fn check_header(&mut self, header: &Header, now: Option<StampNs>) -> Option<StampNs> {
        self.counters.inc("frames_in");
        if header.stamp.nanosec >= 1_000_000_000 {
            self.counters.inc("bad_stamp");
            return None;
        }
        let stamp = convert::stamp_of(&header.stamp);
        if let Some(now) = now {
            if self.cfg.max_age_ns > 0 && stamp < now.saturating_sub(self.cfg.max_age_ns) {
                self.counters.inc("stamp_past");
                return None;
            }
            if stamp > now.saturating_add(self.cfg.max_future_ns) {
                self.counters.inc("stamp_future");
                return None;
            }
        }
        Some(stamp)
    }

    fn keep(&mut self, r: Result<Detection, ConvertError>) -> Option<Detection> {
        self.counters.inc("detections_in");
        match r {
            Ok(d) if d.class == ObjectClass::Unknown && !self.cfg.keep_unknown_class => {
                self.counters.inc("unknown_class");
                None
            }
            Ok(d) => {
                self.counters.inc("detections_out");
                Some(d)
            }
            Err(e) => {
                self.counters.inc(reason_of(&e));
                None
            }
        }
    }

    fn frame(
        &mut self,
        detector: &str,
        header: &Header,
        stamp: StampNs,
        detections: Vec<Detection>,
    ) -> Vec<DetectionFrame> {
        self.counters.inc("frames_out");
        vec![DetectionFrame {
            detector: detector.to_string(),
            stamp,
            frame_id: header.frame_id.clone(),
            detections,
        }]
    }

    /// Validates a `vision_msgs/Detection3DArray` from `detector`; `now` is the node's clock
    /// (the log time in bag mode, `None` when unknown: no stamp check).
    pub fn handle_detection_array(
        &mut self,
        detector: &str,
        msg: &Detection3DArray,
        now: Option<StampNs>,
    ) -> Vec<DetectionFrame> {
        let Some(stamp) = self.check_header(&msg.header, now) else {
            return vec![];
        };
        let dets = msg
            .detections
            .iter()
            .filter_map(|d: &Detection3D| self.keep(convert::detection_of(d)))
            .collect();
        self.frame(detector, &msg.header, stamp, dets)
    }

    /// Validates an autoware `DetectedObjects` from `detector` (score: existence probability,
    /// class: the most probable classification).
    pub fn handle_detected_objects(
        &mut self,
        detector: &str,
        msg: &DetectedObjects,
        now: Option<StampNs>,
    ) -> Vec<DetectionFrame> {
        let Some(stamp) = self.check_header(&msg.header, now) else {
            return vec![];
        };
        let dets = msg
            .objects
            .iter()
            .filter_map(|o| self.keep(detected_object(o)))
            .collect();
        self.frame(detector, &msg.header, stamp, dets)
    }
}

/// An autoware `DetectedObject` as a detection: most probable class, finite values, a valid box.
pub(crate) fn detected_object(o: &DetectedObject) -> Result<Detection, ConvertError> {
    let best = o
        .classification
        .iter()
        .filter(|c| c.probability.is_finite())
        .max_by(|a, b| a.probability.total_cmp(&b.probability))
        .ok_or(ConvertError::NoClass)?;
    let class = ObjectClass::from_label(best.label).map_err(|e| ConvertError::UnknownClass(e.0))?;
    let score = f64::from(o.existence_probability);
    if !score.is_finite() {
        return Err(ConvertError::NonFinite("existence_probability"));
    }
    let pose = convert::pose_of(&o.kinematics.pose_with_covariance.pose)?;
    let heading = pose.rotation * Vector3::x();
    let d = &o.shape.dimensions;
    let bbox = Box3::new(
        Point3::from(pose.translation.vector),
        Vector3::new(d.x, d.y, d.z),
        ppt_geometry::yaw_of(&heading),
    );
    bbox.validate()?;
    Ok(Detection { bbox, class, score })
}

#[cfg(test)]
mod tests {
    use super::*;
    use ppt_msgs::autoware_perception_msgs::ObjectClassification;

    const T0: StampNs = 1_767_225_600_000_000_000;

    fn det(class: ObjectClass, x: f64) -> Detection {
        Detection {
            bbox: Box3::new(Point3::new(x, 1.0, 0.8), Vector3::new(4.0, 1.8, 1.5), 0.3),
            class,
            score: 0.9,
        }
    }

    #[test]
    fn bad_boxes_classes_and_stamps_are_dropped_with_counts() {
        let mut msg = detection_array_msg(
            T0,
            "base_link",
            &[
                det(ObjectClass::Car, 10.0),
                det(ObjectClass::Car, 20.0),
                det(ObjectClass::Car, 30.0),
                det(ObjectClass::Unknown, 40.0),
                det(ObjectClass::Pedestrian, 50.0),
                det(ObjectClass::Car, 60.0),
            ],
        );
        msg.detections[1].bbox.center.position.y = f64::NAN;
        msg.detections[2].bbox.size.z = 0.0;
        msg.detections[5].results[0].hypothesis.class_id = "ufo".into();
        let mut stage = DetectionsStage::new(DetectionsConfig::default());
        let out = stage.handle_detection_array("lidar", &msg, Some(T0 + 100_000_000));
        assert_eq!(out.len(), 1);
        let frame = &out[0];
        assert_eq!(frame.detector, "lidar");
        assert_eq!(frame.stamp, T0);
        assert_eq!(frame.frame_id, "base_link");
        let xs: Vec<f64> = frame.detections.iter().map(|d| d.bbox.center.x).collect();
        assert_eq!(xs.len(), 2);
        assert!((xs[0] - 10.0).abs() < 1e-9 && (xs[1] - 50.0).abs() < 1e-9);
        let c = stage.counters();
        assert_eq!(c.get("non_finite"), 1);
        assert_eq!(c.get("zero_size"), 1);
        assert_eq!(c.get("unknown_class"), 1);
        assert_eq!(c.get("unrecognised_class"), 1);
        assert_eq!(c.get("detections_out"), 2);

        // Stale and future frames are dropped whole.
        assert!(stage
            .handle_detection_array("lidar", &msg, Some(T0 + 3_000_000_000))
            .is_empty());
        assert!(stage
            .handle_detection_array("lidar", &msg, Some(T0 - 1_000_000_000))
            .is_empty());
        assert_eq!(stage.counters().get("stamp_past"), 1);
        assert_eq!(stage.counters().get("stamp_future"), 1);
        // Without a clock there is no stamp check.
        assert_eq!(stage.handle_detection_array("lidar", &msg, None).len(), 1);
        assert_eq!(stage.counters().get("frames_in"), 4);
        assert_eq!(stage.counters().get("frames_out"), 2);
    }

    #[test]
    fn normalised_message_round_trips() {
        let frame = DetectionFrame {
            detector: "cam".into(),
            stamp: T0,
            frame_id: "base_link".into(),
            detections: vec![det(ObjectClass::Bicycle, 5.0)],
        };
        let (back, drops) = DetectionFrame::from_msg("cam", &frame.to_msg());
        assert_eq!(drops, Counters::default());
        assert_eq!(back.stamp, T0);
        assert_eq!(back.detections.len(), 1);
        assert_eq!(back.detections[0].class, ObjectClass::Bicycle);
        assert!((back.detections[0].bbox.yaw - 0.3).abs() < 1e-12);
    }

    #[test]
    fn autoware_objects_are_validated() {
        let good = {
            let mut o = DetectedObject {
                existence_probability: 0.7,
                classification: vec![
                    ObjectClassification {
                        label: ObjectClassification::CAR,
                        probability: 0.2,
                    },
                    ObjectClassification {
                        label: ObjectClassification::TRUCK,
                        probability: 0.8,
                    },
                ],
                ..Default::default()
            };
            o.kinematics.pose_with_covariance.pose.position.x = 3.0;
            o.shape.dimensions.x = 8.0;
            o.shape.dimensions.y = 2.5;
            o.shape.dimensions.z = 3.0;
            o
        };
        let mut nan = good.clone();
        nan.existence_probability = f32::NAN;
        let mut bad_label = good.clone();
        bad_label.classification[1].label = 99;
        let msg = DetectedObjects {
            header: convert::header(T0, "base_link"),
            objects: vec![good, nan, bad_label],
        };
        let mut stage = DetectionsStage::new(DetectionsConfig::default());
        let out = stage.handle_detected_objects("radar", &msg, Some(T0));
        assert_eq!(out[0].detections.len(), 1);
        let d = &out[0].detections[0];
        assert_eq!(d.class, ObjectClass::Truck);
        assert!((d.score - 0.7).abs() < 1e-6);
        assert_eq!(stage.counters().get("non_finite"), 1);
        assert_eq!(stage.counters().get("unrecognised_class"), 1);
    }
}
