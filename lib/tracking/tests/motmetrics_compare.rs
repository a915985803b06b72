//! The motmetrics-compatible accumulator against the Python `motmetrics` package on a random
//! case with plain distance matrices: MOTA, MOTP, switches, false positives and misses agree.
//!
//! Python is `$PPT_PYTHON` or `<workspace>/.venv/bin/python`; without it (or without motmetrics)
//! the test skips with a message, unless `CI` is set, where it fails.

use std::process::Command;

use ppt_tracking::assignment::CostMatrix;
use ppt_tracking::eval::MotAccumulator;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const SCRIPT: &str = r#"
import json, sys, math
import numpy as np
import motmetrics as mm
frames = json.load(open(sys.argv[1]))
acc = mm.MOTAccumulator(auto_id=True)
for f in frames:
    d = np.array([[np.nan if v is None else v for v in row] for row in f["d"]], dtype=float)
    d = d.reshape(len(f["o"]), len(f["h"]))
    acc.update(f["o"], f["h"], d)
mh = mm.metrics.create()
s = mh.compute(acc, metrics=["mota", "motp", "num_switches", "num_false_positives", "num_misses", "num_objects"], name="x")
print(json.dumps({k: float(s[k].iloc[0]) for k in s.columns}))
"#;

#[test]
fn agrees_with_python_motmetrics() {
    let Some(py) = ppt_testkit::interop_python(&["motmetrics"]) else {
        return;
    };
    // 6 objects and up to 7 hypotheses moving on a line with noise; ids of hypotheses swap now
    // and then, some objects vanish, some hypotheses are clutter.
    let mut rng = ChaCha8Rng::seed_from_u64(2024);
    let mut acc = MotAccumulator::new();
    let mut frames = Vec::new();
    let mut hyp_of: Vec<i64> = (0..6).map(|i| 100 + i).collect();
    for f in 0..60 {
        if rng.random_bool(0.1) {
            let a = rng.random_range(0..6);
            let b = rng.random_range(0..6);
            hyp_of.swap(a, b);
        }
        let oids: Vec<i64> = (0..6).filter(|_| rng.random_bool(0.85)).collect();
        let mut hyps: Vec<(i64, f64)> = Vec::new();
        for &o in &oids {
            if rng.random_bool(0.85) {
                let pos = o as f64 * 3.0 + f as f64 * 0.1 + rng.random_range(-0.8..0.8);
                hyps.push((hyp_of[o as usize], pos));
            }
        }
        if rng.random_bool(0.3) {
            hyps.push((200 + f, rng.random_range(0.0..18.0)));
        }
        let hids: Vec<i64> = hyps.iter().map(|h| h.0).collect();
        let d = CostMatrix::from_fn(oids.len(), hyps.len(), |i, j| {
            let opos = oids[i] as f64 * 3.0 + f as f64 * 0.1;
            let dist = (opos - hyps[j].1).abs();
            if dist < 1.0 {
                dist
            } else {
                f64::NAN
            }
        });
        acc.update(&oids, &hids, &d);
        let rows: Vec<Option<f64>> = (0..oids.len())
            .flat_map(|i| (0..hids.len()).map(move |j| (i, j)))
            .map(|(i, j)| d.get(i, j).filter(|v| v.is_finite()))
            .collect();
        frames.push(serde_json::json!({"o": oids, "h": hids, "d": [rows]}));
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("frames.json");
    std::fs::write(&path, serde_json::to_string(&frames).unwrap()).unwrap();
    let out = Command::new(&py)
        .args(["-c", SCRIPT])
        .arg(&path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let py: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let s = acc.summary();
    eprintln!("rust {s:?}\npython {py}");
    assert!(s.num_switches > 0 && s.num_false_positives > 0 && s.num_misses > 0);
    assert_eq!(s.num_objects as f64, py["num_objects"].as_f64().unwrap());
    assert_eq!(s.num_switches as f64, py["num_switches"].as_f64().unwrap());
    assert_eq!(
        s.num_false_positives as f64,
        py["num_false_positives"].as_f64().unwrap()
    );
    assert_eq!(s.num_misses as f64, py["num_misses"].as_f64().unwrap());
    assert!((s.mota() - py["mota"].as_f64().unwrap()).abs() < 1e-9);
    assert!((s.motp() - py["motp"].as_f64().unwrap()).abs() < 1e-9);
}
