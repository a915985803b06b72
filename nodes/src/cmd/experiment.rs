//! `ppt experiment CONFIG.toml --out DIR [--quick]`: runs one PPT study (see `experiments/`) and
//! writes `DIR/report.md`, `DIR/results.json` and the plots.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use clap::Args;
use ppt_experiments::study::{run_study, write_report, StudyConfig};

/// Arguments of `ppt experiment`.
#[derive(Args)]
pub struct ExperimentArgs {
    /// Study configuration (TOML), e.g. `experiments/annotation_efficiency_sim.toml`.
    config: PathBuf,
    /// Output folder (created).
    #[arg(long)]
    out: PathBuf,
    /// Apply the config's `[quick]` overrides (a few minutes on two cores).
    #[arg(long)]
    quick: bool,
}

impl ExperimentArgs {
    /// Runs the study and writes its report.
    pub fn run(self) -> anyhow::Result<()> {
        let text = std::fs::read_to_string(&self.config)
            .with_context(|| format!("reading {}", self.config.display()))?;
        let mut cfg = StudyConfig::from_toml(&text, &self.config.display().to_string())?;
        if self.quick {
            cfg = cfg.quick();
        }
        let start = Instant::now();
        let result = run_study(&cfg, &|m| tracing::info!("{m}"))?;
        let written = write_report(
            &self.out,
            &cfg,
            self.quick,
            &result,
            start.elapsed().as_secs_f64(),
        )?;
        for p in written {
            println!("{}", p.display());
        }
        Ok(())
    }
}
