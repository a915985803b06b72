//! Labels and pseudo-labels from KITTI tracking: human labels of the labelled sequences (train
//! split, with a validation split by sequence), PC3T tracks, and our trackers run on the
//! PointRCNN detections, all in the `map` frame. Pseudo-labels come from every sequence except
//! the validation ones (labels are not needed to make them).

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::Point3;
use ppt_dataset::{kitti_objects_to_tracks, KittiTrackSource, Track, TrajectoryTable};
use ppt_geometry::StampNs;
use ppt_kitti::{KittiRoot, Sequence, DETECTOR_PROFILE as POINTRCNN_PROFILE, FRAME_PERIOD_NS};
use ppt_tracking::{DetectorCalibration, Tracker, TrackerConfig};

use crate::sim_data::output_state;
use crate::study::data::SeedData;
use crate::ExperimentError;

/// Source name of PointRCNN tracked by one of our trackers.
pub fn pointrcnn_source(tracker: &str) -> String {
    format!("pointrcnn+{tracker}")
}

/// Our tracker over a sequence's PointRCNN detections, as map-frame tracks.
pub fn track_pointrcnn(
    seq: &Sequence,
    log: &str,
    source: &str,
    cfg: &TrackerConfig,
) -> Result<TrajectoryTable, ExperimentError> {
    let calibration =
        DetectorCalibration::resolve(POINTRCNN_PROFILE).map_err(|e| ExperimentError::Setup {
            what: format!("calibration of {POINTRCNN_PROFILE}"),
            detail: e.to_string(),
        })?;
    let mut tracker =
        Tracker::new(cfg.clone(), calibration).map_err(|e| ExperimentError::Setup {
            what: format!("tracker for {source}"),
            detail: e.to_string(),
        })?;
    let mut tracks: BTreeMap<u64, Track> = BTreeMap::new();
    for f in seq.map_frames() {
        let sensor = Point3::from(f.pose.translation.vector);
        for t in tracker
            .step_with_sensor(f.stamp, Some(sensor), &f.detections)
            .tracks
        {
            tracks
                .entry(t.id)
                .or_insert_with(|| Track {
                    source: source.to_string(),
                    log: log.to_string(),
                    track_id: i64::try_from(t.id).unwrap_or(i64::MAX),
                    class: t.class,
                    states: Vec::new(),
                })
                .states
                .push(output_state(f.stamp, &t));
        }
    }
    Ok(TrajectoryTable {
        tracks: tracks.into_values().collect(),
    })
}

/// Loads KITTI: labels of the labelled sequences split into train and `val_sequences`, and the
/// pseudo-labels (PC3T and `trackers` on PointRCNN) of every non-validation sequence.
pub fn build_kitti(
    root: &Path,
    val_sequences: &[u32],
    trackers: &[(String, TrackerConfig)],
) -> Result<SeedData, ExperimentError> {
    let kitti = KittiRoot::new(root);
    let setup = |what: String| {
        move |e: ppt_kitti::KittiError| ExperimentError::Setup {
            what,
            detail: e.to_string(),
        }
    };
    let mut data = SeedData::default();
    for id in kitti.sequences().map_err(setup(format!(
        "listing KITTI sequences in {}",
        root.display()
    )))? {
        let seq = kitti
            .load_sequence(id)
            .map_err(setup(format!("loading KITTI sequence {id:04}")))?;
        let log = format!("{id:04}");
        let val = val_sequences.contains(&id);
        data.ego.insert(
            log.clone(),
            seq.poses
                .iter()
                .enumerate()
                .map(|(f, p)| {
                    let v = p.translation.vector;
                    (f as StampNs * FRAME_PERIOD_NS, [v.x, v.y])
                })
                .collect(),
        );
        if let Some(labels) = KittiTrackSource::Labels.objects(&seq) {
            let gt = kitti_objects_to_tracks(&seq, labels, KittiTrackSource::Labels.name());
            if val {
                data.val_gt.extend(gt);
            } else {
                data.train_gt.extend(gt);
            }
        }
        let pseudo = if val {
            &mut data.val_tracks
        } else {
            &mut data.pseudo
        };
        if let Some(pc3t) = KittiTrackSource::Pc3t.objects(&seq) {
            pseudo
                .entry(KittiTrackSource::Pc3t.name().to_string())
                .or_default()
                .extend(kitti_objects_to_tracks(
                    &seq,
                    pc3t,
                    KittiTrackSource::Pc3t.name(),
                ));
        }
        for (name, cfg) in trackers {
            let source = pointrcnn_source(name);
            let table = track_pointrcnn(&seq, &log, &source, cfg)?;
            pseudo.entry(source).or_default().extend(table);
        }
    }
    Ok(data)
}
