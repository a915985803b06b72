//! Trajectory datasets shared by pseudo-labels and ground truth: one Parquet table with one row per
//! (source, log, track, timestamp) in the `map` frame, and a JSON manifest that records where the
//! rows came from. Forecasting trains and evaluates on these tables only, so a table made from a
//! tracker's output and one made from human labels are interchangeable.

#![deny(missing_docs)]

pub mod av2;
mod clean;
mod error;
mod import_table;
mod kitti;
mod manifest;
mod parquet_io;
pub mod remote;
pub mod scenarionet;
mod shards;
mod store;
mod track;
mod tree;

pub use clean::{clean_table, CleanBounds, CleanReport};
pub use error::DatasetError;
pub use import_table::{
    parse_table, parse_table_text, ColumnSpec, TableColumn, TableImportOptions,
};
pub use kitti::{kitti_objects_to_tracks, KittiTrackSource};
pub use manifest::{sha256_file, Manifest, Provenance, SCHEMA_VERSION};
pub use parquet_io::{read_parquet, table_columns, write_parquet};
pub use shards::{part_file, part_manifest_file, partition_dir, ShardWriter, PART_PREFIX};
pub use store::{read_dataset, read_datasets, write_dataset, MANIFEST_FILE, TABLE_FILE};
pub use track::{fill_velocities, State, Track, TrajectoryTable};
pub use tree::{list_dataset_tables, read_dataset_tree, TableRef, TreeReport};
