//! Trajectories from KITTI tracking files (human labels or PC3T tracks) in the `map` frame.

use std::collections::BTreeMap;

use ppt_geometry::ObjectClass;
use ppt_kitti::{KittiObject, Sequence};

use crate::{fill_velocities, State, Track, TrajectoryTable};

/// Which tracks of a KITTI sequence to read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KittiTrackSource {
    /// Human ground truth (`labels/`), train split only.
    Labels,
    /// PC3T tracks run on PointRCNN detections (`tracks/pc3t/`), every sequence.
    Pc3t,
}

impl KittiTrackSource {
    /// Source name stored in the table rows.
    pub fn name(self) -> &'static str {
        match self {
            KittiTrackSource::Labels => "kitti-gt",
            KittiTrackSource::Pc3t => "pc3t",
        }
    }

    /// The sequence's objects of this source, if it has them.
    pub fn objects(self, seq: &Sequence) -> Option<&[KittiObject]> {
        match self {
            KittiTrackSource::Labels => seq.labels.as_deref(),
            KittiTrackSource::Pc3t => seq.pc3t.as_deref(),
        }
    }
}

/// Groups tracked KITTI objects by track id and converts each box to the `map` frame
/// (`calib.cam_box_to_base` then the frame's ego pose). Objects without a track id, DontCare
/// regions and frames without a pose are left out. Time is `frame * 100 ms`; the log is the
/// zero-padded sequence number; velocities come from finite differences of the map positions.
pub fn kitti_objects_to_tracks(
    seq: &Sequence,
    objects: &[KittiObject],
    source: &str,
) -> TrajectoryTable {
    let mut grouped: BTreeMap<i64, (ObjectClass, Vec<State>)> = BTreeMap::new();
    for o in objects {
        let (Some(id), Some(class)) = (o.track_id, o.kind.object_class()) else {
            continue;
        };
        let Some(pose) = seq.poses.get(o.frame as usize) else {
            continue;
        };
        let b = seq.calib.cam_box_to_base(&o.cam).transformed(pose);
        let state = State::from_box(
            i64::from(o.frame) * ppt_kitti::FRAME_PERIOD_NS,
            &b,
            (0.0, 0.0),
            o.score.unwrap_or(1.0),
        );
        grouped
            .entry(id)
            .or_insert_with(|| (class, Vec::new()))
            .1
            .push(state);
    }
    let log = format!("{:04}", seq.id);
    let tracks = grouped
        .into_iter()
        .map(|(track_id, (class, mut states))| {
            states.sort_by_key(|s| s.stamp_ns);
            let mut t = Track {
                source: source.to_string(),
                log: log.clone(),
                track_id,
                class,
                states,
            };
            fill_velocities(&mut t);
            t
        })
        .collect();
    TrajectoryTable { tracks }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn kitti_root() -> Option<PathBuf> {
        let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/kitti");
        p.join("labels").exists().then_some(p)
    }

    #[test]
    fn kitti_labels_of_sequence_0000_move_plausibly_in_map() {
        let Some(root) = kitti_root() else {
            eprintln!("skipping: KITTI data not found at <workspace>/../shared/data/kitti");
            return;
        };
        let seq = ppt_kitti::KittiRoot::new(root).load_sequence(0).unwrap();
        let objs = KittiTrackSource::Labels.objects(&seq).unwrap();
        let table = kitti_objects_to_tracks(&seq, objs, KittiTrackSource::Labels.name());
        assert!(table.tracks.len() > 5, "{} tracks", table.tracks.len());
        // Ground truth must pass cleaning almost untouched: no impossible jumps in the map frame.
        let (_, report) = crate::clean_table(&table, &crate::CleanBounds::default());
        assert_eq!(report.non_finite_states, 0);
        assert!(report.jumps <= 2, "{report:?}");
        // Frame-0 ego is at the map origin, so frame-0 objects are within sensor range of it.
        for t in &table.tracks {
            if let Some(s) = t.states.first().filter(|s| s.stamp_ns == 0) {
                assert!(s.x.hypot(s.y) < 80.0, "{s:?}");
            }
        }
    }
}
