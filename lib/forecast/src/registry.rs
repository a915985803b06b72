//! A model registry: the numbered versions of a forecaster that learns online (`ppt node
//! trainer`), which one is live, and why each became a version.
//!
//! ```text
//! MODELS/current                      the live version's name, e.g. `v0003` (replaced by rename)
//! MODELS/v0001/config.json            a model folder as `ppt train` writes it
//! MODELS/v0001/model.safetensors
//! MODELS/v0001/version.json           its record (VersionRecord)
//! MODELS/decisions.jsonl              one line per gate decision, accepted or not
//! ```
//!
//! A version is written under a hidden name and renamed into place whole, then `current` is
//! replaced by rename: a reader (the forecaster) sees the previous version or the new one, never
//! half of one, and a writer killed at any moment leaves the live version as it was. Versions are
//! never removed; `set_current` returns to any of them (rollback). A registry folder given as a
//! model (`--model MODELS`, the forecaster's `model` parameter) means its current version.

use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::ForecastError;

/// The file naming the live version.
pub const CURRENT_FILE: &str = "current";
/// A version's record inside its folder.
pub const VERSION_FILE: &str = "version.json";
/// The gate's decisions, one JSON object a line.
pub const DECISIONS_FILE: &str = "decisions.jsonl";

/// Why a version exists.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VersionRecord {
    /// Its number (1, 2, ...).
    pub version: u32,
    /// The version it was finetuned from (`None` for the first).
    pub parent: Option<u32>,
    /// Unix seconds when it was committed.
    pub created_unix_s: f64,
    /// Dataset tables (parts) it was trained on.
    pub trained_on: Vec<String>,
    /// Tables held back to score it, never trained on.
    pub held_out: Vec<String>,
    /// Its validation minADE6 on the held-out tables, metres (`None`: not scored, the first).
    pub min_ade: Option<f64>,
    /// The parent's on the same tables.
    pub parent_min_ade: Option<f64>,
    /// Free text: how it was made.
    pub note: String,
}

/// A model registry folder.
#[derive(Debug, Clone)]
pub struct Registry {
    root: PathBuf,
}

/// `vNNNN`.
pub fn version_name(n: u32) -> String {
    format!("v{n:04}")
}

fn parse_version(name: &str) -> Option<u32> {
    name.strip_prefix('v')
        .filter(|d| d.len() >= 4 && d.bytes().all(|b| b.is_ascii_digit()))?
        .parse()
        .ok()
}

impl Registry {
    /// Whether `dir` is a registry (it has a `current` file).
    pub fn is_registry(dir: &Path) -> bool {
        dir.join(CURRENT_FILE).is_file()
    }

    /// Opens an existing registry.
    pub fn open(root: &Path) -> Result<Self, ForecastError> {
        if !Self::is_registry(root) {
            return Err(ForecastError::Data(format!(
                "{} is not a model registry (no `{CURRENT_FILE}` file); start one with \
                 `ppt models init`",
                root.display()
            )));
        }
        Ok(Self {
            root: root.to_path_buf(),
        })
    }

    /// Starts a registry at `root` (created; it must hold no registry yet) whose version 1 is
    /// the model folder `model` (copied), live at once.
    pub fn init(root: &Path, model: &Path, note: &str) -> Result<Self, ForecastError> {
        if Self::is_registry(root) {
            return Err(ForecastError::Data(format!(
                "{} is already a model registry",
                root.display()
            )));
        }
        std::fs::create_dir_all(root).map_err(|e| ForecastError::io(root, e))?;
        let reg = Self {
            root: root.to_path_buf(),
        };
        let record = VersionRecord {
            version: 1,
            parent: None,
            created_unix_s: now_unix(),
            trained_on: Vec::new(),
            held_out: Vec::new(),
            min_ade: None,
            parent_min_ade: None,
            note: note.to_string(),
        };
        reg.commit(model, record)?;
        Ok(reg)
    }

    /// The folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// The live version's number and folder.
    pub fn current(&self) -> Result<(u32, PathBuf), ForecastError> {
        let path = self.root.join(CURRENT_FILE);
        let text = std::fs::read_to_string(&path).map_err(|e| ForecastError::io(&path, e))?;
        let name = text.trim();
        let n = parse_version(name).ok_or_else(|| {
            ForecastError::Data(format!(
                "{}: `{name}` is not a version name",
                path.display()
            ))
        })?;
        let dir = self.root.join(name);
        if !dir.is_dir() {
            return Err(ForecastError::Data(format!(
                "{}: version {name} does not exist",
                path.display()
            )));
        }
        Ok((n, dir))
    }

    /// Every version's record, oldest first.
    pub fn versions(&self) -> Result<Vec<VersionRecord>, ForecastError> {
        let mut out = Vec::new();
        for n in self.numbers()? {
            let path = self.root.join(version_name(n)).join(VERSION_FILE);
            let text = std::fs::read_to_string(&path).map_err(|e| ForecastError::io(&path, e))?;
            out.push(
                serde_json::from_str(&text)
                    .map_err(|source| ForecastError::Json { path, source })?,
            );
        }
        Ok(out)
    }

    fn numbers(&self) -> Result<Vec<u32>, ForecastError> {
        let mut out: Vec<u32> = std::fs::read_dir(&self.root)
            .map_err(|e| ForecastError::io(&self.root, e))?
            .filter_map(|e| e.ok())
            .filter(|e| e.path().is_dir())
            .filter_map(|e| parse_version(&e.file_name().to_string_lossy()))
            .collect();
        out.sort_unstable();
        Ok(out)
    }

    /// Adds the model folder `model` (copied) as the next version with `record` (its number is
    /// set here) and makes it live; returns its number.
    pub fn commit(&self, model: &Path, mut record: VersionRecord) -> Result<u32, ForecastError> {
        let n = self.numbers()?.last().copied().unwrap_or(0) + 1;
        record.version = n;
        let name = version_name(n);
        let tmp = self
            .root
            .join(format!(".{name}.tmp-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&tmp);
        std::fs::create_dir_all(&tmp).map_err(|e| ForecastError::io(&tmp, e))?;
        for file in [
            crate::checkpoint::CONFIG_FILE,
            crate::checkpoint::WEIGHTS_FILE,
        ] {
            let (from, to) = (model.join(file), tmp.join(file));
            std::fs::copy(&from, &to).map_err(|e| ForecastError::io(&from, e))?;
            sync(&to)?;
        }
        let text = serde_json::to_string_pretty(&record).map_err(|source| ForecastError::Json {
            path: tmp.join(VERSION_FILE),
            source,
        })?;
        write_synced(&tmp.join(VERSION_FILE), (text + "\n").as_bytes())?;
        let dir = self.root.join(&name);
        std::fs::rename(&tmp, &dir).map_err(|e| ForecastError::io(&dir, e))?;
        sync(&self.root)?;
        self.set_current(n)?;
        Ok(n)
    }

    /// Makes version `n` live (a rollback when it is older than the live one).
    pub fn set_current(&self, n: u32) -> Result<(), ForecastError> {
        let name = version_name(n);
        if !self.root.join(&name).join(VERSION_FILE).is_file() {
            return Err(ForecastError::Data(format!(
                "{}: no version {name}",
                self.root.display()
            )));
        }
        let tmp = self
            .root
            .join(format!(".{CURRENT_FILE}.tmp-{}", std::process::id()));
        write_synced(&tmp, format!("{name}\n").as_bytes())?;
        let path = self.root.join(CURRENT_FILE);
        std::fs::rename(&tmp, &path).map_err(|e| ForecastError::io(&path, e))?;
        sync(&self.root)
    }

    /// Appends one gate decision to `decisions.jsonl`.
    pub fn log_decision(&self, decision: &serde_json::Value) -> Result<(), ForecastError> {
        let path = self.root.join(DECISIONS_FILE);
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(|e| ForecastError::io(&path, e))?;
        writeln!(f, "{decision}").map_err(|e| ForecastError::io(&path, e))?;
        f.sync_all().map_err(|e| ForecastError::io(&path, e))
    }
}

/// Seconds since the Unix epoch.
pub fn now_unix() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

fn write_synced(path: &Path, bytes: &[u8]) -> Result<(), ForecastError> {
    let mut f = std::fs::File::create(path).map_err(|e| ForecastError::io(path, e))?;
    f.write_all(bytes).map_err(|e| ForecastError::io(path, e))?;
    f.sync_all().map_err(|e| ForecastError::io(path, e))
}

fn sync(path: &Path) -> Result<(), ForecastError> {
    std::fs::File::open(path)
        .and_then(|f| f.sync_all())
        .map_err(|e| ForecastError::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model_folder(dir: &Path) -> PathBuf {
        let (model, saved) = crate::choice::shipped_model().unwrap();
        let out = dir.join("m");
        crate::save_model(&out, &model, &saved).unwrap();
        out
    }

    #[test]
    fn versions_are_numbered_kept_and_rolled_back() {
        let dir = tempfile::tempdir().unwrap();
        let m = model_folder(dir.path());
        let root = dir.path().join("models");
        assert!(Registry::open(&root).is_err());
        let reg = Registry::init(&root, &m, "shipped").unwrap();
        assert!(Registry::init(&root, &m, "again").is_err());
        assert_eq!(reg.current().unwrap().0, 1);
        let rec = VersionRecord {
            version: 0,
            parent: Some(1),
            created_unix_s: now_unix(),
            trained_on: vec!["a".into()],
            held_out: vec!["b".into()],
            min_ade: Some(0.5),
            parent_min_ade: Some(0.6),
            note: "finetuned".into(),
        };
        assert_eq!(reg.commit(&m, rec.clone()).unwrap(), 2);
        let (n, live) = reg.current().unwrap();
        assert_eq!((n, live.clone()), (2, root.join("v0002")));
        assert!(crate::load_model(&live).is_ok());
        let versions = reg.versions().unwrap();
        assert_eq!(versions.len(), 2);
        // JSON keeps the time to about a microsecond, not to the last bit.
        assert!((versions[1].created_unix_s - rec.created_unix_s).abs() < 1e-5);
        assert_eq!(
            versions[1],
            VersionRecord {
                version: 2,
                created_unix_s: versions[1].created_unix_s,
                ..rec
            }
        );
        reg.set_current(1).unwrap();
        assert_eq!(reg.current().unwrap().0, 1);
        assert!(reg.set_current(7).is_err());
        assert_eq!(
            reg.current().unwrap().0,
            1,
            "a failed rollback changes nothing"
        );
        // A writer that died mid-commit leaves a hidden folder, which is not a version.
        std::fs::create_dir(root.join(".v0003.tmp-1")).unwrap();
        assert_eq!(reg.versions().unwrap().len(), 2);
        assert_eq!(reg.commit(&m, versions[0].clone()).unwrap(), 3);
    }
}
