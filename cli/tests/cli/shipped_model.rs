//! The model shipped in the binary (`models/forecaster_small`) is what
//! `scripts/train_default_model.sh` documents: its config records that training command, and
//! scoring it on the script's held-out simulated drive, regenerated here from its seed, gives
//! exactly the metrics stored beside it.

use crate::common;

use serde_json::Value;

fn json(text: &str) -> Value {
    serde_json::from_str(text).expect("json parses")
}

#[test]
fn shipped_model_matches_its_training_command_and_metrics() {
    let root = common::workspace_root();
    let script =
        std::fs::read_to_string(root.join("scripts/train_default_model.sh")).expect("script");
    let config = json(ppt_forecast::SHIPPED_CONFIG);
    // The training command of the script, flag for flag, is the one recorded in the config.
    let train_line = script
        .lines()
        .find(|l| l.contains("\"$PPT\" train"))
        .expect("a train line in the script");
    let flag = |name: &str| -> String {
        let mut it = train_line.split_whitespace();
        it.by_ref().find(|w| *w == name);
        it.next().unwrap_or_default().to_string()
    };
    assert_eq!(flag("--size"), "small");
    assert_eq!(config["train"]["epochs"].to_string(), flag("--epochs"));
    assert_eq!(config["train"]["seed"].to_string(), flag("--seed"));
    assert_eq!(config["init"], Value::Null);
    assert_eq!(config["labeled_fraction"], 1.0);
    // Trained on the script's 12 simulated pseudo-label datasets, nothing else.
    let data = config["data"].as_array().expect("data list");
    assert_eq!(data.len(), 12, "{data:?}");
    assert!(data.iter().all(|d| d
        .as_str()
        .is_some_and(|d| d.contains("lidar_good") || d.contains("lidar_medium"))));

    // The held-out drive, as the script makes it.
    let dir = tempfile::tempdir().expect("tempdir");
    let bag = dir.path().join("heldout.bag");
    let run = dir.path().join("heldout");
    let (bag_s, run_s) = (bag.to_str().expect("utf-8"), run.to_str().expect("utf-8"));
    common::ppt(&[
        "sim",
        "--scenario",
        "intersection",
        "--seconds",
        "30",
        "--seed",
        "99",
        "--detectors",
        "lidar_good",
        "--default-detector",
        "lidar_good",
        "--out",
        bag_s,
    ]);
    common::ppt(&[
        "run",
        bag_s,
        "--out",
        run_s,
        "--detector",
        "lidar_good",
        "--model",
        "cv",
        "--shard-seconds",
        "3600",
    ]);
    let shard = run.join("dataset");
    let out = dir.path().join("metrics.json");
    common::ppt(&[
        "eval",
        "forecast",
        "--model",
        "default",
        "--data",
        shard.to_str().expect("utf-8"),
        "--json",
        out.to_str().expect("utf-8"),
    ]);
    let got = json(&std::fs::read_to_string(&out).expect("metrics written"));
    let want = json(ppt_forecast::SHIPPED_METRICS);
    let (g, w) = (&got["overall"], &want["overall"]);
    assert_eq!(g["count"], w["count"], "targets");
    for key in [
        "min_ade",
        "min_fde",
        "brier_min_fde",
        "diversity",
        "top_probability",
    ] {
        let (a, b) = (
            g[key].as_f64().expect("number"),
            w[key].as_f64().expect("number"),
        );
        assert!((a - b).abs() < 1e-4, "{key}: {a} here, {b} shipped");
    }
}
