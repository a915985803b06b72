//! `ppt dataset ...`: build trajectory datasets (Parquet table + manifest) from other formats.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Subcommand, ValueEnum};
use ppt_dataset::{
    clean_table, kitti_objects_to_tracks, parse_table, read_dataset, write_dataset, CleanBounds,
    ColumnSpec, KittiTrackSource, Provenance, TableImportOptions, TrajectoryTable,
};
use ppt_geometry::ObjectClass;

/// Which KITTI tracks to export.
#[derive(Clone, Copy, ValueEnum)]
pub enum KittiSource {
    /// Human ground truth of the train split.
    Labels,
    /// PC3T tracks on PointRCNN detections.
    Pc3t,
}

/// Dataset builders.
#[derive(Subcommand)]
pub enum DatasetCommand {
    /// Import a CSV/TSV trajectory file of another dataset (e.g. ETH/UCY `frame id x y`).
    FromTable {
        /// The table file.
        file: PathBuf,
        /// Column meanings in order: frame, id, x, y required; z, yaw, class, _ optional.
        #[arg(long)]
        columns: String,
        /// Frames per second of the frame column.
        #[arg(long)]
        hz: f64,
        /// Output dataset folder.
        #[arg(long)]
        out: PathBuf,
        /// Source name stored in the rows.
        #[arg(long, default_value = "table")]
        source: String,
        /// Class of rows without a class column.
        #[arg(long, default_value = "pedestrian")]
        class: ObjectClass,
    },
    /// Export KITTI tracking labels or PC3T tracks in the map frame.
    FromKitti {
        /// KITTI data folder (with calib/, oxts/, labels/, tracks/).
        #[arg(long)]
        root: PathBuf,
        /// Which tracks.
        #[arg(long, value_enum)]
        source: KittiSource,
        /// Sequences to export (comma-separated numbers); default: all that have the source.
        #[arg(long, value_delimiter = ',')]
        sequences: Vec<u32>,
        /// Output dataset folder.
        #[arg(long)]
        out: PathBuf,
    },
    /// Print a dataset's manifest and per-class track counts.
    Info {
        /// Dataset folder.
        dir: PathBuf,
    },
}

fn write_clean(
    out: &std::path::Path,
    table: &TrajectoryTable,
    provenance: Provenance,
) -> anyhow::Result<()> {
    let (clean, report) = clean_table(table, &CleanBounds::default());
    let m = write_dataset(out, &clean, provenance, Some(report))
        .with_context(|| format!("writing dataset {}", out.display()))?;
    println!(
        "wrote {}: {} rows, {} tracks, {} logs (cleaning: {} non-finite, {} duplicate stamps, {} jumps, {} short pieces dropped)",
        out.display(),
        m.rows,
        m.tracks,
        m.logs,
        report.non_finite_states,
        report.duplicate_stamps,
        report.jumps,
        report.short_pieces_dropped
    );
    Ok(())
}

impl DatasetCommand {
    /// Runs the chosen builder.
    pub fn run(self) -> anyhow::Result<()> {
        match self {
            DatasetCommand::FromTable {
                file,
                columns,
                hz,
                out,
                source,
                class,
            } => {
                let columns: ColumnSpec = columns.parse()?;
                let log = file
                    .file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_else(|| "table".into());
                let opts = TableImportOptions {
                    columns,
                    hz,
                    source: source.clone(),
                    log,
                    default_class: class,
                };
                let table = parse_table(&file, &opts)?;
                let provenance = Provenance {
                    detector: "external".into(),
                    tracker: source,
                    source_bag: file.display().to_string(),
                    source_bag_sha256: ppt_dataset::sha256_file(&file)?,
                    software_version: env!("CARGO_PKG_VERSION").into(),
                    ..Default::default()
                };
                write_clean(&out, &table, provenance)
            }
            DatasetCommand::FromKitti {
                root,
                source,
                sequences,
                out,
            } => {
                let kroot = ppt_kitti::KittiRoot::new(&root);
                let src = match source {
                    KittiSource::Labels => KittiTrackSource::Labels,
                    KittiSource::Pc3t => KittiTrackSource::Pc3t,
                };
                let seqs = if sequences.is_empty() {
                    kroot.sequences()?
                } else {
                    sequences
                };
                let mut table = TrajectoryTable::default();
                for s in seqs {
                    let seq = kroot
                        .load_sequence(s)
                        .with_context(|| format!("loading KITTI sequence {s:04}"))?;
                    if let Some(objs) = src.objects(&seq) {
                        table.extend(kitti_objects_to_tracks(&seq, objs, src.name()));
                    } else {
                        tracing::warn!("sequence {s:04} has no {} tracks; skipped", src.name());
                    }
                }
                let (detector, tracker) = match source {
                    KittiSource::Labels => ("ground-truth", "ground-truth"),
                    KittiSource::Pc3t => ("pointrcnn", "pc3t"),
                };
                let provenance = Provenance {
                    detector: detector.into(),
                    tracker: tracker.into(),
                    source_bag: root.display().to_string(),
                    software_version: env!("CARGO_PKG_VERSION").into(),
                    ..Default::default()
                };
                write_clean(&out, &table, provenance)
            }
            DatasetCommand::Info { dir } => {
                let (manifest, table) = read_dataset(&dir)?;
                println!("{}", serde_json::to_string_pretty(&manifest)?);
                let mut counts = std::collections::BTreeMap::new();
                for t in &table.tracks {
                    *counts.entry(t.class.name()).or_insert(0usize) += 1;
                }
                for (class, n) in counts {
                    println!("{class:>12}: {n} tracks");
                }
                Ok(())
            }
        }
    }
}
