//! `ppt experiment` end to end on tiny simulated studies: the report, plots and JSON are
//! written, every table has one value per seed, and the numbers are finite and plausible.

use crate::common;

use serde_json::Value;

const TINY: &str = r#"
name = "tiny"
kind = "KIND"
seeds = [1, 2, 3]
e2e_source = "lidar_good+ab3dmot"

[sim]
scenarios = ["urban"]
train_worlds = 1
val_worlds = 1
seconds = 20.0
agents = 30
detectors = ["lidar_good", "radar_noisy"]
trackers = ["ab3dmot"]
label_range_m = 50.0

[forecast]
hz = 2.0
past_steps = 4
future_steps = 6
d_model = 16
modes = 6
epochs = 1
finetune_epochs = 1
lr = 1e-3
finetune_lr_scale = 0.1
batch_scenes = 16
patience = 2
stride = 1
"#;

fn run(kind: &str) -> Value {
    let dir = tempfile::tempdir().expect("tempdir");
    let cfg = dir.path().join("tiny.toml");
    std::fs::write(&cfg, TINY.replace("KIND", kind)).expect("write config");
    let out = dir.path().join("out");
    common::ppt(&[
        "experiment",
        cfg.to_str().expect("utf-8 path"),
        "--out",
        out.to_str().expect("utf-8 path"),
    ]);
    let report = std::fs::read_to_string(out.join("report.md")).expect("report.md");
    assert!(
        report.contains("# tiny") && report.contains("over 3 seeds"),
        "{report}"
    );
    assert!(out.join("table1.png").is_file());
    serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).expect("json"))
        .expect("results.json parses")
}

fn cell_values(json: &Value, table: usize, row: &str, col: usize) -> Vec<f64> {
    let t = &json["tables"][table];
    let rows = t["rows"].as_array().expect("rows");
    let r = rows
        .iter()
        .position(|x| x == row)
        .unwrap_or_else(|| panic!("row {row} in {t}"));
    t["cells"][r][col]["values"]
        .as_array()
        .expect("values")
        .iter()
        .map(|v| v.as_f64().expect("finite value"))
        .collect()
}

#[test]
fn quality_study_ranks_a_good_lidar_above_a_noisy_radar() {
    let json = run("quality");
    // Column 3: miss rate with a missing pseudo-label counted as a miss (defined for every
    // source, even one that covers no target).
    let good = cell_values(&json, 0, "lidar_good+ab3dmot", 3);
    let radar = cell_values(&json, 0, "radar_noisy+ab3dmot", 3);
    assert_eq!(good.len(), 3);
    for (g, r) in good.iter().zip(&radar) {
        assert!(g <= r, "good {good:?} radar {radar:?}");
    }
    assert!(
        good.iter().sum::<f64>() < radar.iter().sum::<f64>(),
        "good {good:?} radar {radar:?}"
    );
}

#[test]
fn e2e_study_reports_map_f_for_every_model() {
    let json = run("e2e");
    for row in [
        "trained on labels, tracked pasts",
        "trained on pseudo-labels only, tracked pasts",
        "constant velocity, tracked pasts",
        "trained on labels, ground-truth pasts (upper bound)",
    ] {
        let map = cell_values(&json, 0, row, 0);
        assert_eq!(map.len(), 3);
        assert!(
            map.iter().all(|v| (0.0..=1.0).contains(v)),
            "{row}: {map:?}"
        );
    }
}
