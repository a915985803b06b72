//! `ppt eval forecast`: minADE6, minFDE6, MissRate@2m and Brier-minFDE of a model or of the
//! constant-velocity baseline on a trajectory dataset, overall and per class; or, with `--gt BAG
//! --predictions BAG`, the end-to-end scores of forecasts in a bag against a bag's ground truth
//! (what `ppt run` prints).

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use ppt_dataset::read_datasets;
use ppt_forecast::{
    build_scenes, evaluate, load_model, split_by_logs, write_predictions, ConstantVelocity,
    Forecaster, MetricsRow, ModelForecaster, SampleConfig,
};

use super::e2e_forecast::{evaluate_forecast_bags, E2eBagOptions};

/// Arguments of `ppt eval forecast`.
#[derive(Args)]
pub struct EvalForecastArgs {
    /// A model folder written by `ppt train`, or `cv` for the constant-velocity baseline.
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

fn row(name: &str, r: &MetricsRow) -> String {
    format!(
        "{name:<12} {:>7} {:>9.3} {:>9.3} {:>9.3} {:>12.3}",
        r.count, r.min_ade, r.min_fde, r.miss_rate, r.brier_min_fde
    )
}

/// Runs `ppt eval forecast`.
pub fn run(args: EvalForecastArgs) -> anyhow::Result<()> {
    if let (Some(predictions), Some(gt)) = (&args.predictions, &args.gt) {
        let opts = E2eBagOptions {
            predictions_topic: args.predictions_topic.clone(),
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
    let mut table = read_datasets(&args.data)?;
    if !args.logs.is_empty() {
        table = split_by_logs(&table, &args.logs).1;
    }
    let loaded = if model == "cv" {
        None
    } else {
        let dir = PathBuf::from(&model);
        let (model, saved) =
            load_model(&dir).with_context(|| format!("loading model {}", dir.display()))?;
        Some((model.frozen()?, saved))
    };
    let sample = match &loaded {
        Some((_, saved)) => SampleConfig {
            stride: 1,
            ..saved.sample
        },
        None => SampleConfig::default(),
    };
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
    println!(
        "{:<12} {:>7} {:>9} {:>9} {:>9} {:>12}",
        "class", "targets", "minADE6", "minFDE6", "MR@2m", "brier-minFDE"
    );
    println!("{}", row("all", &report.overall));
    for (class, r) in &report.per_class {
        println!("{}", row(class.name(), r));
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
