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
    /// Rebuild a bag whose writer died (as `ros2 bag reindex`): every readable message is
    /// written again into complete files with their summary and a new `metadata.yaml`; the
    /// original is kept beside it as `BAG.orig`.
    Reindex {
        /// Bag directory.
        bag: PathBuf,
    },
}

impl BagCommand {
    /// Runs the chosen bag command.
    pub fn run(self) -> anyhow::Result<()> {
        match self {
            BagCommand::Reindex { bag } => reindex(&bag),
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

/// `ppt bag reindex BAG`: writes every readable message of `bag` into `BAG.reindexing/NAME`
/// (files named after the bag, as the writer names them), then moves `bag` to `BAG.orig` and the
/// new bag into its place. Refuses when either name is taken.
fn reindex(bag: &std::path::Path) -> anyhow::Result<()> {
    let name = bag
        .file_name()
        .with_context(|| format!("{} has no folder name", bag.display()))?
        .to_string_lossy()
        .into_owned();
    anyhow::ensure!(bag.is_dir(), "{} is not a bag folder", bag.display());
    let (parent, orig) = (
        bag.with_file_name(format!("{name}.reindexing")),
        bag.with_file_name(format!("{name}.orig")),
    );
    let fresh = parent.join(&name);
    for p in [&parent, &orig] {
        anyhow::ensure!(
            !p.exists(),
            "{} exists: remove it first (nothing is overwritten)",
            p.display()
        );
    }
    let reader = BagReader::open(bag).with_context(|| format!("opening bag {}", bag.display()))?;
    let mut writer = ppt_rosbag::BagWriter::create(&fresh, ppt_rosbag::WriterOptions::default())
        .with_context(|| format!("creating {}", fresh.display()))?;
    let mut ids = std::collections::BTreeMap::new();
    for t in reader.topics() {
        let mut info = ppt_rosbag::TopicInfo::new(&t.name, &t.ros_type, &t.definition);
        info.type_hash = t.type_hash.clone();
        info.qos = (!t.offered_qos_profiles.is_empty()).then(|| t.offered_qos_profiles.clone());
        ids.insert(t.name.clone(), writer.add_topic(&info)?);
    }
    let mut input = super::recover::Recovering::new(reader.messages(&[]), false);
    let mut written = 0u64;
    for m in input.by_ref().flatten() {
        if let Some(id) = ids.get(&*m.topic) {
            writer.write(*id, m.log_time_ns, &m.data)?;
            written += 1;
        }
    }
    let summary = writer.finish()?;
    std::fs::rename(bag, &orig)
        .with_context(|| format!("moving {} to {}", bag.display(), orig.display()))?;
    std::fs::rename(&fresh, bag)
        .with_context(|| format!("moving {} to {}", fresh.display(), bag.display()))?;
    std::fs::remove_dir(&parent).with_context(|| format!("removing {}", parent.display()))?;
    println!(
        "reindexed {}: {written} messages in {} topics ({} in metadata.yaml); the original is {}",
        bag.display(),
        ids.len(),
        summary.metadata.message_count,
        orig.display()
    );
    if let Some(lost) = input.summary() {
        println!("  {lost}");
    }
    Ok(())
}
