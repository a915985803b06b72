//! The KITTI devkit's input rules: which labels of a sequence are scored, which are ignored
//! (the neighbouring class, truncation and occlusion beyond the limits) and which image regions
//! are DontCare, turning KITTI label and result objects into the evaluation frames of
//! `ppt_tracking::eval`. (This crate depends on the tracking crate, not the other way round: a
//! dev build shares generic instances with its dependents, and the tracker's nalgebra code
//! must stay inlinable in its own crate; with the dependency the other way, `ppt bench tracker`
//! ran 1.8x slower in dev builds.)
//!
//! The frames follow the rules the evaluation will run with ([`EvalRules`]). Under the
//! reference rules they are what AB3DMOT's `evaluate.py` loads: labels of the class and its
//! neighbouring class only (a `Person` label is neither, so it is not ground truth at all and
//! tracker boxes on it are false positives), labels and result lines with track id -1 dropped
//! (DontCare aside), truncation read as an integer (`int(float(...))`), a missing result score
//! read as -1, and frames 0 to the label file's last frame (the frame count of the script's
//! seqmap, which for the KITTI train sequences is that last labelled frame + 1): tracker boxes
//! after it are not scored (the script still averages their scores into their tracks' means;
//! here they are left out, and [`KittiFrames::dropped_tracks`] counts them). Under the strict rules a `Person` label is
//! ignored ground truth like `Person_sitting`, and the frames run to the last frame of either
//! file.

use ppt_geometry::ObjectClass;
use ppt_tracking::eval::{EvalFrame, EvalGt, EvalRules, EvalSequence, EvalTrack};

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

    /// Label types that are ground truth of the class but ignored: the neighbouring class
    /// (Van, Person_sitting); under the strict rules `Person` too.
    pub fn ignored_kind(self, kind: KittiType, rules: EvalRules) -> bool {
        match self {
            Self::Car => kind == KittiType::Van,
            Self::Pedestrian => {
                kind == KittiType::PersonSitting
                    || (rules == EvalRules::Strict && kind == KittiType::Person)
            }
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

/// The evaluation frames of one sequence and class, and what was left out.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct KittiFrames {
    /// One frame per frame number from 0.
    pub frames: EvalSequence,
    /// Tracker objects of the class after the last labelled frame, not scored (reference rules).
    pub dropped_tracks: usize,
}

/// Builds the evaluation frames of one sequence and class from KITTI labels and results, for an
/// evaluation under `rules` (see the module docs).
pub fn kitti_frames(
    gt: &[KittiObject],
    tracks: &[KittiObject],
    class: KittiClass,
    rules: EvalRules,
) -> KittiFrames {
    let reference = rules == EvalRules::Reference;
    let last_gt = gt.iter().map(|o| o.frame).max();
    let last = if reference {
        last_gt
    } else {
        gt.iter().chain(tracks).map(|o| o.frame).max()
    };
    let n_frames = last.map_or(0, |l| l as usize + 1);
    let mut frames = vec![EvalFrame::default(); n_frames];
    for o in gt {
        let Some(frame) = frames.get_mut(o.frame as usize) else {
            continue;
        };
        if o.kind == KittiType::DontCare {
            frame.dont_care.push(o.bbox2d);
            continue;
        }
        let neighbour = class.ignored_kind(o.kind, rules);
        if o.kind != class.own() && !neighbour {
            continue;
        }
        if reference && o.track_id.is_none() {
            continue;
        }
        // evaluate.py reads truncation with int(float(...)).
        let truncated = if reference {
            o.truncated.trunc()
        } else {
            o.truncated
        };
        let ignore = neighbour || truncated > MAX_TRUNCATION || o.occluded > MAX_OCCLUSION;
        frame.gt.push(EvalGt {
            id: o.track_id.unwrap_or(-1),
            bbox: o.cam.upright_box(),
            bbox2d: o.bbox2d,
            ignore,
        });
    }
    let mut dropped_tracks = 0;
    for o in tracks.iter().filter(|o| o.kind == class.own()) {
        if reference && o.track_id.is_none() {
            continue;
        }
        let Some(frame) = frames.get_mut(o.frame as usize) else {
            dropped_tracks += 1;
            continue;
        };
        frame.tracks.push(EvalTrack {
            id: o.track_id.unwrap_or(-1),
            bbox: o.cam.upright_box(),
            bbox2d: o.bbox2d,
            score: o.score.unwrap_or(if reference { -1.0 } else { 1.0 }),
        });
    }
    KittiFrames {
        frames,
        dropped_tracks,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::CamBox;
    use ppt_tracking::eval::{kitti_clear, EvalConfig};

    /// A 1.7 x 0.6 x 0.8 m box at (x, 1.5, 10) in the camera frame, 100 px tall in the image.
    fn obj(kind: KittiType, id: i64, x: f64, score: Option<f64>) -> KittiObject {
        KittiObject {
            frame: 0,
            track_id: Some(id),
            kind,
            truncated: 0.0,
            occluded: 0,
            alpha: 0.0,
            bbox2d: [600.0 + 50.0 * x, 150.0, 640.0 + 50.0 * x, 250.0],
            cam: CamBox {
                h: 1.7,
                w: 0.6,
                l: 0.8,
                x,
                y: 1.5,
                z: 10.0,
                ry: 0.0,
            },
            score,
        }
    }

    /// Reference rule 3: a `Person` label is not pedestrian ground truth, so a tracker box on it
    /// is a false positive; the strict rules ignore it like `Person_sitting`.
    #[test]
    fn person_labels_under_both_rule_sets() {
        assert_eq!(KittiType::from_name("Person"), Some(KittiType::Person));
        assert_eq!(KittiType::Person.name(), "Person");
        let labels = [
            obj(KittiType::Pedestrian, 1, 0.0, None),
            obj(KittiType::Person, 2, 3.0, None),
            obj(KittiType::PersonSitting, 3, 6.0, None),
        ];
        // Tracker boxes exactly on all three.
        let tracks = [
            obj(KittiType::Pedestrian, 10, 0.0, Some(1.0)),
            obj(KittiType::Pedestrian, 11, 3.0, Some(1.0)),
            obj(KittiType::Pedestrian, 12, 6.0, Some(1.0)),
        ];
        // Reference: ground truth is the Pedestrian (scored) and the Person_sitting (ignored);
        // the box on the Person matches nothing and is 100 px tall: 1 TP, 1 FP, MOTA 0.
        // Strict: the Person is ignored ground truth too: 1 TP, no FP, MOTA 1.
        for (rules, n_gt, fp, mota) in [
            (EvalRules::Reference, 2, 1, 0.0),
            (EvalRules::Strict, 3, 0, 1.0),
        ] {
            let f = kitti_frames(&labels, &tracks, KittiClass::Pedestrian, rules);
            assert_eq!(f.frames.len(), 1);
            assert_eq!(f.frames[0].gt.len(), n_gt, "{rules}");
            let cfg = EvalConfig {
                rules,
                ..EvalConfig::default()
            };
            let c = kitti_clear(&[f.frames], &cfg, f64::NEG_INFINITY).clear;
            assert_eq!((c.num_gt, c.fn_, c.fp), (1, 0, fp), "{rules}");
            assert!((c.mota() - mota).abs() < 1e-12, "{rules}: {}", c.mota());
        }
    }

    /// Under the reference rules the frames end at the last labelled frame (the script's seqmap
    /// length), truncation is read as an integer and a missing score is -1; under the strict
    /// ones the frames run to the last frame of either file.
    #[test]
    fn reference_frames_follow_the_script_loader() {
        let mut label = obj(KittiType::Car, 1, 0.0, None);
        label.truncated = 0.5; // int(float("0.5")) = 0: scored
        let mut late = obj(KittiType::Car, 7, 0.0, Some(2.0));
        late.frame = 3;
        let unscored = obj(KittiType::Car, 8, 0.0, None);
        let tracks = [unscored, late];
        let r = kitti_frames(
            std::slice::from_ref(&label),
            &tracks,
            KittiClass::Car,
            EvalRules::Reference,
        );
        assert_eq!((r.frames.len(), r.dropped_tracks), (1, 1));
        assert!(!r.frames[0].gt[0].ignore);
        assert_eq!(r.frames[0].tracks[0].score, -1.0);
        let s = kitti_frames(
            std::slice::from_ref(&label),
            &tracks,
            KittiClass::Car,
            EvalRules::Strict,
        );
        assert_eq!((s.frames.len(), s.dropped_tracks), (4, 0));
        assert!(s.frames[0].gt[0].ignore);
        assert_eq!(s.frames[0].tracks[0].score, 1.0);
    }
}
