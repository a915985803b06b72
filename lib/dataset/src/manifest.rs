use std::io::Read;
use std::path::Path;

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::{CleanReport, DatasetError};

/// Version of the table layout and manifest. Bump it whenever a column or field changes meaning,
/// so that an old dataset fails loudly instead of being misread.
pub const SCHEMA_VERSION: u32 = 1;

/// Where the rows of a dataset came from, so that a pseudo-label run can be reproduced and two
/// datasets compared.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// Detector that produced the boxes (e.g. `pointrcnn`), or `ground-truth`.
    pub detector: String,
    /// Tracker that associated them (e.g. `ppt-tracker`, `pc3t`), or `ground-truth`.
    pub tracker: String,
    /// Hash of the tracker's configuration, empty when not applicable.
    pub tracker_config_hash: String,
    /// The bag or dataset folder the rows were made from.
    pub source_bag: String,
    /// SHA-256 of `source_bag` when it is a file, empty otherwise.
    pub source_bag_sha256: String,
    /// Version of the software that wrote the dataset.
    pub software_version: String,
}

/// The JSON file beside the table: schema version, provenance and counts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Layout version; readers refuse other versions.
    pub schema_version: u32,
    /// Where the rows came from.
    pub provenance: Provenance,
    /// Number of rows (states) in the table.
    pub rows: usize,
    /// Number of tracks in the table.
    pub tracks: usize,
    /// Number of distinct logs.
    pub logs: usize,
    /// What cleaning removed before writing, when cleaning ran.
    #[serde(default)]
    pub cleaning: Option<CleanReport>,
    /// SHA-256 of the table file as written, checked on every read (absent in datasets written
    /// before it existed, which are read unchecked).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub table_sha256: Option<String>,
}

impl Manifest {
    /// Reads and version-checks a manifest file.
    pub fn read(path: &Path) -> Result<Self, DatasetError> {
        let text = std::fs::read_to_string(path).map_err(|e| DatasetError::io(path, e))?;
        let value: serde_json::Value =
            serde_json::from_str(&text).map_err(|source| DatasetError::Manifest {
                path: path.to_path_buf(),
                source,
            })?;
        // Check the version before the shape, so a future layout reports its version, not a field.
        let found = value
            .get("schema_version")
            .and_then(|v| v.as_u64())
            .unwrap_or(0) as u32;
        if found != SCHEMA_VERSION {
            return Err(DatasetError::SchemaVersion {
                path: path.to_path_buf(),
                found,
                expected: SCHEMA_VERSION,
            });
        }
        serde_json::from_value(value).map_err(|source| DatasetError::Manifest {
            path: path.to_path_buf(),
            source,
        })
    }

    /// Writes the manifest as pretty JSON.
    pub fn write(&self, path: &Path) -> Result<(), DatasetError> {
        let text = serde_json::to_string_pretty(self).map_err(|source| DatasetError::Manifest {
            path: path.to_path_buf(),
            source,
        })?;
        std::fs::write(path, text + "\n").map_err(|e| DatasetError::io(path, e))
    }
}

/// SHA-256 of a file as lower-case hex, for `Provenance::source_bag_sha256`.
pub fn sha256_file(path: &Path) -> Result<String, DatasetError> {
    let mut file = std::fs::File::open(path).map_err(|e| DatasetError::io(path, e))?;
    let mut hasher = Sha256::new();
    let mut buf = vec![0u8; 1 << 16];
    loop {
        let n = file.read(&mut buf).map_err(|e| DatasetError::io(path, e))?;
        if n == 0 {
            break;
        }
        hasher.update(buf.get(..n).unwrap_or_default());
    }
    Ok(hasher
        .finalize()
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sha256_of_known_content() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("abc");
        std::fs::write(&p, b"abc").unwrap();
        assert_eq!(
            sha256_file(&p).unwrap(),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }

    #[test]
    fn other_schema_version_is_refused_with_both_versions_named() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("manifest.json");
        std::fs::write(&p, r#"{"schema_version": 99, "rows": 0}"#).unwrap();
        let err = Manifest::read(&p).unwrap_err();
        let msg = err.to_string();
        assert!(
            matches!(err, DatasetError::SchemaVersion { found: 99, .. }),
            "{msg}"
        );
        assert!(
            msg.contains("99") && msg.contains(&SCHEMA_VERSION.to_string()),
            "{msg}"
        );
    }
}
