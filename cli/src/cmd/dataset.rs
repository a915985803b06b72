//! `ppt dataset ...`: build trajectory datasets (Parquet table + manifest) from other formats,
//! and describe one in any layout.

use std::path::PathBuf;

use anyhow::{bail, Context};
use clap::{Subcommand, ValueEnum};
use ppt_dataset::{
    clean_table, kitti_objects_to_tracks, list_dataset_tables, parse_table, table_columns,
    write_dataset, CleanBounds, ColumnSpec, KittiTrackSource, Provenance, TableImportOptions,
    TrajectoryTable,
};
use ppt_geometry::ObjectClass;

/// Which KITTI tracks to export.
#[derive(Clone, Copy, ValueEnum)]
pub enum KittiSource {
    /// Human ground truth of the train split.
    Labels,
    /// PC3T tracks on PointRCNN detections.
    Pc3t,
    /// Tracking results in the KITTI format under `--results` (one `NNNN.txt` per sequence,
    /// camera frame), e.g. what `ppt track --kitti --kitti-out DIR` writes.
    Results,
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
    /// Export KITTI tracking labels, PC3T tracks or any tracker's KITTI-format results in the
    /// map frame.
    FromKitti {
        /// KITTI data folder (with calib/, oxts/, labels/, tracks/).
        #[arg(long)]
        root: PathBuf,
        /// Which tracks.
        #[arg(long, value_enum)]
        source: KittiSource,
        /// With `--source results`: the folder of `NNNN.txt` result files.
        #[arg(long, required_if_eq("source", "results"))]
        results: Option<PathBuf>,
        /// With `--source results`: the source name stored in the rows and the manifest's
        /// tracker (e.g. `ab3dmot`).
        #[arg(long, default_value = "ppt-tracker")]
        name: String,
        /// Sequences to export (comma-separated numbers); default: all that have the source.
        #[arg(long, value_delimiter = ',')]
        sequences: Vec<u32>,
        /// Output dataset folder.
        #[arg(long)]
        out: PathBuf,
    },
    /// Print a dataset's tables, rows, columns, sources and logs, and per-class track counts
    /// (and the manifest of a single dataset folder). Every table is read and checked.
    Info {
        /// A dataset in any layout ppt writes, local or `s3://BUCKET/PREFIX`: a Hive tree
        /// (`source=S/log=L/part-N.parquet`, `ppt run`'s `OUT/dataset`), a dataset folder, a
        /// folder of older `shard_NNNNN` folders, or one table.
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
        "wrote {}: {} rows, {} tracks, {} logs (cleaning: {} non-finite, {} duplicate stamps, {} jumps, {} gaps, {} short pieces dropped)",
        out.display(),
        m.rows,
        m.tracks,
        m.logs,
        report.non_finite_states,
        report.duplicate_stamps,
        report.jumps,
        report.gaps,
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
                super::fresh::ensure_fresh(&out, "--out")?;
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
                results,
                name,
                sequences,
                out,
            } => {
                super::fresh::ensure_fresh(&out, "--out")?;
                let kroot = ppt_kitti::KittiRoot::new(&root);
                let seqs = if sequences.is_empty() {
                    kroot.sequences()?
                } else {
                    sequences
                };
                let (source_name, detector, tracker) = match source {
                    KittiSource::Labels => (
                        KittiTrackSource::Labels.name().to_string(),
                        "ground-truth",
                        "ground-truth".to_string(),
                    ),
                    KittiSource::Pc3t => (
                        KittiTrackSource::Pc3t.name().to_string(),
                        "pointrcnn",
                        "pc3t".to_string(),
                    ),
                    KittiSource::Results => (name.clone(), "pointrcnn", name.clone()),
                };
                let mut table = TrajectoryTable::default();
                for s in seqs {
                    let seq = kroot
                        .load_sequence(s)
                        .with_context(|| format!("loading KITTI sequence {s:04}"))?;
                    let objects = match (source, &results) {
                        (KittiSource::Labels, _) => seq.labels.clone(),
                        (KittiSource::Pc3t, _) => seq.pc3t.clone(),
                        (KittiSource::Results, Some(dir)) => {
                            let path = dir.join(format!("{s:04}.txt"));
                            if path.exists() {
                                let parsed = ppt_kitti::parse_tracking_file(&path)?;
                                if !parsed.skipped.is_empty() {
                                    tracing::warn!(
                                        "{}: {} malformed lines skipped",
                                        path.display(),
                                        parsed.skipped.len()
                                    );
                                }
                                Some(parsed.items)
                            } else {
                                None
                            }
                        }
                        (KittiSource::Results, None) => {
                            bail!("--source results needs --results DIR")
                        }
                    };
                    match objects {
                        Some(objs) => {
                            table.extend(kitti_objects_to_tracks(&seq, &objs, &source_name))
                        }
                        None => {
                            tracing::warn!("sequence {s:04} has no {source_name} tracks; skipped")
                        }
                    }
                }
                let provenance = Provenance {
                    detector: detector.into(),
                    tracker,
                    source_bag: results.as_ref().unwrap_or(&root).display().to_string(),
                    software_version: env!("CARGO_PKG_VERSION").into(),
                    ..Default::default()
                };
                write_clean(&out, &table, provenance)
            }
            DatasetCommand::Info { dir } => {
                let (tables, report) = list_dataset_tables(&dir)?;
                let mut table = TrajectoryTable::default();
                for t in &tables {
                    let (manifest, rows) = t.read_with_manifest()?;
                    if let (Some(m), 1) = (manifest, tables.len()) {
                        println!("{}", serde_json::to_string_pretty(&m)?);
                    }
                    table.extend(rows);
                }
                let joined = table.merge_split_tracks();
                let mut rows_by_source = std::collections::BTreeMap::new();
                for t in &table.tracks {
                    *rows_by_source.entry(t.source.as_str()).or_insert(0usize) += t.states.len();
                }
                println!(
                    "tables: {} ({} dataset folders, {} parts{})",
                    tables.len(),
                    report.folders,
                    report.parts,
                    if report.uncommitted_partitions.is_empty() {
                        String::new()
                    } else {
                        format!(
                            "; {} uncommitted partitions skipped",
                            report.uncommitted_partitions.len()
                        )
                    }
                );
                println!("rows: {}", table.num_rows());
                println!(
                    "tracks: {}{}",
                    table.tracks.len(),
                    if joined > 0 {
                        format!(" ({joined} pieces split over several tables joined)")
                    } else {
                        String::new()
                    }
                );
                println!("logs: {}", table.logs().len());
                println!("columns: {}", table_columns().join(", "));
                for (source, rows) in rows_by_source {
                    println!("source {source}: {rows} rows");
                }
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
