//! Faults a user or a broken disk produces (issue #16), each reproduced first: the command gives
//! a clear error or carries on, never a panic, a hang or silent loss.

use crate::common;

use std::process::{Command, Stdio};

/// Runs `ppt args` with stdout a pipe whose reader has already gone (`ppt ... | head -0`).
fn with_closed_stdout(args: &[&str]) -> std::process::Output {
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    Command::new(env!("CARGO_BIN_EXE_ppt"))
        .args(args)
        .stdout(Stdio::from(writer))
        .stderr(Stdio::piped())
        .output()
        .unwrap()
}

#[test]
fn a_closed_stdout_is_not_a_panic_and_the_work_is_finished() {
    let sample = common::workspace_root().join("bags/sample_urban");
    let out = with_closed_stdout(&["bag", "info", sample.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{:?}: {stderr}", out.status);
    assert!(!stderr.contains("panicked"), "{stderr}");

    // A command that prints while it writes: its output is complete although nobody read it.
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("t");
    let out = with_closed_stdout(&[
        "track",
        sample.to_str().unwrap(),
        "--out",
        bag.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{:?}: {stderr}", out.status);
    assert!(!stderr.contains("panicked"), "{stderr}");
    let tracks = ppt_rosbag::BagReader::open(&bag).unwrap();
    let n = tracks.messages(&["/tracks"]).count();
    assert_eq!(n, 200, "every frame of the sample tracked");
}
