//! `ppt bench forecaster`: inference latency for 1 and 64 agents and training throughput.

use clap::Args;
use ppt_forecast::bench::{inference_latency, training_throughput};
use ppt_forecast::{load_model, Device, ForecastModel, ModelConfig, SampleConfig};

/// Arguments of `ppt bench forecaster`.
#[derive(Args)]
pub struct BenchForecasterArgs {
    /// Benchmark this trained model instead of a freshly initialised default one.
    #[arg(long)]
    model: Option<std::path::PathBuf>,
    /// Scene sizes to time.
    #[arg(long, value_delimiter = ',', default_value = "1,64")]
    agents: Vec<usize>,
    /// Timed runs per scene size.
    #[arg(long, default_value_t = 100)]
    iters: usize,
    /// Training steps to time.
    #[arg(long, default_value_t = 20)]
    train_steps: usize,
}

/// Runs `ppt bench forecaster`.
pub fn run(args: BenchForecasterArgs) -> anyhow::Result<()> {
    let (model, sample) = match &args.model {
        Some(dir) => {
            let (m, saved) = load_model(dir)?;
            (m, saved.sample)
        }
        None => {
            let sample = SampleConfig::default();
            (
                ForecastModel::new(ModelConfig::for_samples(&sample), 0, &Device::Cpu)?,
                sample,
            )
        }
    };
    println!(
        "model: d={} heads={} K={} past={} future={} ({} parameters), CANDLE_NUM_THREADS={}",
        model.config.d_model,
        model.config.heads,
        model.config.modes,
        model.config.past_steps,
        model.config.future_steps,
        model.params.num_parameters(),
        std::env::var("CANDLE_NUM_THREADS").unwrap_or_else(|_| "all cores".into())
    );
    println!("{:<28} {:>10} {:>10}", "inference", "median ms", "p99 ms");
    for &a in &args.agents {
        let l = inference_latency(&model, &sample, a, args.iters)?;
        println!(
            "{:<28} {:>10.2} {:>10.2}",
            format!("{a} agents / scene"),
            l.median_ms,
            l.p99_ms
        );
    }
    let sps = training_throughput(&model, &sample, 8, 16, args.train_steps)?;
    println!("training: {sps:.0} samples/s (16 scenes x 8 agents per step)");
    Ok(())
}
