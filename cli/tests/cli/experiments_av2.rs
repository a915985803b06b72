//! mAP_f agreement with av2: random labels and forecasts go to `av2.evaluation.forecasting.eval`
//! (through `testkit/python/av2_forecasting.py`) and to `ppt_experiments::e2e`; every AP of every
//! (category, profile, threshold), the ADE/FDE and av2's rounded table must agree.

use crate::common;

use std::collections::BTreeMap;

use ppt_experiments::e2e::{
    self, E2eConfig, E2eFrame, LabelFrame, LabelObject, PredAgent, Profile,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::{json, Value};

const CATEGORIES: [&str; 3] = ["REGULAR_VEHICLE", "PEDESTRIAN", "BICYCLIST"];
const FRAMES: usize = 14;
const STEPS: usize = 6;

/// A moving object: start, velocity, turn rate, life span (with a gap sometimes).
struct Mover {
    id: String,
    category: &'static str,
    pos: [f64; 2],
    vel: [f64; 2],
    turn: f64,
    born: usize,
    dies: usize,
    gap: Option<usize>,
}

impl Mover {
    fn at(&self, k: usize) -> Option<[f64; 2]> {
        if k < self.born || k >= self.dies || self.gap == Some(k) {
            return None;
        }
        let (mut p, mut v) = (self.pos, self.vel);
        for _ in self.born..k {
            p = [p[0] + 0.5 * v[0], p[1] + 0.5 * v[1]];
            let (s, c) = (self.turn * 0.5).sin_cos();
            v = [c * v[0] - s * v[1], s * v[0] + c * v[1]];
        }
        Some(p)
    }
}

fn movers(rng: &mut ChaCha8Rng, log: usize) -> Vec<Mover> {
    let mut out = Vec::new();
    for i in 0..12 {
        let category = CATEGORIES[rng.random_range(0..CATEGORIES.len())];
        let speed = match rng.random_range(0..3) {
            0 => 0.0,
            1 => rng.random_range(0.2..1.5),
            _ => rng.random_range(1.5..8.0),
        };
        let heading: f64 = rng.random_range(-3.0..3.0);
        let born = if i == 0 {
            0
        } else {
            rng.random_range(0..FRAMES - 2)
        };
        out.push(Mover {
            id: format!("{log}-{i}"),
            category,
            // The first mover stays near the ego so that no frame is empty after the range cut.
            pos: if i == 0 {
                [2.0, 1.0]
            } else {
                [rng.random_range(-55.0..55.0), rng.random_range(-25.0..25.0)]
            },
            vel: if i == 0 {
                [0.3, 0.0]
            } else {
                [speed * heading.cos(), speed * heading.sin()]
            },
            turn: if rng.random_bool(0.4) {
                rng.random_range(-0.6..0.6)
            } else {
                0.0
            },
            born,
            dies: if i == 0 {
                FRAMES
            } else {
                rng.random_range(born + 1..=FRAMES)
            },
            gap: (i != 0 && rng.random_bool(0.2)).then(|| rng.random_range(born..FRAMES)),
        });
    }
    out
}

fn noisy(rng: &mut ChaCha8Rng, p: [f64; 2], sigma: f64) -> [f64; 2] {
    [
        p[0] + rng.random_range(-sigma..sigma),
        p[1] + rng.random_range(-sigma..sigma),
    ]
}

/// A forecast of `m` at frame `k`: current position off by up to 1.5 m, five modes of growing
/// error around the true continuation (continued with its velocity past its death).
fn forecast(rng: &mut ChaCha8Rng, m: &Mover, k: usize, now: [f64; 2]) -> PredAgent {
    let offset = rng.random_range(0.05..1.5);
    let current = noisy(rng, now, offset);
    let truth: Vec<[f64; 2]> = (1..=STEPS)
        .map(|s| {
            m.at(k + s).unwrap_or([
                now[0] + 0.5 * s as f64 * m.vel[0],
                now[1] + 0.5 * s as f64 * m.vel[1],
            ])
        })
        .collect();
    let modes: Vec<Vec<[f64; 2]>> = (0..5)
        .map(|i| {
            let sigma = 0.2 + i as f64 * rng.random_range(0.2..1.5);
            truth.iter().map(|p| noisy(rng, *p, sigma)).collect()
        })
        .collect();
    // Some ties in the detection score exercise av2's ranking of equal scores.
    let score = if rng.random_bool(0.3) {
        0.5
    } else {
        rng.random_range(0.0..1.0)
    };
    PredAgent {
        category: m.category.to_string(),
        current,
        modes,
        mode_scores: (0..5).map(|_| rng.random_range(0.0..1.0)).collect(),
        score,
    }
}

fn clutter(rng: &mut ChaCha8Rng) -> PredAgent {
    let current = [rng.random_range(-50.0..50.0), rng.random_range(-20.0..20.0)];
    let v = [rng.random_range(-5.0..5.0), rng.random_range(-5.0..5.0)];
    PredAgent {
        category: CATEGORIES[rng.random_range(0..CATEGORIES.len())].to_string(),
        current,
        modes: (0..5)
            .map(|i| {
                (1..=STEPS)
                    .map(|s| {
                        let t = 0.5 * s as f64 * (1.0 + 0.3 * i as f64);
                        [current[0] + t * v[0], current[1] + t * v[1]]
                    })
                    .collect()
            })
            .collect(),
        mode_scores: (0..5).map(|_| rng.random_range(0.0..1.0)).collect(),
        score: rng.random_range(0.0..0.6),
    }
}

struct Case {
    logs: BTreeMap<String, Vec<LabelFrame>>,
    preds: BTreeMap<String, BTreeMap<i64, Vec<PredAgent>>>,
}

fn random_case(seed: u64) -> Case {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut logs = BTreeMap::new();
    let mut preds = BTreeMap::new();
    for log in 0..3 {
        let ms = movers(&mut rng, log);
        let name = format!("log{log}");
        let mut frames = Vec::new();
        let mut by_stamp = BTreeMap::new();
        for k in 0..FRAMES {
            let stamp = 1_000_000_000 + k as i64 * 500_000_000;
            let mut objects = Vec::new();
            let mut fc = Vec::new();
            for m in &ms {
                let Some(p) = m.at(k) else { continue };
                objects.push(LabelObject {
                    track_id: m.id.clone(),
                    category: m.category.to_string(),
                    xy: p,
                });
                if rng.random_bool(0.8) {
                    fc.push(forecast(&mut rng, m, k, p));
                }
            }
            for _ in 0..rng.random_range(0..4) {
                fc.push(clutter(&mut rng));
            }
            frames.push(LabelFrame {
                stamp_ns: stamp,
                ego: [0.0, 0.0],
                objects,
            });
            by_stamp.insert(stamp, fc);
        }
        logs.insert(name.clone(), frames);
        preds.insert(name, by_stamp);
    }
    Case { logs, preds }
}

fn rust_frames(case: &Case) -> Vec<E2eFrame> {
    let mut out = Vec::new();
    for (log, frames) in &case.logs {
        for mut f in e2e::gt_frames(log, frames, STEPS) {
            f.preds = case
                .preds
                .get(log)
                .and_then(|p| p.get(&f.stamp_ns))
                .cloned()
                .unwrap_or_default();
            out.push(f);
        }
    }
    out
}

fn input_json(case: &Case, cfg: &E2eConfig) -> Value {
    let logs: serde_json::Map<String, Value> = case
        .logs
        .iter()
        .map(|(log, frames)| (log.clone(), serde_json::to_value(frames).expect("frames")))
        .collect();
    let preds: serde_json::Map<String, Value> = case
        .preds
        .iter()
        .map(|(log, by_stamp)| {
            let m: serde_json::Map<String, Value> = by_stamp
                .iter()
                .map(|(s, p)| (s.to_string(), serde_json::to_value(p).expect("preds")))
                .collect();
            (log.clone(), Value::Object(m))
        })
        .collect();
    json!({"top_k": cfg.top_k, "max_range_m": cfg.max_range_m, "logs": logs, "predictions": preds})
}

fn close(a: f64, b: Option<f64>, tol: f64) -> bool {
    match b {
        None => a.is_nan(),
        Some(b) => (a - b).abs() <= tol,
    }
}

fn profile_of(name: &str) -> Profile {
    Profile::ALL
        .into_iter()
        .find(|p| p.name() == name)
        .expect("av2 profile name")
}

fn check_against_av2(python: &std::path::Path, seed: u64, top_k: usize) {
    let case = random_case(seed);
    let cfg = E2eConfig {
        top_k,
        ..Default::default()
    };
    let ours = e2e::evaluate(&rust_frames(&case), &cfg).expect("evaluate");
    let dir = tempfile::tempdir().expect("tempdir");
    let input = dir.path().join("input.json");
    std::fs::write(&input, input_json(&case, &cfg).to_string()).expect("write input");
    let out = common::interop_script(python, "av2_forecasting.py", &[&input]);
    let av2: Value = serde_json::from_str(&out).expect("av2 json");
    let raw = av2["raw"].as_array().expect("raw");
    let mut compared = 0;
    let mut positives = 0;
    for row in raw {
        let category = row[0].as_str().expect("category");
        let profile = profile_of(row[1].as_str().expect("profile"));
        let threshold = row[2].as_f64().expect("threshold");
        let Some(cell) = ours.cell(category, profile) else {
            assert!(
                row[3].is_null(),
                "{category} absent here but scored by av2: {row}"
            );
            continue;
        };
        let ti = cfg
            .thresholds_m
            .iter()
            .position(|t| *t == threshold)
            .expect("threshold");
        assert!(
            close(cell.ap[ti], row[3].as_f64(), 1e-9),
            "seed {seed} top{top_k} {category} {profile:?} @{threshold}: AP {} vs av2 {}",
            cell.ap[ti],
            row[3]
        );
        if threshold == cfg.ade_threshold_m {
            assert!(
                close(cell.ade, row[4].as_f64(), 1e-9),
                "ADE {category} {profile:?}: {} vs {}",
                cell.ade,
                row[4]
            );
            assert!(
                close(cell.fde, row[5].as_f64(), 1e-9),
                "FDE {category} {profile:?}: {} vs {}",
                cell.fde,
                row[5]
            );
        }
        compared += 1;
        positives += usize::from(row[3].as_f64().is_some_and(|v| v > 0.0));
    }
    // The case must be non-trivial: many cells with a positive AP.
    assert!(
        compared >= 30 && positives >= 15,
        "compared {compared}, positive {positives}"
    );
    // av2's own rounded table (3 decimals).
    let results = &av2["results"];
    let mut av2_cells = Vec::new();
    for profile in Profile::ALL {
        for (category, m) in results[profile.name()].as_object().expect("profile table") {
            let v = m["mAP_F"].as_f64();
            if let Some(v) = v {
                av2_cells.push(v);
            }
            let here = ours.cell(category, profile).map_or(f64::NAN, |c| c.map_f);
            assert!(
                close(here, v, 5e-4 + 1e-12),
                "{category} {profile:?}: {here} vs {v:?}"
            );
        }
    }
    let av2_mean = av2_cells.iter().sum::<f64>() / av2_cells.len() as f64;
    assert!(
        (ours.mean_map_f - av2_mean).abs() < 1e-3,
        "{} vs {av2_mean}",
        ours.mean_map_f
    );
    eprintln!(
        "seed {seed} top-{top_k}: {compared} (category, profile, threshold) values agree; mAP_f {:.4}",
        ours.mean_map_f
    );
}

#[test]
fn map_f_agrees_with_av2() {
    let Some(python) = common::python() else {
        return;
    };
    for seed in [1, 2, 3] {
        check_against_av2(&python, seed, 5);
        check_against_av2(&python, seed, 1);
    }
}
