//! Opening a dataset in any of the layouts ppt writes, for readers that take "a dataset" as one
//! path or URI (`ppt export`, `ppt train`, `ppt dataset info`):
//!
//! - a dataset folder: `trajectories.parquet` + `manifest.json` ([`crate::write_dataset`]);
//! - a folder of dataset folders, e.g. `shard_NNNNN/` (what the recorder wrote before it wrote
//!   Hive partitions); hidden ones (`.open-shard_NNNNN`) are not data and are skipped;
//! - one table file, `*.parquet` (a dataset's `trajectories.parquet`, a Hive part);
//! - a Hive-partitioned tree, `source=S/log=L/part-NNNNN.parquet` with
//!   `_part-NNNNN.manifest.json` beside each part (the recorder, `ppt run`'s `DIR/dataset`,
//!   `ppt_fleet`; [`crate::ShardWriter`]); where the tree has a `_commits`
//!   folder, a partition without its commit record `_commits/S/L.json` is not committed and is
//!   skipped, as the fleet job's readers do.
//!
//! Any of these on a local file system or under `s3://BUCKET/PREFIX` ([`crate::remote`]): the
//! files are listed, and the same rules ([`plan`]) pick the tables from the list. Names starting
//! with `.` or `_` are never read as tables (temporary files, manifests, commit records), as
//! pyarrow.dataset and Spark treat them.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::remote::{is_uri, Remote};
use crate::{read_dataset, read_parquet, DatasetError, Manifest, TrajectoryTable};
use crate::{MANIFEST_FILE, TABLE_FILE};

/// What [`list_dataset_tables`] found.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TreeReport {
    /// Dataset folders (a single folder, or each committed shard).
    pub folders: usize,
    /// Hive part files.
    pub parts: usize,
    /// Hive partitions skipped because the tree records no commit for them.
    pub uncommitted_partitions: Vec<PathBuf>,
}

impl TreeReport {
    /// Number of tables, folders and parts together.
    pub fn tables(&self) -> usize {
        self.folders + self.parts
    }
}

/// What a table is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum TableKind {
    /// A dataset folder (`trajectories.parquet` + `manifest.json`), checked as [`read_dataset`]
    /// checks it.
    Folder,
    /// A Parquet part, checked against the SHA-256 of its `_NAME.manifest.json` where it has one.
    Part,
}

#[derive(Debug, Clone)]
enum Location {
    Local(PathBuf),
    /// The remote and the table's path relative to its prefix.
    Remote(Arc<Remote>, String),
}

/// One table of a dataset, read on demand: what [`list_dataset_tables`] finds, so that readers
/// that stream a dataset (`ppt train`) hold one table at a time.
#[derive(Debug, Clone)]
pub struct TableRef {
    kind: TableKind,
    at: Location,
    /// A part's `_NAME.manifest.json` exists.
    has_manifest: bool,
}

impl TableRef {
    /// The folder, file or URI, for messages.
    pub fn name(&self) -> String {
        match &self.at {
            Location::Local(p) => p.display().to_string(),
            Location::Remote(r, rel) => r.uri(rel),
        }
    }

    /// Reads and checks the table.
    pub fn read(&self) -> Result<TrajectoryTable, DatasetError> {
        Ok(self.read_with_manifest()?.1)
    }

    /// Reads and checks the table, with the manifest of a dataset folder.
    pub fn read_with_manifest(&self) -> Result<(Option<Manifest>, TrajectoryTable), DatasetError> {
        match &self.at {
            Location::Local(path) => read_local(self.kind, path),
            Location::Remote(remote, rel) => {
                let dir =
                    tempfile::tempdir().map_err(|e| DatasetError::io(std::env::temp_dir(), e))?;
                let (files, local) = match self.kind {
                    TableKind::Folder => {
                        let files = [MANIFEST_FILE, TABLE_FILE]
                            .iter()
                            .map(|f| join_rel(rel, f))
                            .collect::<Vec<_>>();
                        (files, dir.path().to_path_buf())
                    }
                    TableKind::Part => {
                        let mut files = vec![rel.clone()];
                        if self.has_manifest {
                            files.push(part_manifest_rel(rel));
                        }
                        let name = rel.rsplit('/').next().unwrap_or(rel);
                        (files, dir.path().join(name))
                    }
                };
                remote.download(&files, dir.path())?;
                read_local(self.kind, &local).map_err(|source| DatasetError::Remote {
                    uri: remote.uri(rel),
                    source: Box::new(source),
                })
            }
        }
    }
}

fn read_local(
    kind: TableKind,
    path: &Path,
) -> Result<(Option<Manifest>, TrajectoryTable), DatasetError> {
    match kind {
        TableKind::Folder => {
            let (m, t) = read_dataset(path)?;
            Ok((Some(m), t))
        }
        TableKind::Part => {
            let name = path
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            check_part_manifest(path, &name)?;
            Ok((None, read_parquet(path)?))
        }
    }
}

fn join_rel(dir: &str, name: &str) -> String {
    if dir.is_empty() {
        name.to_string()
    } else {
        format!("{dir}/{name}")
    }
}

/// `dir/_stem.manifest.json` of a part `dir/stem.parquet`.
fn part_manifest_rel(rel: &str) -> String {
    let (dir, name) = rel.rsplit_once('/').unwrap_or(("", rel));
    let stem = name.strip_suffix(".parquet").unwrap_or(name);
    join_rel(dir, &format!("_{stem}.manifest.json"))
}

/// Reads every table of the dataset at `root` (any layout of the module docs, a path or an
/// `s3://` URI) into one table.
///
/// Each dataset folder is checked as [`read_dataset`] checks it (schema version, SHA-256, counts),
/// each Hive part against the SHA-256 of its `_part-N.manifest.json` when it has one. A track split
/// over several tables (a log recorded into several shards) stays split here: callers that need
/// whole tracks merge them ([`TrajectoryTable::merge_split_tracks`]).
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

/// Lists the tables of the dataset at `root` (any layout of the module docs; a path, or an
/// `s3://BUCKET/PREFIX` URI given as a path) in a stable order (by path), without reading them;
/// [`TableRef::read`] reads one.
///
/// Fails when `root` does not exist or holds no table.
pub fn list_dataset_tables(root: &Path) -> Result<(Vec<TableRef>, TreeReport), DatasetError> {
    let text = root.to_string_lossy();
    if is_uri(&text) {
        let remote = Arc::new(Remote::open(&text)?);
        return list_remote(remote);
    }
    if !root.exists() {
        return Err(DatasetError::io(
            root,
            std::io::Error::new(std::io::ErrorKind::NotFound, "no such dataset"),
        ));
    }
    let table = |kind, path: PathBuf, has_manifest| TableRef {
        kind,
        at: Location::Local(path),
        has_manifest,
    };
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
            return Ok((
                vec![table(TableKind::Folder, dir.to_path_buf(), true)],
                report,
            ));
        }
        let report = TreeReport {
            parts: 1,
            ..Default::default()
        };
        return Ok((
            vec![table(TableKind::Part, root.to_path_buf(), true)],
            report,
        ));
    }
    if !root.is_dir() {
        return Err(DatasetError::Argument(format!(
            "{} is not a dataset (a folder with {TABLE_FILE} and {MANIFEST_FILE}, a folder of \
             shard_NNNNN folders, a source=S/log=L/part-N.parquet tree, or one .parquet table)",
            root.display()
        )));
    }
    let mut files = Vec::new();
    list_local(root, "", &mut files)?;
    let (planned, report) = plan(
        &files,
        &root.display().to_string(),
        root.join("_commits").is_dir(),
    )?;
    let tables = planned
        .into_iter()
        .map(|(kind, rel, has_manifest)| {
            let path = if rel.is_empty() {
                root.to_path_buf()
            } else {
                root.join(&rel)
            };
            table(kind, path, has_manifest)
        })
        .collect();
    Ok((tables, report))
}

fn list_remote(remote: Arc<Remote>) -> Result<(Vec<TableRef>, TreeReport), DatasetError> {
    let files = remote.list()?;
    if files.is_empty() {
        return Err(DatasetError::Object {
            uri: remote.uri(""),
            problem: "no such dataset: no object under this prefix".into(),
        });
    }
    let (planned, report) = plan(&files, &remote.uri(""), false)?;
    let tables = planned
        .into_iter()
        .map(|(kind, rel, has_manifest)| TableRef {
            kind,
            at: Location::Remote(Arc::clone(&remote), rel),
            has_manifest,
        })
        .collect();
    Ok((tables, report))
}

/// Every file under `dir` as a '/'-separated path relative to the root, skipping hidden
/// folders (open shards, staging) except the root's `_commits`.
fn list_local(dir: &Path, rel: &str, out: &mut Vec<String>) -> Result<(), DatasetError> {
    for entry in std::fs::read_dir(dir).map_err(|e| DatasetError::io(dir, e))? {
        let entry = entry.map_err(|e| DatasetError::io(dir, e))?;
        let Some(name) = entry.file_name().to_str().map(str::to_string) else {
            continue;
        };
        let path = entry.path();
        let child = join_rel(rel, &name);
        if path.is_dir() {
            if hidden(&name) && !(rel.is_empty() && name == "_commits") {
                continue;
            }
            list_local(&path, &child, out)?;
        } else {
            out.push(child);
        }
    }
    Ok(())
}

fn hidden(name: &str) -> bool {
    name.starts_with('.') || name.starts_with('_')
}

/// A table [`plan`] picked: its kind, the path of the folder or part relative to the root, and
/// whether a part has its manifest.
pub(crate) type Planned = (TableKind, String, bool);

/// The tables among `files` (paths relative to the dataset root, '/'-separated), by the rules
/// of the module docs, ordered by path: (kind, path of the folder or part, whether a part has
/// its manifest). `root` names the dataset in errors; with `has_commits_folder` (or any file
/// under `_commits/`) partitions need their commit record.
pub(crate) fn plan(
    files: &[String],
    root: &str,
    has_commits_folder: bool,
) -> Result<(Vec<Planned>, TreeReport), DatasetError> {
    let set: BTreeSet<&str> = files.iter().map(String::as_str).collect();
    let parent = |f: &str| f.rsplit_once('/').map_or("", |(d, _)| d).to_string();
    let shown = |rel: &str| !rel.split('/').any(hidden);
    // Dataset folders: a manifest and a table side by side, not inside another folder.
    let mut folders: Vec<String> = set
        .iter()
        .filter(|f| f.rsplit('/').next() == Some(TABLE_FILE))
        .map(|f| parent(f))
        .filter(|d| set.contains(join_rel(d, MANIFEST_FILE).as_str()))
        .filter(|d| d.is_empty() || shown(d))
        .collect();
    folders.sort();
    let within = |f: &str, d: &str| d.is_empty() || f.starts_with(&format!("{d}/"));
    let folders: Vec<String> = folders
        .iter()
        .filter(|d| !folders.iter().any(|o| o != *d && within(d, o)))
        .cloned()
        .collect();
    let commits = has_commits_folder || set.iter().any(|f| f.starts_with("_commits/"));
    let mut report = TreeReport::default();
    let mut uncommitted: BTreeSet<String> = BTreeSet::new();
    let mut tables: Vec<(Vec<String>, Planned)> = Vec::new();
    for d in &folders {
        report.folders += 1;
        let key = d.split('/').map(str::to_string).collect();
        tables.push((key, (TableKind::Folder, d.clone(), true)));
    }
    for f in &set {
        if !f.ends_with(".parquet") || !shown(f) || folders.iter().any(|d| within(f, d)) {
            continue;
        }
        if commits {
            if let Some((dir, source, log)) = hive_partition(f) {
                if !set.contains(format!("_commits/{source}/{log}.json").as_str()) {
                    if uncommitted.insert(dir.clone()) {
                        tracing::warn!(
                            "{root}/{dir}: no commit record under _commits; skipped as not committed"
                        );
                    }
                    continue;
                }
            }
        }
        report.parts += 1;
        let has_manifest = set.contains(part_manifest_rel(f).as_str());
        let key = f.split('/').map(str::to_string).collect();
        tables.push((key, (TableKind::Part, f.to_string(), has_manifest)));
    }
    tables.sort_by(|a, b| a.0.cmp(&b.0));
    report.uncommitted_partitions = uncommitted.into_iter().map(PathBuf::from).collect();
    if report.tables() == 0 && !report.uncommitted_partitions.is_empty() {
        return Err(DatasetError::Argument(format!(
            "{root} holds no committed table: its {} partitions have no commit record in _commits",
            report.uncommitted_partitions.len()
        )));
    }
    if report.tables() == 0 {
        return Err(DatasetError::Argument(format!(
            "{root} holds no trajectory table: expected {TABLE_FILE} with {MANIFEST_FILE}, \
             shard_NNNNN folders, or source=S/log=L/part-N.parquet files"
        )));
    }
    Ok((tables.into_iter().map(|(_, t)| t).collect(), report))
}

/// The nearest Hive partition `.../source=S/log=L` holding the file `f`: (its path, S, L).
fn hive_partition(f: &str) -> Option<(String, String, String)> {
    let parts: Vec<&str> = f.split('/').collect();
    let dirs = parts.get(..parts.len().saturating_sub(1))?;
    for i in (1..dirs.len()).rev() {
        let (Some(s), Some(l)) = (dirs.get(i - 1), dirs.get(i)) else {
            continue;
        };
        if let (Some(source), Some(log)) = (s.strip_prefix("source="), l.strip_prefix("log=")) {
            return Some((dirs[..=i].join("/"), source.to_string(), log.to_string()));
        }
    }
    None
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

    pub(super) fn table(log: &str, id: i64) -> TrajectoryTable {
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

#[cfg(test)]
mod remote_tests {
    use super::tests::table;
    use super::*;
    use crate::{write_dataset, write_parquet, Provenance};
    use object_store::memory::InMemory;
    use object_store::{ObjectStoreExt, PutPayload};

    /// Uploads every file under `dir` to `store` under `prefix`.
    fn upload(store: &InMemory, dir: &Path, prefix: &str) {
        let mut files = Vec::new();
        list_all(dir, "", &mut files);
        let rt = tokio::runtime::Builder::new_current_thread()
            .build()
            .unwrap();
        for rel in files {
            let bytes = std::fs::read(dir.join(&rel)).unwrap();
            let key = object_store::path::Path::from(format!("{prefix}/{rel}"));
            rt.block_on(store.put(&key, PutPayload::from(bytes)))
                .unwrap();
        }
    }

    fn list_all(dir: &Path, rel: &str, out: &mut Vec<String>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let e = e.unwrap();
            let name = e.file_name().to_string_lossy().into_owned();
            let child = join_rel(rel, &name);
            if e.path().is_dir() {
                list_all(&e.path(), &child, out);
            } else {
                out.push(child);
            }
        }
    }

    #[test]
    fn an_object_store_tree_reads_as_the_same_tree_on_disk() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().join("ds");
        for (i, id) in [(0, 1), (1, 2)] {
            let d = root.join(format!("shards/shard_{i:05}"));
            write_dataset(&d, &table("a", id), Provenance::default(), None).unwrap();
        }
        std::fs::create_dir_all(root.join("shards/.open-shard_00002")).unwrap();
        std::fs::write(root.join("shards/.open-shard_00002/x.parquet"), b"junk").unwrap();
        for log in ["b", "c"] {
            let p = root.join(format!("source=s/log={log}"));
            std::fs::create_dir_all(&p).unwrap();
            write_parquet(&p.join("part-00000.parquet"), &table(log, 3)).unwrap();
        }
        std::fs::create_dir_all(root.join("_commits/s")).unwrap();
        std::fs::write(root.join("_commits/s/b.json"), "{}").unwrap();
        let (local, local_report) = read_dataset_tree(&root).unwrap();
        assert_eq!(local_report.tables(), 3);
        assert_eq!(
            local_report.uncommitted_partitions,
            [PathBuf::from("source=s/log=c")]
        );

        let store = Arc::new(InMemory::new());
        upload(&store, &root, "prefix/ds");
        let remote =
            Arc::new(Remote::with_store(store.clone(), "s3://bucket", "prefix/ds").unwrap());
        let (tables, report) = list_remote(remote).unwrap();
        assert_eq!(report, local_report);
        let names: Vec<String> = tables.iter().map(TableRef::name).collect();
        assert_eq!(
            names,
            [
                "s3://bucket/prefix/ds/shards/shard_00000",
                "s3://bucket/prefix/ds/shards/shard_00001",
                "s3://bucket/prefix/ds/source=s/log=b/part-00000.parquet",
            ]
        );
        let mut remote_table = TrajectoryTable::default();
        for t in &tables {
            remote_table.extend(t.read().unwrap());
        }
        assert_eq!(remote_table, local);

        // A damaged shard is an error naming its URI; an empty prefix says so.
        let rt = tokio::runtime::Builder::new_current_thread()
            .build()
            .unwrap();
        let key =
            object_store::path::Path::from("prefix/ds/shards/shard_00001/trajectories.parquet");
        rt.block_on(store.put(&key, PutPayload::from(b"PAR1 not a table".to_vec())))
            .unwrap();
        let e = tables[1].read().unwrap_err().to_string();
        assert!(
            e.starts_with("s3://bucket/prefix/ds/shards/shard_00001: "),
            "{e}"
        );
        let empty = Arc::new(Remote::with_store(store, "s3://bucket", "nothing").unwrap());
        let e = list_remote(empty).unwrap_err().to_string();
        assert!(
            e.contains("s3://bucket/nothing") && e.contains("no object"),
            "{e}"
        );
    }

    #[test]
    fn unsupported_schemes_and_a_missing_bucket_are_clear_errors() {
        let e = list_dataset_tables(Path::new("gs://b/x"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("gs:// is not supported"), "{e}");
        let e = list_dataset_tables(Path::new("s3:///x"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("no bucket"), "{e}");
    }
}
