//! `ppt eval ...`: one variant per kind of evaluation, each implemented in its own module.

use clap::Subcommand;

/// What to evaluate.
#[derive(Subcommand)]
pub enum EvalCommand {}

impl EvalCommand {
    /// Runs the chosen evaluation.
    pub fn run(self) -> anyhow::Result<()> {
        match self {}
    }
}
