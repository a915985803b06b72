//! `ppt eval forecast`: minADE6, minFDE6, MissRate@2m, Brier-minFDE and the modes' spread,
//! plausibility, top probability and calibration error of a model or of the
//! constant-velocity baseline on a trajectory dataset, overall and per class; or, with `--gt BAG
//! --predictions BAG`, the end-to-end scores of forecasts in a bag against a bag's ground truth
//! (what `ppt run` prints).

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use ppt_dataset::read_datasets;
use ppt_forecast::{
    build_scenes, evaluate, split_by_logs, write_predictions, ConstantVelocity, Forecaster,
    MetricsRow, ModelChoice, ModelForecaster, SampleConfig, MAX_HZ, MAX_STEPS,
};

use super::e2e_forecast::{evaluate_forecast_bags, E2eBagOptions};

/// Arguments of `ppt eval forecast`.
#[derive(Args)]
pub struct EvalForecastArgs {
    /// A model folder written by `ppt train`, `default` for the model shipped in the binary, or
    /// `cv` for the constant-velocity baseline.
    #[arg(long, required_unless_present = "predictions")]
    model: Option<String>,
    /// Dataset folders with the ground truth to score against.
    #[arg(long, num_args = 1.., required_unless_present = "predictions")]
    data: Vec<PathBuf>,
    /// End to end: a bag with `PredictedObjects` (`ppt run`'s `DIR/bag`) to score against the
    /// ground truth of `--gt` (forecasts matched to visible ground truth within 2 m).
    #[arg(long, requires = "gt", conflicts_with_all = ["model", "data"])]
    predictions: Option<PathBuf>,
    /// End to end: the bag with `/ground_truth` (and `/ground_truth/visibility`).
    #[arg(long, requires = "predictions")]
    gt: Option<PathBuf>,
    /// End to end: the predictions topic.
    #[arg(long, default_value = "/predictions")]
    predictions_topic: String,
    /// With --gt/--predictions: fail on the first damaged part of either bag. By default
    /// damaged chunks are skipped, what was lost is printed, and forecasts at stamps whose
    /// ground truth was lost are not scored.
    #[arg(long)]
    strict: bool,
    /// Sampling rate of the windows, Hz, for `--model cv` (default 10, as `ppt train`). A model
    /// folder carries its own windows: with one, this flag may only repeat the model's value
    /// (so one command line can score the baseline and a model on the same protocol); a
    /// different value is refused.
    #[arg(long, conflicts_with = "predictions")]
    hz: Option<f64>,
    /// Past steps including the current one, for `--model cv` (default 20, as `ppt train`).
    /// With a model folder: only the model's own value is accepted.
    #[arg(long, conflicts_with = "predictions")]
    past_steps: Option<usize>,
    /// Future steps to score, for `--model cv` (default 30, as `ppt train`). With a model
    /// folder: only the model's own value is accepted.
    #[arg(long, conflicts_with = "predictions")]
    future_steps: Option<usize>,
    /// Only these logs (comma-separated); default: all.
    #[arg(long, value_delimiter = ',')]
    logs: Vec<String>,
    /// Write every target's forecasts (map frame) to this Parquet file.
    #[arg(long)]
    predictions_out: Option<PathBuf>,
    /// Also write the metrics as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

/// The windows of the constant-velocity baseline: `ppt train`'s defaults, overridden by the flags.
fn baseline_windows(args: &EvalForecastArgs) -> anyhow::Result<SampleConfig> {
    let d = SampleConfig::default();
    let sample = SampleConfig {
        hz: args.hz.unwrap_or(d.hz),
        past_steps: args.past_steps.unwrap_or(d.past_steps),
        future_steps: args.future_steps.unwrap_or(d.future_steps),
        ..d.for_evaluation()
    };
    anyhow::ensure!(
        sample.hz.is_finite() && sample.hz > 0.0 && sample.hz <= MAX_HZ,
        "--hz {} must be a rate in (0, {MAX_HZ}] Hz",
        sample.hz
    );
    anyhow::ensure!(
        (sample.min_past_observed..=MAX_STEPS).contains(&sample.past_steps),
        "--past-steps {} must be in {}..={MAX_STEPS} (the current step and at least one before it)",
        sample.past_steps,
        sample.min_past_observed
    );
    anyhow::ensure!(
        (1..=MAX_STEPS).contains(&sample.future_steps),
        "--future-steps {} must be in 1..={MAX_STEPS}",
        sample.future_steps
    );
    Ok(sample)
}

/// A model's windows; a windowing flag that differs from them is an error saying so.
fn model_windows(
    args: &EvalForecastArgs,
    model: &str,
    saved: &SampleConfig,
) -> anyhow::Result<SampleConfig> {
    // (flag, the value given where it differs from the model's, the model's value)
    let checks = [
        (
            "--hz",
            args.hz.filter(|v| *v != saved.hz).map(|v| v.to_string()),
            saved.hz.to_string(),
        ),
        (
            "--past-steps",
            args.past_steps
                .filter(|v| *v != saved.past_steps)
                .map(|v| v.to_string()),
            saved.past_steps.to_string(),
        ),
        (
            "--future-steps",
            args.future_steps
                .filter(|v| *v != saved.future_steps)
                .map(|v| v.to_string()),
            saved.future_steps.to_string(),
        ),
    ];
    if let Some((flag, Some(given), own)) = checks.into_iter().find(|(_, g, _)| g.is_some()) {
        anyhow::bail!(
            "{flag} {given} differs from model {model}'s {own}: a model carries its own windows \
             (its config.json); leave {flag} out, or pass {own}. The windowing flags choose the \
             protocol of --model cv"
        );
    }
    Ok(saved.for_evaluation())
}

fn row(name: &str, r: &MetricsRow) -> String {
    format!(
        "{name:<12} {:>7} {:>9.3} {:>9.3} {:>9.3} {:>12.3} {:>9.2} {:>8.3} {:>6.2} {:>6.3}",
        r.count,
        r.min_ade,
        r.min_fde,
        r.miss_rate,
        r.brier_min_fde,
        r.diversity,
        r.implausible,
        r.top_probability,
        r.calibration_error
    )
}

/// Runs `ppt eval forecast`.
pub fn run(args: EvalForecastArgs) -> anyhow::Result<()> {
    if let (Some(predictions), Some(gt)) = (&args.predictions, &args.gt) {
        let opts = E2eBagOptions {
            predictions_topic: args.predictions_topic.clone(),
            strict: args.strict,
            ..E2eBagOptions::default()
        };
        let e = evaluate_forecast_bags(gt, predictions, &opts)?;
        print!("{}", e.lines(&opts));
        if let Some(path) = &args.json {
            std::fs::write(path, serde_json::to_string_pretty(&e.report)? + "\n")?;
        }
        return Ok(());
    }
    let model = args.model.clone().context("--model is required")?;
    // Model and windows first: a bad model or flag is refused before the data is read.
    let choice: ModelChoice = model.parse()?;
    let loaded = match choice
        .load()
        .with_context(|| format!("loading model {model}"))?
    {
        Some((m, saved)) => Some((m.frozen()?, saved)),
        None => None,
    };
    let sample = match &loaded {
        Some((_, saved)) => model_windows(&args, &model, &saved.sample)?,
        None => baseline_windows(&args)?,
    };
    eprintln!(
        "windows: {} past + {} future steps at {} Hz ({:.1} s + {:.1} s)",
        sample.past_steps,
        sample.future_steps,
        sample.hz,
        sample.past_steps as f64 / sample.hz,
        sample.future_steps as f64 / sample.hz
    );
    let mut table = read_datasets(&args.data)?;
    if !args.logs.is_empty() {
        table = split_by_logs(&table, &args.logs).1;
    }
    let scenes = build_scenes(&table, &sample);
    let cv = ConstantVelocity { sample };
    let model_fc = loaded.as_ref().map(|(m, _)| ModelForecaster {
        model: m,
        sample,
        batch_scenes: 32,
        pool: None,
    });
    let forecaster: &dyn Forecaster = match &model_fc {
        Some(m) => m,
        None => &cv,
    };
    let report = evaluate(forecaster, &scenes)?;
    if report.overall.count == 0 {
        eprintln!("warning: the data holds no target to score with these windows");
    }
    println!(
        "{:<12} {:>7} {:>9} {:>9} {:>9} {:>12} {:>9} {:>8} {:>6} {:>6}",
        "class",
        "targets",
        "minADE6",
        "minFDE6",
        "MR@2m",
        "brier-minFDE",
        "spread_m",
        "implaus",
        "top_p",
        "ECE"
    );
    eprintln!(
        "spread_m: mean distance between the modes' final positions; implaus: share of modes \
         beyond their class's speed or acceleration bound; top_p: mean probability of the most \
         probable mode; ECE: calibration error of the mode probabilities"
    );
    println!("{}", row("all", &report.overall));
    for (class, r) in &report.per_class {
        println!("{}", row(class.name(), r));
    }
    if let Some((m, _)) = &loaded {
        let as_unknown = m.anchors()?.as_unknown();
        let scored: Vec<&str> = report
            .per_class
            .iter()
            .filter(|(c, r)| r.count > 0 && as_unknown.contains(c))
            .map(|(c, _)| c.name())
            .collect();
        if !scored.is_empty() {
            eprintln!(
                "forecast as of no known class (too few targets in the model's training data): {}",
                scored.join(", ")
            );
        }
    }
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&report)? + "\n")?;
    }
    if let Some(path) = &args.predictions_out {
        let forecasts = forecaster.forecast(&scenes)?;
        let rows = write_predictions(path, &scenes, &forecasts)?;
        eprintln!("wrote {rows} prediction rows to {}", path.display());
    }
    Ok(())
}
