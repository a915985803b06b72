use std::fmt;
use std::path::PathBuf;

/// Why a KITTI file could not be used at all.
#[derive(Debug, thiserror::Error)]
pub enum KittiError {
    /// The file is missing or unreadable.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The error reading it.
        #[source]
        source: std::io::Error,
    },
    /// A required entry (e.g. `Tr_velo_cam` in a calib file) is absent or malformed.
    #[error("{path}: {what}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is missing or wrong.
        what: String,
    },
}

impl KittiError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            source,
        }
    }

    pub(crate) fn invalid(path: impl Into<PathBuf>, what: impl Into<String>) -> Self {
        Self::Invalid {
            path: path.into(),
            what: what.into(),
        }
    }
}

/// A line that was skipped while parsing, with the reason; reported as `file:line: reason`.
#[derive(Debug, Clone, PartialEq)]
pub struct SkippedLine {
    /// The file the line is in.
    pub path: PathBuf,
    /// 1-based line number.
    pub line: usize,
    /// Why the line could not be parsed.
    pub reason: String,
}

impl fmt::Display for SkippedLine {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}: {}", self.path.display(), self.line, self.reason)
    }
}

/// Items parsed from a line-oriented file, together with the lines that were skipped.
///
/// Bad lines never abort a whole file: the caller decides how loudly to report them.
#[derive(Debug, Clone, PartialEq)]
pub struct Parsed<T> {
    /// One item per line that parsed, in file order.
    pub items: Vec<T>,
    /// The lines that did not.
    pub skipped: Vec<SkippedLine>,
}

impl<T> Default for Parsed<T> {
    fn default() -> Self {
        Self {
            items: Vec::new(),
            skipped: Vec::new(),
        }
    }
}

/// Reads a whole file, mapping the error to one that names it.
pub(crate) fn read_file(path: &std::path::Path) -> Result<String, KittiError> {
    std::fs::read_to_string(path).map_err(|e| KittiError::io(path, e))
}

/// Parses whitespace- or comma-separated finite numbers, naming the first bad column.
pub(crate) fn parse_numbers(fields: &[&str]) -> Result<Vec<f64>, String> {
    fields
        .iter()
        .enumerate()
        .map(|(i, s)| match s.trim().parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            Ok(v) => Err(format!("column {}: non-finite value {v}", i + 1)),
            Err(_) => Err(format!("column {}: not a number: {s:?}", i + 1)),
        })
        .collect()
}
