//! `ppt eval forecast`: minADE6, minFDE6, MissRate@2m and Brier-minFDE of a model or of the
//! constant-velocity baseline on a trajectory dataset, overall and per class.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use ppt_dataset::read_datasets;
use ppt_forecast::{
    build_scenes, evaluate, load_model, split_by_logs, write_predictions, ConstantVelocity,
    Forecaster, MetricsRow, ModelForecaster, SampleConfig,
};

/// Arguments of `ppt eval forecast`.
#[derive(Args)]
pub struct EvalForecastArgs {
    /// A model folder written by `ppt train`, or `cv` for the constant-velocity baseline.
    #[arg(long)]
    model: String,
    /// Dataset folders with the ground truth to score against.
    #[arg(long, num_args = 1.., required = true)]
    data: Vec<PathBuf>,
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
    let mut table = read_datasets(&args.data)?;
    if !args.logs.is_empty() {
        table = split_by_logs(&table, &args.logs).1;
    }
    let loaded = if args.model == "cv" {
        None
    } else {
        let dir = PathBuf::from(&args.model);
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
