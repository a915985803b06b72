//! A dataset on disk: a folder with `trajectories.parquet` and `manifest.json`.

use std::path::Path;

use crate::{read_parquet, write_parquet, DatasetError, Manifest, Provenance, TrajectoryTable};
use crate::{CleanReport, SCHEMA_VERSION};

/// File name of the table inside a dataset folder.
pub const TABLE_FILE: &str = "trajectories.parquet";
/// File name of the manifest inside a dataset folder.
pub const MANIFEST_FILE: &str = "manifest.json";

/// Writes a dataset folder (created if missing) and returns the manifest written with it.
pub fn write_dataset(
    dir: &Path,
    table: &TrajectoryTable,
    provenance: Provenance,
    cleaning: Option<CleanReport>,
) -> Result<Manifest, DatasetError> {
    std::fs::create_dir_all(dir).map_err(|e| DatasetError::io(dir, e))?;
    let path = dir.join(TABLE_FILE);
    write_parquet(&path, table)?;
    let manifest = Manifest {
        schema_version: SCHEMA_VERSION,
        provenance,
        rows: table.num_rows(),
        tracks: table.tracks.len(),
        logs: table.logs().len(),
        cleaning,
        table_sha256: Some(crate::sha256_file(&path)?),
    };
    manifest.write(&dir.join(MANIFEST_FILE))?;
    Ok(manifest)
}

/// Reads a dataset folder, checking the schema version first, the table file against the
/// manifest's SHA-256 (a damaged page would otherwise read as data), and that the counts match.
pub fn read_dataset(dir: &Path) -> Result<(Manifest, TrajectoryTable), DatasetError> {
    let manifest = Manifest::read(&dir.join(MANIFEST_FILE))?;
    let path = dir.join(TABLE_FILE);
    if let Some(want) = &manifest.table_sha256 {
        let got = crate::sha256_file(&path)?;
        if got != *want {
            return Err(DatasetError::Column {
                path,
                column: "*".into(),
                problem: format!(
                    "the file is damaged: its SHA-256 is {got}, the manifest's {want}"
                ),
            });
        }
    }
    let table = read_parquet(&path)?;
    if table.num_rows() != manifest.rows || table.tracks.len() != manifest.tracks {
        return Err(DatasetError::Column {
            path,
            column: "*".into(),
            problem: format!(
                "table has {} rows in {} tracks but the manifest says {} rows in {} tracks",
                table.num_rows(),
                table.tracks.len(),
                manifest.rows,
                manifest.tracks
            ),
        });
    }
    Ok((manifest, table))
}

/// Reads several datasets, each in any layout [`crate::read_dataset_tree`] reads (a dataset
/// folder, a folder of dataset folders, a Hive tree, one table), into one table (e.g. pseudo-labels of
/// several trackers), with the pieces of tracks split over several shards joined
/// ([`TrajectoryTable::merge_split_tracks`]).
pub fn read_datasets(dirs: &[std::path::PathBuf]) -> Result<TrajectoryTable, DatasetError> {
    let mut table = TrajectoryTable::default();
    for d in dirs {
        table.extend(crate::read_dataset_tree(d)?.0);
    }
    table.merge_split_tracks();
    Ok(table)
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_damaged_table_is_an_error_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        let table = TrajectoryTable {
            tracks: vec![Track {
                source: "s".into(),
                log: "l".into(),
                track_id: 1,
                class: ObjectClass::Car,
                states: (0..50)
                    .map(|i| state(i as f64 * 0.1, i as f64, 0.0))
                    .collect(),
            }],
        };
        let m = write_dataset(dir.path(), &table, Provenance::default(), None).unwrap();
        assert_eq!(m.table_sha256.as_deref().map(str::len), Some(64));
        assert_eq!(read_dataset(dir.path()).unwrap().1, table);
        let path = dir.path().join(TABLE_FILE);
        let mut bytes = std::fs::read(&path).unwrap();
        let mid = bytes.len() / 2;
        bytes[mid] ^= 0xff;
        std::fs::write(&path, bytes).unwrap();
        let e = read_dataset(dir.path()).unwrap_err().to_string();
        assert!(e.contains(TABLE_FILE) && e.contains("damaged"), "{e}");
    }

    use super::*;
    use crate::track::tests::state;
    use crate::Track;
    use ppt_geometry::ObjectClass;

    #[test]
    fn dataset_round_trip_and_count_check() {
        let dir = tempfile::tempdir().unwrap();
        let table = TrajectoryTable {
            tracks: vec![Track {
                source: "pc3t".into(),
                log: "0004".into(),
                track_id: 7,
                class: ObjectClass::Car,
                states: vec![state(0.0, 0.0, 0.0), state(0.1, 1.0, 0.0)],
            }],
        };
        let prov = Provenance {
            detector: "pointrcnn".into(),
            tracker: "pc3t".into(),
            ..Default::default()
        };
        let m = write_dataset(dir.path(), &table, prov.clone(), None).unwrap();
        assert_eq!((m.rows, m.tracks, m.logs), (2, 1, 1));
        let (m2, t2) = read_dataset(dir.path()).unwrap();
        assert_eq!(m2.provenance, prov);
        assert_eq!(t2, table);

        let mut wrong = m2.clone();
        wrong.rows = 5;
        wrong.write(&dir.path().join(MANIFEST_FILE)).unwrap();
        let msg = read_dataset(dir.path()).unwrap_err().to_string();
        assert!(msg.contains("5 rows"), "{msg}");
    }
}
