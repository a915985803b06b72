//! Outputs are never overwritten silently: commands that write a folder refuse one that
//! already holds something, before they read or write anything else.

use std::path::Path;

use anyhow::{bail, Context, Result};

/// Fails unless `path` is absent or an empty folder. `what` names the output in the error
/// (e.g. "--out").
pub fn ensure_fresh(path: &Path, what: &str) -> Result<()> {
    if path.exists() && !path.is_dir() {
        bail!(
            "{what} {} exists and is not a folder: nothing is overwritten; give another path",
            path.display()
        );
    }
    match std::fs::read_dir(path) {
        Ok(mut entries) => {
            if entries.next().is_some() {
                bail!(
                    "{what} {} already exists and is not empty: nothing is overwritten; remove it \
                     or give another path",
                    path.display()
                );
            }
            Ok(())
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(e).with_context(|| format!("reading {what} {}", path.display())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn absent_and_empty_folders_pass_the_rest_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        assert!(ensure_fresh(&dir.path().join("new"), "--out").is_ok());
        assert!(ensure_fresh(dir.path(), "--out").is_ok());
        std::fs::write(dir.path().join("x"), "1").unwrap();
        let e = ensure_fresh(dir.path(), "--out").unwrap_err().to_string();
        assert!(e.contains("not empty"), "{e}");
        let e = ensure_fresh(&dir.path().join("x"), "--out")
            .unwrap_err()
            .to_string();
        assert!(e.contains("not a folder"), "{e}");
    }
}
