//! `ppt bag ...`: inspect rosbag2 bags.

use std::path::PathBuf;

use anyhow::Context;
use clap::Subcommand;
use ppt_rosbag::BagReader;

/// What to do with a bag.
#[derive(Subcommand)]
pub enum BagCommand {
    /// Print what `ros2 bag info` prints: files, duration, start/end, counts per topic.
    Info {
        /// Bag directory or a single `.mcap` file.
        bag: PathBuf,
    },
}

impl BagCommand {
    /// Runs the chosen bag command.
    pub fn run(self) -> anyhow::Result<()> {
        match self {
            BagCommand::Info { bag } => {
                let reader = BagReader::open(&bag)
                    .with_context(|| format!("opening bag {}", bag.display()))?;
                print!("{}", reader.info());
                // Topics whose type this build has no definition for are listed, and every ppt
                // command that reads bags skips them.
                for topic in reader.topics() {
                    if ppt_msgs::registry::lookup(&topic.ros_type).is_none() {
                        println!(
                            "Unknown type (skipped by ppt): {} [{}]",
                            topic.name, topic.ros_type
                        );
                    }
                }
                for problem in reader.problems() {
                    eprintln!("warning: {problem}");
                }
                Ok(())
            }
        }
    }
}
