//! The Parquet layout of a trajectory table: one row per (source, log, track, timestamp).

use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

use arrow_array::{Array, ArrayRef, Float64Array, Int64Array, RecordBatch, StringArray};
use arrow_schema::{DataType, Field, Schema};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::arrow::ArrowWriter;
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;
use ppt_geometry::ObjectClass;

use crate::{DatasetError, State, Track, TrajectoryTable, SCHEMA_VERSION};

/// Key of the Parquet file metadata entry holding the schema version.
const VERSION_KEY: &str = "ppt.schema_version";
/// Floating-point columns in row-layout order.
const FLOAT_COLUMNS: [&str; 10] = [
    "x", "y", "z", "yaw", "length", "width", "height", "vx", "vy", "score",
];

/// The table's column names, in file order.
pub fn table_columns() -> Vec<String> {
    schema().fields().iter().map(|f| f.name().clone()).collect()
}

fn schema() -> Schema {
    let mut fields = vec![
        Field::new("source", DataType::Utf8, false),
        Field::new("log", DataType::Utf8, false),
        Field::new("track_id", DataType::Int64, false),
        Field::new("stamp_ns", DataType::Int64, false),
        Field::new("class", DataType::Utf8, false),
    ];
    fields.extend(
        FLOAT_COLUMNS
            .iter()
            .map(|n| Field::new(*n, DataType::Float64, false)),
    );
    Schema::new(fields)
}

/// Maps a Parquet error on `path` to [`DatasetError::Parquet`].
pub(crate) fn parquet_err(
    path: &Path,
) -> impl FnOnce(parquet::errors::ParquetError) -> DatasetError + '_ {
    move |source| DatasetError::Parquet {
        path: path.to_path_buf(),
        source,
    }
}

/// Rows per record batch handed to the Parquet writer: what a write holds in Arrow arrays at
/// once, whatever the size of the table.
const ROWS_PER_BATCH: usize = 8192;
/// Rows per Parquet row group: what the writer holds encoded before it writes them out.
const ROWS_PER_ROW_GROUP: usize = 8 * ROWS_PER_BATCH;

/// Writes a table to a Parquet file (Snappy-compressed), tagging it with [`SCHEMA_VERSION`].
/// The rows go out [`ROWS_PER_BATCH`] at a time in row groups of [`ROWS_PER_ROW_GROUP`], so
/// the memory a write takes beside the table stays bounded (a recorder's shard of a busy
/// minute is hundreds of thousands of rows).
pub fn write_parquet(path: &Path, table: &TrajectoryTable) -> Result<(), DatasetError> {
    let schema = Arc::new(schema());
    let mut rows = table
        .tracks
        .iter()
        .flat_map(|t| t.states.iter().map(move |s| (t, s)))
        .peekable();
    let batches = std::iter::from_fn(|| {
        rows.peek()?;
        Some(row_batch(&schema, rows.by_ref().take(ROWS_PER_BATCH)))
    });
    write_batches(
        path,
        schema.clone(),
        batches,
        vec![KeyValue::new(
            VERSION_KEY.to_string(),
            SCHEMA_VERSION.to_string(),
        )],
    )
}

/// One record batch of [`schema`] holding `rows`.
fn row_batch<'a>(
    schema: &Arc<Schema>,
    rows: impl Iterator<Item = (&'a Track, &'a State)>,
) -> Result<RecordBatch, DatasetError> {
    let mut source = Vec::with_capacity(ROWS_PER_BATCH);
    let mut log = Vec::with_capacity(ROWS_PER_BATCH);
    let mut track_id = Vec::with_capacity(ROWS_PER_BATCH);
    let mut stamp = Vec::with_capacity(ROWS_PER_BATCH);
    let mut class = Vec::with_capacity(ROWS_PER_BATCH);
    let mut floats: Vec<Vec<f64>> = vec![Vec::with_capacity(ROWS_PER_BATCH); FLOAT_COLUMNS.len()];
    for (t, s) in rows {
        source.push(t.source.as_str());
        log.push(t.log.as_str());
        track_id.push(t.track_id);
        stamp.push(s.stamp_ns);
        class.push(t.class.name());
        let values = [s.x, s.y, s.z, s.yaw, s.l, s.w, s.h, s.vx, s.vy, s.score];
        for (col, v) in floats.iter_mut().zip(values) {
            col.push(v);
        }
    }
    let mut columns: Vec<ArrayRef> = vec![
        Arc::new(StringArray::from(source)),
        Arc::new(StringArray::from(log)),
        Arc::new(Int64Array::from(track_id)),
        Arc::new(Int64Array::from(stamp)),
        Arc::new(StringArray::from(class)),
    ];
    columns.extend(
        floats
            .into_iter()
            .map(|c| Arc::new(Float64Array::from(c)) as ArrayRef),
    );
    Ok(RecordBatch::try_new(schema.clone(), columns)?)
}

/// Writes one record batch to a new Parquet file at `path` (Snappy-compressed), with
/// `metadata` as the file's key-value metadata (none when empty).
pub(crate) fn write_batch(
    path: &Path,
    schema: Arc<Schema>,
    batch: &RecordBatch,
    metadata: Vec<KeyValue>,
) -> Result<(), DatasetError> {
    write_batches(path, schema, std::iter::once(Ok(batch.clone())), metadata)
}

/// Writes `batches` to a new Parquet file at `path` (Snappy-compressed) in row groups of at
/// most [`ROWS_PER_ROW_GROUP`] rows, with `metadata` as the file's key-value metadata (none
/// when empty).
fn write_batches(
    path: &Path,
    schema: Arc<Schema>,
    batches: impl Iterator<Item = Result<RecordBatch, DatasetError>>,
    metadata: Vec<KeyValue>,
) -> Result<(), DatasetError> {
    let props = WriterProperties::builder()
        .set_compression(parquet::basic::Compression::SNAPPY)
        .set_max_row_group_row_count(Some(ROWS_PER_ROW_GROUP))
        .set_key_value_metadata((!metadata.is_empty()).then_some(metadata))
        .build();
    let file = std::fs::File::create(path).map_err(|e| DatasetError::io(path, e))?;
    let mut writer = ArrowWriter::try_new(file, schema, Some(props)).map_err(parquet_err(path))?;
    for batch in batches {
        writer.write(&batch?).map_err(parquet_err(path))?;
    }
    writer.close().map_err(parquet_err(path))?;
    Ok(())
}

/// A column of `batch` as `T`, or a [`DatasetError::Column`] naming what is wrong.
pub(crate) fn column<'a, T: 'static>(
    path: &Path,
    batch: &'a RecordBatch,
    name: &str,
) -> Result<&'a T, DatasetError> {
    let problem = |p: String| DatasetError::Column {
        path: path.to_path_buf(),
        column: name.to_string(),
        problem: p,
    };
    let col = batch
        .column_by_name(name)
        .ok_or_else(|| problem("missing".into()))?;
    if col.null_count() > 0 {
        return Err(problem("has null values".into()));
    }
    col.as_any()
        .downcast_ref::<T>()
        .ok_or_else(|| problem(format!("unexpected type {}", col.data_type())))
}

/// Reads a table written by [`write_parquet`] (or any file with the same columns). Rows are grouped
/// into tracks by (source, log, track_id) in order of first appearance and sorted by time.
pub fn read_parquet(path: &Path) -> Result<TrajectoryTable, DatasetError> {
    let file = std::fs::File::open(path).map_err(|e| DatasetError::io(path, e))?;
    let builder = ParquetRecordBatchReaderBuilder::try_new(file).map_err(parquet_err(path))?;
    if let Some(kv) = builder.metadata().file_metadata().key_value_metadata() {
        if let Some(v) = kv.iter().find(|kv| kv.key == VERSION_KEY) {
            let found = v.value.as_deref().unwrap_or("").parse::<u32>().unwrap_or(0);
            if found != SCHEMA_VERSION {
                return Err(DatasetError::SchemaVersion {
                    path: path.to_path_buf(),
                    found,
                    expected: SCHEMA_VERSION,
                });
            }
        }
    }
    let reader = builder.build().map_err(parquet_err(path))?;
    let mut index: HashMap<(String, String, i64), usize> = HashMap::new();
    let mut table = TrajectoryTable::default();
    for batch in reader {
        let batch = batch?;
        let source = column::<StringArray>(path, &batch, "source")?;
        let log = column::<StringArray>(path, &batch, "log")?;
        let track_id = column::<Int64Array>(path, &batch, "track_id")?;
        let stamp = column::<Int64Array>(path, &batch, "stamp_ns")?;
        let class = column::<StringArray>(path, &batch, "class")?;
        let floats = FLOAT_COLUMNS
            .iter()
            .map(|n| column::<Float64Array>(path, &batch, n))
            .collect::<Result<Vec<_>, _>>()?;
        for row in 0..batch.num_rows() {
            let f = |c: usize| floats.get(c).map(|a| a.value(row)).unwrap_or(f64::NAN);
            let key = (
                source.value(row).to_string(),
                log.value(row).to_string(),
                track_id.value(row),
            );
            let slot = match index.get(&key) {
                Some(&i) => i,
                None => {
                    let cls = ObjectClass::from_name(class.value(row)).map_err(|e| {
                        DatasetError::Column {
                            path: path.to_path_buf(),
                            column: "class".into(),
                            problem: e.to_string(),
                        }
                    })?;
                    table.tracks.push(Track {
                        source: key.0.clone(),
                        log: key.1.clone(),
                        track_id: key.2,
                        class: cls,
                        states: Vec::new(),
                    });
                    index.insert(key, table.tracks.len() - 1);
                    table.tracks.len() - 1
                }
            };
            if let Some(track) = table.tracks.get_mut(slot) {
                track.states.push(State {
                    stamp_ns: stamp.value(row),
                    x: f(0),
                    y: f(1),
                    z: f(2),
                    yaw: f(3),
                    l: f(4),
                    w: f(5),
                    h: f(6),
                    vx: f(7),
                    vy: f(8),
                    score: f(9),
                });
            }
        }
    }
    for t in &mut table.tracks {
        t.states.sort_by_key(|s| s.stamp_ns);
    }
    Ok(table)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::track::tests::state;

    pub(crate) fn sample_table() -> TrajectoryTable {
        TrajectoryTable {
            tracks: vec![
                Track {
                    source: "gt".into(),
                    log: "0000".into(),
                    track_id: 3,
                    class: ObjectClass::Car,
                    states: vec![state(0.0, 1.0, 2.0), state(0.1, 1.5, 2.0)],
                },
                Track {
                    source: "gt".into(),
                    log: "0001".into(),
                    track_id: 3,
                    class: ObjectClass::Pedestrian,
                    states: vec![state(0.0, -1.0, 0.25)],
                },
            ],
        }
    }

    #[test]
    fn round_trip_keeps_every_field() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.parquet");
        let mut table = sample_table();
        table.tracks[0].states[1].vx = 5.0;
        table.tracks[0].states[1].yaw = -3.0;
        table.tracks[0].states[1].score = 0.25;
        write_parquet(&p, &table).unwrap();
        let back = read_parquet(&p).unwrap();
        assert_eq!(back, table);
        assert_eq!(back.num_rows(), 3);
    }

    #[test]
    fn a_large_table_goes_out_in_bounded_row_groups_and_reads_back_whole() {
        // Three tracks whose rows straddle batch and row-group boundaries.
        let lens = [
            ROWS_PER_ROW_GROUP + 5,
            ROWS_PER_BATCH - 1,
            2 * ROWS_PER_BATCH + 3,
        ];
        let tracks: Vec<Track> = lens
            .iter()
            .enumerate()
            .map(|(i, &n)| Track {
                source: "det+trk".into(),
                log: "drive".into(),
                track_id: i as i64,
                class: ObjectClass::Car,
                states: (0..n)
                    .map(|k| state(k as f64 * 0.1, k as f64, i as f64))
                    .collect(),
            })
            .collect();
        let table = TrajectoryTable { tracks };
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.parquet");
        write_parquet(&p, &table).unwrap();
        let meta = ParquetRecordBatchReaderBuilder::try_new(std::fs::File::open(&p).unwrap())
            .unwrap()
            .metadata()
            .clone();
        let total: usize = lens.iter().sum();
        assert_eq!(meta.num_row_groups(), total.div_ceil(ROWS_PER_ROW_GROUP));
        assert!(meta
            .row_groups()
            .iter()
            .all(|g| g.num_rows() as usize <= ROWS_PER_ROW_GROUP));
        assert_eq!(read_parquet(&p).unwrap(), table);
    }
}
