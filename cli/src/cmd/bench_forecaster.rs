//! `ppt bench forecaster`: inference latency for 1 and 64 agents and training throughput.

use clap::Args;
use ppt_forecast::bench::{frame_latency, inference_latency, training_throughput};
use ppt_forecast::{
    load_model, Device, ForecastModel, ModelSize, SampleConfig, LIVE_SCENES_PER_BATCH,
};

/// Arguments of `ppt bench forecaster`.
#[derive(Args)]
pub struct BenchForecasterArgs {
    /// Benchmark this trained model instead of a freshly initialised one of `--size`.
    #[arg(long, conflicts_with = "size")]
    model: Option<std::path::PathBuf>,
    /// Size of the freshly initialised model: small, base or large.
    #[arg(long, default_value = "small")]
    size: ModelSize,
    /// Scene sizes to time.
    #[arg(long, value_delimiter = ',', default_value = "1,64")]
    agents: Vec<usize>,
    /// Live frames (tracks per frame) to time as the forecaster node runs them: split into
    /// scenes of nearby agents, batched, on one thread and on every core.
    #[arg(long, value_delimiter = ',', default_value = "150")]
    frames: Vec<usize>,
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
            // Timed on the scenes evaluation cuts, whatever the model was trained on.
            (m, saved.sample.for_evaluation())
        }
        None => {
            let sample = SampleConfig::default();
            (
                ForecastModel::new(args.size.config(&sample), 0, &Device::Cpu)?,
                sample,
            )
        }
    };
    println!(
        "model: d={} heads={} K={} past={} future={} ({} parameters), CANDLE_NUM_THREADS={}, RAYON_NUM_THREADS={}",
        model.config.d_model,
        model.config.heads,
        model.config.modes,
        model.config.past_steps,
        model.config.future_steps,
        model.params.num_parameters(),
        std::env::var("CANDLE_NUM_THREADS").unwrap_or_else(|_| "all cores".into()),
        std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| "all cores".into())
    );
    // The nodes forecast with the frozen copy; the graph-recording model (what training and
    // validation run) is timed beside it as the same-run baseline.
    let frozen = model.frozen()?;
    println!(
        "{:<28} {:>16} {:>16} {:>8}",
        "inference (median / p99 ms)", "frozen (fused)", "graph", "speedup"
    );
    for &a in &args.agents {
        let f = inference_latency(&frozen, &sample, a, args.iters)?;
        let g = inference_latency(&model, &sample, a, args.iters)?;
        println!(
            "{:<28} {:>16} {:>16} {:>7.2}x",
            format!("{a} agents / scene"),
            format!("{:.2} / {:.2}", f.median_ms, f.p99_ms),
            format!("{:.2} / {:.2}", g.median_ms, g.p99_ms),
            g.median_ms / f.median_ms.max(1e-9)
        );
    }
    // A live frame as the node runs it, beside the way it ran before the frozen model and
    // one-scene batches on a pool (the graph-recording model, every scene in one batch).
    let cores = ppt_pipeline::forecaster::all_cores();
    println!(
        "{:<28} {:>16} {:>16} {:>16}",
        "live frame (median / p99 ms)",
        "graph, 1 batch",
        "1 thread",
        format!("{cores} threads")
    );
    for &tracks in &args.frames {
        let cell =
            |l: &ppt_forecast::bench::Latency| format!("{:.2} / {:.2}", l.median_ms, l.p99_ms);
        let (before, sizes) = frame_latency(&model, &sample, tracks, (usize::MAX, 1), args.iters)?;
        let (one, _) = frame_latency(
            &frozen,
            &sample,
            tracks,
            (LIVE_SCENES_PER_BATCH, 1),
            args.iters,
        )?;
        let (all, _) = frame_latency(
            &frozen,
            &sample,
            tracks,
            (LIVE_SCENES_PER_BATCH, cores),
            args.iters,
        )?;
        println!(
            "{:<28} {:>16} {:>16} {:>16}",
            format!("{tracks} tracks in {} scenes", sizes.len()),
            cell(&before),
            cell(&one),
            cell(&all)
        );
    }
    let sps = training_throughput(&model, &sample, 8, 16, args.train_steps)?;
    println!("training: {sps:.0} samples/s (16 scenes x 8 agents per step)");
    Ok(())
}
