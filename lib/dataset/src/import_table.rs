//! Import of plain CSV/TSV trajectory files from other datasets (ETH/UCY-style `frame id x y`),
//! so that their trajectories can join the same tables as KITTI labels and pseudo-labels.

use std::collections::BTreeMap;
use std::path::Path;
use std::str::FromStr;

use ppt_geometry::{wrap_angle, ObjectClass};

use crate::{fill_velocities, DatasetError, State, Track, TrajectoryTable};

/// What one column of an imported table holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TableColumn {
    /// Frame number (may be fractional); time = frame / rate.
    Frame,
    /// Track identifier.
    Id,
    /// Position x, metres.
    X,
    /// Position y, metres.
    Y,
    /// Position z, metres (0 when the table has no z column).
    Z,
    /// Heading, radians (when absent, the heading follows the direction of motion).
    Yaw,
    /// Class name (e.g. `car`, `pedestrian`).
    Class,
    /// A column to ignore.
    Skip,
}

/// The ordered meaning of the columns, parsed from e.g. `frame,id,x,y,class`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ColumnSpec(pub Vec<TableColumn>);

impl FromStr for ColumnSpec {
    type Err = DatasetError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let cols = s
            .split(',')
            .map(|c| match c.trim().to_ascii_lowercase().as_str() {
                "frame" => Ok(TableColumn::Frame),
                "id" => Ok(TableColumn::Id),
                "x" => Ok(TableColumn::X),
                "y" => Ok(TableColumn::Y),
                "z" => Ok(TableColumn::Z),
                "yaw" => Ok(TableColumn::Yaw),
                "class" => Ok(TableColumn::Class),
                "_" | "skip" => Ok(TableColumn::Skip),
                other => Err(DatasetError::Argument(format!(
                    "unknown column {other:?} (known: frame, id, x, y, z, yaw, class, _)"
                ))),
            })
            .collect::<Result<Vec<_>, _>>()?;
        for needed in [
            TableColumn::Frame,
            TableColumn::Id,
            TableColumn::X,
            TableColumn::Y,
        ] {
            if !cols.contains(&needed) {
                return Err(DatasetError::Argument(format!(
                    "column spec {s:?} lacks {needed:?}; frame, id, x and y are required"
                )));
            }
        }
        Ok(ColumnSpec(cols))
    }
}

/// How to turn a table file into tracks.
#[derive(Debug, Clone)]
pub struct TableImportOptions {
    /// Column meanings in file order.
    pub columns: ColumnSpec,
    /// Frames per second of the `frame` column.
    pub hz: f64,
    /// Source name stored in every row.
    pub source: String,
    /// Log name stored in every row (usually the file stem).
    pub log: String,
    /// Class for rows without a class column.
    pub default_class: ObjectClass,
}

/// Typical box size (l, w, h) of a class, for tables that give positions only.
fn default_size(class: ObjectClass) -> (f64, f64, f64) {
    match class {
        ObjectClass::Pedestrian => (0.6, 0.6, 1.7),
        ObjectClass::Bicycle | ObjectClass::Motorcycle => (1.8, 0.7, 1.6),
        ObjectClass::Truck | ObjectClass::Bus | ObjectClass::Trailer => (10.0, 2.6, 3.2),
        ObjectClass::Car | ObjectClass::Unknown => (4.5, 1.8, 1.6),
    }
}

fn split_fields(line: &str) -> Vec<&str> {
    if line.contains(',') {
        line.split(',').map(str::trim).collect()
    } else {
        line.split_whitespace().collect()
    }
}

/// The largest stamp a table row may have, ns (about 292 years, half of `i64`'s range, so that
/// differences of stamps cannot overflow).
const MAX_STAMP_NS: f64 = (i64::MAX / 2) as f64;

/// Finite-difference velocities of each run of states no more than `max_gap_s` apart, so
/// that no velocity spans a gap (cleaning cuts the track there).
fn fill_velocities_within_gaps(track: &mut Track, max_gap_s: f64) {
    let max_gap_ns = (max_gap_s * 1e9) as i64;
    let mut start = 0;
    let n = track.states.len();
    for i in 1..=n {
        let cut = i == n || track.states[i].stamp_ns - track.states[i - 1].stamp_ns > max_gap_ns;
        if cut {
            let mut run = Track {
                states: track.states[start..i].to_vec(),
                ..track.clone()
            };
            fill_velocities(&mut run);
            track.states[start..i].clone_from_slice(&run.states);
            start = i;
        }
    }
}

/// Parses a CSV/TSV/space-separated trajectory file. A first line whose frame is not a number
/// is taken as a header; `#` lines and blank lines are skipped. Velocities come from finite
/// differences (never across more than [`crate::clean::MAX_GAP_S`]); a missing heading follows
/// the direction of motion. A repeated (id, frame) and a stamp out of range are errors naming
/// the line.
pub fn parse_table(
    path: &Path,
    opts: &TableImportOptions,
) -> Result<TrajectoryTable, DatasetError> {
    check_rate(opts)?;
    let text = std::fs::read_to_string(path).map_err(|e| DatasetError::io(path, e))?;
    parse_table_text(&text, path, opts)
}

/// A refused `--hz`.
fn check_rate(opts: &TableImportOptions) -> Result<(), DatasetError> {
    if opts.hz.is_finite() && opts.hz > 0.0 {
        return Ok(());
    }
    Err(DatasetError::Argument(format!(
        "rate must be positive, got {}",
        opts.hz
    )))
}

/// [`parse_table`] of a file's text; `path` only names it in errors.
pub fn parse_table_text(
    text: &str,
    path: &Path,
    opts: &TableImportOptions,
) -> Result<TrajectoryTable, DatasetError> {
    check_rate(opts)?;
    let cell = |line: usize, problem: String| DatasetError::Cell {
        path: path.to_path_buf(),
        line,
        problem,
    };
    let mut tracks: BTreeMap<i64, (ObjectClass, Vec<(State, bool)>)> = BTreeMap::new();
    // Line of each (id, stamp) seen, to name both lines of a repeated one.
    let mut seen: BTreeMap<(i64, i64), usize> = BTreeMap::new();
    for (i, raw) in text.lines().enumerate() {
        let line_no = i + 1;
        let line = raw.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let fields = split_fields(line);
        if fields.len() < opts.columns.0.len() {
            return Err(cell(
                line_no,
                format!(
                    "{} fields, the column spec needs {}",
                    fields.len(),
                    opts.columns.0.len()
                ),
            ));
        }
        let frame_field = opts
            .columns
            .0
            .iter()
            .zip(&fields)
            .find(|(c, _)| **c == TableColumn::Frame)
            .map(|(_, f)| *f);
        let Some(frame) = frame_field.and_then(|f| f.parse::<f64>().ok()) else {
            if tracks.is_empty() {
                continue; // header line
            }
            return Err(cell(line_no, "frame is not a number".into()));
        };
        let (mut id, mut class) = (None, opts.default_class);
        let (mut x, mut y, mut z, mut yaw) = (f64::NAN, f64::NAN, 0.0, None);
        for (col, field) in opts.columns.0.iter().zip(&fields) {
            let num = || field.parse::<f64>();
            match col {
                TableColumn::Frame => {}
                TableColumn::Id => id = num().ok().filter(|v| v.fract() == 0.0).map(|v| v as i64),
                TableColumn::X => {
                    x = num().map_err(|e| cell(line_no, format!("x {field:?}: {e}")))?
                }
                TableColumn::Y => {
                    y = num().map_err(|e| cell(line_no, format!("y {field:?}: {e}")))?
                }
                TableColumn::Z => {
                    z = num().map_err(|e| cell(line_no, format!("z {field:?}: {e}")))?
                }
                TableColumn::Yaw => {
                    yaw = Some(num().map_err(|e| cell(line_no, format!("yaw {field:?}: {e}")))?)
                }
                TableColumn::Class => {
                    class =
                        ObjectClass::from_name(field).map_err(|e| cell(line_no, e.to_string()))?
                }
                TableColumn::Skip => {}
            }
        }
        let id = id.ok_or_else(|| cell(line_no, "id is not an integer".into()))?;
        let stamp = (frame / opts.hz * 1e9).round();
        if !(0.0..=MAX_STAMP_NS).contains(&stamp) {
            return Err(cell(
                line_no,
                format!(
                    "frame {frame} at {} Hz is {:.3e} s, outside 0 ..= {:.1e} s",
                    opts.hz,
                    stamp * 1e-9,
                    MAX_STAMP_NS * 1e-9
                ),
            ));
        }
        let stamp_ns = stamp as i64;
        if let Some(first) = seen.insert((id, stamp_ns), line_no) {
            return Err(cell(
                line_no,
                format!("id {id} at frame {frame} again (first on line {first})"),
            ));
        }
        let (l, w, h) = default_size(class);
        let state = State {
            stamp_ns,
            x,
            y,
            z,
            yaw: yaw.map(wrap_angle).unwrap_or(0.0),
            l,
            w,
            h,
            vx: 0.0,
            vy: 0.0,
            score: 1.0,
        };
        tracks
            .entry(id)
            .or_insert_with(|| (class, Vec::new()))
            .1
            .push((state, yaw.is_some()));
    }
    let mut table = TrajectoryTable::default();
    for (id, (class, mut rows)) in tracks {
        rows.sort_by_key(|(s, _)| s.stamp_ns);
        let has_yaw = rows.iter().all(|(_, y)| *y);
        let mut track = Track {
            source: opts.source.clone(),
            log: opts.log.clone(),
            track_id: id,
            class,
            states: rows.into_iter().map(|(s, _)| s).collect(),
        };
        fill_velocities_within_gaps(&mut track, crate::clean::MAX_GAP_S);
        if !has_yaw {
            let mut last = 0.0;
            for s in &mut track.states {
                if s.vx.hypot(s.vy) > 0.2 {
                    last = s.vy.atan2(s.vx);
                }
                s.yaw = last;
            }
        }
        table.tracks.push(track);
    }
    Ok(table)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn column_spec_needs_the_basics() {
        let spec: ColumnSpec = "frame,id,x,y,class".parse().unwrap();
        assert_eq!(spec.0.len(), 5);
        assert!("frame,x,y".parse::<ColumnSpec>().is_err());
        assert!("frame,id,x,y,colour".parse::<ColumnSpec>().is_err());
    }

    #[test]
    fn parses_eth_style_tsv_with_header() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("biwi.txt");
        std::fs::write(
            &p,
            "frame\tped\tx\ty\n0\t1\t0.0\t0.0\n10\t1\t0.0\t1.0\n20\t1\t0.0\t2.0\n10\t2\t5.0\t5.0\n",
        )
        .unwrap();
        let opts = TableImportOptions {
            columns: "frame,id,x,y".parse().unwrap(),
            hz: 25.0,
            source: "eth".into(),
            log: "biwi".into(),
            default_class: ObjectClass::Pedestrian,
        };
        let t = parse_table(&p, &opts).unwrap();
        assert_eq!(t.tracks.len(), 2);
        let a = &t.tracks[0];
        assert_eq!(a.states[1].stamp_ns, 400_000_000);
        assert!((a.states[1].vy - 2.5).abs() < 1e-9, "{}", a.states[1].vy);
        assert!((a.states[1].yaw - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
        assert_eq!(a.class, ObjectClass::Pedestrian);
    }

    fn import(text: &str, hz: f64) -> Result<TrajectoryTable, DatasetError> {
        let mut f = tempfile::NamedTempFile::new().unwrap();
        std::io::Write::write_all(&mut f, text.as_bytes()).unwrap();
        let opts = TableImportOptions {
            columns: "frame,id,x,y".parse().unwrap(),
            hz,
            source: "t".into(),
            log: "l".into(),
            default_class: ObjectClass::Pedestrian,
        };
        parse_table(f.path(), &opts)
    }

    #[test]
    fn a_repeated_id_and_frame_is_an_error_naming_both_lines() {
        let e = import("frame,id,x,y\n0,1,0,0\n1,1,1,0\n1,1,5,0\n", 10.0).unwrap_err();
        let e = e.to_string();
        assert!(e.contains(":4: ") && e.contains("first on line 3"), "{e}");
    }

    #[test]
    fn stamps_out_of_range_are_errors_not_saturated() {
        let e = import("0,1,0,0\n1,1,1,0\n", 1e-12).unwrap_err().to_string();
        assert!(e.contains("outside"), "{e}");
        assert!(import("0,1,0,0\n1e300,1,1,0\n", 10.0).is_err());
    }

    #[test]
    fn no_velocity_spans_a_gap() {
        let t = import(
            "0,1,0,0\n1,1,1,0\n100000000,1,50,0\n100000001,1,51,0\n",
            10.0,
        )
        .unwrap();
        let v: Vec<f64> = t.tracks[0].states.iter().map(|s| s.vx).collect();
        for vx in v {
            assert!((vx - 10.0).abs() < 1e-6, "{vx}");
        }
        let (clean, report) = crate::clean_table(&t, &crate::CleanBounds::default());
        assert_eq!(report.gaps, 1);
        assert_eq!(clean.tracks.len(), 2);
    }

    #[test]
    fn reports_line_of_bad_cell() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.csv");
        std::fs::write(&p, "0,1,0.0,0.0,car\n1,1,zz,0.0,car\n").unwrap();
        let opts = TableImportOptions {
            columns: "frame,id,x,y,class".parse().unwrap(),
            hz: 10.0,
            source: "x".into(),
            log: "t".into(),
            default_class: ObjectClass::Car,
        };
        let msg = parse_table(&p, &opts).unwrap_err().to_string();
        assert!(msg.contains("t.csv:2") && msg.contains("zz"), "{msg}");
    }
}
