//! Our per-sample metrics against `av2.datasets.motion_forecasting.eval.metrics` on the same arrays.

use std::process::Command;

use ppt_forecast::metrics::{ade, fde, score, MISS_THRESHOLD_M};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[test]
fn metrics_match_av2() {
    let Some(py) = ppt_testkit::interop_python(&["av2.datasets.motion_forecasting.eval.metrics"])
    else {
        return;
    };
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let (k, t, cases) = (6usize, 30usize, 20usize);
    let mut inputs = Vec::new();
    for _ in 0..cases {
        let gt: Vec<[f64; 2]> = (1..=t)
            .map(|s| [s as f64 * 0.8, rng.random_range(-0.5..0.5)])
            .collect();
        let modes: Vec<Vec<[f64; 2]>> = (0..k)
            .map(|_| {
                let (sx, sy) = (rng.random_range(0.6..1.0), rng.random_range(-0.2..0.2));
                (1..=t).map(|s| [s as f64 * sx, s as f64 * sy]).collect()
            })
            .collect();
        let raw: Vec<f64> = (0..k).map(|_| rng.random_range(0.01..1.0)).collect();
        let sum: f64 = raw.iter().sum();
        let probs: Vec<f64> = raw.iter().map(|p| p / sum).collect();
        inputs.push((modes, probs, gt));
    }
    let json = serde_json::to_string(
        &inputs
            .iter()
            .map(|(m, p, g)| serde_json::json!({"modes": m, "probs": p, "gt": g}))
            .collect::<Vec<_>>(),
    )
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("cases.json");
    std::fs::write(&path, json).unwrap();
    let script = r#"
import sys, json, numpy as np
from av2.datasets.motion_forecasting.eval import metrics as m
out = []
for c in json.load(open(sys.argv[1])):
    f, g, p = np.array(c["modes"]), np.array(c["gt"]), np.array(c["probs"])
    out.append({
        "ade": m.compute_ade(f, g).tolist(),
        "fde": m.compute_fde(f, g).tolist(),
        "miss": m.compute_is_missed_prediction(f, g, 2.0).tolist(),
        "brier": m.compute_brier_fde(f, g, p, normalize=True).tolist(),
    })
print(json.dumps(out))
"#;
    let out = Command::new(&py)
        .args(["-c", script])
        .arg(&path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let theirs: Vec<serde_json::Value> = serde_json::from_slice(&out.stdout).unwrap();
    let mut missed_any = false;
    for ((modes, probs, gt), v) in inputs.iter().zip(&theirs) {
        let a: Vec<f64> = serde_json::from_value(v["ade"].clone()).unwrap();
        let f: Vec<f64> = serde_json::from_value(v["fde"].clone()).unwrap();
        let miss: Vec<bool> = serde_json::from_value(v["miss"].clone()).unwrap();
        let brier: Vec<f64> = serde_json::from_value(v["brier"].clone()).unwrap();
        for (i, traj) in modes.iter().enumerate() {
            assert!((ade(traj, gt) - a[i]).abs() < 1e-9);
            assert!((fde(traj, gt) - f[i]).abs() < 1e-9);
            assert_eq!(fde(traj, gt) > MISS_THRESHOLD_M, miss[i]);
        }
        // Aggregates as the AV2 challenge computes them: best mode = argmin FDE.
        let best = (0..k).min_by(|&x, &y| f[x].total_cmp(&f[y])).unwrap();
        let s = score(modes, probs, gt).unwrap();
        assert!((s.min_fde - f[best]).abs() < 1e-9);
        assert!((s.min_ade - a[best]).abs() < 1e-9);
        assert!((s.brier_min_fde - brier[best]).abs() < 1e-9);
        assert_eq!(s.missed, miss[best]);
        missed_any |= s.missed;
    }
    assert!(missed_any, "test cases should include misses");
}
