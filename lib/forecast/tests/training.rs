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
    // The forecasts are bounded ([`ppt_forecast::plausible::bound_path`]); the network's own
    // paths, before that, are plausible too: the training penalty taught it.
    let refs: Vec<&ppt_forecast::Scene> = va.iter().collect();
    let batch = ppt_forecast::Batch::new(&refs, &sample, &Device::Cpu).unwrap();
    let traj = m.forward(&batch).unwrap().traj;
    let traj = traj.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    let (k, f) = (m.config.modes, sample.future_steps);
    let lim = ppt_forecast::plausible::limits(ppt_geometry::ObjectClass::Car);
    let mut raw = 0;
    for (idx, _) in batch.target_host.iter().enumerate().filter(|(_, t)| **t) {
        for mode in traj[idx * k * f * 2..(idx + 1) * k * f * 2].chunks(f * 2) {
            let path: Vec<[f64; 2]> = mode
                .chunks(2)
                .map(|c| [f64::from(c[0]), f64::from(c[1])])
                .collect();
            assert!(
                ppt_forecast::plausible::is_plausible(&path, 1.0 / sample.hz, lim),
                "{path:?}"
            );
            raw += 1;
        }
    }
    assert!(raw > 50 * k, "{raw} modes checked");
    assert!(r.top_probability > 0.2 && r.top_probability < 0.75, "{r:?}");
    eprintln!("model {r:?}\ncv {cv:?}");
    let gap = r.brier_min_fde - r.min_fde;
    assert!(gap > 0.1 && gap < 0.7, "{r:?}");
    assert_eq!(cv.diversity, 0.0);
    assert_eq!(cv.calibration_error, 0.0);
}

/// Five logs of synthetic tracks written as a Hive tree, one log split over two parts in time
/// (as a log recorded into two shards is), and the same tracks in memory.
fn streamed_dataset(dir: &std::path::Path) -> ppt_dataset::TrajectoryTable {
    let mut all = ppt_dataset::TrajectoryTable::default();
    for l in 0..5u64 {
        let mut t = synthetic_table(5, 36, 20 + l);
        let log = format!("log{l}");
        for track in &mut t.tracks {
            track.log = log.clone();
        }
        let part = dir.join(format!("source=synthetic/log={log}"));
        std::fs::create_dir_all(&part).unwrap();
        if l == 2 {
            // Split at 1.5 s: the first 15 states in part 0, the rest in part 1.
            let (mut a, mut b) = (t.clone(), t.clone());
            for (x, y) in a.tracks.iter_mut().zip(&mut b.tracks) {
                x.states.truncate(15);
                y.states.drain(..15);
            }
            ppt_dataset::write_parquet(&part.join("part-00000.parquet"), &a).unwrap();
            ppt_dataset::write_parquet(&part.join("part-00001.parquet"), &b).unwrap();
        } else {
            ppt_dataset::write_parquet(&part.join("part-00000.parquet"), &t).unwrap();
        }
        all.extend(t);
    }
    all
}

/// Streaming from disk is one mechanism with in-memory training: with the dataset in one window
/// it trains step for step as `train` on the same scenes (same weights); in windows of one log it
/// still sees every scene once per epoch, deterministically, and learns.
#[test]
fn streamed_training_matches_in_memory_and_windows_see_every_scene() {
    use ppt_forecast::{train_on, DatasetStream, StreamOptions, TrainData};
    let dir = tempfile::tempdir().unwrap();
    let table = streamed_dataset(dir.path());
    let sample = SampleConfig {
        past_steps: 6,
        future_steps: 8,
        stride: 2,
        ..Default::default()
    };
    let val_logs = vec!["log3".to_string()];
    let (tr_table, va_table) = ppt_forecast::split_by_logs(&table, &val_logs);
    let tr = build_scenes(&tr_table, &sample);
    let va = build_scenes(
        &va_table,
        &SampleConfig {
            stride: 1,
            ..sample
        },
    );
    let cfg = TrainConfig {
        epochs: 2,
        batch_scenes: 4,
        lr: 3e-3,
        seed: 3,
        ..Default::default()
    };
    let roots = [dir.path().to_path_buf()];
    let open = |window_rows: usize| {
        DatasetStream::open(
            &roots,
            &sample,
            StreamOptions {
                val_logs: Some(val_logs.clone()),
                seed: 3,
                window_rows,
                ..Default::default()
            },
        )
        .unwrap()
    };
    let whole = open(usize::MAX);
    let s = whole.summary().clone();
    assert_eq!((s.tables, s.groups), (6, 5), "{s:?}");
    assert_eq!(s.joined_pieces, 5, "the split log's five tracks joined");
    assert_eq!(s.state_step_ns, Some(100_000_000), "10 Hz tracks");
    assert_eq!(s.train_scenes, tr.len());
    assert_eq!(s.val_scenes, va.len());
    assert_eq!(
        s.train_targets,
        tr.iter().map(|x| x.num_targets()).sum::<usize>()
    );
    // Cut at 5 Hz, these 10 Hz tracks give twice the training scenes on two grid phases;
    // validation stays on the one grid.
    let coarse = SampleConfig { hz: 5.0, ..sample };
    let two = SampleConfig {
        phases: 2,
        ..coarse
    };
    let s2 = DatasetStream::open(
        &roots,
        &two,
        StreamOptions {
            val_logs: Some(val_logs.clone()),
            seed: 3,
            ..Default::default()
        },
    )
    .unwrap()
    .summary()
    .clone();
    let one_phase = build_scenes(&tr_table, &coarse).len();
    assert_eq!(s2.train_scenes, build_scenes(&tr_table, &two).len());
    assert!(s2.train_scenes > one_phase * 3 / 2, "{s2:?} {one_phase}");
    assert_eq!(
        s2.val_scenes,
        build_scenes(&va_table, &coarse.for_evaluation()).len()
    );

    let mut in_memory = ForecastModel::new(small(&sample), 3, &Device::Cpu).unwrap();
    let r_mem = train(&mut in_memory, &sample, &tr, &va, &cfg, &mut |_| {}).unwrap();
    let stream_run = |mut data: DatasetStream| {
        let mut m = ForecastModel::new(small(&sample), 3, &Device::Cpu).unwrap();
        let r = train_on(&mut m, &sample, &mut data, &cfg, &mut |_| {}).unwrap();
        (m, r)
    };
    let (streamed, r_str) = stream_run(whole);
    assert!(
        weights(&streamed) == weights(&in_memory),
        "one window must train as in memory"
    );
    assert_eq!(r_str.epochs.len(), r_mem.epochs.len());
    for (a, b) in r_str.epochs.iter().zip(&r_mem.epochs) {
        assert_eq!((a.train_loss, a.val_min_ade), (b.train_loss, b.val_min_ade));
    }

    // Windows of one log: every training scene once per epoch, in an order that changes.
    let mut small_windows = open(1);
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
    let mut epochs_seen = Vec::new();
    for epoch in 1..=2 {
        let mut seen: Vec<(String, i64)> = Vec::new();
        small_windows
            .epoch(epoch, &mut rng, 4, &mut |b, _| {
                assert!(!b.is_empty() && b.len() <= 4);
                seen.extend(b.iter().map(|x| (x.log.clone(), x.t0_ns)));
                Ok(())
            })
            .unwrap();
        epochs_seen.push(seen);
    }
    let mut want: Vec<(String, i64)> = tr.iter().map(|x| (x.log.clone(), x.t0_ns)).collect();
    want.sort();
    for seen in &epochs_seen {
        let mut sorted = seen.clone();
        sorted.sort();
        assert_eq!(sorted, want);
    }
    assert_ne!(epochs_seen[0], epochs_seen[1]);
    let (a, ra) = stream_run(open(1));
    let (b, _) = stream_run(open(1));
    assert!(weights(&a) == weights(&b), "deterministic for a seed");
    let first = ra.epochs.first().unwrap().train_loss;
    let last = ra.epochs.last().unwrap().train_loss;
    assert!(last < first, "train loss {first} -> {last}");
    // Validation streams to the same numbers as in memory.
    let fc = ModelForecaster {
        model: &a,
        sample,
        batch_scenes: 8,
        pool: None,
    };
    let mut data = open(1);
    let streamed_val = data.validate(&fc).unwrap().overall;
    let whole_val = evaluate(&fc, &va).unwrap().overall;
    assert_eq!(streamed_val.count, whole_val.count);
    assert!((streamed_val.min_ade - whole_val.min_ade).abs() < 1e-9);
}

/// Distillation: a student trained with a teacher takes its anchors and forecasts much nearer
/// to it than the same student trained on the same data alone; a student whose modes cannot
/// correspond to the teacher's is refused.
#[test]
fn a_distilled_student_forecasts_as_its_teacher() {
    use ppt_forecast::distill;
    let sample = SampleConfig {
        past_steps: 10,
        future_steps: 20,
        ..Default::default()
    };
    let cfg = TrainConfig {
        epochs: 8,
        batch_scenes: 8,
        lr: 3e-3,
        patience: 8,
        ..Default::default()
    };
    let va = build_scenes(&fork_table(30, 1), &sample);
    let mut teacher = ForecastModel::new(small(&sample), 4, &Device::Cpu).unwrap();
    let tr = build_scenes(&fork_table(60, 0), &sample);
    train(&mut teacher, &sample, &tr, &va, &cfg, &mut |_| {}).unwrap();
    // The students see a few cars only, and for fewer epochs.
    let few = build_scenes(&fork_table(9, 2), &sample);
    let student_cfg = TrainConfig { epochs: 4, ..cfg };
    let student = |with: Option<&ForecastModel>| {
        let mut m = ForecastModel::new(small(&sample), 9, &Device::Cpu).unwrap();
        distill(&mut m, with, &sample, &few, &va, &student_cfg, &mut |_| {}).unwrap();
        m
    };
    let (taught, alone) = (student(Some(&teacher)), student(None));
    assert_eq!(taught.anchors().unwrap(), teacher.anchors().unwrap());
    // Per validation target, each teacher mode's distance to the nearest student mode (mean
    // over steps), weighted by the teacher's probability.
    let refs: Vec<&ppt_forecast::Scene> = va.iter().collect();
    let batch = ppt_forecast::Batch::new(&refs, &sample, &Device::Cpu).unwrap();
    let host = |t: &candle_core::Tensor| t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    let t_out = teacher.forward(&batch).unwrap();
    let (t_traj, t_p) = (
        host(&t_out.traj),
        host(&ForecastModel::probabilities(&t_out).unwrap()),
    );
    let (k, f) = (teacher.config.modes, sample.future_steps);
    let gap = |m: &ForecastModel| -> f64 {
        let s = host(&m.forward(&batch).unwrap().traj);
        let (mut total, mut n) = (0f64, 0usize);
        for (i, _) in batch.target_host.iter().enumerate().filter(|(_, t)| **t) {
            n += 1;
            for a in 0..k {
                let tp = &t_traj[(i * k + a) * f * 2..][..f * 2];
                let nearest = (0..k)
                    .map(|b| {
                        let sp = &s[(i * k + b) * f * 2..][..f * 2];
                        tp.chunks(2)
                            .zip(sp.chunks(2))
                            .map(|(x, y)| f64::from((x[0] - y[0]).hypot(x[1] - y[1])))
                            .sum::<f64>()
                            / f as f64
                    })
                    .fold(f64::INFINITY, f64::min);
                total += f64::from(t_p[i * k + a]) * nearest;
            }
        }
        total / n as f64
    };
    let (g_taught, g_alone) = (gap(&taught), gap(&alone));
    eprintln!("gap to the teacher: distilled {g_taught:.3} m, alone {g_alone:.3} m");
    assert!(g_taught < 0.7 * g_alone, "{g_taught} {g_alone}");

    // Four modes cannot be six.
    let mut other = ForecastModel::new(
        ModelConfig {
            modes: 4,
            ..small(&sample)
        },
        1,
        &Device::Cpu,
    )
    .unwrap();
    let e = distill(
        &mut other,
        Some(&teacher),
        &sample,
        &few,
        &va,
        &cfg,
        &mut |_| {},
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("must agree"), "{e}");
}
