//! Argoverse 2 motion-forecasting scenarios from a trajectory table, for the frameworks that
//! train large forecasting models on av2 (`ppt export av2`).
//!
//! A scenario is 11 s at 10 Hz ([`SCENARIO_STEPS`] timesteps, the first [`OBSERVED_STEPS`]
//! observed) of one (source, log): every track is resampled onto the scenario's 10 Hz grid, one
//! track is the focal track, the other fully observed road users are scored. One Parquet file per
//! scenario with the columns, types and row layout of av2's `scenario_serialization.py`
//! ([`COLUMNS`]); [`read_scenario_parquet`] reads one back and checks that layout. Every choice
//! (grid, windows, gaps, classes, categories, city) is described in `docs/export.md`.

use std::collections::{BTreeMap, HashSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow_array::{ArrayRef, BooleanArray, Float64Array, Int64Array, RecordBatch};
use arrow_array::{LargeStringArray, StringArray};
use arrow_schema::{DataType, Field, Schema};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use ppt_geometry::{ObjectClass, StampNs};
use serde::Serialize;

use crate::parquet_io::{column, parquet_err, write_batch};
use crate::{DatasetError, State, TrajectoryTable};

/// Time between two timesteps of a scenario: av2's 10 Hz.
pub const STEP_NS: i64 = 100_000_000;
/// Timesteps of a scenario: 11 s at 10 Hz.
pub const SCENARIO_STEPS: usize = 110;
/// Timesteps of the observed part (5 s), the rest (6 s) being the future to forecast.
pub const OBSERVED_STEPS: usize = 50;

/// The columns of an av2 scenario file in order, with their Arrow types, as
/// `serialize_argoverse_scenario_parquet` (pandas `to_parquet` through pyarrow) writes them.
pub const COLUMNS: [(&str, DataType); 16] = [
    ("observed", DataType::Boolean),
    ("track_id", DataType::Utf8),
    ("object_type", DataType::Utf8),
    ("object_category", DataType::Int64),
    ("timestep", DataType::Int64),
    ("position_x", DataType::Float64),
    ("position_y", DataType::Float64),
    ("heading", DataType::Float64),
    ("velocity_x", DataType::Float64),
    ("velocity_y", DataType::Float64),
    ("scenario_id", DataType::Utf8),
    ("start_timestamp", DataType::Int64),
    ("end_timestamp", DataType::Int64),
    ("num_timestamps", DataType::Int64),
    ("focal_track_id", DataType::Utf8),
    ("city", DataType::Utf8),
];

/// av2's `TrackCategory`: how a track is scored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
pub enum TrackCategory {
    /// 0: a short or interrupted track, context only.
    TrackFragment,
    /// 1: context track, not scored.
    UnscoredTrack,
    /// 2: scored in multi-agent forecasting.
    ScoredTrack,
    /// 3: the scenario's one focal track, scored in single-agent forecasting.
    FocalTrack,
}

impl TrackCategory {
    /// Every category, in av2's value order.
    pub const ALL: [TrackCategory; 4] = [
        TrackCategory::TrackFragment,
        TrackCategory::UnscoredTrack,
        TrackCategory::ScoredTrack,
        TrackCategory::FocalTrack,
    ];

    /// The integer av2 stores in `object_category`.
    pub fn value(self) -> i64 {
        match self {
            TrackCategory::TrackFragment => 0,
            TrackCategory::UnscoredTrack => 1,
            TrackCategory::ScoredTrack => 2,
            TrackCategory::FocalTrack => 3,
        }
    }

    /// The category of an `object_category` value.
    pub fn from_value(v: i64) -> Option<Self> {
        Self::ALL.into_iter().find(|c| c.value() == v)
    }
}

/// av2's `ObjectType` value (the `object_type` string) for a ppt class. Cars, trucks and
/// trailers are `vehicle` (av2 keeps only buses apart among motor vehicles); ppt's motorcycle
/// and bicycle classes are the vehicle with its rider, av2's `motorcyclist` and `cyclist`.
pub fn object_type(class: ObjectClass) -> &'static str {
    match class {
        ObjectClass::Car | ObjectClass::Truck | ObjectClass::Trailer => "vehicle",
        ObjectClass::Bus => "bus",
        ObjectClass::Motorcycle => "motorcyclist",
        ObjectClass::Bicycle => "cyclist",
        ObjectClass::Pedestrian => "pedestrian",
        ObjectClass::Unknown => "unknown",
    }
}

/// True for av2's dynamic object types, the ones a focal or scored track may have (av2 scores
/// road users, never `static`, `background`, `construction`, `riderless_bicycle` or `unknown`).
pub fn is_dynamic(object_type: &str) -> bool {
    matches!(
        object_type,
        "vehicle" | "pedestrian" | "motorcyclist" | "cyclist" | "bus"
    )
}

/// How scenarios are cut from the logs of a table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Av2Options {
    /// Timesteps (of 0.1 s) between the starts of consecutive scenarios of a log; the default,
    /// [`SCENARIO_STEPS`], cuts non-overlapping scenarios.
    pub stride_steps: usize,
    /// Longest interval between two states of a track that a grid time in between is
    /// interpolated over, nanoseconds; a longer gap leaves the grid times in it unobserved.
    pub max_gap_ns: i64,
    /// The `city` column of every scenario.
    pub city: String,
}

impl Default for Av2Options {
    fn default() -> Self {
        Self {
            stride_steps: SCENARIO_STEPS,
            max_gap_ns: 300_000_000,
            city: "unknown".into(),
        }
    }
}

/// One state of a track at one timestep of a scenario (av2's `ObjectState`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Av2State {
    /// Timestep, 0..[`SCENARIO_STEPS`].
    pub timestep: i64,
    /// Position x, metres (the dataset's `map` frame).
    pub x: f64,
    /// Position y, metres.
    pub y: f64,
    /// Heading, radians in (-pi, pi].
    pub heading: f64,
    /// Velocity x, m/s.
    pub vx: f64,
    /// Velocity y, m/s.
    pub vy: f64,
    /// The box's height and size, which av2's files do not carry (`None` when read from one,
    /// or when the dataset's values are not finite); ScenarioNet's have them.
    pub shape: Option<BoxShape>,
}

/// A state's box beyond av2's columns.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BoxShape {
    /// Centre height, metres, `map` frame.
    pub z: f64,
    /// Length along the heading, metres.
    pub length: f64,
    /// Width, metres.
    pub width: f64,
    /// Height, metres.
    pub height: f64,
}

impl Av2State {
    /// Whether the state is in the observed part (av2's `observed` column).
    pub fn observed(&self) -> bool {
        self.timestep < OBSERVED_STEPS as i64
    }
}

/// A track of a scenario (av2's `Track`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Av2Track {
    /// The dataset's track id as a string.
    pub track_id: String,
    /// av2 object type ([`object_type`]).
    pub object_type: String,
    /// How the track is scored.
    pub category: TrackCategory,
    /// States at the timesteps the track has, in timestep order.
    pub states: Vec<Av2State>,
}

/// One scenario (av2's `ArgoverseScenario`, without the map).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Av2Scenario {
    /// Identifier, also the file and folder name: `SOURCE_LOG_STEP` with characters outside
    /// `[A-Za-z0-9._-]` replaced by `-` and `STEP` the first timestep's index on the log's grid.
    pub scenario_id: String,
    /// The dataset source the tracks come from.
    pub source: String,
    /// The dataset log the tracks come from.
    pub log: String,
    /// Time of timestep 0, nanoseconds (the dataset's clock).
    pub start_timestamp_ns: i64,
    /// Time of the last timestep, nanoseconds.
    pub end_timestamp_ns: i64,
    /// Number of timesteps ([`SCENARIO_STEPS`]).
    pub num_timestamps: i64,
    /// Track id of the focal track.
    pub focal_track_id: String,
    /// The `city` column.
    pub city: String,
    /// The tracks, by track id (numerically where the ids are numbers).
    pub tracks: Vec<Av2Track>,
}

/// A log left out of the export, with why.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SkippedLog {
    /// Dataset source.
    pub source: String,
    /// Dataset log.
    pub log: String,
    /// Why it gave no scenario.
    pub reason: String,
}

/// What an export did: what it cut, what it skipped and what it dropped.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Av2Report {
    /// (source, log) pairs in the table.
    pub logs: usize,
    /// Logs shorter than one scenario (10.9 s from the first to the last state), skipped.
    pub short_logs: Vec<SkippedLog>,
    /// Logs whose states are further apart than `max_gap_ns` (median interval), skipped.
    pub sparse_logs: Vec<SkippedLog>,
    /// Windows cut from the logs that were long enough (windows without any state, in a gap of
    /// a log, are passed over and not counted).
    pub windows: usize,
    /// Windows skipped because no road user was observed at every timestep (no focal track).
    pub windows_without_focal: usize,
    /// Scenarios written.
    pub scenarios: usize,
    /// Tracks written over all scenarios, per category (av2 value order).
    pub tracks_per_category: [usize; 4],
    /// Rows (track states) written over all scenarios.
    pub rows: usize,
    /// Dataset states dropped because a position, heading or velocity was not finite.
    pub non_finite_states: usize,
    /// Dataset states dropped because their track already had a state at that stamp.
    pub duplicate_stamps: usize,
    /// Median interval between consecutive states of a track over the exported logs, seconds
    /// (0 when no log had two), the rate the resampling started from.
    pub median_interval_s: f64,
}

/// A track of one log: class and finite, time-ordered, stamp-unique states.
struct LogTrack {
    track_id: i64,
    class: ObjectClass,
    states: Vec<State>,
}

/// The tracks of a table grouped by (source, log), tracks split over several tables merged, with
/// non-finite and duplicate states dropped and counted.
fn group_logs(
    table: &TrajectoryTable,
    report: &mut Av2Report,
) -> BTreeMap<(String, String), Vec<LogTrack>> {
    let mut logs: BTreeMap<(String, String), BTreeMap<i64, LogTrack>> = BTreeMap::new();
    for t in &table.tracks {
        let entry = logs
            .entry((t.source.clone(), t.log.clone()))
            .or_default()
            .entry(t.track_id)
            .or_insert_with(|| LogTrack {
                track_id: t.track_id,
                class: t.class,
                states: Vec::new(),
            });
        for s in &t.states {
            if [s.x, s.y, s.yaw, s.vx, s.vy].iter().all(|v| v.is_finite()) {
                entry.states.push(*s);
            } else {
                report.non_finite_states += 1;
            }
        }
    }
    logs.into_iter()
        .map(|(key, tracks)| {
            let tracks = tracks
                .into_values()
                .filter_map(|mut t| {
                    t.states.sort_by_key(|s| s.stamp_ns);
                    let before = t.states.len();
                    t.states.dedup_by_key(|s| s.stamp_ns);
                    report.duplicate_stamps += before - t.states.len();
                    (!t.states.is_empty()).then_some(t)
                })
                .collect();
            (key, tracks)
        })
        .collect()
}

/// Wraps an angle to (-pi, pi].
fn wrap(a: f64) -> f64 {
    let w = a.rem_euclid(std::f64::consts::TAU);
    if w > std::f64::consts::PI {
        w - std::f64::consts::TAU
    } else {
        w
    }
}

/// The state of a track at timestep `k` of a window starting at `start`: the state at that stamp,
/// else the interpolation of the two around it when they are at most `max_gap_ns` apart (heading
/// along the shorter arc), else none.
fn state_at(states: &[State], start: StampNs, k: i64, max_gap_ns: i64) -> Option<Av2State> {
    let at = start.checked_add(k.checked_mul(STEP_NS)?)?;
    let i = states.partition_point(|s| s.stamp_ns < at);
    let (a, b, f) = match (i.checked_sub(1).and_then(|j| states.get(j)), states.get(i)) {
        (_, Some(b)) if b.stamp_ns == at => (b, b, 0.0),
        (Some(a), Some(b)) if b.stamp_ns.saturating_sub(a.stamp_ns) <= max_gap_ns => (
            a,
            b,
            (at - a.stamp_ns) as f64 / (b.stamp_ns - a.stamp_ns) as f64,
        ),
        _ => return None,
    };
    let lerp = |p: f64, q: f64| if f == 0.0 { p } else { p + f * (q - p) };
    let shape = BoxShape {
        z: lerp(a.z, b.z),
        length: lerp(a.l, b.l),
        width: lerp(a.w, b.w),
        height: lerp(a.h, b.h),
    };
    let finite = [shape.z, shape.length, shape.width, shape.height]
        .iter()
        .all(|v| v.is_finite());
    Some(Av2State {
        timestep: k,
        x: lerp(a.x, b.x),
        y: lerp(a.y, b.y),
        heading: wrap(a.yaw + f * wrap(b.yaw - a.yaw)),
        vx: lerp(a.vx, b.vx),
        vy: lerp(a.vy, b.vy),
        shape: finite.then_some(shape),
    })
}

/// `s` with every character outside `[A-Za-z0-9._-]` replaced by `-`.
fn file_safe(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-') {
                c
            } else {
                '-'
            }
        })
        .collect()
}

fn median(mut v: Vec<i64>) -> Option<i64> {
    if v.is_empty() {
        return None;
    }
    let mid = v.len() / 2;
    Some(*v.select_nth_unstable(mid).1)
}

/// Cuts the av2 scenarios of a table, handing each to `emit` in (source, log, start) order, and
/// returns what was cut and skipped. Fails only when `opts` are unusable or `emit` fails.
pub fn build_scenarios<E: From<DatasetError>>(
    table: &TrajectoryTable,
    opts: &Av2Options,
    mut emit: impl FnMut(Av2Scenario) -> Result<(), E>,
) -> Result<Av2Report, E> {
    if opts.stride_steps == 0 {
        return Err(
            DatasetError::Argument("the scenario stride must be at least one step".into()).into(),
        );
    }
    if opts.max_gap_ns < 0 {
        return Err(DatasetError::Argument("the largest gap must not be negative".into()).into());
    }
    let mut report = Av2Report::default();
    let logs = group_logs(table, &mut report);
    report.logs = logs.len();
    let span_ns = (SCENARIO_STEPS as i64 - 1) * STEP_NS;
    let mut intervals_all = Vec::new();
    for ((source, log), tracks) in logs {
        let skipped = |reason: String| SkippedLog {
            source: source.clone(),
            log: log.clone(),
            reason,
        };
        let first = tracks
            .iter()
            .filter_map(|t| t.states.first())
            .map(|s| s.stamp_ns)
            .min();
        let last = tracks
            .iter()
            .filter_map(|t| t.states.last())
            .map(|s| s.stamp_ns)
            .max();
        let (Some(first), Some(last)) = (first, last) else {
            report.short_logs.push(skipped("no finite state".into()));
            continue;
        };
        if last.saturating_sub(first) < span_ns {
            let reason = format!(
                "{:.2} s from its first to its last state, a scenario needs {:.1} s",
                last.saturating_sub(first) as f64 * 1e-9,
                span_ns as f64 * 1e-9
            );
            tracing::info!("{source}/{log}: skipped, {reason}");
            report.short_logs.push(skipped(reason));
            continue;
        }
        let intervals: Vec<i64> = tracks
            .iter()
            .flat_map(|t| {
                t.states
                    .windows(2)
                    .map(|w| w[1].stamp_ns.saturating_sub(w[0].stamp_ns))
            })
            .collect();
        match median(intervals.clone()) {
            Some(m) if m <= opts.max_gap_ns => {}
            m => {
                let reason = match m {
                    Some(m) => format!(
                        "its states are {:.3} s apart (median), more than the largest gap \
                         interpolated over ({:.3} s; raise it to export this log)",
                        m as f64 * 1e-9,
                        opts.max_gap_ns as f64 * 1e-9
                    ),
                    None => "no track has two states".into(),
                };
                tracing::warn!("{source}/{log}: skipped, {reason}");
                report.sparse_logs.push(skipped(reason));
                continue;
            }
        }
        intervals_all.extend(intervals);
        let mut stamps: Vec<i64> = tracks
            .iter()
            .flat_map(|t| t.states.iter().map(|s| s.stamp_ns))
            .collect();
        stamps.sort_unstable();
        stamps.dedup();
        let mut w = 0usize;
        loop {
            // Stamps near the ends of i64 end the windows instead of overflowing.
            let start_step = w.saturating_mul(opts.stride_steps);
            let start = i64::try_from(start_step)
                .ok()
                .and_then(|n| n.checked_mul(STEP_NS))
                .and_then(|d| first.checked_add(d));
            let Some(start) = start.filter(|s| s.checked_add(span_ns).is_some_and(|e| e <= last))
            else {
                break;
            };
            // A window without any state is no window: go to the first one that reaches the
            // next state (a log with a gap of hours, or a stray stamp, costs nothing).
            let next = stamps.get(stamps.partition_point(|&t| t < start)).copied();
            let Some(next) = next else { break };
            if next > start + span_ns {
                let stride_ns = opts.stride_steps as i128 * STEP_NS as i128;
                let need = next as i128 - span_ns as i128 - first as i128;
                let jump = (need + stride_ns - 1).div_euclid(stride_ns);
                w = usize::try_from(jump).unwrap_or(usize::MAX).max(w + 1);
                continue;
            }
            w += 1;
            report.windows += 1;
            let Some(scenario) = cut_window(&source, &log, &tracks, start, start_step, opts) else {
                report.windows_without_focal += 1;
                continue;
            };
            report.scenarios += 1;
            for t in &scenario.tracks {
                if let Some(n) = report
                    .tracks_per_category
                    .get_mut(t.category.value() as usize)
                {
                    *n += 1;
                }
                report.rows += t.states.len();
            }
            emit(scenario)?;
        }
    }
    report.median_interval_s = median(intervals_all).map_or(0.0, |m| m as f64 * 1e-9);
    Ok(report)
}

/// The scenario of the window starting at `start`, or `None` when no road user is observed at
/// every timestep.
fn cut_window(
    source: &str,
    log: &str,
    tracks: &[LogTrack],
    start: StampNs,
    start_step: usize,
    opts: &Av2Options,
) -> Option<Av2Scenario> {
    let end = start + (SCENARIO_STEPS as i64 - 1) * STEP_NS;
    let current = OBSERVED_STEPS as i64 - 1;
    // (track, its states, path length) of the tracks with a state in the window.
    let mut found: Vec<(&LogTrack, Vec<Av2State>, f64)> = Vec::new();
    for t in tracks {
        let (Some(a), Some(b)) = (t.states.first(), t.states.last()) else {
            continue;
        };
        if b.stamp_ns < start || a.stamp_ns > end {
            continue;
        }
        let states: Vec<Av2State> = (0..SCENARIO_STEPS as i64)
            .filter_map(|k| state_at(&t.states, start, k, opts.max_gap_ns))
            .collect();
        if states.is_empty() {
            continue;
        }
        let path: f64 = states
            .windows(2)
            .map(|w| (w[1].x - w[0].x).hypot(w[1].y - w[0].y))
            .sum();
        found.push((t, states, path));
    }
    let full = |t: &LogTrack, s: &[Av2State]| {
        s.len() == SCENARIO_STEPS && is_dynamic(object_type(t.class))
    };
    // The focal track: the fully observed road user that travels furthest (ties: lower id).
    let focal = found
        .iter()
        .filter(|(t, s, _)| full(t, s))
        .max_by(|a, b| a.2.total_cmp(&b.2).then(b.0.track_id.cmp(&a.0.track_id)))
        .map(|(t, _, _)| t.track_id)?;
    let tracks = found
        .into_iter()
        .map(|(t, states, _)| {
            let category = if t.track_id == focal {
                TrackCategory::FocalTrack
            } else if full(t, &states) {
                TrackCategory::ScoredTrack
            } else if states.iter().any(|s| s.timestep == current) {
                TrackCategory::UnscoredTrack
            } else {
                TrackCategory::TrackFragment
            };
            Av2Track {
                track_id: t.track_id.to_string(),
                object_type: object_type(t.class).to_string(),
                category,
                states,
            }
        })
        .collect();
    Some(Av2Scenario {
        scenario_id: file_safe(&format!("{source}_{log}_{start_step:06}")),
        source: source.to_string(),
        log: log.to_string(),
        start_timestamp_ns: start,
        end_timestamp_ns: end,
        num_timestamps: SCENARIO_STEPS as i64,
        focal_track_id: focal.to_string(),
        city: opts.city.clone(),
        tracks,
    })
}

/// The Arrow schema of a scenario file ([`COLUMNS`], nullable as pandas writes them).
pub fn scenario_schema() -> Schema {
    Schema::new(
        COLUMNS
            .iter()
            .map(|(n, t)| Field::new(*n, t.clone(), true))
            .collect::<Vec<_>>(),
    )
}

/// Writes a scenario as one av2 Parquet file (Snappy, as pandas writes it): one row per track
/// state, tracks in order, each in timestep order.
pub fn write_scenario_parquet(path: &Path, scenario: &Av2Scenario) -> Result<(), DatasetError> {
    let rows: Vec<(&Av2Track, &Av2State)> = scenario
        .tracks
        .iter()
        .flat_map(|t| t.states.iter().map(move |s| (t, s)))
        .collect();
    let n = rows.len();
    let strings = |v: Vec<&str>| Arc::new(StringArray::from(v)) as ArrayRef;
    let ints = |v: Vec<i64>| Arc::new(Int64Array::from(v)) as ArrayRef;
    let floats = |f: fn(&Av2State) -> f64| {
        Arc::new(Float64Array::from(
            rows.iter().map(|(_, s)| f(s)).collect::<Vec<_>>(),
        )) as ArrayRef
    };
    let columns: Vec<ArrayRef> = vec![
        Arc::new(BooleanArray::from(
            rows.iter().map(|(_, s)| s.observed()).collect::<Vec<_>>(),
        )),
        strings(rows.iter().map(|(t, _)| t.track_id.as_str()).collect()),
        strings(rows.iter().map(|(t, _)| t.object_type.as_str()).collect()),
        ints(rows.iter().map(|(t, _)| t.category.value()).collect()),
        ints(rows.iter().map(|(_, s)| s.timestep).collect()),
        floats(|s| s.x),
        floats(|s| s.y),
        floats(|s| s.heading),
        floats(|s| s.vx),
        floats(|s| s.vy),
        strings(vec![scenario.scenario_id.as_str(); n]),
        ints(vec![scenario.start_timestamp_ns; n]),
        ints(vec![scenario.end_timestamp_ns; n]),
        ints(vec![scenario.num_timestamps; n]),
        strings(vec![scenario.focal_track_id.as_str(); n]),
        strings(vec![scenario.city.as_str(); n]),
    ];
    let schema = Arc::new(scenario_schema());
    let batch = RecordBatch::try_new(schema.clone(), columns)?;
    write_batch(path, schema, &batch, Vec::new())
}

/// The string column `name` of `batch`, `Utf8` or `LargeUtf8` (pandas writes either).
fn string_values(
    path: &Path,
    batch: &RecordBatch,
    name: &str,
) -> Result<Vec<String>, DatasetError> {
    if let Ok(a) = column::<StringArray>(path, batch, name) {
        return Ok(a
            .iter()
            .map(|v| v.unwrap_or_default().to_string())
            .collect());
    }
    let a = column::<LargeStringArray>(path, batch, name)?;
    Ok(a.iter()
        .map(|v| v.unwrap_or_default().to_string())
        .collect())
}

/// Reads an av2 scenario file, checking that its columns are exactly [`COLUMNS`] (names, order,
/// types; strings may be `Utf8` or `LargeUtf8`) and that the per-scenario columns are constant.
/// Rows are grouped into tracks in order of first appearance.
pub fn read_scenario_parquet(path: &Path) -> Result<Av2Scenario, DatasetError> {
    let file = std::fs::File::open(path).map_err(|e| DatasetError::io(path, e))?;
    let builder = ParquetRecordBatchReaderBuilder::try_new(file).map_err(parquet_err(path))?;
    let schema = builder.schema().clone();
    let names: Vec<&str> = schema.fields().iter().map(|f| f.name().as_str()).collect();
    let want: Vec<&str> = COLUMNS.iter().map(|(n, _)| *n).collect();
    if names != want {
        return Err(DatasetError::Column {
            path: path.to_path_buf(),
            column: "*".into(),
            problem: format!("columns {names:?}, av2 has {want:?}"),
        });
    }
    for ((name, ty), field) in COLUMNS.iter().zip(schema.fields()) {
        let ok = field.data_type() == ty
            || (*ty == DataType::Utf8 && *field.data_type() == DataType::LargeUtf8);
        if !ok {
            return Err(DatasetError::Column {
                path: path.to_path_buf(),
                column: name.to_string(),
                problem: format!("type {}, av2 writes {ty}", field.data_type()),
            });
        }
    }
    let reader = builder.build().map_err(parquet_err(path))?;
    let mut scenario: Option<Av2Scenario> = None;
    let mut index: BTreeMap<String, usize> = BTreeMap::new();
    for batch in reader {
        let batch = batch?;
        let observed = column::<BooleanArray>(path, &batch, "observed")?;
        let track_id = string_values(path, &batch, "track_id")?;
        let object_type = string_values(path, &batch, "object_type")?;
        let category = column::<Int64Array>(path, &batch, "object_category")?;
        let timestep = column::<Int64Array>(path, &batch, "timestep")?;
        let f = |n: &str| column::<Float64Array>(path, &batch, n);
        let (x, y, heading, vx, vy) = (
            f("position_x")?,
            f("position_y")?,
            f("heading")?,
            f("velocity_x")?,
            f("velocity_y")?,
        );
        let scenario_id = string_values(path, &batch, "scenario_id")?;
        let start = column::<Int64Array>(path, &batch, "start_timestamp")?;
        let end = column::<Int64Array>(path, &batch, "end_timestamp")?;
        let num = column::<Int64Array>(path, &batch, "num_timestamps")?;
        let focal = string_values(path, &batch, "focal_track_id")?;
        let city = string_values(path, &batch, "city")?;
        for row in 0..batch.num_rows() {
            let bad = |column: &str, problem: String| DatasetError::Column {
                path: path.to_path_buf(),
                column: column.into(),
                problem,
            };
            let get = |v: &[String]| v.get(row).cloned().unwrap_or_default();
            let header = Av2Scenario {
                scenario_id: get(&scenario_id),
                source: String::new(),
                log: String::new(),
                start_timestamp_ns: start.value(row),
                end_timestamp_ns: end.value(row),
                num_timestamps: num.value(row),
                focal_track_id: get(&focal),
                city: get(&city),
                tracks: Vec::new(),
            };
            let sc = scenario.get_or_insert_with(|| header.clone());
            let same = sc.scenario_id == header.scenario_id
                && sc.start_timestamp_ns == header.start_timestamp_ns
                && sc.end_timestamp_ns == header.end_timestamp_ns
                && sc.num_timestamps == header.num_timestamps
                && sc.focal_track_id == header.focal_track_id
                && sc.city == header.city;
            if !same {
                return Err(bad("*", format!("row {row}: the scenario columns change")));
            }
            let cat = TrackCategory::from_value(category.value(row)).ok_or_else(|| {
                bad(
                    "object_category",
                    format!("row {row}: value {}", category.value(row)),
                )
            })?;
            let id = get(&track_id);
            let slot = match index.get(&id) {
                Some(&i) => i,
                None => {
                    sc.tracks.push(Av2Track {
                        track_id: id.clone(),
                        object_type: get(&object_type),
                        category: cat,
                        states: Vec::new(),
                    });
                    index.insert(id, sc.tracks.len() - 1);
                    sc.tracks.len() - 1
                }
            };
            let state = Av2State {
                timestep: timestep.value(row),
                x: x.value(row),
                y: y.value(row),
                heading: heading.value(row),
                vx: vx.value(row),
                vy: vy.value(row),
                shape: None,
            };
            if state.observed() != observed.value(row) {
                return Err(bad(
                    "observed",
                    format!(
                        "row {row}: {} at timestep {}",
                        observed.value(row),
                        state.timestep
                    ),
                ));
            }
            if let Some(t) = sc.tracks.get_mut(slot) {
                t.states.push(state);
            }
        }
    }
    scenario.ok_or_else(|| DatasetError::Column {
        path: path.to_path_buf(),
        column: "*".into(),
        problem: "no rows".into(),
    })
}

/// The vector map written beside each scenario: av2's `log_map_archive_ID.json` with no drivable
/// area, lane segment or pedestrian crossing, since a ppt dataset has no map. av2's
/// `ArgoverseStaticMap.from_json` loads it as a map without elements.
pub const EMPTY_MAP: &str =
    "{\"drivable_areas\": {}, \"lane_segments\": {}, \"pedestrian_crossings\": {}}\n";

/// Where [`export_av2`] writes a scenario: `OUT/ID/scenario_ID.parquet`, av2's layout.
pub fn scenario_path(out: &Path, scenario_id: &str) -> PathBuf {
    out.join(scenario_id)
        .join(format!("scenario_{scenario_id}.parquet"))
}

/// Writes every scenario of `table` under `out` (created if missing) in av2's layout
/// ([`scenario_path`], with an [`EMPTY_MAP`] as `log_map_archive_ID.json` beside it); each scenario folder is written under a hidden name and renamed into
/// place, so a reader never sees half a scenario. Returns what was written and skipped.
pub fn export_av2(
    table: &TrajectoryTable,
    out: &Path,
    opts: &Av2Options,
) -> Result<Av2Report, DatasetError> {
    std::fs::create_dir_all(out).map_err(|e| DatasetError::io(out, e))?;
    let mut ids: HashSet<String> = HashSet::new();
    build_scenarios(table, opts, |mut scenario: Av2Scenario| {
        // Two (source, log) pairs can differ only in characters made file-safe.
        if !ids.insert(scenario.scenario_id.clone()) {
            let base = scenario.scenario_id.clone();
            let mut n = 2;
            while !ids.insert(format!("{base}-{n}")) {
                n += 1;
            }
            scenario.scenario_id = format!("{base}-{n}");
        }
        let id = scenario.scenario_id.clone();
        let tmp = out.join(format!(".partial-{id}"));
        std::fs::create_dir_all(&tmp).map_err(|e| DatasetError::io(&tmp, e))?;
        write_scenario_parquet(&tmp.join(format!("scenario_{id}.parquet")), &scenario)?;
        let map = tmp.join(format!("log_map_archive_{id}.json"));
        std::fs::write(&map, EMPTY_MAP).map_err(|e| DatasetError::io(&map, e))?;
        let done = out.join(&id);
        std::fs::rename(&tmp, &done).map_err(|e| DatasetError::io(&done, e))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::track::tests::state;
    use crate::Track;

    /// A track moving along x at `speed` m/s with states every `dt` s from `t0` for `secs` s.
    fn track(id: i64, class: ObjectClass, t0: f64, secs: f64, dt: f64, speed: f64) -> Track {
        let n = (secs / dt).round() as usize + 1;
        Track {
            source: "src".into(),
            log: "log/1".into(),
            track_id: id,
            class,
            states: (0..n)
                .map(|i| {
                    let t = t0 + i as f64 * dt;
                    let mut s = state(t, speed * t, id as f64);
                    s.vx = speed;
                    s
                })
                .collect(),
        }
    }

    fn cut(table: &TrajectoryTable, opts: &Av2Options) -> (Vec<Av2Scenario>, Av2Report) {
        let mut out = Vec::new();
        let report = build_scenarios::<DatasetError>(table, opts, |s| {
            out.push(s);
            Ok(())
        })
        .unwrap();
        (out, report)
    }

    #[test]
    fn windows_categories_and_focal_follow_the_rules() {
        let table = TrajectoryTable {
            tracks: vec![
                track(1, ObjectClass::Car, 0.0, 23.0, 0.1, 5.0),
                track(2, ObjectClass::Pedestrian, 0.0, 23.0, 0.1, 1.0),
                track(3, ObjectClass::Car, 0.0, 23.0, 0.1, 9.0),
                // Fully observed but not a road user: unscored.
                track(4, ObjectClass::Unknown, 0.0, 23.0, 0.1, 20.0),
                // Ends before the current step of the first window: fragment.
                track(5, ObjectClass::Car, 0.0, 3.0, 0.1, 5.0),
                // Starts at the current step: unscored.
                track(6, ObjectClass::Car, 4.9, 3.0, 0.1, 5.0),
            ],
        };
        let (sc, r) = cut(&table, &Av2Options::default());
        // 23 s: windows at 0 and 11 s (the third would end at 32.9 s).
        assert_eq!((r.windows, r.scenarios, r.logs), (2, 2, 1));
        let s = &sc[0];
        assert_eq!(s.scenario_id, "src_log-1_000000");
        assert_eq!(sc[1].scenario_id, "src_log-1_000110");
        assert_eq!(s.focal_track_id, "3");
        let cat = |id: &str| s.tracks.iter().find(|t| t.track_id == id).unwrap().category;
        assert_eq!(cat("3"), TrackCategory::FocalTrack);
        assert_eq!(cat("1"), TrackCategory::ScoredTrack);
        assert_eq!(cat("2"), TrackCategory::ScoredTrack);
        assert_eq!(cat("4"), TrackCategory::UnscoredTrack);
        assert_eq!(cat("5"), TrackCategory::TrackFragment);
        assert_eq!(cat("6"), TrackCategory::UnscoredTrack);
        assert_eq!(s.start_timestamp_ns, 0);
        assert_eq!(s.end_timestamp_ns, 10_900_000_000);
        let focal = s.tracks.iter().find(|t| t.track_id == "3").unwrap();
        assert_eq!(focal.states.len(), SCENARIO_STEPS);
        assert!((focal.states[109].x - 9.0 * 10.9).abs() < 1e-9);
        assert_eq!(r.tracks_per_category, [1, 3, 4, 2]);
    }

    #[test]
    fn other_rates_are_interpolated_and_gaps_left_out() {
        // 4 Hz states (0.25 s apart) at an offset: every 10 Hz step is interpolated.
        let mut t = track(1, ObjectClass::Car, 0.05, 12.0, 0.25, 4.0);
        t.states.iter_mut().for_each(|s| s.yaw = 3.1);
        // A heading crossing pi goes the short way.
        t.states[10].yaw = -3.1;
        let mut gap = track(2, ObjectClass::Car, 0.05, 12.0, 0.25, 1.0);
        gap.states
            .retain(|s| !(2_000_000_000..3_000_000_000).contains(&s.stamp_ns));
        let table = TrajectoryTable {
            tracks: vec![t, gap],
        };
        let (sc, r) = cut(&table, &Av2Options::default());
        assert_eq!(r.scenarios, 1);
        assert!((r.median_interval_s - 0.25).abs() < 1e-6);
        let s = &sc[0];
        let one = &s.tracks[0];
        assert_eq!(one.states.len(), SCENARIO_STEPS);
        for st in &one.states {
            let t = 0.05 + st.timestep as f64 * 0.1;
            assert!((st.x - 4.0 * t).abs() < 1e-9, "{st:?}");
        }
        // Between 2.3 s (3.1 rad) and 2.55 s (-3.1 rad) the heading stays near pi.
        assert!(
            one.states.iter().all(|s| s.heading.abs() > 3.09),
            "{:?}",
            one.states
        );
        // Track 2 misses the grid times in its 1.25 s gap.
        let two = &s.tracks[1];
        assert_eq!(two.category, TrackCategory::UnscoredTrack);
        assert!(two.states.len() < SCENARIO_STEPS);
        // Too sparse for the largest gap: skipped with a reason.
        let opts = Av2Options {
            max_gap_ns: 200_000_000,
            ..Default::default()
        };
        let (sc, r) = cut(&table, &opts);
        assert!(sc.is_empty());
        assert_eq!(r.sparse_logs.len(), 1);
        assert!(r.sparse_logs[0].reason.contains("0.250 s apart"), "{r:?}");
    }

    #[test]
    fn short_logs_non_finite_states_and_no_focal_are_counted() {
        let mut bad = track(1, ObjectClass::Car, 0.0, 12.0, 0.1, 5.0);
        bad.states[3].x = f64::NAN;
        bad.states[4].vy = f64::INFINITY;
        let mut short = track(2, ObjectClass::Car, 0.0, 10.0, 0.1, 5.0);
        short.log = "short".into();
        let mut pedless = track(3, ObjectClass::Unknown, 0.0, 12.0, 0.1, 5.0);
        pedless.log = "unknown-only".into();
        let table = TrajectoryTable {
            tracks: vec![bad, short, pedless],
        };
        let (sc, r) = cut(&table, &Av2Options::default());
        assert_eq!(r.non_finite_states, 2);
        assert_eq!(r.short_logs.len(), 1);
        assert_eq!(r.short_logs[0].log, "short");
        assert_eq!(r.windows_without_focal, 1);
        // The two dropped states are interpolated over (0.3 s gap).
        assert_eq!(sc.len(), 1);
        assert_eq!(sc[0].tracks[0].states.len(), SCENARIO_STEPS);
        assert!(sc[0].tracks[0].states.iter().all(|s| s.x.is_finite()));
    }

    #[test]
    fn stamps_at_the_ends_of_i64_do_not_overflow() {
        let mut far = track(1, ObjectClass::Car, 0.0, 12.0, 0.1, 5.0);
        far.states[0].stamp_ns = i64::MIN;
        far.states[1].stamp_ns = i64::MIN + 1;
        let n = far.states.len();
        far.states[n - 1].stamp_ns = i64::MAX;
        let mut late = track(2, ObjectClass::Car, 0.0, 12.0, 0.1, 5.0);
        late.log = "late".into();
        for (i, s) in late.states.iter_mut().enumerate() {
            s.stamp_ns = i64::MAX - 12_000_000_000 + i as i64 * STEP_NS;
        }
        let table = TrajectoryTable {
            tracks: vec![far, late],
        };
        // Windows without states are jumped over, not cut one by one (there are 1.7e9 of them
        // between i64::MIN and i64::MAX at 11 s).
        let (sc, r) = cut(&table, &Av2Options::default());
        assert_eq!(r.logs, 2);
        assert!(r.windows < 10, "{r:?}");
        let late = sc
            .iter()
            .find(|s| s.log == "late")
            .expect("the late log's scenario");
        assert_eq!(late.end_timestamp_ns, i64::MAX - 1_100_000_000);
    }

    #[test]
    fn parquet_round_trip_keeps_the_av2_layout() {
        let table = TrajectoryTable {
            tracks: vec![
                track(7, ObjectClass::Bicycle, 1.0, 12.0, 0.1, 3.0),
                track(8, ObjectClass::Bus, 1.0, 3.0, 0.1, 3.0),
            ],
        };
        let dir = tempfile::tempdir().unwrap();
        let r = export_av2(&table, dir.path(), &Av2Options::default()).unwrap();
        assert_eq!(r.scenarios, 1);
        let (sc, _) = cut(&table, &Av2Options::default());
        let path = scenario_path(dir.path(), &sc[0].scenario_id);
        let mut back = read_scenario_parquet(&path).unwrap();
        back.source = sc[0].source.clone();
        back.log = sc[0].log.clone();
        // av2 files carry no box size.
        let mut want = sc[0].clone();
        for t in &mut want.tracks {
            assert!(t.states.iter().all(|s| s.shape.is_some()));
            t.states.iter_mut().for_each(|s| s.shape = None);
        }
        assert_eq!(back, want);
        assert_eq!(back.tracks[0].object_type, "cyclist");
        assert_eq!(back.tracks[1].object_type, "bus");
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        assert_eq!(names, [sc[0].scenario_id.clone()]);
    }
}
