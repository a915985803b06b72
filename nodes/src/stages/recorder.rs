//! The `recorder` stage: `TrackedObjects` in, the pseudo-labeled trajectory dataset out, in
//! rolling shards that are committed atomically.
//!
//! Each shard is a complete dataset folder (`trajectories.parquet` + `manifest.json`, the format
//! `ppt train --data` reads) covering a span of stamps. It is written under a hidden
//! `.open-shard_NNNNN` name, synced, then renamed to `shard_NNNNN`, and the parent directory is
//! synced: a crash loses at most the open shard and never leaves a committed one half-written.
//! Leftover open shards are removed when a recorder starts on the same folder, and numbering
//! continues after the last committed shard.

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};

use anyhow::Context;
use ppt_dataset::{write_dataset, Provenance, Track, TrajectoryTable};
use ppt_geometry::StampNs;
use ppt_msgs::autoware_perception_msgs::TrackedObjects;

use super::Counters;
use crate::convert;

/// Prefix of committed shard folders.
pub const SHARD_PREFIX: &str = "shard_";
const OPEN_PREFIX: &str = ".open-";

/// Where and how the recorder writes.
#[derive(Debug, Clone)]
pub struct RecorderConfig {
    /// Dataset folder holding the shards.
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

/// The stage.
pub struct RecorderStage {
    cfg: RecorderConfig,
    tracks: BTreeMap<u64, Track>,
    shard_start: Option<StampNs>,
    next_index: usize,
    committed: Vec<PathBuf>,
    counters: Counters,
}

impl RecorderStage {
    /// Opens (or resumes) the dataset folder `cfg.out`.
    pub fn open(cfg: RecorderConfig) -> anyhow::Result<Self> {
        std::fs::create_dir_all(&cfg.out)
            .with_context(|| format!("creating {}", cfg.out.display()))?;
        let mut next_index = 0;
        for entry in
            std::fs::read_dir(&cfg.out).with_context(|| format!("listing {}", cfg.out.display()))?
        {
            let entry = entry?;
            let name = entry.file_name().to_string_lossy().into_owned();
            if name.starts_with(OPEN_PREFIX) {
                tracing::warn!(
                    "removing shard left open by an earlier run: {}",
                    entry.path().display()
                );
                std::fs::remove_dir_all(entry.path())
                    .with_context(|| format!("removing {}", entry.path().display()))?;
            } else if let Some(n) = name
                .strip_prefix(SHARD_PREFIX)
                .and_then(|n| n.parse::<usize>().ok())
            {
                next_index = next_index.max(n + 1);
            }
        }
        Ok(Self {
            cfg,
            tracks: BTreeMap::new(),
            shard_start: None,
            next_index,
            committed: Vec::new(),
            counters: Counters::default(),
        })
    }

    /// Frames, rows, shards and drops by reason so far.
    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// Records one frame; commits the open shard first when this frame starts a new span.
    pub fn handle_tracks(&mut self, msg: &TrackedObjects) -> anyhow::Result<()> {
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
                    self.counters.inc(super::detections::reason_of(&e));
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
            track.states.push(super::dataset_state(stamp, &s));
            self.counters.inc("rows");
        }
        Ok(())
    }

    /// Commits the open shard (if it holds anything) and returns every committed shard.
    pub fn finish(mut self) -> anyhow::Result<Vec<PathBuf>> {
        self.commit()?;
        Ok(self.committed)
    }

    fn commit(&mut self) -> anyhow::Result<()> {
        self.shard_start = None;
        let tracks: Vec<Track> = std::mem::take(&mut self.tracks)
            .into_values()
            .filter(|t| !t.states.is_empty())
            .collect();
        if tracks.is_empty() {
            return Ok(());
        }
        let name = format!("{SHARD_PREFIX}{:05}", self.next_index);
        let open = self.cfg.out.join(format!("{OPEN_PREFIX}{name}"));
        let done = self.cfg.out.join(&name);
        write_dataset(
            &open,
            &TrajectoryTable { tracks },
            self.cfg.provenance.clone(),
            None,
        )
        .with_context(|| format!("writing shard {}", open.display()))?;
        sync_dir_contents(&open)?;
        std::fs::rename(&open, &done).with_context(|| format!("committing {}", done.display()))?;
        sync_path(&self.cfg.out)?;
        self.next_index += 1;
        self.counters.inc("shards");
        self.committed.push(done);
        Ok(())
    }
}

fn sync_path(path: &Path) -> anyhow::Result<()> {
    File::open(path)
        .and_then(|f| f.sync_all())
        .with_context(|| format!("syncing {}", path.display()))
}

fn sync_dir_contents(dir: &Path) -> anyhow::Result<()> {
    for entry in std::fs::read_dir(dir).with_context(|| format!("listing {}", dir.display()))? {
        sync_path(&entry?.path())?;
    }
    sync_path(dir)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::convert::{test_car, tracked_objects_msg, TrackedState};
    use nalgebra::Point3;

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
    fn shards_roll_by_time_and_resume_after_a_crash() {
        let dir = tempfile::tempdir().unwrap();
        let mut rec = RecorderStage::open(config(dir.path())).unwrap();
        for k in 0..25 {
            rec.handle_tracks(&frame(k * 100_000_000, &[1, 2])).unwrap();
        }
        // 2.5 s at 1 s per shard: two committed, one open.
        let on_disk = |d: &Path| {
            std::fs::read_dir(d)
                .unwrap()
                .filter(|e| {
                    e.as_ref()
                        .unwrap()
                        .file_name()
                        .to_string_lossy()
                        .starts_with(SHARD_PREFIX)
                })
                .count()
        };
        assert_eq!(on_disk(dir.path()), 2);
        let (m, t) = ppt_dataset::read_dataset(&dir.path().join("shard_00000")).unwrap();
        assert_eq!((m.rows, t.tracks.len()), (20, 2));
        // A crash mid-write leaves an open shard; a new recorder removes it and continues numbering.
        drop(rec);
        std::fs::create_dir(dir.path().join(".open-shard_00002")).unwrap();
        std::fs::write(
            dir.path().join(".open-shard_00002/trajectories.parquet"),
            b"partial",
        )
        .unwrap();
        let mut rec = RecorderStage::open(config(dir.path())).unwrap();
        assert!(!dir.path().join(".open-shard_00002").exists());
        rec.handle_tracks(&frame(5_000_000_000, &[3])).unwrap();
        let shards = rec.finish().unwrap();
        assert_eq!(shards, vec![dir.path().join("shard_00002")]);
        assert!(ppt_dataset::read_dataset(&dir.path().join("shard_00001")).is_ok());
    }
}
