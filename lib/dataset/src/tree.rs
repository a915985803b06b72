//! Opening a dataset in any of the layouts ppt writes, for readers that take "a dataset" as one
//! path (`ppt export`, `ppt train`, `ppt dataset info`):
//!
//! - a dataset folder: `trajectories.parquet` + `manifest.json` ([`crate::write_dataset`]);
//! - a folder of committed shards, `shard_NNNNN/` (the recorder, `ppt run`'s `DIR/dataset`);
//!   open shards (`.open-shard_NNNNN`) are not data and are skipped;
//! - one table file, `*.parquet` (a dataset's `trajectories.parquet`, a Hive part);
//! - a Hive-partitioned tree, `source=S/log=L/part-NNNNN.parquet` with
//!   `_part-NNNNN.manifest.json` beside each part (`ppt_fleet`); where the tree has a `_commits`
//!   folder, a partition without its commit record `_commits/S/L.json` is not committed and is
//!   skipped, as the fleet job's readers do.
//!
//! Names starting with `.` or `_` are never read as tables (temporary files, manifests, commit
//! records), as pyarrow.dataset and Spark treat them.

use std::path::{Path, PathBuf};

use crate::{read_dataset, read_parquet, DatasetError, Manifest, TrajectoryTable};
use crate::{MANIFEST_FILE, TABLE_FILE};

/// What [`read_dataset_tree`] found and read.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TreeReport {
    /// Dataset folders read (a single folder, or each committed shard).
    pub folders: usize,
    /// Hive part files read.
    pub parts: usize,
    /// Hive partitions skipped because the tree records no commit for them.
    pub uncommitted_partitions: Vec<PathBuf>,
}

impl TreeReport {
    /// Number of tables read, folders and parts together.
    pub fn tables(&self) -> usize {
        self.folders + self.parts
    }
}

/// One table of a dataset, read on demand: what [`list_dataset_tables`] finds, so that readers
/// that stream a dataset (`ppt train`) hold one table at a time.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TableRef {
    /// A dataset folder (`trajectories.parquet` + `manifest.json`), checked as [`read_dataset`]
    /// checks it.
    Folder(PathBuf),
    /// A Parquet part, checked against the SHA-256 of its `_NAME.manifest.json` where it has one.
    Part(PathBuf),
}

impl TableRef {
    /// The folder or file.
    pub fn path(&self) -> &Path {
        match self {
            TableRef::Folder(p) | TableRef::Part(p) => p,
        }
    }

    /// Reads and checks the table.
    pub fn read(&self) -> Result<TrajectoryTable, DatasetError> {
        match self {
            TableRef::Folder(dir) => Ok(read_dataset(dir)?.1),
            TableRef::Part(path) => {
                let name = path
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default();
                check_part_manifest(path, &name)?;
                read_parquet(path)
            }
        }
    }
}

/// Reads every table of the dataset at `root` (any layout of the module docs) into one table.
///
/// Each dataset folder is checked as [`read_dataset`] checks it (schema version, SHA-256, counts),
/// each Hive part against the SHA-256 of its `_part-N.manifest.json` when it has one. A track split
/// over several tables (a log recorded into several shards) stays split here: callers that need
/// whole tracks merge by (source, log, track id).
///
/// Fails when `root` does not exist or holds no table; a dataset without rows is returned as is.
pub fn read_dataset_tree(root: &Path) -> Result<(TrajectoryTable, TreeReport), DatasetError> {
    let (tables, report) = list_dataset_tables(root)?;
    let mut table = TrajectoryTable::default();
    for t in &tables {
        table.extend(t.read()?);
    }
    Ok((table, report))
}

/// Lists the tables of the dataset at `root` (any layout of the module docs) in a stable order
/// (sorted paths), without reading them; [`TableRef::read`] reads one.
///
/// Fails when `root` does not exist or holds no table.
pub fn list_dataset_tables(root: &Path) -> Result<(Vec<TableRef>, TreeReport), DatasetError> {
    if !root.exists() {
        return Err(DatasetError::io(
            root,
            std::io::Error::new(std::io::ErrorKind::NotFound, "no such dataset"),
        ));
    }
    if root.is_file() && root.extension().is_some_and(|e| e == "parquet") {
        let name = root
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        if let Some(dir) = root
            .parent()
            .filter(|d| name == TABLE_FILE && d.join(MANIFEST_FILE).is_file())
        {
            // A dataset folder's table: checked against its manifest as the folder would be.
            let report = TreeReport {
                folders: 1,
                ..Default::default()
            };
            return Ok((vec![TableRef::Folder(dir.to_path_buf())], report));
        }
        let report = TreeReport {
            parts: 1,
            ..Default::default()
        };
        return Ok((vec![TableRef::Part(root.to_path_buf())], report));
    }
    if !root.is_dir() {
        return Err(DatasetError::Argument(format!(
            "{} is not a dataset (a folder with {TABLE_FILE} and {MANIFEST_FILE}, a folder of \
             shard_NNNNN folders, a source=S/log=L/part-N.parquet tree, or one .parquet table)",
            root.display()
        )));
    }
    let commits = root.join("_commits");
    let commits = commits.is_dir().then_some(commits);
    let mut tables = Vec::new();
    let mut report = TreeReport::default();
    walk(root, root, commits.as_deref(), &mut tables, &mut report)?;
    if report.tables() == 0 && !report.uncommitted_partitions.is_empty() {
        return Err(DatasetError::Argument(format!(
            "{} holds no committed table: its {} partitions have no commit record in _commits",
            root.display(),
            report.uncommitted_partitions.len()
        )));
    }
    if report.tables() == 0 {
        return Err(DatasetError::Argument(format!(
            "{} holds no trajectory table: expected {TABLE_FILE} with {MANIFEST_FILE}, shard_NNNNN \
             folders, or source=S/log=L/part-N.parquet files",
            root.display()
        )));
    }
    Ok((tables, report))
}

fn hidden(name: &str) -> bool {
    name.starts_with('.') || name.starts_with('_')
}

fn sorted_entries(dir: &Path) -> Result<Vec<PathBuf>, DatasetError> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(|e| DatasetError::io(dir, e))? {
        out.push(entry.map_err(|e| DatasetError::io(dir, e))?.path());
    }
    out.sort();
    Ok(out)
}

/// The (source, log) of a Hive partition folder `.../source=S/log=L`, if it is one.
fn hive_partition(dir: &Path) -> Option<(String, String)> {
    let log = dir.file_name()?.to_str()?.strip_prefix("log=")?;
    let source = dir
        .parent()?
        .file_name()?
        .to_str()?
        .strip_prefix("source=")?;
    Some((source.to_string(), log.to_string()))
}

fn walk(
    root: &Path,
    dir: &Path,
    commits: Option<&Path>,
    tables: &mut Vec<TableRef>,
    report: &mut TreeReport,
) -> Result<(), DatasetError> {
    if dir.join(MANIFEST_FILE).is_file() && dir.join(TABLE_FILE).is_file() {
        tables.push(TableRef::Folder(dir.to_path_buf()));
        report.folders += 1;
        return Ok(());
    }
    if let (Some(commits), Some((source, log))) = (commits, hive_partition(dir)) {
        if !commits.join(&source).join(format!("{log}.json")).is_file() {
            tracing::warn!(
                "{}: no commit record under {}; skipped as not committed",
                dir.display(),
                commits.display()
            );
            report
                .uncommitted_partitions
                .push(dir.strip_prefix(root).unwrap_or(dir).to_path_buf());
            return Ok(());
        }
    }
    for path in sorted_entries(dir)? {
        let Some(name) = path.file_name().and_then(|n| n.to_str()) else {
            continue;
        };
        if hidden(name) {
            continue;
        }
        if path.is_dir() {
            walk(root, &path, commits, tables, report)?;
        } else if name.ends_with(".parquet") {
            tables.push(TableRef::Part(path));
            report.parts += 1;
        }
    }
    Ok(())
}

/// Checks a Hive part against the SHA-256 its `_NAME.manifest.json` records, where it has one.
fn check_part_manifest(path: &Path, name: &str) -> Result<(), DatasetError> {
    let stem = name.strip_suffix(".parquet").unwrap_or(name);
    let manifest = path.with_file_name(format!("_{stem}.manifest.json"));
    if !manifest.is_file() {
        return Ok(());
    }
    let m = Manifest::read(&manifest)?;
    if let Some(want) = m.table_sha256 {
        let got = crate::sha256_file(path)?;
        if got != want {
            return Err(DatasetError::Column {
                path: path.to_path_buf(),
                column: "*".into(),
                problem: format!(
                    "the file is damaged: its SHA-256 is {got}, {}'s {want}",
                    manifest.display()
                ),
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::track::tests::state;
    use crate::{write_dataset, write_parquet, Provenance, Track};
    use ppt_geometry::ObjectClass;

    fn table(log: &str, id: i64) -> TrajectoryTable {
        TrajectoryTable {
            tracks: vec![Track {
                source: "s".into(),
                log: log.into(),
                track_id: id,
                class: ObjectClass::Car,
                states: vec![state(0.0, 1.0, 2.0), state(0.1, 1.5, 2.0)],
            }],
        }
    }

    #[test]
    fn reads_a_folder_shards_and_a_hive_tree() {
        let dir = tempfile::tempdir().unwrap();
        let one = dir.path().join("one");
        write_dataset(&one, &table("a", 1), Provenance::default(), None).unwrap();
        let (t, r) = read_dataset_tree(&one).unwrap();
        assert_eq!((t.tracks.len(), r.folders, r.parts), (1, 1, 0));
        let (t, r) = read_dataset_tree(&one.join(TABLE_FILE)).unwrap();
        assert_eq!((t.tracks.len(), r.folders, r.parts), (1, 1, 0));

        let shards = dir.path().join("shards");
        for (i, id) in [(0, 1), (1, 2)] {
            let d = shards.join(format!("shard_{i:05}"));
            write_dataset(&d, &table("a", id), Provenance::default(), None).unwrap();
        }
        std::fs::create_dir_all(shards.join(".open-shard_00002")).unwrap();
        let (t, r) = read_dataset_tree(&shards).unwrap();
        assert_eq!((t.tracks.len(), r.folders), (2, 2));

        let hive = dir.path().join("hive");
        for log in ["a", "b"] {
            let p = hive.join(format!("source=s/log={log}"));
            std::fs::create_dir_all(&p).unwrap();
            write_parquet(&p.join("part-00000.parquet"), &table(log, 1)).unwrap();
        }
        let part = hive.join("source=s/log=a/part-00000.parquet");
        let (t, r) = read_dataset_tree(&part).unwrap();
        assert_eq!((t.tracks.len(), r.parts), (1, 1));
        let (t, r) = read_dataset_tree(&hive).unwrap();
        assert_eq!((t.tracks.len(), r.parts), (2, 2));
        // With commit records, an uncommitted partition is skipped.
        std::fs::create_dir_all(hive.join("_commits/s")).unwrap();
        std::fs::write(hive.join("_commits/s/a.json"), "{}").unwrap();
        let (t, r) = read_dataset_tree(&hive).unwrap();
        assert_eq!((t.tracks.len(), r.parts), (1, 1));
        assert_eq!(r.uncommitted_partitions, [PathBuf::from("source=s/log=b")]);
        std::fs::remove_file(hive.join("_commits/s/a.json")).unwrap();
        let e = read_dataset_tree(&hive).unwrap_err().to_string();
        assert!(
            e.contains("no committed table") && e.contains("2 partitions"),
            "{e}"
        );
    }

    #[test]
    fn missing_and_empty_roots_are_clear_errors() {
        let dir = tempfile::tempdir().unwrap();
        let e = read_dataset_tree(&dir.path().join("nope"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("nope") && e.contains("no such dataset"), "{e}");
        let e = read_dataset_tree(dir.path()).unwrap_err().to_string();
        assert!(e.contains("holds no trajectory table"), "{e}");
    }
}
