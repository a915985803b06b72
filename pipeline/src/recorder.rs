//! The `recorder` stage: `TrackedObjects` in, the pseudo-labeled trajectory dataset out, in
//! rolling parts of a span of stamps each, in the Hive partition `source=S/log=L` of its source
//! and log, committed atomically by [`ppt_dataset::ShardWriter`] (a crash loses at most the open
//! part).

use std::collections::BTreeMap;
use std::path::PathBuf;

use ppt_dataset::{Provenance, ShardWriter, Track, TrajectoryTable};
use ppt_geometry::StampNs;
use ppt_msgs::autoware_perception_msgs::TrackedObjects;

use crate::convert;
use crate::error::{PipelineError, Result};
use crate::Counters;

/// Where and how the recorder writes.
#[derive(Debug, Clone)]
pub struct RecorderConfig {
    /// Dataset folder (the root of the Hive tree) holding the partition.
    pub out: PathBuf,
    /// Span of stamps one shard covers.
    pub shard_ns: StampNs,
    /// `source` column of the rows (e.g. `sim/pointrcnn_kitti+ab3dmot`).
    pub source: String,
    /// `log` column of the rows (e.g. the bag name).
    pub log: String,
    /// Provenance written into each shard's manifest.
    pub provenance: Provenance,
}

impl RecorderConfig {
    /// The configuration the `recorder` parameters describe, writing into `out`, for tracks
    /// made with `tracker` from the bag (or stream) named `source_bag`.
    pub fn new(
        out: PathBuf,
        p: &crate::config::RecorderParams,
        tracker: &ppt_tracking::TrackerConfig,
        source_bag: &str,
    ) -> Result<Self> {
        Ok(Self {
            out,
            shard_ns: p.shard_ns()?,
            source: if p.source.is_empty() {
                format!("{}+{}", p.detector, tracker.name)
            } else {
                p.source.clone()
            },
            log: p.log.clone(),
            provenance: Provenance {
                detector: p.detector.clone(),
                tracker: tracker.name.clone(),
                tracker_config_hash: tracker.stable_hash(),
                source_bag: source_bag.to_string(),
                source_bag_sha256: String::new(),
                software_version: env!("CARGO_PKG_VERSION").into(),
            },
        })
    }
}

/// The stage.
pub struct RecorderStage {
    cfg: RecorderConfig,
    tracks: BTreeMap<u64, Track>,
    shard_start: Option<StampNs>,
    shards: ShardWriter,
    counters: Counters,
}

impl RecorderStage {
    /// Opens (or resumes) the dataset folder `cfg.out`.
    pub fn open(cfg: RecorderConfig) -> Result<Self> {
        let shards = ShardWriter::open(&cfg.out, &cfg.source, &cfg.log).map_err(|source| {
            PipelineError::Dataset {
                path: cfg.out.clone(),
                source,
            }
        })?;
        Ok(Self {
            cfg,
            tracks: BTreeMap::new(),
            shard_start: None,
            shards,
            counters: Counters::default(),
        })
    }

    /// Frames, rows, shards and drops by reason so far.
    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// How many parts this stage has committed so far.
    pub fn parts_committed(&self) -> usize {
        self.shards.committed().len()
    }

    /// Records one frame; commits the open shard first when this frame starts a new span.
    pub fn handle_tracks(&mut self, msg: &TrackedObjects) -> Result<()> {
        self.counters.inc("frames_in");
        let stamp = convert::stamp_of(&msg.header.stamp);
        match self.shard_start {
            Some(start) if stamp >= start + self.cfg.shard_ns || stamp < start => self.commit()?,
            _ => {}
        }
        self.shard_start.get_or_insert(stamp);
        for object in &msg.objects {
            let s = match convert::tracked_state_of(object) {
                Ok(s) => s,
                Err(e) => {
                    self.counters.inc(crate::detections::reason_of(&e));
                    continue;
                }
            };
            let track = self.tracks.entry(s.id).or_insert_with(|| Track {
                source: self.cfg.source.clone(),
                log: self.cfg.log.clone(),
                track_id: s.id as i64,
                class: s.class,
                states: Vec::new(),
            });
            if track
                .states
                .last()
                .is_some_and(|last| last.stamp_ns >= stamp)
            {
                self.counters.inc("stale_stamp");
                continue;
            }
            track.states.push(crate::dataset_state(stamp, &s));
            self.counters.inc("rows");
        }
        Ok(())
    }

    /// Commits the open part (if it holds anything) and returns every part committed.
    pub fn finish(mut self) -> Result<Vec<PathBuf>> {
        self.commit()?;
        Ok(self.shards.into_committed())
    }

    fn commit(&mut self) -> Result<()> {
        self.shard_start = None;
        let tracks: Vec<Track> = std::mem::take(&mut self.tracks)
            .into_values()
            .filter(|t| !t.states.is_empty())
            .collect();
        let table = TrajectoryTable { tracks };
        if self
            .shards
            .commit(&table, self.cfg.provenance.clone())
            .map_err(|source| PipelineError::Dataset {
                path: self.cfg.out.clone(),
                source,
            })?
            .is_some()
        {
            self.counters.inc("parts");
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::convert::{test_car, tracked_objects_msg, TrackedState};
    use nalgebra::Point3;
    use ppt_dataset::PART_PREFIX;
    use std::path::Path;

    fn frame(stamp: StampNs, ids: &[u64]) -> TrackedObjects {
        let states: Vec<TrackedState> = ids
            .iter()
            .map(|&id| test_car(id, Point3::new(stamp as f64 * 1e-9, id as f64, 0.8)))
            .collect();
        tracked_objects_msg(stamp, "map", &states)
    }

    fn config(out: &Path) -> RecorderConfig {
        RecorderConfig {
            out: out.to_path_buf(),
            shard_ns: 1_000_000_000,
            source: "test".into(),
            log: "log".into(),
            provenance: Provenance::default(),
        }
    }

    #[test]
    fn parts_roll_by_time_and_resume_after_a_crash() {
        let dir = tempfile::tempdir().unwrap();
        let mut rec = RecorderStage::open(config(dir.path())).unwrap();
        for k in 0..25 {
            rec.handle_tracks(&frame(k * 100_000_000, &[1, 2])).unwrap();
        }
        // 2.5 s at 1 s per part: two committed, one open.
        let part_dir = dir.path().join("source=test/log=log");
        let on_disk = |d: &Path| {
            std::fs::read_dir(d)
                .unwrap()
                .filter(|e| {
                    e.as_ref()
                        .unwrap()
                        .file_name()
                        .to_string_lossy()
                        .starts_with(PART_PREFIX)
                })
                .count()
        };
        assert_eq!(on_disk(&part_dir), 2);
        assert_eq!(rec.parts_committed(), 2);
        let (t, report) =
            ppt_dataset::read_dataset_tree(&part_dir.join("part-00000.parquet")).unwrap();
        assert_eq!((t.num_rows(), t.tracks.len(), report.parts), (20, 2, 1));
        // A crash mid-write leaves an open part; a new recorder removes it and continues numbering.
        drop(rec);
        std::fs::create_dir(part_dir.join(".open-part-00002")).unwrap();
        std::fs::write(
            part_dir.join(".open-part-00002/trajectories.parquet"),
            b"partial",
        )
        .unwrap();
        let mut rec = RecorderStage::open(config(dir.path())).unwrap();
        assert!(!part_dir.join(".open-part-00002").exists());
        rec.handle_tracks(&frame(5_000_000_000, &[3])).unwrap();
        let parts = rec.finish().unwrap();
        assert_eq!(parts, vec![part_dir.join("part-00002.parquet")]);
        assert_eq!(
            ppt_dataset::read_dataset_tree(dir.path()).unwrap().1.parts,
            3
        );
    }
}
