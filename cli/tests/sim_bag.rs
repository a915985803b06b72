//! `ppt sim` writes deterministic bags with the KITTI import's topics, readable by `rosbags`,
//! and the sample bag shipped in `bags/` is exactly what the documented command produces.

mod common;

use std::path::Path;

use ppt_rosbag::BagReader;

fn sim(out: &Path, seed: &str) {
    common::ppt(&[
        "sim",
        "--scenario",
        "urban",
        "--seconds",
        "5",
        "--seed",
        seed,
        "--agents",
        "20",
        "--out",
        out.to_str().unwrap(),
    ]);
}

fn mcap_bytes(bag: &Path) -> Vec<u8> {
    let reader = BagReader::open(bag).unwrap();
    reader
        .files()
        .iter()
        .flat_map(|f| std::fs::read(f).unwrap())
        .collect()
}

#[test]
fn same_seed_same_bytes_other_seed_other_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b, c) = (
        dir.path().join("a"),
        dir.path().join("b"),
        dir.path().join("c"),
    );
    sim(&a, "7");
    sim(&b, "7");
    sim(&c, "8");
    assert_eq!(mcap_bytes(&a), mcap_bytes(&b));
    assert_ne!(mcap_bytes(&a), mcap_bytes(&c));

    let reader = BagReader::open(&a).unwrap();
    let topics: Vec<String> = reader.topics().into_iter().map(|t| t.name).collect();
    for t in [
        "/tf",
        "/tf_static",
        "/detections",
        "/ground_truth",
        "/ground_truth/visibility",
        "/detections/pointrcnn_kitti",
        "/detections/lidar_good",
    ] {
        assert!(topics.iter().any(|x| x == t), "{t} missing from {topics:?}");
    }
    assert_eq!(reader.messages(&["/tf"]).count(), 50);
    if let Some(python) = common::python() {
        let json = common::interop_script(&python, "rosbags_read.py", &[&a]);
        let v: serde_json::Value = serde_json::from_str(&json).unwrap();
        assert_eq!(
            v["total"].as_u64(),
            Some(reader.messages(&[]).count() as u64)
        );
        // The visibility messages decode from the schema in the file alone.
        let vis = &v["topics"]["/ground_truth/visibility"];
        assert_eq!(vis["type"], "ppt_msgs/msg/GroundTruthVisibility");
        assert_eq!(vis["count"].as_u64(), Some(50));
    }
}

#[test]
fn unknown_scenario_and_detector_list_valid_names() {
    let dir = tempfile::tempdir().unwrap();
    let run = |args: &[&str]| {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_ppt"))
            .args(args)
            .output()
            .unwrap();
        assert!(!out.status.success());
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let out = dir.path().join("x");
    let err = run(&["sim", "--scenario", "moon", "--out", out.to_str().unwrap()]);
    assert!(
        err.contains("highway") && err.contains("intersection") && err.contains("urban"),
        "{err}"
    );
    let err = run(&[
        "sim",
        "--scenario",
        "urban",
        "--detectors",
        "x_ray",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(err.contains("x_ray") && err.contains("lidar_good"), "{err}");
}

#[test]
fn shipped_sample_is_what_the_documented_command_writes() {
    let sample = common::workspace_root().join("bags/sample_urban");
    let dir = tempfile::tempdir().unwrap();
    let fresh = dir.path().join("sample_urban");
    common::ppt(&[
        "sim",
        "--scenario",
        "intersection",
        "--seconds",
        "20",
        "--seed",
        "1",
        "--agents",
        "80",
        "--detectors",
        "lidar_good,lidar_medium,pointrcnn_kitti",
        "--default-detector",
        "lidar_good",
        "--out",
        fresh.to_str().unwrap(),
    ]);
    assert!(
        mcap_bytes(&sample) == mcap_bytes(&fresh),
        "bags/sample_urban is stale: regenerate it with the command in the README"
    );
}
