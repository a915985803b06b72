//! `ppt bag ...`: inspect rosbag2 bags.

use clap::Subcommand;

/// What to do with a bag.
#[derive(Subcommand)]
pub enum BagCommand {}

impl BagCommand {
    /// Runs the chosen bag command.
    pub fn run(self) -> anyhow::Result<()> {
        match self {}
    }
}
