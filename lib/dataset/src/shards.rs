//! A dataset written as rolling parts of one Hive partition, each committed atomically.
//!
//! The writer of (source, log) writes into `OUT/source=S/log=L/` (the layout ppt-fleet and every
//! engine that reads Hive-partitioned Parquet use, [`crate::read_dataset_tree`]): part N is
//! `part-NNNNN.parquet` with `_part-NNNNN.manifest.json` beside it (provenance, counts, the
//! part's SHA-256). A part is written into a hidden `.open-part-NNNNN/` folder, synced, then its
//! manifest and its table are renamed into place, manifest first, and the folder is synced: a
//! crash loses at most the open part and never leaves a committed one half-written (a reader
//! sees the table only once its manifest is there). A writer opening the same partition removes
//! what an earlier one left open, and numbers after the last committed part. Several writers
//! (logs, sources) share one `OUT`, each in its own partition.

use std::fs::File;
use std::path::{Path, PathBuf};

use crate::{write_dataset, DatasetError, Provenance, TrajectoryTable};
use crate::{MANIFEST_FILE, TABLE_FILE};

/// Prefix of committed part files.
pub const PART_PREFIX: &str = "part-";
/// Prefix of a part being written (never read as data).
const OPEN_PREFIX: &str = ".open-";

/// The partition folder `source=S/log=L` of (source, log), each value percent-encoded where it
/// holds a character other than `A-Z a-z 0-9 . _ + - ~` (as Hive readers decode them).
pub fn partition_dir(source: &str, log: &str) -> PathBuf {
    PathBuf::from(format!("source={}", encode(source))).join(format!("log={}", encode(log)))
}

fn encode(value: &str) -> String {
    let mut out = String::with_capacity(value.len());
    for b in value.bytes() {
        if b.is_ascii_alphanumeric() || b"._+-~".contains(&b) {
            out.push(char::from(b));
        } else {
            out.push_str(&format!("%{b:02X}"));
        }
    }
    if out.is_empty() {
        out.push_str("%20");
    }
    out
}

/// `part-NNNNN.parquet`.
pub fn part_file(n: usize) -> String {
    format!("{PART_PREFIX}{n:05}.parquet")
}

/// `_part-NNNNN.manifest.json`, the manifest of [`part_file`]`(n)`.
pub fn part_manifest_file(n: usize) -> String {
    format!("_{PART_PREFIX}{n:05}.manifest.json")
}

/// Writes the parts of one (source, log) partition.
#[derive(Debug)]
pub struct ShardWriter {
    dir: PathBuf,
    next_index: usize,
    committed: Vec<PathBuf>,
}

impl ShardWriter {
    /// Opens (or resumes) the partition of (`source`, `log`) under the dataset folder `out`:
    /// creates it, removes what an earlier writer left open (an open part, a manifest whose
    /// table never arrived), and continues the numbering after the last committed part.
    pub fn open(out: &Path, source: &str, log: &str) -> Result<Self, DatasetError> {
        let dir = out.join(partition_dir(source, log));
        std::fs::create_dir_all(&dir).map_err(|e| DatasetError::io(&dir, e))?;
        let mut next_index = 0;
        let mut names = Vec::new();
        for entry in std::fs::read_dir(&dir).map_err(|e| DatasetError::io(&dir, e))? {
            let entry = entry.map_err(|e| DatasetError::io(&dir, e))?;
            names.push(entry.file_name().to_string_lossy().into_owned());
        }
        for name in &names {
            let path = dir.join(name);
            if name.starts_with(OPEN_PREFIX) {
                tracing::warn!(
                    "removing a part left open by an earlier run: {}",
                    path.display()
                );
                std::fs::remove_dir_all(&path).map_err(|e| DatasetError::io(&path, e))?;
            } else if let Some(n) = part_index(name) {
                next_index = next_index.max(n + 1);
            }
        }
        for name in &names {
            let orphan = name
                .strip_prefix('_')
                .and_then(|n| n.strip_suffix(".manifest.json"))
                .and_then(|stem| part_index(&format!("{stem}.parquet")))
                .filter(|&n| !names.contains(&part_file(n)));
            if orphan.is_some() {
                let path = dir.join(name);
                tracing::warn!(
                    "removing a manifest whose part never arrived: {}",
                    path.display()
                );
                std::fs::remove_file(&path).map_err(|e| DatasetError::io(&path, e))?;
            }
        }
        Ok(Self {
            dir,
            next_index,
            committed: Vec::new(),
        })
    }

    /// Writes `table` as the next part and commits it; an empty table writes nothing and
    /// returns `None`.
    pub fn commit(
        &mut self,
        table: &TrajectoryTable,
        provenance: Provenance,
    ) -> Result<Option<&Path>, DatasetError> {
        if table.tracks.is_empty() {
            return Ok(None);
        }
        let n = self.next_index;
        let open = self.dir.join(format!("{OPEN_PREFIX}{PART_PREFIX}{n:05}"));
        write_dataset(&open, table, provenance, None)?;
        sync_dir_contents(&open)?;
        let manifest = self.dir.join(part_manifest_file(n));
        let part = self.dir.join(part_file(n));
        std::fs::rename(open.join(MANIFEST_FILE), &manifest)
            .map_err(|e| DatasetError::io(&manifest, e))?;
        std::fs::rename(open.join(TABLE_FILE), &part).map_err(|e| DatasetError::io(&part, e))?;
        sync_path(&self.dir)?;
        std::fs::remove_dir(&open).map_err(|e| DatasetError::io(&open, e))?;
        self.next_index += 1;
        self.committed.push(part);
        Ok(self.committed.last().map(PathBuf::as_path))
    }

    /// The parts committed by this writer, in order.
    pub fn committed(&self) -> &[PathBuf] {
        &self.committed
    }

    /// The parts committed by this writer, in order.
    pub fn into_committed(self) -> Vec<PathBuf> {
        self.committed
    }
}

/// N of `part-NNNNN.parquet`.
fn part_index(name: &str) -> Option<usize> {
    name.strip_prefix(PART_PREFIX)?
        .strip_suffix(".parquet")?
        .parse()
        .ok()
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
        let mut w = ShardWriter::open(dir.path(), "det+trk", "drive 1").unwrap();
        let part_dir = dir.path().join("source=det+trk/log=drive%201");
        assert!(w
            .commit(&TrajectoryTable::default(), Provenance::default())
            .unwrap()
            .is_none());
        w.commit(&table(1), Provenance::default()).unwrap();
        w.commit(&table(2), Provenance::default()).unwrap();
        assert_eq!(
            w.committed(),
            [
                part_dir.join("part-00000.parquet"),
                part_dir.join("part-00001.parquet")
            ]
        );
        let mut names: Vec<String> = std::fs::read_dir(&part_dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        assert_eq!(
            names,
            [
                "_part-00000.manifest.json",
                "_part-00001.manifest.json",
                "part-00000.parquet",
                "part-00001.parquet"
            ]
        );
        // A writer that died mid-part leaves an open folder, or a manifest without its table;
        // the next one removes both and numbers after the committed parts.
        std::fs::create_dir(part_dir.join(".open-part-00002")).unwrap();
        std::fs::write(part_dir.join("_part-00002.manifest.json"), "{}").unwrap();
        let mut w = ShardWriter::open(dir.path(), "det+trk", "drive 1").unwrap();
        assert!(!part_dir.join(".open-part-00002").exists());
        assert!(!part_dir.join("_part-00002.manifest.json").exists());
        let path = w.commit(&table(3), Provenance::default()).unwrap().unwrap();
        assert_eq!(path, part_dir.join("part-00002.parquet"));
        let (back, report) = crate::read_dataset_tree(dir.path()).unwrap();
        assert_eq!(report.parts, 3);
        assert_eq!(
            back.tracks.iter().map(|t| t.track_id).collect::<Vec<_>>(),
            [1, 2, 3]
        );
        // A damaged part is caught by its manifest's SHA-256.
        let mut bytes = std::fs::read(path).unwrap();
        let mid = bytes.len() / 2;
        bytes[mid] ^= 0xff;
        std::fs::write(path, bytes).unwrap();
        let e = crate::read_dataset_tree(dir.path())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("part-00002.parquet") && e.contains("damaged"),
            "{e}"
        );
    }
}
