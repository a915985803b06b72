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
        /// Read every message (checking each chunk's CRC) and print the counts that can really
        /// be read and the damaged parts, instead of trusting the files' summaries.
        #[arg(long)]
        verify: bool,
    },
}

impl BagCommand {
    /// Runs the chosen bag command.
    pub fn run(self) -> anyhow::Result<()> {
        match self {
            BagCommand::Info { bag, verify } => {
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
                if verify {
                    verify_bag(&reader);
                } else {
                    println!("(counts from the files' summaries; --verify reads every chunk)");
                }
                Ok(())
            }
        }
    }
}

/// Reads every message of `reader` and prints the readable count per topic against the
/// summary's, and what was damaged.
fn verify_bag(reader: &BagReader) {
    let mut read: std::collections::BTreeMap<String, u64> = Default::default();
    let mut input = super::recover::Recovering::new(reader.messages(&[]), false);
    for m in input.by_ref().flatten() {
        *read.entry(m.topic.to_string()).or_default() += 1;
    }
    let (mut total, mut claimed) = (0, 0);
    println!("Verified (every chunk read):");
    for t in reader.topics() {
        let n = read.get(&*t.name).copied().unwrap_or(0);
        total += n;
        claimed += t.message_count;
        let flag = if n == t.message_count {
            ""
        } else {
            "  <- differs"
        };
        println!("  {}: {n} readable of {}{flag}", t.name, t.message_count);
    }
    println!("  total: {total} readable of {claimed}");
    match input.summary() {
        Some(lost) => println!("  {lost}"),
        None => println!("  no damaged part"),
    }
}
