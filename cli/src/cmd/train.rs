//! `ppt train`: pretrain or finetune the forecaster on trajectory datasets.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use ppt_forecast::train::Progress;
use ppt_forecast::{
    distill_on, load_model, plot_curves, save_model, DatasetStream, Device, ForecastModel,
    ModelSize, SampleConfig, SavedConfig, StreamOptions, TrainConfig,
};

/// Arguments of `ppt train`.
#[derive(Args)]
pub struct TrainArgs {
    /// Datasets to train on (pseudo-labels for pretraining, labels for finetuning): Hive trees
    /// (`source=S/log=L/part-N.parquet`: `ppt run`'s `OUT/dataset`, ppt-fleet's), dataset
    /// folders, folders of older `shard_NNNNN` folders or single tables, local or
    /// `s3://BUCKET/PREFIX`. They are streamed, a window of tables at a time (`--window-rows`).
    #[arg(long, num_args = 1.., required = true)]
    data: Vec<PathBuf>,
    /// Output model folder (weights, config, curves).
    #[arg(long)]
    out: PathBuf,
    /// Start from this model (finetuning); the learning rate is then multiplied by 0.1.
    #[arg(long)]
    init: Option<PathBuf>,
    /// Share of the tracks to use, drawn reproducibly from the seed.
    #[arg(long, default_value_t = 1.0)]
    labeled_fraction: f64,
    /// Most epochs.
    #[arg(long, default_value_t = 30)]
    epochs: usize,
    /// Seed of initialisation, subset and shuffling.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Peak learning rate (before the x0.1 of finetuning).
    #[arg(long, default_value_t = 1e-3)]
    lr: f64,
    /// Validation logs (comma-separated); default: 20% of the logs drawn from the seed.
    #[arg(long, value_delimiter = ',', conflicts_with = "val_data")]
    val_logs: Vec<String>,
    /// Datasets to validate on instead of a split of `--data`'s logs (any layout `--data`
    /// takes): every table of `--data` trains, every table of these validates.
    #[arg(long, num_args = 1..)]
    val_data: Vec<PathBuf>,
    /// Scenes per step.
    #[arg(long, default_value_t = 16)]
    batch_scenes: usize,
    /// Early-stopping patience in epochs (validation minADE6 on pseudo-labels is noisy from
    /// epoch to epoch: at 5, pedestrian training stopped at epoch 7 of a curve still falling at 30).
    #[arg(long, default_value_t = 10)]
    patience: usize,
    /// Future steps of a new model [default: 30, 3 s at 10 Hz] (a model given with `--init`
    /// keeps its own windows; a different value is refused).
    #[arg(long)]
    future_steps: Option<usize>,
    /// Past steps including the current one, of a new model [default: 20].
    #[arg(long)]
    past_steps: Option<usize>,
    /// Sampling rate of the windows of a new model, Hz [default: 10].
    #[arg(long)]
    hz: Option<f64>,
    /// Steps between consecutive training scenes.
    #[arg(long, default_value_t = 1)]
    stride: usize,
    /// Grids to cut the training scenes on: with N > 1 each log is also cut on the grids
    /// shifted by 1/N, 2/N, ... of a step, for N times the scenes when the tracks are denser
    /// than `--hz` (10 Hz tracks at `--hz 2`: `--phases 5`, a scene every 0.1 s). Validation
    /// and `ppt eval` cut on the one grid.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u16).range(1..=ppt_forecast::MAX_PHASES as i64))]
    phases: u16,
    /// Size of a new model: `small` (the live forecaster's, sized for the node's latency
    /// budget), `base` (about 1.4 M parameters, for offline pretraining) or `large`.
    #[arg(long, default_value = "small", conflicts_with = "init")]
    size: ModelSize,
    /// Most rows of tracks held in memory at once: each epoch reads the tables in windows of
    /// this many rows (tables of one log together), in an order drawn from the seed, and
    /// shuffles the scenes within a window. A dataset that fits in one window trains exactly as
    /// in memory; memory grows with this, not with the dataset.
    #[arg(long, default_value_t = ppt_forecast::stream::DEFAULT_WINDOW_ROWS)]
    window_rows: usize,
    /// Distil from this trained model (any size, the same windows and modes): each step also
    /// pulls the forecasts towards the teacher's on the same scenes, mode for mode (the new
    /// model takes the teacher's anchors).
    #[arg(long)]
    teacher: Option<PathBuf>,
    /// Share of the training agents given to the network as of no known class, which trains
    /// the class-agnostic forecast given to every class with too few training targets for
    /// anchors of its own (a class the training data lacks: trucks in pseudo-labels of a
    /// detector that finds cars, pedestrians and cyclists). 0 to 1.
    #[arg(long, default_value_t = 0.1)]
    class_dropout: f64,
}

/// A note when the tracks are at least twice as dense as the windows' grid and one phase is
/// cut: how many phases would start a window at every state.
fn phases_hint(sample: &SampleConfig, state_step_ns: Option<i64>) -> Option<String> {
    let state = state_step_ns.filter(|s| *s > 0)?;
    let ratio = (sample.step_ns() as f64 / state as f64).round() as usize;
    (sample.phases == 1 && ratio >= 2).then(|| {
        let n = ratio.min(ppt_forecast::MAX_PHASES);
        format!(
            "note: the tracks' states are {:.3} s apart, the windows' steps {:.3} s: --phases {n} \
             would cut a training window at every state ({n}x the scenes)",
            state as f64 * 1e-9,
            sample.dt()
        )
    })
}

/// Runs `ppt train`.
pub fn run(args: TrainArgs) -> anyhow::Result<()> {
    super::fresh::ensure_fresh(&args.out, "--out")?;
    anyhow::ensure!(args.window_rows > 0, "--window-rows must be at least 1");
    anyhow::ensure!(
        (0.0..=1.0).contains(&args.class_dropout),
        "--class-dropout {} is not in 0..=1",
        args.class_dropout
    );
    let (mut model, sample, lr, init) = match &args.init {
        Some(dir) => {
            let (m, saved) =
                load_model(dir).with_context(|| format!("loading {}", dir.display()))?;
            let own = &saved.sample;
            for (flag, given, kept) in [
                ("--hz", args.hz, own.hz),
                (
                    "--past-steps",
                    args.past_steps.map(|v| v as f64),
                    own.past_steps as f64,
                ),
                (
                    "--future-steps",
                    args.future_steps.map(|v| v as f64),
                    own.future_steps as f64,
                ),
            ] {
                if let Some(v) = given {
                    anyhow::ensure!(
                        v == kept,
                        "{flag} {v} differs from {}'s {kept}: a model given with --init keeps \
                         its own windows; leave {flag} out",
                        dir.display()
                    );
                }
            }
            // Windows and rate come with the model; the scene stride and phases are data choices.
            let sample = SampleConfig {
                stride: args.stride,
                phases: args.phases.into(),
                ..saved.sample
            };
            (m, sample, args.lr * 0.1, Some(dir.display().to_string()))
        }
        None => {
            let sample = SampleConfig {
                hz: args.hz.unwrap_or(10.0),
                past_steps: args.past_steps.unwrap_or(20),
                future_steps: args.future_steps.unwrap_or(30),
                stride: args.stride,
                phases: args.phases.into(),
                ..Default::default()
            };
            // The ranges a saved model must keep to load again (`load_model`).
            anyhow::ensure!(
                sample.hz.is_finite() && sample.hz > 0.0 && sample.hz <= ppt_forecast::MAX_HZ,
                "--hz {} must be a rate in (0, {}] Hz",
                sample.hz,
                ppt_forecast::MAX_HZ
            );
            for (flag, steps) in [
                ("--past-steps", sample.past_steps),
                ("--future-steps", sample.future_steps),
            ] {
                anyhow::ensure!(
                    (1..=ppt_forecast::MAX_STEPS).contains(&steps),
                    "{flag} {steps} must be in 1..={}",
                    ppt_forecast::MAX_STEPS
                );
            }
            let cfg = args.size.config(&sample);
            (
                ForecastModel::new(cfg, args.seed, &Device::Cpu)?,
                sample,
                args.lr,
                None,
            )
        }
    };
    let teacher = match &args.teacher {
        Some(dir) => {
            let (t, saved) =
                load_model(dir).with_context(|| format!("loading teacher {}", dir.display()))?;
            let ts = &saved.sample;
            anyhow::ensure!(
                (ts.hz, ts.past_steps, ts.future_steps)
                    == (sample.hz, sample.past_steps, sample.future_steps),
                "teacher {} forecasts {} + {} steps at {} Hz, this model {} + {} at {} Hz: \
                 they must agree (--hz, --past-steps, --future-steps)",
                dir.display(),
                ts.past_steps,
                ts.future_steps,
                ts.hz,
                sample.past_steps,
                sample.future_steps,
                sample.hz
            );
            Some(t)
        }
        None => None,
    };
    let mut data = DatasetStream::open(
        &args.data,
        &sample,
        StreamOptions {
            val_logs: (!args.val_logs.is_empty()).then(|| args.val_logs.clone()),
            val_roots: args.val_data.clone(),
            labeled_fraction: args.labeled_fraction,
            seed: args.seed,
            window_rows: args.window_rows,
        },
    )?;
    let val_logs = data.val_logs();
    anyhow::ensure!(
        !val_logs.is_empty(),
        "need at least two logs (or --val-logs, or --val-data) to validate"
    );
    let s = data.summary().clone();
    eprintln!(
        "train: {} tables in {} groups, {} rows (largest group {}, window {}); {} tracks, {} scenes, {} targets; validation logs {:?}: {} scenes, {} targets; {} parameters; lr {lr}",
        s.tables,
        s.groups,
        s.rows,
        s.largest_group_rows,
        args.window_rows,
        s.train_tracks,
        s.train_scenes,
        s.train_targets,
        val_logs,
        s.val_scenes,
        s.val_targets,
        model.params.num_parameters()
    );
    anyhow::ensure!(
        s.val_targets > 0,
        "validation logs {val_logs:?} have no forecasting target"
    );
    if let Some(hint) = phases_hint(&sample, s.state_step_ns) {
        eprintln!("{hint}");
    }
    let cfg = TrainConfig {
        epochs: args.epochs,
        lr,
        batch_scenes: args.batch_scenes,
        seed: args.seed,
        patience: args.patience,
        class_dropout: args.class_dropout,
        ..Default::default()
    };
    std::fs::create_dir_all(&args.out)?;
    let bar = ProgressBar::new(1);
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} steps  loss {msg}  ETA {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let report = distill_on(
        &mut model,
        teacher.as_ref(),
        &sample,
        &mut data,
        &cfg,
        &mut |p| {
            match p {
                Progress::Step { done, total, loss } => {
                    bar.set_length(total as u64);
                    bar.set_position(done as u64);
                    bar.set_message(format!("{loss:.3}"));
                }
                Progress::Epoch(e) => {
                    let line = format!(
            "epoch {:>3}: train loss {:.3}  val minADE6 {:.3} m  minFDE6 {:.3} m  lr {:.2e}  {:.0} samples/s",
            e.epoch, e.train_loss, e.val_min_ade, e.val_min_fde, e.lr, e.samples_per_s
        );
                    // A hidden bar (no terminal) drops println, so logs get the line on stderr.
                    if bar.is_hidden() {
                        eprintln!("{line}");
                    } else {
                        bar.println(line);
                    }
                }
            }
        },
    )?;
    bar.finish_and_clear();
    let as_unknown = model.anchors()?.as_unknown();
    if !as_unknown.is_empty() {
        let names: Vec<&str> = as_unknown.iter().map(|c| c.name()).collect();
        println!(
            "forecast as of no known class (too few training targets for anchors of their own): {}",
            names.join(", ")
        );
    }
    let saved = SavedConfig {
        model: model.config,
        sample,
        train: cfg,
        data: args.data.iter().map(|d| d.display().to_string()).collect(),
        init,
        teacher: args.teacher.as_ref().map(|d| d.display().to_string()),
        labeled_fraction: args.labeled_fraction,
        best_epoch: report.best_epoch,
    };
    save_model(&args.out, &model, &saved)?;
    let csv_path = args.out.join("curves.csv");
    let mut csv = std::fs::File::create(&csv_path)?;
    writeln!(
        csv,
        "epoch,train_loss,val_min_ade,val_min_fde,lr,samples_per_s"
    )?;
    for e in &report.epochs {
        writeln!(
            csv,
            "{},{},{},{},{},{}",
            e.epoch, e.train_loss, e.val_min_ade, e.val_min_fde, e.lr, e.samples_per_s
        )?;
    }
    plot_curves(&args.out.join("curves.png"), &report.epochs)?;
    println!(
        "saved {} (best epoch {}, val minADE6 {:.3} m)",
        args.out.display(),
        report.best_epoch,
        report.best_val_min_ade
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_phases_hint_names_the_tracks_rate_over_the_windows() {
        let at = |hz: f64, phases: usize| SampleConfig {
            hz,
            phases,
            ..Default::default()
        };
        let hint = phases_hint(&at(2.0, 1), Some(100_000_000)).unwrap();
        assert!(hint.contains("--phases 5"), "{hint}");
        assert!(phases_hint(&at(2.5, 1), Some(100_000_000))
            .unwrap()
            .contains("--phases 4"));
        // Tracks as dense as the grid, phases already chosen, or no rate known: nothing.
        assert_eq!(phases_hint(&at(10.0, 1), Some(100_000_000)), None);
        assert_eq!(phases_hint(&at(2.0, 5), Some(100_000_000)), None);
        assert_eq!(phases_hint(&at(2.0, 1), None), None);
    }
}
