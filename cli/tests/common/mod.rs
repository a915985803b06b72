//! Helpers shared by the integration tests of the `ppt` binary: where the binary, the shared data and
//! the interop Python live.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The workspace root (the folder holding `Cargo.toml` with `[workspace]`).
pub fn workspace_root() -> PathBuf {
    ppt_testkit::workspace_root()
}

/// `../shared/data/kitti` beside the workspace, or `None` (with a printed SKIP) where absent.
pub fn kitti_data() -> Option<PathBuf> {
    let path = workspace_root().join("../shared/data/kitti");
    if path.join("oxts").is_dir() {
        Some(path)
    } else {
        eprintln!("SKIP: KITTI data not found at {}", path.display());
        None
    }
}

/// The Python interpreter with the interop packages ([`ppt_testkit::interop_python`]).
pub fn python() -> Option<PathBuf> {
    ppt_testkit::interop_python(&[])
}

/// Runs the `ppt` binary with `args`, asserting success, and returns its output.
pub fn ppt(args: &[&str]) -> Output {
    let out = Command::new(env!("CARGO_BIN_EXE_ppt"))
        .args(args)
        .output()
        .expect("run ppt");
    assert!(
        out.status.success(),
        "ppt {args:?} failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Runs a script of `testkit/python` with the interop Python, asserting success; returns stdout.
pub fn interop_script(python: &Path, script: &str, args: &[&Path]) -> String {
    let out = Command::new(python)
        .arg(ppt_testkit::interop_script(script))
        .args(args)
        .output()
        .expect("run python");
    assert!(
        out.status.success(),
        "{script} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("utf-8 output")
}

/// Every file under `dir` (path relative to it) with its bytes, sorted.
pub fn files_under(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push((
                    p.strip_prefix(dir).unwrap().display().to_string(),
                    std::fs::read(&p).unwrap(),
                ));
            }
        }
    }
    out.sort();
    out
}

/// Every entry (file or folder name) of every Hive partition `source=*/log=*/` of a dataset
/// folder a run wrote, with the partition's folder.
pub fn partition_entries(dataset: &Path) -> Vec<(PathBuf, String)> {
    let mut out = Vec::new();
    let list = |d: &Path| -> Vec<PathBuf> {
        let mut v: Vec<PathBuf> = std::fs::read_dir(d)
            .into_iter()
            .flatten()
            .filter_map(|e| e.ok().map(|e| e.path()))
            .collect();
        v.sort();
        v
    };
    for source in list(dataset) {
        for log in list(&source) {
            for entry in list(&log) {
                let name = entry
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default();
                out.push((log.clone(), name));
            }
        }
    }
    out
}

/// `ppt run BAG --out OUT --model cv EXTRA…` (constant velocity: the runs that feed dataset
/// tests need tracks, not forecasts); returns `OUT/dataset`.
pub fn run_cv(bag: &Path, out: &Path, extra: &[&str]) -> PathBuf {
    let mut args = vec![
        "run",
        bag.to_str().expect("utf-8 path"),
        "--out",
        out.to_str().expect("utf-8 path"),
        "--model",
        "cv",
    ];
    args.extend(extra);
    ppt(&args);
    out.join("dataset")
}
