//! The KITTI devkit's input rules: which labels of a sequence are scored, which are ignored
//! (the neighbouring class, truncation and occlusion beyond the limits) and which image regions
//! are DontCare, turning KITTI label and result objects into the evaluation frames of
//! `ppt_tracking::eval`. (This crate depends on the tracking crate, not the other way round: a
//! dev build shares generic instances with its dependents, and the tracker's nalgebra code
//! must stay inlinable in its own crate; with the dependency the other way, `ppt bench tracker`
//! ran 1.8x slower in dev builds.)

use std::collections::BTreeMap;

use ppt_geometry::ObjectClass;
use ppt_tracking::eval::{EvalFrame, EvalGt, EvalSequence, EvalTrack};

use crate::{KittiObject, KittiType};

/// Ground truth with more truncation than this is ignored (KITTI devkit `max_truncation`).
const MAX_TRUNCATION: f64 = 0.0;
/// Ground truth with more occlusion than this is ignored (KITTI devkit `max_occlusion`).
const MAX_OCCLUSION: i32 = 2;

/// A KITTI evaluation class with its neighbouring (ignored) class.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KittiClass {
    /// Car; Van is ignored.
    Car,
    /// Pedestrian; Person_sitting is ignored.
    Pedestrian,
}

impl KittiClass {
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

    /// The domain class objects in bags carry.
    pub fn object_class(self) -> ObjectClass {
        match self {
            Self::Car => ObjectClass::Car,
            Self::Pedestrian => ObjectClass::Pedestrian,
        }
    }
}

impl std::str::FromStr for KittiClass {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim().to_ascii_lowercase().as_str() {
            "car" => Ok(Self::Car),
            "pedestrian" => Ok(Self::Pedestrian),
            other => Err(format!(
                "unknown KITTI evaluation class {other:?} (car, pedestrian)"
            )),
        }
    }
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
                bbox: o.cam.upright_box(),
                bbox2d: o.bbox2d,
                ignore,
            });
        }
    }
    for o in tracks.iter().filter(|o| o.kind == class.own()) {
        if let Some(frame) = frames.get_mut(&o.frame) {
            frame.tracks.push(EvalTrack {
                id: o.track_id.unwrap_or(-1),
                bbox: o.cam.upright_box(),
                bbox2d: o.bbox2d,
                score: o.score.unwrap_or(1.0),
            });
        }
    }
    frames.into_values().collect()
}
