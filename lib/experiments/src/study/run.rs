//! The studies: each seed simulates its worlds, builds the pseudo-label sources, trains and
//! scores the forecasters its experiment compares, and adds one value per cell to the tables.

use std::collections::BTreeMap;

use ppt_dataset::TrajectoryTable;
use ppt_forecast::metrics::MetricsRow;
use ppt_forecast::{
    select_tracks, ConstantVelocity, ForecastModel, ModelForecaster, Scene, TrainConfig,
};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::e2e::{self, E2eConfig, Profile};
use crate::e2e_tables::{e2e_frames, tracked_forecasts};
use crate::forecasting::{fit, scenes, score, training_scenes, ForecastSetup};
use crate::kitti_data::build_kitti;
use crate::quality::{pseudo_label_quality, tracking_metrics, QualityConfig};
use crate::smoothing::{smooth_table, SmootherConfig, SmoothingMode};
use crate::study::config::{Domain, SimData, StudyConfig, StudyKind};
use crate::study::data::{build_sim, tracker_config, SeedData};
use crate::study::examples::{forecast_examples, pick_scene, pseudo_label_examples, Example};
use crate::study::table::{Better, Table};
use crate::ExperimentError;

/// Most scenes used to pick the best epoch (drawn from the training scenes themselves, so that
/// no held-out label is ever seen during training).
const DEV_SCENES: usize = 128;

const FORECAST_COLUMNS: [(&str, Better); 4] = [
    ("Brier-minFDE", Better::Lower),
    ("minADE6", Better::Lower),
    ("minFDE6", Better::Lower),
    ("MR", Better::Lower),
];

fn forecast_values(m: &MetricsRow) -> [f64; 4] {
    [m.brier_min_fde, m.min_ade, m.min_fde, m.miss_rate]
}

/// The forecaster setup of a study.
pub fn setup(cfg: &StudyConfig) -> ForecastSetup {
    let f = &cfg.forecast;
    let sample = ppt_forecast::SampleConfig {
        hz: f.hz,
        past_steps: f.past_steps,
        future_steps: f.future_steps,
        stride: f.stride,
        phases: f.phases,
        ..Default::default()
    };
    ForecastSetup {
        sample,
        model: f.model_config(&sample),
        train: TrainConfig {
            epochs: f.epochs,
            lr: f.lr,
            batch_scenes: f.batch_scenes,
            patience: f.patience,
            ..Default::default()
        },
        finetune_epochs: f.finetune_epochs,
        finetune_lr_scale: f.finetune_lr_scale,
        finetune_distill: f.finetune_distill,
    }
}

fn dev(train: &[Scene]) -> Vec<Scene> {
    let step = (train.len() / DEV_SCENES).max(1);
    train
        .iter()
        .step_by(step)
        .take(DEV_SCENES)
        .cloned()
        .collect()
}

/// Pseudo-labels of several sources as one pretraining table; logs are renamed per source so
/// that the same object tracked by two sources never appears twice in one scene.
fn pretraining_table<'a>(sources: impl Iterator<Item = &'a TrajectoryTable>) -> TrajectoryTable {
    let mut out = TrajectoryTable::default();
    for t in sources {
        let mut t = t.clone();
        for track in &mut t.tracks {
            track.log = format!("{}/{}", track.log, track.source);
        }
        out.extend(t);
    }
    out
}

fn train_on(
    table: &TrajectoryTable,
    setup: &ForecastSetup,
    init: Option<&ForecastModel>,
    seed: u64,
) -> Result<ForecastModel, ExperimentError> {
    let s = training_scenes(table, setup);
    fit(&s, &dev(&s), setup, init, seed)
}

/// The tables of a study and the per-seed numbers that are not in a table.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct StudyResult {
    /// Tables of the report, in order.
    pub tables: Vec<Table>,
    /// Notes for the report (facts about the data, not conclusions).
    pub notes: Vec<String>,
    /// Anything else worth keeping, per seed.
    pub extra: BTreeMap<String, serde_json::Value>,
    /// Example scenes of the first seed, drawn into the report (not in `results.json`).
    #[serde(skip)]
    pub examples: Vec<Example>,
}

fn sim_section(cfg: &StudyConfig) -> Result<&SimData, ExperimentError> {
    cfg.sim
        .as_ref()
        .ok_or_else(|| ExperimentError::InvalidInput {
            what: "the study has no [sim] section".into(),
        })
}

fn load_kitti(cfg: &StudyConfig) -> Result<SeedData, ExperimentError> {
    let k = cfg
        .kitti
        .as_ref()
        .ok_or_else(|| ExperimentError::InvalidInput {
            what: "the study has no [kitti] section".into(),
        })?;
    let root = std::path::Path::new(&k.root);
    if !root.join("oxts").is_dir() {
        return Err(ExperimentError::InvalidInput {
            what: format!(
                "KITTI data not found at {} (set [kitti] root)",
                root.display()
            ),
        });
    }
    let trackers = k
        .trackers
        .iter()
        .map(|n| tracker_config(n).map(|c| (n.clone(), c)))
        .collect::<Result<Vec<_>, _>>()?;
    build_kitti(root, &k.val_sequences, &trackers)
}

/// The example scenes of a study, drawn for its first seed only: ground truth next to the
/// pseudo-labels of the best source (by pseudo-label miss rate) in a training world, and each of
/// `forecasters` on the validation scene with the most targets, next to its true future.
fn add_examples(
    cfg: &StudyConfig,
    setup: &ForecastSetup,
    data: &SeedData,
    val: &[Scene],
    seed: u64,
    forecasters: &[(&str, &dyn ppt_forecast::Forecaster)],
    result: &mut StudyResult,
) -> Result<(), ExperimentError> {
    if cfg.seeds.first() != Some(&seed) {
        return Ok(());
    }
    if let Some(best) = ranked_sources(cfg, data).first() {
        result
            .examples
            .extend(pseudo_label_examples(data, best, &setup.sample));
    }
    if let Some(scene) = pick_scene(val) {
        result.examples.extend(forecast_examples(
            scene,
            &data.val_gt,
            &setup.sample,
            forecasters,
        )?);
    }
    Ok(())
}

/// A trained model as a [`ppt_forecast::Forecaster`].
fn forecaster<'a>(model: &'a ForecastModel, setup: &ForecastSetup) -> ModelForecaster<'a> {
    ModelForecaster {
        model,
        sample: setup.sample,
        batch_scenes: 32,
        pool: None,
    }
}

/// Progress messages of a study, callable from the threads that run its seeds.
pub type Log = dyn Fn(&str) + Sync;

/// Runs a study. Seeds are independent, so they run in parallel (one rayon task each, candle
/// single-threaded inside); their results are merged in seed order, which makes the outcome the
/// same as a sequential run.
pub fn run_study(cfg: &StudyConfig, log: &Log) -> Result<StudyResult, ExperimentError> {
    let setup = setup(cfg);
    let kitti = if cfg.domain == Domain::Kitti || cfg.kind == StudyKind::CrossDomain {
        log("loading KITTI");
        Some(load_kitti(cfg)?)
    } else {
        None
    };
    let per_seed = cfg
        .seeds
        .par_iter()
        .map(|&seed| run_seed(cfg, &setup, kitti.as_ref(), seed, log))
        .collect::<Result<Vec<_>, _>>()?;
    let mut result = StudyResult::default();
    for r in per_seed {
        result.absorb(r);
    }
    Ok(result)
}

/// One seed of a study.
fn run_seed(
    cfg: &StudyConfig,
    setup: &ForecastSetup,
    kitti: Option<&SeedData>,
    seed: u64,
    log: &Log,
) -> Result<StudyResult, ExperimentError> {
    let mut result = StudyResult::default();
    let data = match (kitti, cfg.domain) {
        (Some(k), Domain::Kitti) => k.clone(),
        _ => {
            log(&format!("seed {seed}: simulating"));
            build_sim(sim_section(cfg)?, seed)?
        }
    };
    result.notes.push(format!(
        "seed {seed}: {} labelled training tracks, {} validation tracks, {} sources ({} pseudo-label tracks)",
        data.train_gt.tracks.len(),
        data.val_gt.tracks.len(),
        data.pseudo.len(),
        data.pseudo.values().map(|t| t.tracks.len()).sum::<usize>()
    ));
    match cfg.kind {
        StudyKind::Quality => {
            quality(cfg, &data, &mut result);
            // No forecaster is trained: the examples show constant velocity.
            let cv = ConstantVelocity {
                sample: setup.sample,
            };
            let val = scenes(&data.val_gt, setup);
            add_examples(
                cfg,
                setup,
                &data,
                &val,
                seed,
                &[("constant velocity", &cv)],
                &mut result,
            )?;
        }
        StudyKind::AnnotationEfficiency => annotation(cfg, setup, &data, seed, &mut result, log)?,
        StudyKind::Diversity => diversity(cfg, setup, &data, seed, &mut result, log)?,
        StudyKind::Postprocessing => postprocessing(cfg, setup, &data, seed, &mut result, log)?,
        StudyKind::E2e => end_to_end(cfg, setup, &data, seed, &mut result, log)?,
        StudyKind::CrossDomain => {
            if let Some(k) = kitti {
                cross_domain(cfg, setup, &data, k, seed, &mut result, log)?;
            }
        }
    }
    Ok(result)
}

impl StudyResult {
    /// Appends another seed's result: its notes and extras, and its per-seed values to the
    /// tables and rows of the same names (created in the order first seen).
    fn absorb(&mut self, other: StudyResult) {
        self.notes.extend(other.notes);
        self.extra.extend(other.extra);
        self.examples.extend(other.examples);
        for t in other.tables {
            match self.tables.iter_mut().find(|x| x.title == t.title) {
                Some(mine) => mine.absorb(&t),
                None => self.tables.push(t),
            }
        }
    }
}

fn table_mut<'a>(
    result: &'a mut StudyResult,
    title: &str,
    columns: &[(&str, Better)],
    baseline: Option<usize>,
) -> &'a mut Table {
    let i = match result.tables.iter().position(|t| t.title == title) {
        Some(i) => i,
        None => {
            result.tables.push(Table::new(title, columns, baseline));
            result.tables.len() - 1
        }
    };
    &mut result.tables[i]
}

fn quality(cfg: &StudyConfig, data: &SeedData, result: &mut StudyResult) {
    let qcfg = QualityConfig {
        hz: cfg.forecast.hz,
        past_steps: cfg.forecast.past_steps,
        future_steps: cfg.forecast.future_steps,
        stride: 1,
        ..Default::default()
    };
    let title = "Pseudo-label quality: pseudo-label continuations scored as forecasts of the labelled future";
    let t = table_mut(
        result,
        title,
        &[
            ("minADE", Better::Lower),
            ("minFDE", Better::Lower),
            ("MR", Better::Lower),
            ("MR (missing = miss)", Better::Lower),
            ("coverage", Better::Higher),
        ],
        None,
    );
    for (source, table) in &data.pseudo {
        let q = pseudo_label_quality(&data.train_gt, table, &qcfg);
        let coverage = q.covered as f64 / q.targets.max(1) as f64;
        t.push(
            source,
            &[q.min_ade, q.min_fde, q.miss_rate, q.miss_rate_all, coverage],
        );
    }
    let title = "Tracking metrics of the pseudo-label sources (ppt-tracking evaluation)";
    let t = table_mut(
        result,
        title,
        &[
            ("MOTA (2 m)", Better::Higher),
            ("MOTP (m)", Better::Lower),
            ("IDS", Better::Lower),
            ("sAMOTA", Better::Higher),
            ("AMOTA", Better::Higher),
            ("HOTA", Better::Higher),
        ],
        None,
    );
    for (source, table) in &data.pseudo {
        let m = tracking_metrics(&data.train_gt, table, &data.hidden, &data.unlabelled);
        t.push(
            source,
            &[
                m.mota_2m,
                m.motp_2m,
                m.id_switches as f64,
                m.samota,
                m.amota,
                m.hota,
            ],
        );
    }
}

fn annotation(
    cfg: &StudyConfig,
    setup: &ForecastSetup,
    data: &SeedData,
    seed: u64,
    result: &mut StudyResult,
    log: &Log,
) -> Result<(), ExperimentError> {
    let val = scenes(&data.val_gt, setup);
    log(&format!(
        "seed {seed}: pretraining on {} sources",
        data.pseudo.len()
    ));
    let pre = train_on(&pretraining_table(data.pseudo.values()), setup, None, seed)?;
    let zero_shot = score(&pre, setup, &val)?;
    let cv = ppt_forecast::evaluate(
        &ConstantVelocity {
            sample: setup.sample,
        },
        &val,
    )?
    .overall;
    for (i, &fraction) in cfg.fractions.iter().enumerate() {
        let labels = select_tracks(&data.train_gt, fraction, seed);
        log(&format!(
            "seed {seed}: {:.0}% labels ({} tracks)",
            fraction * 100.0,
            labels.tracks.len()
        ));
        let scratch_model = train_on(&labels, setup, None, seed)?;
        let ppt_model = train_on(&labels, setup, Some(&pre), seed)?;
        let scratch = score(&scratch_model, setup, &val)?;
        let ppt = score(&ppt_model, setup, &val)?;
        if i == 0 {
            let share = format!("{:.0}% of labels", fraction * 100.0);
            add_examples(
                cfg,
                setup,
                data,
                &val,
                seed,
                &[
                    (
                        &format!("no pretraining ({share})"),
                        &forecaster(&scratch_model, setup),
                    ),
                    (&format!("PPT ({share})"), &forecaster(&ppt_model, setup)),
                ],
                result,
            )?;
        }
        let title = format!(
            "Annotation efficiency, {:.0}% of the labels",
            fraction * 100.0
        );
        let t = table_mut(result, &title, &FORECAST_COLUMNS, Some(0));
        t.push("no pretraining", &forecast_values(&scratch));
        t.push("PPT without finetuning", &forecast_values(&zero_shot));
        t.push("PPT (pretrain + finetune, lr x0.1)", &forecast_values(&ppt));
        t.push("constant velocity (no learning)", &forecast_values(&cv));
    }
    Ok(())
}

/// Sources ranked by pseudo-label quality (minFDE on the training worlds), best first.
fn ranked_sources(cfg: &StudyConfig, data: &SeedData) -> Vec<String> {
    let qcfg = QualityConfig {
        hz: cfg.forecast.hz,
        past_steps: cfg.forecast.past_steps,
        future_steps: cfg.forecast.future_steps,
        stride: 1,
        ..Default::default()
    };
    let mut q: Vec<(f64, String)> = data
        .pseudo
        .iter()
        .map(|(s, t)| {
            (
                pseudo_label_quality(&data.train_gt, t, &qcfg).miss_rate_all,
                s.clone(),
            )
        })
        .collect();
    q.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    q.into_iter().map(|(_, s)| s).collect()
}

/// `n` tracks drawn evenly from `sources`, reproducibly.
fn sample_tracks(data: &SeedData, sources: &[String], n: usize, seed: u64) -> TrajectoryTable {
    let per = n / sources.len().max(1);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xd1ce);
    let mut out = TrajectoryTable::default();
    for s in sources {
        let Some(t) = data.pseudo.get(s) else {
            continue;
        };
        let mut tracks = t.tracks.clone();
        tracks.sort_by_key(|t| (t.log.clone(), t.track_id));
        tracks.shuffle(&mut rng);
        tracks.truncate(per);
        out.extend(TrajectoryTable { tracks });
    }
    pretraining_table(std::iter::once(&out))
}

fn diversity(
    cfg: &StudyConfig,
    setup: &ForecastSetup,
    data: &SeedData,
    seed: u64,
    result: &mut StudyResult,
    log: &Log,
) -> Result<(), ExperimentError> {
    let ranked = ranked_sources(cfg, data);
    let k = ranked.len();
    let take = |idx: &[usize]| -> Vec<String> {
        idx.iter().filter_map(|&i| ranked.get(i).cloned()).collect()
    };
    let all: Vec<usize> = (0..k).collect();
    let mut configs: Vec<(String, Vec<String>)> = vec![
        ("1 source (best)".into(), take(&[0])),
        ("1 source (worst)".into(), take(&[k.saturating_sub(1)])),
    ];
    if k >= 2 {
        configs.push(("2 sources (best two)".into(), take(&[0, 1])));
    }
    if k >= 4 {
        configs.push(("4 sources".into(), take(&[0, 1, 2, 3])));
    }
    if k >= 3 {
        configs.push(("leave-best-out".into(), take(&all[1..])));
        configs.push(("leave-worst-out".into(), take(&all[..k - 1])));
    }
    let smallest = configs
        .iter()
        .map(|(_, s)| {
            let per = s
                .iter()
                .filter_map(|x| data.pseudo.get(x))
                .map(|t| t.tracks.len())
                .min()
                .unwrap_or(0);
            per * s.len()
        })
        .min()
        .unwrap_or(0);
    let n = if cfg.pretrain_tracks > 0 {
        cfg.pretrain_tracks.min(smallest)
    } else {
        smallest
    };
    result.notes.push(format!("seed {seed}: sources best to worst by pseudo-label miss rate: {}; {n} pretraining tracks per configuration", ranked.join(", ")));
    let val = scenes(&data.val_gt, setup);
    let labels = select_tracks(&data.train_gt, cfg.finetune_fraction, seed);
    let scratch_model = train_on(&labels, setup, None, seed)?;
    let scratch = score(&scratch_model, setup, &val)?;
    let title = format!(
        "Diversity: equal-size pretraining sets, finetuned on {:.0}% of the labels",
        cfg.finetune_fraction * 100.0
    );
    table_mut(result, &title, &FORECAST_COLUMNS, Some(0))
        .push("no pretraining", &forecast_values(&scratch));
    for (i, (name, sources)) in configs.iter().enumerate() {
        log(&format!("seed {seed}: diversity {name}"));
        let pre = train_on(&sample_tracks(data, sources, n, seed), setup, None, seed)?;
        let ft_model = train_on(&labels, setup, Some(&pre), seed)?;
        let ft = score(&ft_model, setup, &val)?;
        let t = table_mut(result, &title, &FORECAST_COLUMNS, Some(0));
        t.push(name, &forecast_values(&ft));
        if i == 0 {
            add_examples(
                cfg,
                setup,
                data,
                &val,
                seed,
                &[
                    ("no pretraining", &forecaster(&scratch_model, setup)),
                    (
                        &format!("pretrained on {name}"),
                        &forecaster(&ft_model, setup),
                    ),
                ],
                result,
            )?;
        }
    }
    Ok(())
}

fn postprocessing(
    cfg: &StudyConfig,
    setup: &ForecastSetup,
    data: &SeedData,
    seed: u64,
    result: &mut StudyResult,
    log: &Log,
) -> Result<(), ExperimentError> {
    let val = scenes(&data.val_gt, setup);
    let labels = select_tracks(&data.train_gt, cfg.finetune_fraction, seed);
    let raw = pretraining_table(data.pseudo.values());
    let variants = [
        ("raw pseudo-labels", None),
        ("causal CV-Kalman smoothing", Some(SmoothingMode::Causal)),
        ("offline CV-RTS smoothing", Some(SmoothingMode::Offline)),
    ];
    let mut finetuned = Vec::new();
    for (name, mode) in variants {
        log(&format!("seed {seed}: post-processing {name}"));
        let table = match mode {
            None => raw.clone(),
            Some(m) => smooth_table(&raw, &SmootherConfig::new(m)),
        };
        let pre = train_on(&table, setup, None, seed)?;
        let zero = score(&pre, setup, &val)?;
        let ft_model = train_on(&labels, setup, Some(&pre), seed)?;
        let ft = score(&ft_model, setup, &val)?;
        if mode != Some(SmoothingMode::Causal) {
            finetuned.push((name, ft_model));
        }
        let t1 = "Post-processing: pretrained only";
        table_mut(result, t1, &FORECAST_COLUMNS, Some(0)).push(name, &forecast_values(&zero));
        let t2 = format!(
            "Post-processing: finetuned on {:.0}% of the labels",
            cfg.finetune_fraction * 100.0
        );
        table_mut(result, &t2, &FORECAST_COLUMNS, Some(0)).push(name, &forecast_values(&ft));
    }
    let names: Vec<String> = finetuned
        .iter()
        .map(|(name, _)| format!("{name}, finetuned"))
        .collect();
    let models: Vec<ModelForecaster<'_>> = finetuned
        .iter()
        .map(|(_, m)| forecaster(m, setup))
        .collect();
    let shown: Vec<(&str, &dyn ppt_forecast::Forecaster)> = names
        .iter()
        .zip(&models)
        .map(|(n, f)| (n.as_str(), f as &dyn ppt_forecast::Forecaster))
        .collect();
    add_examples(cfg, setup, data, &val, seed, &shown, result)
}

fn end_to_end(
    cfg: &StudyConfig,
    setup: &ForecastSetup,
    data: &SeedData,
    seed: u64,
    result: &mut StudyResult,
    log: &Log,
) -> Result<(), ExperimentError> {
    let ecfg = E2eConfig::default();
    let source = cfg
        .e2e_source
        .clone()
        .or_else(|| data.val_tracks.keys().next().cloned())
        .ok_or_else(|| ExperimentError::InvalidInput {
            what: "the end-to-end study needs at least one detector and tracker".into(),
        })?;
    let tracked = data
        .val_tracks
        .get(&source)
        .ok_or_else(|| ExperimentError::InvalidInput {
            what: format!(
                "e2e source {source} is not simulated (sources: {:?})",
                data.val_tracks.keys()
            ),
        })?;
    log(&format!("seed {seed}: training on labels"));
    let on_labels = train_on(&data.train_gt, setup, None, seed)?;
    log(&format!("seed {seed}: training on pseudo-labels only"));
    let on_pseudo = train_on(&pretraining_table(data.pseudo.values()), setup, None, seed)?;
    let step = setup.sample.step_ns();
    let cv = ConstantVelocity {
        sample: setup.sample,
    };
    let labels_f = ModelForecaster {
        model: &on_labels,
        sample: setup.sample,
        batch_scenes: 32,
        pool: None,
    };
    let pseudo_f = ModelForecaster {
        model: &on_pseudo,
        sample: setup.sample,
        batch_scenes: 32,
        pool: None,
    };
    let val = scenes(&data.val_gt, setup);
    add_examples(
        cfg,
        setup,
        data,
        &val,
        seed,
        &[
            ("trained on labels", &labels_f),
            ("trained on pseudo-labels only", &pseudo_f),
        ],
        result,
    )?;
    let rows: [(&str, &dyn ppt_forecast::Forecaster, &TrajectoryTable); 4] = [
        ("trained on labels, tracked pasts", &labels_f, tracked),
        (
            "trained on pseudo-labels only, tracked pasts",
            &pseudo_f,
            tracked,
        ),
        ("constant velocity, tracked pasts", &cv, tracked),
        (
            "trained on labels, ground-truth pasts (upper bound)",
            &labels_f,
            &data.val_gt,
        ),
    ];
    let title = format!("End-to-end forecasting (AV2 mAP_f, K=5) from `{source}` tracks");
    for (name, f, pasts) in rows {
        let fc = tracked_forecasts(f, pasts, &setup.sample, ecfg.dt_s, ecfg.horizon_steps)?;
        let frames = e2e_frames(&data.val_gt, &fc, step, ecfg.horizon_steps, &data.ego);
        let r = e2e::evaluate(&frames, &ecfg)?;
        result.extra.insert(
            format!("seed{seed}/{name}"),
            serde_json::to_value(&r).unwrap_or_default(),
        );
        let t = table_mut(
            result,
            &title,
            &[
                ("mAP_f", Better::Higher),
                ("mAP_f static", Better::Higher),
                ("mAP_f linear", Better::Higher),
                ("mAP_f non-linear", Better::Higher),
                ("ADE", Better::Lower),
                ("FDE", Better::Lower),
            ],
            Some(0),
        );
        t.push(
            name,
            &[
                r.mean_map_f,
                r.profile_map_f(Profile::Static),
                r.profile_map_f(Profile::Linear),
                r.profile_map_f(Profile::NonLinear),
                r.mean_ade,
                r.mean_fde,
            ],
        );
    }
    Ok(())
}

/// Pretraining on the pseudo-labels of `source` domain, finetuning and scoring on `target`;
/// with `examples`, the report's example scenes come from `target`, with the model trained
/// from scratch and the one pretrained on the last of `pretrainings`.
#[allow(clippy::too_many_arguments)]
fn transfer_rows(
    cfg: &StudyConfig,
    setup: &ForecastSetup,
    target: &SeedData,
    target_name: &str,
    pretrainings: &[(&str, &SeedData)],
    seed: u64,
    examples: bool,
    result: &mut StudyResult,
    log: &Log,
) -> Result<(), ExperimentError> {
    let val = scenes(&target.val_gt, setup);
    let labels = select_tracks(&target.train_gt, cfg.finetune_fraction, seed);
    let title = format!(
        "Cross-domain: evaluated on {target_name}, finetuned on {:.0}% of its labels",
        cfg.finetune_fraction * 100.0
    );
    let scratch_model = train_on(&labels, setup, None, seed)?;
    let scratch = score(&scratch_model, setup, &val)?;
    table_mut(result, &title, &FORECAST_COLUMNS, Some(0))
        .push("no pretraining", &forecast_values(&scratch));
    let mut last = None;
    for (name, source) in pretrainings {
        log(&format!("seed {seed}: {target_name} <- {name}"));
        let pre = train_on(
            &pretraining_table(source.pseudo.values()),
            setup,
            None,
            seed,
        )?;
        let ft_model = train_on(&labels, setup, Some(&pre), seed)?;
        let ft = score(&ft_model, setup, &val)?;
        let row = format!("pretrained on {name} pseudo-labels");
        table_mut(result, &title, &FORECAST_COLUMNS, Some(0)).push(&row, &forecast_values(&ft));
        last = Some((row, ft_model));
    }
    if let (true, Some((row, model))) = (examples, &last) {
        add_examples(
            cfg,
            setup,
            target,
            &val,
            seed,
            &[
                ("no pretraining", &forecaster(&scratch_model, setup)),
                (row.as_str(), &forecaster(model, setup)),
            ],
            result,
        )?;
    }
    Ok(())
}

fn cross_domain(
    cfg: &StudyConfig,
    setup: &ForecastSetup,
    sim: &SeedData,
    kitti: &SeedData,
    seed: u64,
    result: &mut StudyResult,
    log: &Log,
) -> Result<(), ExperimentError> {
    transfer_rows(
        cfg,
        setup,
        kitti,
        "KITTI",
        &[("KITTI", kitti), ("simulated", sim)],
        seed,
        true,
        result,
        log,
    )?;
    transfer_rows(
        cfg,
        setup,
        sim,
        "simulated worlds",
        &[("simulated", sim), ("KITTI", kitti)],
        seed,
        false,
        result,
        log,
    )
}
