//! Test-only helpers shared by every crate's integration tests, so that finding the interop
//! Python (and deciding whether a missing one skips or fails) has one definition.

#![deny(missing_docs)]

use std::path::PathBuf;
use std::process::Command;

/// The workspace root (this crate lives in `<root>/testkit`).
pub fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(PathBuf::from)
        .unwrap_or_default()
}

/// Whether a missing prerequisite must fail the test: under CI (`CI` set) nothing may skip.
pub fn required() -> bool {
    std::env::var_os("CI").is_some()
}

/// A Python script of the interop tests (`testkit/python/NAME`), shared by every crate's tests.
pub fn interop_script(name: &str) -> PathBuf {
    workspace_root().join("testkit/python").join(name)
}

/// Skips (prints why and returns `None`) or, under CI, fails.
fn skip<T>(why: String) -> Option<T> {
    assert!(!required(), "{why} (CI is set, so this is a failure)");
    eprintln!("SKIP: {why}");
    None
}

/// The Python interpreter of the interop tests, `$PPT_PYTHON` or `<root>/.venv/bin/python`
/// (`scripts/test` creates it from `testkit/python/requirements*.txt`), provided it can import
/// every module of `modules`. Otherwise the test is skipped with a message, or fails under CI.
pub fn interop_python(modules: &[&str]) -> Option<PathBuf> {
    let candidate = std::env::var_os("PPT_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace_root().join(".venv/bin/python"));
    if !candidate.exists() {
        return skip(format!(
            "no interop Python at {} (set PPT_PYTHON or run scripts/test, which creates .venv)",
            candidate.display()
        ));
    }
    if !modules.is_empty() {
        let imports = format!("import {}", modules.join(", "));
        let ok = Command::new(&candidate)
            .args(["-c", &imports])
            .status()
            .is_ok_and(|s| s.success());
        if !ok {
            return skip(format!(
                "{} cannot `{imports}` (see testkit/python/requirements*.txt)",
                candidate.display()
            ));
        }
    }
    Some(candidate)
}
