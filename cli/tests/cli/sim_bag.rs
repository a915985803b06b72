//! `ppt sim` writes deterministic bags with the KITTI import's topics, readable by `rosbags`,
//! and the sample bag shipped in `bags/` is exactly what the documented command produces.

use crate::common;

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
        "bags/sample_urban is stale: regenerate it with the command in docs/design.md (The sample bag)"
    );
}

/// `ppt calibrate --gt` fits a simulated detector's scores into a profile that `ppt track
/// --detector FILE` then uses; calibrating again replaces only what it wrote; bad profiles are
/// refused with the file and key named.
#[test]
fn calibrate_writes_a_profile_the_tracker_reads() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("sim");
    sim(&bag, "7");
    let profile = dir.path().join("mine.toml");
    std::fs::write(&profile, "description = \"kept\"\n").unwrap();
    let calibrate = || {
        let out = common::ppt(&[
            "calibrate",
            "--gt",
            bag.to_str().unwrap(),
            "--detections-topic",
            "/detections/lidar_good",
            "--out",
            profile.to_str().unwrap(),
        ]);
        String::from_utf8(out.stdout).unwrap()
    };
    let printed = calibrate();
    assert!(
        printed.contains("car:") && printed.contains("ECE"),
        "{printed}"
    );
    let text = std::fs::read_to_string(&profile).unwrap();
    assert!(text.starts_with("description = \"kept\"\n"), "{text}");
    assert!(text.contains("[calibration.car]") && text.contains("method = \"logistic\""));
    // A second run rewrites its own part only: same text again.
    calibrate();
    assert_eq!(std::fs::read_to_string(&profile).unwrap(), text);
    let cal = ppt_tracking::DetectorCalibration::from_file(&profile).unwrap();
    // lidar_good scores its cars near 0.99: calibrated, a typical one is a likely true positive.
    let car = cal.for_class(ppt_geometry::ObjectClass::Car).unwrap();
    assert!(car.probability(0.95, Some(20.0)) > 0.9);
    assert!(car.probability(0.3, Some(20.0)) < 0.1);

    let tracked = dir.path().join("tracked");
    let out = common::ppt(&[
        "track",
        bag.to_str().unwrap(),
        "--out",
        tracked.to_str().unwrap(),
        "--detector",
        profile.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("no detector profile given"), "{err}");

    let fails = |profile: &str| {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_ppt"))
            .args(["track", bag.to_str().unwrap(), "--out"])
            .arg(dir.path().join("never"))
            .args(["--detector", profile])
            .output()
            .unwrap();
        assert!(!out.status.success(), "{profile}");
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let bad = dir.path().join("bad.toml");
    std::fs::write(
        &bad,
        "[calibration.car]\nmethod = \"isotonic\"\nscores = [0.0, 1.0]\nprobabilities = [0.9, 0.1]\n",
    )
    .unwrap();
    let err = fails(bad.to_str().unwrap());
    assert!(
        err.contains("bad.toml") && err.contains("calibration.car.probabilities"),
        "{err}"
    );
    let err = fails("/no/such/profile.toml");
    assert!(
        err.contains("unknown detector") && err.contains("lidar_good"),
        "{err}"
    );
}
