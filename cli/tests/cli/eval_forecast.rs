//! `ppt eval forecast` on a small table of walkers: `--model cv` scores any windowing protocol
//! (`--hz`, `--past-steps`, `--future-steps`), a model folder keeps its own windows and refuses
//! other ones, and a model with NaN weights or a config that does not fit its weights is refused
//! with an error naming the file instead of scoring "0 targets"; classes a model forecasts as of
//! no known class are named.

use crate::common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use ppt_forecast::{save_model, Device, ForecastModel, ModelConfig, SampleConfig, SavedConfig};
use serde_json::Value;

/// Ten walkers over 30 s at 10 Hz, each on a gentle arc, starting and stopping at staggered
/// frames (so how many targets a protocol finds depends on its window lengths), written as a
/// dataset by `ppt dataset from-table`.
fn walkers(dir: &Path) -> PathBuf {
    let mut text = String::from("frame id x y\n");
    for id in 0..10u32 {
        let first = 7 * id;
        let last = 300 - 11 * id;
        let (speed, turn) = (0.9 + 0.07 * f64::from(id), 0.02 * (f64::from(id) - 4.5));
        let (mut x, mut y, mut heading) = (3.0 * f64::from(id), -2.0 * f64::from(id), 0.3);
        for frame in first..last {
            text.push_str(&format!("{frame} {id} {x:.3} {y:.3}\n"));
            heading += turn * 0.1;
            x += speed * 0.1 * heading.cos();
            y += speed * 0.1 * heading.sin();
        }
    }
    let table = dir.join("walkers.txt");
    std::fs::write(&table, text).expect("write table");
    let out = dir.join("walkers");
    common::ppt(&[
        "dataset",
        "from-table",
        table.to_str().expect("utf-8 path"),
        "--columns",
        "frame,id,x,y",
        "--hz",
        "10",
        "--out",
        out.to_str().expect("utf-8 path"),
    ]);
    out
}

/// `ppt eval forecast ARGS --json FILE`: the report and stderr.
fn eval(args: &[&str], json: &Path) -> (Value, String) {
    let mut all = vec![
        "eval",
        "forecast",
        "--json",
        json.to_str().expect("utf-8 path"),
    ];
    all.extend_from_slice(args);
    let out = common::ppt(&all);
    let report = serde_json::from_str(&std::fs::read_to_string(json).expect("json written"))
        .expect("json parses");
    (report, String::from_utf8_lossy(&out.stderr).into_owned())
}

/// Runs `ppt eval forecast ARGS`, asserting that it fails; returns stderr.
fn eval_fails(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_ppt"))
        .args(["eval", "forecast"])
        .args(args)
        .output()
        .expect("run ppt");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(
        !out.status.success(),
        "ppt eval forecast {args:?} succeeded:\n{}\n{stderr}",
        String::from_utf8_lossy(&out.stdout)
    );
    stderr
}

fn targets(report: &Value) -> u64 {
    report["overall"]["count"].as_u64().expect("target count")
}

/// An untrained small model with `ppt train`'s default windows (10 Hz, 20 + 30 steps).
fn model_folder(dir: &Path) -> PathBuf {
    let sample = SampleConfig::default();
    let cfg = ModelConfig {
        d_model: 16,
        ..ModelConfig::for_samples(&sample)
    };
    let model = ForecastModel::new(cfg, 1, &Device::Cpu).expect("build model");
    let out = dir.join("model");
    save_model(&out, &model, &SavedConfig::untrained(cfg, sample)).expect("save model");
    out
}

/// Overwrites the first value of `tensor` in a safetensors file (F32) with NaN.
fn poison_first_value(weights: &Path, tensor: &str) {
    let mut bytes = std::fs::read(weights).expect("read weights");
    let header_len = u64::from_le_bytes(bytes[..8].try_into().expect("8 bytes")) as usize;
    let header: Value = serde_json::from_slice(&bytes[8..8 + header_len]).expect("header");
    let begin = header[tensor]["data_offsets"][0]
        .as_u64()
        .unwrap_or_else(|| panic!("no tensor {tensor} in {header}")) as usize;
    let at = 8 + header_len + begin;
    bytes[at..at + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    std::fs::write(weights, bytes).expect("write weights");
}

#[test]
fn cv_scores_the_protocol_of_the_windowing_flags() {
    let dir = tempfile::tempdir().expect("tempdir");
    let data = walkers(dir.path());
    let data = data.to_str().expect("utf-8 path");

    let (default, stderr) = eval(
        &["--model", "cv", "--data", data],
        &dir.path().join("default.json"),
    );
    assert!(
        stderr.contains("windows: 20 past + 30 future steps at 10 Hz"),
        "{stderr}"
    );
    let (explicit, _) = eval(
        &[
            "--model",
            "cv",
            "--data",
            data,
            "--hz",
            "10",
            "--past-steps",
            "20",
            "--future-steps",
            "30",
        ],
        &dir.path().join("explicit.json"),
    );
    assert_eq!(explicit, default, "the defaults are ppt train's windows");

    let (coarse, stderr) = eval(
        &[
            "--model",
            "cv",
            "--data",
            data,
            "--hz",
            "2.5",
            "--past-steps",
            "8",
            "--future-steps",
            "12",
        ],
        &dir.path().join("coarse.json"),
    );
    assert!(
        stderr.contains("windows: 8 past + 12 future steps at 2.5 Hz (3.2 s + 4.8 s)"),
        "{stderr}"
    );
    let (n_default, n_coarse) = (targets(&default), targets(&coarse));
    assert!(n_default > 0 && n_coarse > 0, "{default} {coarse}");
    // 2.5 Hz has a quarter of the scene times of 10 Hz, and longer windows fit fewer tracks.
    assert!(n_coarse < n_default, "{n_coarse} vs {n_default}");
    let fde = |r: &Value| r["overall"]["min_fde"].as_f64().expect("minFDE");
    // 4.8 s ahead on arcs: constant velocity drifts further than 3 s ahead.
    assert!(fde(&coarse) > fde(&default), "{coarse} vs {default}");

    // Windows no protocol can have are refused, naming the flag.
    let stderr = eval_fails(&["--model", "cv", "--data", data, "--past-steps", "1"]);
    assert!(
        stderr.contains("--past-steps 1 must be in 2..=10000"),
        "{stderr}"
    );
    let stderr = eval_fails(&["--model", "cv", "--data", data, "--hz", "0"]);
    assert!(stderr.contains("--hz 0 must be a rate"), "{stderr}");
    let stderr = eval_fails(&["--model", "cv", "--data", data, "--future-steps", "0"]);
    assert!(stderr.contains("--future-steps 0 must be in"), "{stderr}");
}

#[test]
fn a_model_keeps_its_windows_and_bad_models_are_refused() {
    let dir = tempfile::tempdir().expect("tempdir");
    let data = walkers(dir.path());
    let data = data.to_str().expect("utf-8 path");
    let model = model_folder(dir.path());
    let model_arg = model.to_str().expect("utf-8 path");

    // Repeating the model's own windows is accepted; it scores what the default cv scores.
    let (own, own_stderr) = eval(
        &[
            "--model",
            model_arg,
            "--data",
            data,
            "--hz",
            "10",
            "--past-steps",
            "20",
        ],
        &dir.path().join("own.json"),
    );
    let (cv, _) = eval(
        &["--model", "cv", "--data", data],
        &dir.path().join("cv.json"),
    );
    assert_eq!(targets(&own), targets(&cv));

    // A model that forecasts the walkers' class as of no known class says so.
    assert!(
        !own_stderr.contains("forecast as of no known class"),
        "{own_stderr}"
    );
    let (m, saved) = ppt_forecast::load_model(&model).expect("load");
    let mut anchors = m.anchors().expect("anchors");
    anchors.own_class = [false; ppt_forecast::batch::NUM_CLASSES];
    anchors.own_class[ppt_geometry::ObjectClass::Unknown.label() as usize] = true;
    m.set_anchors(&anchors).expect("set anchors");
    let as_unknown = dir.path().join("as_unknown");
    save_model(&as_unknown, &m, &saved).expect("save");
    let (_, stderr) = eval(
        &[
            "--model",
            as_unknown.to_str().expect("utf-8"),
            "--data",
            data,
        ],
        &dir.path().join("unknown.json"),
    );
    assert!(
        stderr.contains(
            "forecast as of no known class (too few targets in the model's training data): \
             pedestrian"
        ),
        "{stderr}"
    );

    // Other windows are refused: the model carries its own.
    let stderr = eval_fails(&["--model", model_arg, "--data", data, "--past-steps", "8"]);
    assert!(
        stderr.contains("--past-steps 8 differs from model")
            && stderr.contains("'s 20")
            && stderr.contains("a model carries its own windows"),
        "{stderr}"
    );
    let stderr = eval_fails(&["--model", model_arg, "--data", data, "--hz", "2.5"]);
    assert!(stderr.contains("--hz 2.5 differs from model"), "{stderr}");

    // A config that does not fit its weights is refused at once, before allocating.
    let config = model.join("config.json");
    let original = std::fs::read_to_string(&config).expect("config");
    let mut v: Value = serde_json::from_str(&original).expect("config parses");
    v["model"]["past_steps"] = 100_000_000.into();
    v["sample"]["past_steps"] = 100_000_000.into();
    std::fs::write(&config, v.to_string()).expect("write config");
    let start = Instant::now();
    let stderr = eval_fails(&["--model", model_arg, "--data", data]);
    assert!(
        start.elapsed() < Duration::from_secs(5),
        "{:?}",
        start.elapsed()
    );
    assert!(
        stderr.contains("weights do not match the model config")
            && stderr.contains("past_steps 100000000"),
        "{stderr}"
    );
    std::fs::write(&config, original).expect("restore config");

    // NaN weights are refused, naming the file and the tensor.
    poison_first_value(&model.join("model.safetensors"), "decoder.att.q.weight");
    let stderr = eval_fails(&["--model", model_arg, "--data", data]);
    assert!(
        stderr.contains("model.safetensors: tensor `decoder.att.q.weight` has 1 non-finite"),
        "{stderr}"
    );
}
