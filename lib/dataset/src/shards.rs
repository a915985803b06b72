//! A dataset written as rolling shards that are committed atomically.
//!
//! Each shard is a complete dataset folder (`trajectories.parquet` + `manifest.json`, the format
//! `ppt train --data` reads). It is written under a hidden `.open-shard_NNNNN` name, synced, then
//! renamed to `shard_NNNNN`, and the parent directory is synced: a crash loses at most the open
//! shard and never leaves a committed one half-written. Leftover open shards are removed when a
//! writer opens the same folder, and numbering continues after the last committed shard.

use std::fs::File;
use std::path::{Path, PathBuf};

use crate::{write_dataset, DatasetError, Provenance, TrajectoryTable};

/// Prefix of committed shard folders.
pub const SHARD_PREFIX: &str = "shard_";
/// Prefix of a shard folder being written (never read as data).
const OPEN_PREFIX: &str = ".open-";

/// Writes shards into one dataset folder.
#[derive(Debug)]
pub struct ShardWriter {
    out: PathBuf,
    next_index: usize,
    committed: Vec<PathBuf>,
}

impl ShardWriter {
    /// Opens (or resumes) the dataset folder `out`: creates it, removes shards an earlier writer
    /// left open, and continues the numbering after the last committed shard.
    pub fn open(out: &Path) -> Result<Self, DatasetError> {
        std::fs::create_dir_all(out).map_err(|e| DatasetError::io(out, e))?;
        let mut next_index = 0;
        for entry in std::fs::read_dir(out).map_err(|e| DatasetError::io(out, e))? {
            let entry = entry.map_err(|e| DatasetError::io(out, e))?;
            let name = entry.file_name().to_string_lossy().into_owned();
            if name.starts_with(OPEN_PREFIX) {
                tracing::warn!(
                    "removing shard left open by an earlier run: {}",
                    entry.path().display()
                );
                std::fs::remove_dir_all(entry.path())
                    .map_err(|e| DatasetError::io(entry.path(), e))?;
            } else if let Some(n) = name
                .strip_prefix(SHARD_PREFIX)
                .and_then(|n| n.parse::<usize>().ok())
            {
                next_index = next_index.max(n + 1);
            }
        }
        Ok(Self {
            out: out.to_path_buf(),
            next_index,
            committed: Vec::new(),
        })
    }

    /// Writes `table` as the next shard and commits it; an empty table writes nothing and
    /// returns `None`.
    pub fn commit(
        &mut self,
        table: &TrajectoryTable,
        provenance: Provenance,
    ) -> Result<Option<&Path>, DatasetError> {
        if table.tracks.is_empty() {
            return Ok(None);
        }
        let name = format!("{SHARD_PREFIX}{:05}", self.next_index);
        let open = self.out.join(format!("{OPEN_PREFIX}{name}"));
        let done = self.out.join(&name);
        write_dataset(&open, table, provenance, None)?;
        sync_dir_contents(&open)?;
        std::fs::rename(&open, &done).map_err(|e| DatasetError::io(&done, e))?;
        sync_path(&self.out)?;
        self.next_index += 1;
        self.committed.push(done);
        Ok(self.committed.last().map(PathBuf::as_path))
    }

    /// The shards committed by this writer, in order.
    pub fn committed(&self) -> &[PathBuf] {
        &self.committed
    }

    /// The shards committed by this writer, in order.
    pub fn into_committed(self) -> Vec<PathBuf> {
        self.committed
    }
}

fn sync_path(path: &Path) -> Result<(), DatasetError> {
    File::open(path)
        .and_then(|f| f.sync_all())
        .map_err(|e| DatasetError::io(path, e))
}

fn sync_dir_contents(dir: &Path) -> Result<(), DatasetError> {
    for entry in std::fs::read_dir(dir).map_err(|e| DatasetError::io(dir, e))? {
        sync_path(&entry.map_err(|e| DatasetError::io(dir, e))?.path())?;
    }
    sync_path(dir)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{State, Track};
    use ppt_geometry::ObjectClass;

    fn table(id: i64) -> TrajectoryTable {
        TrajectoryTable {
            tracks: vec![Track {
                source: "s".into(),
                log: "l".into(),
                track_id: id,
                class: ObjectClass::Car,
                states: vec![State::from_box(
                    0,
                    &ppt_geometry::Box3::new(
                        nalgebra::Point3::new(1.0, 2.0, 0.0),
                        nalgebra::Vector3::new(4.0, 2.0, 1.5),
                        0.0,
                    ),
                    (0.0, 0.0),
                    0.9,
                )],
            }],
        }
    }

    #[test]
    fn commits_in_order_skips_empty_and_resumes_after_leftovers() {
        let dir = tempfile::tempdir().unwrap();
        let mut w = ShardWriter::open(dir.path()).unwrap();
        assert!(w
            .commit(&TrajectoryTable::default(), Provenance::default())
            .unwrap()
            .is_none());
        w.commit(&table(1), Provenance::default()).unwrap();
        w.commit(&table(2), Provenance::default()).unwrap();
        assert_eq!(
            w.committed(),
            [
                dir.path().join("shard_00000"),
                dir.path().join("shard_00001")
            ]
        );
        // A writer that died mid-shard leaves an open folder; the next one removes it and
        // numbers after the committed shards.
        std::fs::create_dir(dir.path().join(".open-shard_00002")).unwrap();
        let mut w = ShardWriter::open(dir.path()).unwrap();
        assert!(!dir.path().join(".open-shard_00002").exists());
        let path = w.commit(&table(3), Provenance::default()).unwrap().unwrap();
        assert_eq!(path, dir.path().join("shard_00002"));
        let back = crate::read_dataset(path).unwrap();
        assert_eq!(back.1.tracks[0].track_id, 3);
    }
}
