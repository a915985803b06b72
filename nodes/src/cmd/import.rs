//! `ppt import ...`: one variant per dataset, each implemented in its own module.

use clap::Subcommand;

/// Which dataset to import.
#[derive(Subcommand)]
pub enum ImportCommand {}

impl ImportCommand {
    /// Runs the chosen import.
    pub fn run(self) -> anyhow::Result<()> {
        match self {}
    }
}
