//! `ppt bench ...`: benchmarks that print a table, one variant per component.

use clap::Subcommand;

/// What to benchmark.
#[derive(Subcommand)]
pub enum BenchCommand {
    /// Tracker frames/s and per-frame latency on KITTI and synthetic scenes.
    Tracker(super::bench_tracker::BenchTrackerArgs),
    /// Forecaster inference latency (1 and 64 agents) and training samples/s.
    Forecaster(super::bench_forecaster::BenchForecasterArgs),
    /// Training samples/s of candle against a PyTorch twin of the same model, same batches.
    Train(super::bench_train::BenchTrainArgs),
    /// Simulator agent-steps per second per scenario.
    Sim(super::bench_sim::BenchSimArgs),
    /// The four nodes as processes over DDS on loopback: latency, CPU and drops per load.
    Pipeline(super::bench_pipeline::BenchPipelineArgs),
    /// The four nodes over DDS for an hour on a looped drive: losses, memory, p99 per window.
    Soak(super::bench_soak::BenchSoakArgs),
    /// Random and mutated inputs to every decoder of outside bytes: inputs tried and failures.
    Fuzz(super::bench_fuzz::BenchFuzzArgs),
}

impl BenchCommand {
    /// Runs the chosen benchmark.
    pub fn run(self) -> anyhow::Result<()> {
        match self {
            BenchCommand::Tracker(a) => a.run(),
            BenchCommand::Forecaster(a) => super::bench_forecaster::run(a),
            BenchCommand::Train(a) => super::bench_train::run(a),
            BenchCommand::Sim(a) => a.run(),
            BenchCommand::Pipeline(a) => a.run(),
            BenchCommand::Soak(a) => a.run(),
            BenchCommand::Fuzz(a) => a.run(),
        }
    }
}
