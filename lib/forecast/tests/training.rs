//! End-to-end training behaviour on tiny synthetic data: reproducibility, learning, checkpoints.

use ppt_forecast::bench::synthetic_table;
use ppt_forecast::{
    build_scenes, evaluate, load_model, save_model, train, ConstantVelocity, Device, ForecastError,
    ForecastModel, Forecaster, ModelConfig, ModelForecaster, SampleConfig, SavedConfig,
    TrainConfig,
};

fn setup() -> (
    SampleConfig,
    Vec<ppt_forecast::Scene>,
    Vec<ppt_forecast::Scene>,
) {
    let sample = SampleConfig {
        past_steps: 6,
        future_steps: 8,
        stride: 2,
        ..Default::default()
    };
    let tr = build_scenes(&synthetic_table(6, 40, 5), &sample);
    let va = build_scenes(&synthetic_table(6, 30, 6), &sample);
    (sample, tr, va)
}

fn small(sample: &SampleConfig) -> ModelConfig {
    ModelConfig {
        d_model: 32,
        ..ModelConfig::for_samples(sample)
    }
}

fn weights(m: &ForecastModel) -> Vec<f32> {
    m.params
        .named()
        .flat_map(|(_, v)| {
            v.as_tensor()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap()
        })
        .collect()
}

#[test]
fn same_seed_same_weights_and_training_beats_untrained() {
    let (sample, tr, va) = setup();
    let cfg = TrainConfig {
        epochs: 3,
        batch_scenes: 4,
        lr: 3e-3,
        patience: 10,
        ..Default::default()
    };
    let run = |seed: u64| {
        let mut m = ForecastModel::new(small(&sample), seed, &Device::Cpu).unwrap();
        let report = train(
            &mut m,
            &sample,
            &tr,
            &va,
            &TrainConfig { seed, ..cfg },
            &mut |_| {},
        )
        .unwrap();
        (m, report)
    };
    let (a, ra) = run(1);
    let (b, rb) = run(1);
    let (c, _) = run(2);
    assert_eq!(
        weights(&a),
        weights(&b),
        "same seed and data must give identical weights"
    );
    let curve = |r: &ppt_forecast::TrainReport| -> Vec<(f64, f64)> {
        r.epochs
            .iter()
            .map(|e| (e.train_loss, e.val_min_ade))
            .collect()
    };
    assert_eq!(curve(&ra), curve(&rb));
    assert_eq!(ra.best_epoch, rb.best_epoch);
    assert_ne!(weights(&a), weights(&c));
    // Loss goes down and the model is better than before training.
    let first = ra.epochs.first().unwrap().train_loss;
    let last = ra.epochs.last().unwrap().train_loss;
    assert!(last < first, "train loss {first} -> {last}");
    let untrained = ForecastModel::new(small(&sample), 1, &Device::Cpu).unwrap();
    let fc = |m| ModelForecaster {
        model: m,
        sample,
        batch_scenes: 8,
        pool: None,
    };
    let before = evaluate(&fc(&untrained), &va).unwrap().overall.min_ade;
    let after = evaluate(&fc(&a), &va).unwrap().overall.min_ade;
    assert!(after < before, "val minADE {before} -> {after}");
    let cv = evaluate(&ConstantVelocity { sample }, &va).unwrap().overall;
    assert!(cv.count > 0 && cv.min_ade.is_finite());
}

#[test]
fn checkpoint_round_trip_and_mismatch_is_reported() {
    let (sample, _, va) = setup();
    let m = ForecastModel::new(small(&sample), 3, &Device::Cpu).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let saved = SavedConfig::untrained(m.config, sample);
    save_model(dir.path(), &m, &saved).unwrap();
    let (back, cfg) = load_model(dir.path()).unwrap();
    assert_eq!(cfg, saved);
    assert_eq!(weights(&back), weights(&m));
    let fc = |m| ModelForecaster {
        model: m,
        sample,
        batch_scenes: 8,
        pool: None,
    };
    let a = evaluate(&fc(&m), &va).unwrap();
    let b = evaluate(&fc(&back), &va).unwrap();
    assert_eq!(a, b);

    // A config claiming a wider model than the weights must say so.
    let wrong = SavedConfig {
        model: ModelConfig {
            d_model: 64,
            ..saved.model
        },
        ..saved
    };
    let text = serde_json::to_string(&wrong).unwrap();
    std::fs::write(dir.path().join(ppt_forecast::CONFIG_FILE), text).unwrap();
    let err = match load_model(dir.path()) {
        Err(e) => e,
        Ok(_) => panic!("mismatched config must not load"),
    };
    assert!(matches!(err, ForecastError::WeightMismatch { .. }), "{err}");
    assert!(err.to_string().contains("needs at least"), "{err}");
}

/// The batches of a frame spread over a thread pool give exactly the forecasts of running them
/// one after the other, in the order of the scenes, whatever the number of threads.
#[test]
fn forecasts_do_not_depend_on_the_thread_pool() {
    let (sample, _, va) = setup();
    let m = ForecastModel::new(small(&sample), 5, &Device::Cpu)
        .unwrap()
        .frozen()
        .unwrap();
    let scenes: Vec<_> = va.into_iter().take(7).collect();
    assert!(scenes.len() >= 5, "too few scenes: {}", scenes.len());
    let run = |pool: Option<&rayon::ThreadPool>| {
        ModelForecaster {
            model: &m,
            sample,
            batch_scenes: 1,
            pool,
        }
        .forecast(&scenes)
        .unwrap()
    };
    let alone = run(None);
    assert_eq!(alone.len(), scenes.len());
    for (scene, forecasts) in scenes.iter().zip(&alone) {
        assert_eq!(forecasts.len(), scene.agents.len());
    }
    for threads in [1, 3] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        assert_eq!(run(Some(&pool)), alone, "{threads} pool threads");
    }
}

/// Cars that drive straight for 1 s, then a third keep straight, a third turn left and a third
/// right (yaw rate 0.6 rad/s at 10 m/s): three futures with equal odds, each log one car.
fn fork_table(n: usize, seed: u64) -> ppt_dataset::TrajectoryTable {
    use ppt_dataset::{State, Track};
    let tracks = (0..n)
        .map(|i| {
            let turn = [0.0, 0.6, -0.6][(i + seed as usize) % 3];
            let (mut x, mut y, mut yaw) = (0.0f64, 0.0f64, 0.3 * (i % 7) as f64);
            let states = (0..30)
                .map(|k| {
                    if k >= 10 {
                        yaw += turn * 0.1;
                    }
                    x += 10.0 * yaw.cos() * 0.1;
                    y += 10.0 * yaw.sin() * 0.1;
                    State {
                        stamp_ns: k as i64 * 100_000_000,
                        x,
                        y,
                        z: 0.0,
                        yaw,
                        l: 4.5,
                        w: 1.8,
                        h: 1.6,
                        vx: 10.0 * yaw.cos(),
                        vy: 10.0 * yaw.sin(),
                        score: 1.0,
                    }
                })
                .collect();
            Track {
                source: "fork".into(),
                log: format!("fork{seed}-{i}"),
                track_id: 1,
                class: ppt_geometry::ObjectClass::Car,
                states,
            }
        })
        .collect();
    ppt_dataset::TrajectoryTable { tracks }
}

/// The modes of a trained model cover the three futures of a fork instead of collapsing on one:
/// they are far apart, each is a plausible path, the most probable mode has about a third of the
/// probability, and the best of them is far closer to the truth than constant velocity.
#[test]
fn trained_modes_cover_a_three_way_fork() {
    let sample = SampleConfig {
        past_steps: 10,
        future_steps: 20,
        ..Default::default()
    };
    let tr = build_scenes(&fork_table(90, 0), &sample);
    let va = build_scenes(&fork_table(30, 1), &sample);
    let mut m = ForecastModel::new(small(&sample), 4, &Device::Cpu).unwrap();
    let cfg = TrainConfig {
        epochs: 12,
        batch_scenes: 8,
        lr: 3e-3,
        patience: 12,
        ..Default::default()
    };
    train(&mut m, &sample, &tr, &va, &cfg, &mut |_| {}).unwrap();
    let fc = ModelForecaster {
        model: &m,
        sample,
        batch_scenes: 8,
        pool: None,
    };
    let r = evaluate(&fc, &va).unwrap().overall;
    let cv = evaluate(&ConstantVelocity { sample }, &va).unwrap().overall;
    // Left and right ends of the fork are about 5 m apart after 2 s; straight is between.
    assert!(r.count > 50, "{r:?}");
    assert!(r.min_fde < 0.5 * cv.min_fde, "model {r:?}\ncv {cv:?}");
    assert!(r.diversity > 2.0, "{r:?}");
    assert_eq!(r.implausible, 0.0, "{r:?}");
    assert!(r.top_probability > 0.2 && r.top_probability < 0.75, "{r:?}");
    eprintln!("model {r:?}\ncv {cv:?}");
    let gap = r.brier_min_fde - r.min_fde;
    assert!(gap > 0.1 && gap < 0.7, "{r:?}");
    assert_eq!(cv.diversity, 0.0);
    assert_eq!(cv.calibration_error, 0.0);
}
