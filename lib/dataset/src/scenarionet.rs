//! ScenarioNet scenarios, the format UniTraj trains MTR, Wayformer and AutoBot on
//! (`ppt export scenarionet`).
//!
//! ScenarioNet stores each scenario as a pickled dict, MetaDrive's `ScenarioDescription`
//! (`metadrive/scenario/scenario_description.py`): `id`, `version`, `length`, `metadata`,
//! `tracks` (per object a `type`, a `state` dict of arrays with one row per timestep and a
//! `valid` mask, a `metadata` dict), `dynamic_map_states` and `map_features`. A dataset folder
//! holds the scenario files with `dataset_summary.pkl` (file name -> the scenario's metadata) and
//! `dataset_mapping.pkl` (file name -> folder relative to the dataset, `""` here). The scenarios
//! are the av2 ones ([`crate::av2::build_scenarios`]: same windows, focal and scored tracks), so
//! both exports of a dataset hold the same data. Choices are described in `docs/export.md`.
//!
//! The pickles are written here (protocol 2, [`Py`]), numpy arrays as calls of `numpy.array` on
//! nested lists, so that reading them needs numpy and nothing of ppt.

use std::path::{Path, PathBuf};

use crate::av2::{build_scenarios, Av2Options, Av2Report, Av2Scenario, TrackCategory, STEP_NS};
use crate::{DatasetError, TrajectoryTable};

/// A Python value to pickle.
#[derive(Debug, Clone, PartialEq)]
pub enum Py {
    /// `None`.
    None,
    /// `bool`.
    Bool(bool),
    /// `int`.
    Int(i64),
    /// `float`.
    Float(f64),
    /// `str`.
    Str(String),
    /// `list`.
    List(Vec<Py>),
    /// `dict` with string keys, in insertion order.
    Dict(Vec<(String, Py)>),
    /// `numpy.array(values, dtype)`: `values` a (nested) list, `dtype` a numpy type name.
    Array(Box<Py>, &'static str),
}

impl Py {
    /// A `str`.
    pub fn str(s: impl Into<String>) -> Self {
        Py::Str(s.into())
    }

    /// A 1-D float64 array.
    pub fn f64s(v: impl IntoIterator<Item = f64>) -> Self {
        Py::Array(
            Box::new(Py::List(v.into_iter().map(Py::Float).collect())),
            "float64",
        )
    }

    /// A 2-D float64 array of rows.
    pub fn rows<const N: usize>(v: impl IntoIterator<Item = [f64; N]>) -> Self {
        Py::Array(
            Box::new(Py::List(
                v.into_iter()
                    .map(|r| Py::List(r.into_iter().map(Py::Float).collect()))
                    .collect(),
            )),
            "float64",
        )
    }

    /// A 1-D bool array.
    pub fn bools(v: impl IntoIterator<Item = bool>) -> Self {
        Py::Array(
            Box::new(Py::List(v.into_iter().map(Py::Bool).collect())),
            "bool",
        )
    }

    fn encode(&self, out: &mut Vec<u8>) {
        match self {
            Py::None => out.push(b'N'),
            Py::Bool(b) => out.push(if *b { 0x88 } else { 0x89 }),
            Py::Int(i) => match i32::try_from(*i) {
                Ok(small) => {
                    out.push(b'J');
                    out.extend(small.to_le_bytes());
                }
                Err(_) => {
                    // LONG1: a length byte, then the two's complement, little-endian.
                    out.extend([0x8a, 8]);
                    out.extend(i.to_le_bytes());
                }
            },
            Py::Float(f) => {
                out.push(b'G');
                out.extend(f.to_be_bytes());
            }
            Py::Str(s) => {
                out.push(b'X');
                out.extend((s.len() as u32).to_le_bytes());
                out.extend(s.as_bytes());
            }
            Py::List(items) => {
                out.push(b']');
                if !items.is_empty() {
                    out.push(b'(');
                    items.iter().for_each(|i| i.encode(out));
                    out.push(b'e');
                }
            }
            Py::Dict(items) => {
                out.push(b'}');
                if !items.is_empty() {
                    out.push(b'(');
                    for (k, v) in items {
                        Py::Str(k.clone()).encode(out);
                        v.encode(out);
                    }
                    out.push(b'u');
                }
            }
            Py::Array(values, dtype) => {
                out.extend(b"cnumpy\narray\n");
                values.encode(out);
                Py::str(*dtype).encode(out);
                out.push(0x86); // TUPLE2
                out.push(b'R'); // REDUCE
            }
        }
    }

    /// The value as a pickle (protocol 2) that `pickle.load` reads.
    pub fn to_pickle(&self) -> Vec<u8> {
        let mut out = vec![0x80, 2];
        self.encode(&mut out);
        out.push(b'.');
        out
    }
}

/// MetaDrive's agent type (`MetaDriveType`) for an av2 object type: buses are vehicles,
/// motorcyclists cyclists (as ScenarioNet's own converters map them), `unknown` is `OTHER`.
pub fn metadrive_type(av2_type: &str) -> &'static str {
    match av2_type {
        "vehicle" | "bus" => "VEHICLE",
        "pedestrian" => "PEDESTRIAN",
        "cyclist" | "motorcyclist" => "CYCLIST",
        _ => "OTHER",
    }
}

/// The version string written in each scenario: the MetaDrive release whose
/// `ScenarioDescription.sanity_check` the export is checked with.
pub const VERSION: &str = "MetaDrive v0.4.3";
/// The `dataset` metadata entry and file name prefix (`sd_ppt_ID.pkl`).
pub const DATASET: &str = "ppt";
/// Name of the summary file of a ScenarioNet dataset.
pub const SUMMARY_FILE: &str = "dataset_summary.pkl";
/// Name of the mapping file of a ScenarioNet dataset.
pub const MAPPING_FILE: &str = "dataset_mapping.pkl";

/// The file name of a scenario in a ScenarioNet dataset.
pub fn scenario_file(scenario_id: &str) -> String {
    format!("sd_{DATASET}_{scenario_id}.pkl")
}

/// The scenario's metadata dict (also its entry in the summary).
fn metadata(sc: &Av2Scenario) -> Py {
    let steps = sc.num_timestamps.max(0) as usize;
    let interest: Vec<&str> = sc
        .tracks
        .iter()
        .filter(|t| {
            matches!(
                t.category,
                TrackCategory::FocalTrack | TrackCategory::ScoredTrack
            )
        })
        .map(|t| t.track_id.as_str())
        .collect();
    let to_predict = sc
        .tracks
        .iter()
        .enumerate()
        .filter(|(_, t)| interest.contains(&t.track_id.as_str()))
        .map(|(i, t)| {
            (
                t.track_id.clone(),
                Py::Dict(vec![
                    ("track_index".into(), Py::Int(i as i64)),
                    ("track_id".into(), Py::str(&t.track_id)),
                    ("difficulty".into(), Py::Int(0)),
                    (
                        "object_type".into(),
                        Py::str(metadrive_type(&t.object_type)),
                    ),
                ]),
            )
        })
        .collect();
    Py::Dict(vec![
        (
            "ts".into(),
            Py::f64s((0..steps).map(|k| k as f64 * STEP_NS as f64 * 1e-9)),
        ),
        ("metadrive_processed".into(), Py::Bool(false)),
        ("coordinate".into(), Py::str("right-handed")),
        ("dataset".into(), Py::str(DATASET)),
        ("scenario_id".into(), Py::str(&sc.scenario_id)),
        (
            "source_file".into(),
            Py::str(format!("{}/{}", sc.source, sc.log)),
        ),
        ("sdc_id".into(), Py::str(&sc.focal_track_id)),
        (
            "current_time_index".into(),
            Py::Int(crate::av2::OBSERVED_STEPS as i64 - 1),
        ),
        ("track_length".into(), Py::Int(steps as i64)),
        (
            "objects_of_interest".into(),
            Py::List(interest.iter().map(|s| Py::str(*s)).collect()),
        ),
        ("tracks_to_predict".into(), Py::Dict(to_predict)),
        ("start_timestamp_ns".into(), Py::Int(sc.start_timestamp_ns)),
        ("city".into(), Py::str(&sc.city)),
    ])
}

/// The `ScenarioDescription` dict of a scenario: every state array has one row per timestep,
/// zeros where `valid` is false.
pub fn scenario_description(sc: &Av2Scenario) -> Py {
    let steps = sc.num_timestamps.max(0) as usize;
    let tracks =
        sc.tracks
            .iter()
            .map(|t| {
                let mut rows = vec![None; steps];
                for s in &t.states {
                    if let Some(slot) = usize::try_from(s.timestep)
                        .ok()
                        .and_then(|k| rows.get_mut(k))
                    {
                        *slot = Some(*s);
                    }
                }
                let col = |f: &dyn Fn(&crate::av2::Av2State) -> f64| {
                    Py::f64s(rows.iter().map(|r| r.as_ref().map_or(0.0, f)))
                };
                let shape = |f: fn(&crate::av2::BoxShape) -> f64| {
                    Py::f64s(
                        rows.iter()
                            .map(|r| r.and_then(|s| s.shape).as_ref().map_or(0.0, f)),
                    )
                };
                let kind = metadrive_type(&t.object_type);
                let state = Py::Dict(vec![
                    (
                        "position".into(),
                        Py::rows(rows.iter().map(|r| {
                            r.map_or([0.0; 3], |s| [s.x, s.y, s.shape.map_or(0.0, |b| b.z)])
                        })),
                    ),
                    ("length".into(), shape(|b| b.length)),
                    ("width".into(), shape(|b| b.width)),
                    ("height".into(), shape(|b| b.height)),
                    ("heading".into(), col(&|s| s.heading)),
                    (
                        "velocity".into(),
                        Py::rows(rows.iter().map(|r| r.map_or([0.0; 2], |s| [s.vx, s.vy]))),
                    ),
                    ("valid".into(), Py::bools(rows.iter().map(Option::is_some))),
                ]);
                let meta = Py::Dict(vec![
                    ("type".into(), Py::str(kind)),
                    ("track_length".into(), Py::Int(steps as i64)),
                    ("object_id".into(), Py::str(&t.track_id)),
                    ("original_id".into(), Py::str(&t.track_id)),
                    ("av2_object_type".into(), Py::str(&t.object_type)),
                    ("av2_category".into(), Py::Int(t.category.value())),
                ]);
                (
                    t.track_id.clone(),
                    Py::Dict(vec![
                        ("type".into(), Py::str(kind)),
                        ("state".into(), state),
                        ("metadata".into(), meta),
                    ]),
                )
            })
            .collect();
    Py::Dict(vec![
        ("id".into(), Py::str(&sc.scenario_id)),
        ("version".into(), Py::str(VERSION)),
        ("length".into(), Py::Int(steps as i64)),
        ("metadata".into(), metadata(sc)),
        ("tracks".into(), Py::Dict(tracks)),
        ("dynamic_map_states".into(), Py::Dict(Vec::new())),
        ("map_features".into(), Py::Dict(Vec::new())),
    ])
}

fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), DatasetError> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.tmp"));
    std::fs::write(&tmp, bytes).map_err(|e| DatasetError::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| DatasetError::io(path, e))
}

/// Writes every scenario of `table` (cut as [`build_scenarios`] cuts them) as a ScenarioNet
/// dataset in `out` (created if missing): `sd_ppt_ID.pkl` per scenario, then
/// `dataset_mapping.pkl` and `dataset_summary.pkl` last, each file written under a hidden name
/// and renamed, so that the summary lists only whole scenarios. Returns what was written and
/// skipped, and the scenario files.
pub fn export_scenarionet(
    table: &TrajectoryTable,
    out: &Path,
    opts: &Av2Options,
) -> Result<(Av2Report, Vec<PathBuf>), DatasetError> {
    std::fs::create_dir_all(out).map_err(|e| DatasetError::io(out, e))?;
    let mut summary = Vec::new();
    let mut files = Vec::new();
    let mut ids = std::collections::HashSet::new();
    let report = build_scenarios(table, opts, |mut sc: Av2Scenario| {
        if !ids.insert(sc.scenario_id.clone()) {
            let base = sc.scenario_id.clone();
            let mut n = 2;
            while !ids.insert(format!("{base}-{n}")) {
                n += 1;
            }
            sc.scenario_id = format!("{base}-{n}");
        }
        let name = scenario_file(&sc.scenario_id);
        let path = out.join(&name);
        write_atomic(&path, &scenario_description(&sc).to_pickle())?;
        summary.push((name, metadata(&sc)));
        files.push(path);
        Ok::<(), DatasetError>(())
    })?;
    let mapping = Py::Dict(
        summary
            .iter()
            .map(|(n, _)| (n.clone(), Py::str("")))
            .collect(),
    );
    write_atomic(&out.join(MAPPING_FILE), &mapping.to_pickle())?;
    write_atomic(&out.join(SUMMARY_FILE), &Py::Dict(summary).to_pickle())?;
    Ok((report, files))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pickle_opcodes_of_known_values() {
        // Bytes as CPython's pickle.dumps(..., protocol=2) writes them, less its memo (PUT)
        // opcodes and with BININT for every int.
        assert_eq!(Py::None.to_pickle(), b"\x80\x02N.");
        assert_eq!(Py::Bool(true).to_pickle(), b"\x80\x02\x88.");
        assert_eq!(Py::Int(5).to_pickle(), b"\x80\x02J\x05\x00\x00\x00.");
        assert_eq!(
            Py::Int(1 << 40).to_pickle(),
            b"\x80\x02\x8a\x08\x00\x00\x00\x00\x00\x01\x00\x00."
        );
        assert_eq!(
            Py::Float(1.5).to_pickle(),
            b"\x80\x02G\x3f\xf8\x00\x00\x00\x00\x00\x00."
        );
        assert_eq!(Py::str("ab").to_pickle(), b"\x80\x02X\x02\x00\x00\x00ab.");
        assert_eq!(
            Py::Dict(vec![("k".into(), Py::List(vec![Py::Int(1)]))]).to_pickle(),
            b"\x80\x02}(X\x01\x00\x00\x00k](J\x01\x00\x00\x00eu."
        );
        assert_eq!(
            Py::bools([true]).to_pickle(),
            b"\x80\x02cnumpy\narray\n](\x88eX\x04\x00\x00\x00bool\x86R."
        );
    }

    #[test]
    fn types_follow_metadrive() {
        assert_eq!(metadrive_type("bus"), "VEHICLE");
        assert_eq!(metadrive_type("motorcyclist"), "CYCLIST");
        assert_eq!(metadrive_type("unknown"), "OTHER");
    }
}
