//! `ppt bench sim`: simulator throughput (agent-steps per second, real-time factor) per
//! scenario at a given agent count.

use clap::Args;
use ppt_sim::{measure_throughput, Scenario, ScenarioConfig};

/// Arguments of `ppt bench sim`.
#[derive(Args)]
pub struct BenchSimArgs {
    /// Agents per scene besides the ego.
    #[arg(long, default_value_t = 500)]
    agents: usize,
    /// Simulated seconds per scenario.
    #[arg(long, default_value_t = 60.0)]
    seconds: f64,
    /// Seed of the worlds.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

impl BenchSimArgs {
    /// Runs every scenario and prints a table.
    pub fn run(self) -> anyhow::Result<()> {
        anyhow::ensure!(
            self.seconds.is_finite() && self.seconds > 0.0,
            "--seconds must be positive"
        );
        let steps = (self.seconds / ppt_sim::FRAME_DT).round() as usize;
        println!("| scenario | moving agents | steps | wall s | agent-steps/s | x real time |");
        println!("|---|---|---|---|---|---|");
        for scenario in Scenario::ALL {
            let config = ScenarioConfig {
                agents: Some(self.agents),
                ..ScenarioConfig::new(scenario, self.seed)
            };
            let t = measure_throughput(config, steps)?;
            println!(
                "| {} | {} | {} | {:.2} | {:.0} | {:.1} |",
                scenario.name(),
                t.moving_agents,
                t.steps,
                t.seconds,
                t.agent_steps_per_second,
                t.real_time_factor
            );
        }
        Ok(())
    }
}
