//! `ppt export ...`: a trajectory dataset in the formats of the frameworks that train large
//! forecasting models. The conversion is `ppt_dataset::av2` and `ppt_dataset::scenarionet`; this module reads the dataset,
//! checks the flags and prints what was written and skipped (docs/export.md).

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use clap::{Args, Subcommand};
use ppt_dataset::av2::{export_av2, Av2Options, Av2Report, TrackCategory, STEP_NS};
use ppt_dataset::read_dataset_tree;
use ppt_dataset::scenarionet::export_scenarionet;

/// The flags both exports share: the dataset, the output and how scenarios are cut.
#[derive(Args)]
pub struct ScenarioArgs {
    /// The dataset: a Hive-partitioned `source=S/log=L/part-N.parquet` tree (`ppt run`'s
    /// `DIR/dataset`, ppt-fleet's), a dataset folder, a folder of older `shard_NNNNN` folders, or
    /// one `.parquet` table; local or `s3://BUCKET/PREFIX`.
    dataset: PathBuf,
    /// Output folder (must be absent or empty).
    #[arg(long)]
    out: PathBuf,
    /// Seconds between the starts of consecutive scenarios of a log, a multiple of 0.1;
    /// the default, 11, cuts non-overlapping scenarios.
    #[arg(long, default_value_t = 11.0)]
    stride_s: f64,
    /// Longest interval between two states of a track interpolated over onto the 10 Hz
    /// grid, seconds; longer gaps stay unobserved, and a log whose states are further apart
    /// (median) is skipped.
    #[arg(long, default_value_t = 0.3)]
    max_gap_s: f64,
    /// The `city` column (a ppt dataset records no city).
    #[arg(long, default_value = "unknown")]
    city: String,
    /// Also write the summary (counts, skipped logs) as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
}

/// Export formats.
#[derive(Subcommand)]
pub enum ExportCommand {
    /// Argoverse 2 motion-forecasting scenarios: one `ID/scenario_ID.parquet` per 11 s window
    /// of a log (10 Hz, 50 observed steps), av2's columns, focal and scored tracks
    /// (docs/export.md).
    Av2(ScenarioArgs),
    /// The same scenarios as a ScenarioNet dataset (pickled MetaDrive `ScenarioDescription`s
    /// with `dataset_summary.pkl` and `dataset_mapping.pkl`), the format UniTraj trains on
    /// (docs/export.md).
    Scenarionet(ScenarioArgs),
}

/// Seconds to nanoseconds for a flag that must be finite and non-negative.
fn flag_ns(flag: &str, seconds: f64) -> anyhow::Result<i64> {
    if !(0.0..=1e6).contains(&seconds) {
        bail!("{flag} {seconds} must be a number of seconds in [0, 1e6]");
    }
    Ok((seconds * 1e9).round() as i64)
}

/// The options of `ppt export av2`'s flags, refused when unusable.
fn av2_options(stride_s: f64, max_gap_s: f64, city: String) -> anyhow::Result<Av2Options> {
    let stride_ns = flag_ns("--stride-s", stride_s)?;
    if stride_ns < STEP_NS || stride_ns % STEP_NS != 0 {
        bail!("--stride-s {stride_s} must be a positive multiple of 0.1 s (av2's 10 Hz step)");
    }
    if city.is_empty() {
        bail!("--city must not be empty");
    }
    Ok(Av2Options {
        stride_steps: (stride_ns / STEP_NS) as usize,
        max_gap_ns: flag_ns("--max-gap-s", max_gap_s)?,
        city,
    })
}

fn print_report(format: &str, out: &Path, r: &Av2Report) {
    println!(
        "wrote {} {format} scenarios to {} ({} rows) from {} logs ({} windows)",
        r.scenarios,
        out.display(),
        r.rows,
        r.logs,
        r.windows
    );
    let cats: Vec<String> = TrackCategory::ALL
        .iter()
        .zip(r.tracks_per_category)
        .map(|(c, n)| format!("{c:?} {n}"))
        .collect();
    println!("tracks: {}", cats.join(", "));
    println!(
        "resampled to 10 Hz from states {:.3} s apart (median)",
        r.median_interval_s
    );
    println!(
        "skipped: {} logs shorter than a scenario, {} logs too sparse, {} windows without a \
         fully observed road user; dropped {} non-finite states, {} duplicate stamps",
        r.short_logs.len(),
        r.sparse_logs.len(),
        r.windows_without_focal,
        r.non_finite_states,
        r.duplicate_stamps
    );
    for s in r.short_logs.iter().chain(&r.sparse_logs) {
        println!("  skipped {}/{}: {}", s.source, s.log, s.reason);
    }
}

impl ExportCommand {
    /// Runs the chosen export.
    pub fn run(self) -> anyhow::Result<()> {
        let (args, format) = match self {
            ExportCommand::Av2(a) => (a, "av2"),
            ExportCommand::Scenarionet(a) => (a, "ScenarioNet"),
        };
        super::fresh::ensure_fresh(&args.out, "--out")?;
        let opts = av2_options(args.stride_s, args.max_gap_s, args.city)?;
        let dataset = &args.dataset;
        let (table, tree) = read_dataset_tree(dataset)
            .with_context(|| format!("reading dataset {}", dataset.display()))?;
        if table.num_rows() == 0 {
            bail!(
                "dataset {} has no rows ({} tables read): nothing to export",
                dataset.display(),
                tree.tables()
            );
        }
        tracing::info!(
            "{}: {} rows in {} tracks from {} tables",
            dataset.display(),
            table.num_rows(),
            table.tracks.len(),
            tree.tables()
        );
        if !tree.uncommitted_partitions.is_empty() {
            println!(
                "skipped {} uncommitted partitions of {}",
                tree.uncommitted_partitions.len(),
                dataset.display()
            );
        }
        let out = &args.out;
        let report = match format {
            "av2" => export_av2(&table, out, &opts),
            _ => export_scenarionet(&table, out, &opts).map(|(r, _)| r),
        }
        .with_context(|| format!("writing {format} scenarios to {}", out.display()))?;
        print_report(format, out, &report);
        if let Some(path) = &args.json {
            let text = serde_json::to_string_pretty(&report)?;
            std::fs::write(path, text + "\n")
                .with_context(|| format!("writing {}", path.display()))?;
        }
        if report.scenarios == 0 {
            bail!(
                "no scenario could be cut from {}: every log was skipped or had no road user \
                 observed for 11 s (see above)",
                dataset.display()
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flags_are_checked() {
        let o = av2_options(11.0, 0.3, "unknown".into()).unwrap();
        assert_eq!((o.stride_steps, o.max_gap_ns), (110, 300_000_000));
        assert_eq!(av2_options(0.5, 0.0, "x".into()).unwrap().stride_steps, 5);
        for (stride, gap, city) in [
            (0.0, 0.3, "x"),
            (0.25, 0.3, "x"),
            (f64::NAN, 0.3, "x"),
            (11.0, -1.0, "x"),
            (11.0, f64::INFINITY, "x"),
            (11.0, 0.3, ""),
        ] {
            assert!(
                av2_options(stride, gap, city.into()).is_err(),
                "{stride} {gap} {city:?}"
            );
        }
    }
}
