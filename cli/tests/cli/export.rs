//! `ppt export av2`: a simulated drive through `ppt run`, exported as Argoverse 2 scenarios,
//! read back with the av2 layout checked and positions compared with the dataset to 1 mm; the
//! bad inputs (missing, empty, short logs, non-finite values, a used --out) as clear errors or
//! counted skips; the same scenarios as a ScenarioNet dataset. With `PPT_AV2_PYTHON` (a Python
//! with av2, testkit/python/requirements-av2.txt) av2's own loader reads every scenario too, with
//! `PPT_SCENARIONET_PYTHON` (testkit/python/requirements-scenarionet.txt) MetaDrive checks the
//! ScenarioNet ones.

use crate::common;

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use ppt_dataset::av2::{
    read_scenario_parquet, scenario_path, TrackCategory, OBSERVED_STEPS, SCENARIO_STEPS, STEP_NS,
};
use ppt_dataset::scenarionet::{scenario_file, MAPPING_FILE, SUMMARY_FILE};
use ppt_dataset::{read_dataset_tree, write_dataset, Provenance, State, Track, TrajectoryTable};
use ppt_geometry::ObjectClass;

fn ppt_fails(args: &[&str]) -> Output {
    let out = Command::new(env!("CARGO_BIN_EXE_ppt"))
        .args(args)
        .output()
        .expect("run ppt");
    assert!(!out.status.success(), "ppt {args:?} succeeded");
    out
}

fn text(out: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

/// The scenario folders under an export, sorted.
fn scenario_ids(dir: &Path) -> Vec<String> {
    let mut ids: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    ids.sort();
    ids
}

#[test]
fn run_dataset_exports_to_av2_and_positions_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("drive");
    let run = dir.path().join("run");
    let av2 = dir.path().join("av2");
    common::ppt(&[
        "sim",
        "--scenario",
        "intersection",
        "--seconds",
        "18",
        "--seed",
        "5",
        "--agents",
        "30",
        "--detectors",
        "lidar_good",
        "--out",
        bag.to_str().unwrap(),
    ]);
    // Shards of 5 s: tracks cross shards, and the export joins them again.
    common::ppt(&[
        "run",
        bag.to_str().unwrap(),
        "--out",
        run.to_str().unwrap(),
        "--model",
        "cv",
        "--shard-seconds",
        "5",
    ]);
    let dataset = run.join("dataset");
    let out = common::ppt(&[
        "export",
        "av2",
        dataset.to_str().unwrap(),
        "--out",
        av2.to_str().unwrap(),
        "--stride-s",
        "2",
    ]);
    let summary = String::from_utf8_lossy(&out.stdout).to_string();
    let ids = scenario_ids(&av2);
    assert!(ids.len() >= 2, "{summary}\n{ids:?}");
    assert!(
        summary.contains(&format!("wrote {} av2 scenarios", ids.len())),
        "{summary}"
    );

    // The dataset, by (log, track id) and stamp.
    let (table, tree) = read_dataset_tree(&dataset).unwrap();
    assert!(tree.parts >= 3, "{tree:?}");
    // One bag, one detector: one (source, log), and track ids are unique in it.
    assert_eq!(table.logs(), ["drive"]);
    let sources: std::collections::BTreeSet<&str> =
        table.tracks.iter().map(|t| t.source.as_str()).collect();
    assert_eq!(sources.len(), 1, "{sources:?}");
    let mut states: HashMap<String, Vec<State>> = HashMap::new();
    for t in &table.tracks {
        states
            .entry(t.track_id.to_string())
            .or_default()
            .extend(t.states.iter().copied());
    }
    for v in states.values_mut() {
        v.sort_by_key(|s| s.stamp_ns);
    }

    let (mut exact, mut interpolated) = (0usize, 0usize);
    for id in &ids {
        let folder = av2.join(id);
        assert!(
            folder.join(format!("log_map_archive_{id}.json")).is_file(),
            "{id}: no map"
        );
        // The column names, order and types are checked by the reader.
        let sc = read_scenario_parquet(&scenario_path(&av2, id)).unwrap();
        assert_eq!(&sc.scenario_id, id);
        assert_eq!(sc.num_timestamps, SCENARIO_STEPS as i64);
        assert_eq!(
            sc.end_timestamp_ns - sc.start_timestamp_ns,
            (SCENARIO_STEPS as i64 - 1) * STEP_NS
        );
        assert_eq!(sc.city, "unknown");
        let focal: Vec<_> = sc
            .tracks
            .iter()
            .filter(|t| t.category == TrackCategory::FocalTrack)
            .collect();
        assert_eq!(focal.len(), 1, "{id}");
        assert_eq!(focal[0].track_id, sc.focal_track_id);
        for t in &sc.tracks {
            if matches!(
                t.category,
                TrackCategory::FocalTrack | TrackCategory::ScoredTrack
            ) {
                assert_eq!(t.states.len(), SCENARIO_STEPS, "{id} {}", t.track_id);
            }
            assert!(t.states.windows(2).all(|w| w[0].timestep < w[1].timestep));
            assert!(t
                .states
                .iter()
                .all(|s| (0..SCENARIO_STEPS as i64).contains(&s.timestep)));
            assert!(
                t.states
                    .iter()
                    .any(|s| s.timestep == OBSERVED_STEPS as i64 - 1)
                    || t.category == TrackCategory::TrackFragment,
                "{id} {}: unscored without the current step",
                t.track_id
            );
            let rows = states
                .get(&t.track_id)
                .unwrap_or_else(|| panic!("{id}: track {} not in the dataset", t.track_id));
            for s in &t.states {
                let at = sc.start_timestamp_ns + s.timestep * STEP_NS;
                let i = rows.partition_point(|r| r.stamp_ns < at);
                match rows.get(i) {
                    Some(r) if r.stamp_ns == at => {
                        assert!(
                            (r.x - s.x).abs() <= 1e-3 && (r.y - s.y).abs() <= 1e-3,
                            "{id} {} step {}: {s:?} vs {r:?}",
                            t.track_id,
                            s.timestep
                        );
                        exact += 1;
                    }
                    Some(b) if i > 0 => {
                        // Between two dataset states: on the segment joining them.
                        let a = &rows[i - 1];
                        let f = (at - a.stamp_ns) as f64 / (b.stamp_ns - a.stamp_ns) as f64;
                        let (x, y) = (a.x + f * (b.x - a.x), a.y + f * (b.y - a.y));
                        assert!((x - s.x).abs() <= 1e-3 && (y - s.y).abs() <= 1e-3);
                        interpolated += 1;
                    }
                    _ => panic!("{id} {}: step {} outside the track", t.track_id, s.timestep),
                }
            }
        }
    }
    // A 10 Hz simulation lands on the grid: nearly every row is a dataset state.
    assert!(
        exact > 20 * interpolated.max(1),
        "{exact} exact, {interpolated} interpolated"
    );
    eprintln!(
        "{} scenarios, {exact} rows equal to dataset states, {interpolated} interpolated",
        ids.len()
    );

    // A used --out is refused, nothing touched.
    let again = ppt_fails(&[
        "export",
        "av2",
        dataset.to_str().unwrap(),
        "--out",
        av2.to_str().unwrap(),
    ]);
    assert!(text(&again).contains("not empty"), "{}", text(&again));
    assert_eq!(scenario_ids(&av2), ids);

    av2_loader_check(&dataset, &av2);

    // The same scenarios as a ScenarioNet dataset.
    let sn = dir.path().join("scenarionet");
    let out = common::ppt(&[
        "export",
        "scenarionet",
        dataset.to_str().unwrap(),
        "--out",
        sn.to_str().unwrap(),
        "--stride-s",
        "2",
    ]);
    let summary = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(
        summary.contains(&format!("wrote {} ScenarioNet scenarios", ids.len())),
        "{summary}"
    );
    let mut want: Vec<String> = ids.iter().map(|id| scenario_file(id)).collect();
    want.extend([MAPPING_FILE.to_string(), SUMMARY_FILE.to_string()]);
    want.sort();
    assert_eq!(scenario_ids(&sn), want);
    for name in &want {
        let bytes = std::fs::read(sn.join(name)).unwrap();
        assert!(
            bytes.starts_with(b"\x80\x02") && bytes.ends_with(b"."),
            "{name}"
        );
    }
    scenarionet_check(&dataset, &sn);
}

/// Runs testkit/python/scenarionet_check.py with `PPT_SCENARIONET_PYTHON` when set; skips
/// otherwise.
fn scenarionet_check(dataset: &Path, sn: &Path) {
    let Some(python) = std::env::var_os("PPT_SCENARIONET_PYTHON").map(PathBuf::from) else {
        eprintln!(
            "SKIP: MetaDrive's ScenarioDescription check not run: set PPT_SCENARIONET_PYTHON to a \
             Python with testkit/python/requirements-scenarionet.txt installed"
        );
        return;
    };
    let out = common::interop_script(&python, "scenarionet_check.py", &[dataset, sn]);
    assert!(out.contains("OK"), "{out}");
    eprintln!("{out}");
}

/// Runs testkit/python/av2_check.py with `PPT_AV2_PYTHON` when set; skips otherwise.
fn av2_loader_check(dataset: &Path, av2: &Path) {
    let Some(python) = std::env::var_os("PPT_AV2_PYTHON").map(PathBuf::from) else {
        eprintln!(
            "SKIP: av2's own loader not run: set PPT_AV2_PYTHON to a Python with \
             testkit/python/requirements-av2.txt installed"
        );
        return;
    };
    let out = common::interop_script(&python, "av2_check.py", &[dataset, av2]);
    assert!(out.contains("OK"), "{out}");
    eprintln!("{out}");
}

fn st(t: f64, x: f64) -> State {
    State {
        stamp_ns: (t * 1e9).round() as i64,
        x,
        y: 1.0,
        z: 0.0,
        yaw: 0.0,
        l: 4.0,
        w: 2.0,
        h: 1.5,
        vx: 1.0,
        vy: 0.0,
        score: 0.9,
    }
}

fn track(log: &str, id: i64, seconds: f64) -> Track {
    Track {
        source: "s".into(),
        log: log.into(),
        track_id: id,
        class: ObjectClass::Car,
        states: (0..=(seconds * 10.0) as usize)
            .map(|i| st(i as f64 * 0.1, i as f64 * 0.1))
            .collect(),
    }
}

#[test]
fn bad_input_is_a_clear_error_or_a_counted_skip() {
    let dir = tempfile::tempdir().unwrap();
    let p = |name: &str| dir.path().join(name);
    let s = |p: &PathBuf| p.to_str().unwrap().to_string();

    let missing = ppt_fails(&["export", "av2", &s(&p("nope")), "--out", &s(&p("o1"))]);
    assert!(
        text(&missing).contains("nope") && text(&missing).contains("no such dataset"),
        "{}",
        text(&missing)
    );

    std::fs::create_dir(p("empty")).unwrap();
    let empty = ppt_fails(&["export", "av2", &s(&p("empty")), "--out", &s(&p("o2"))]);
    assert!(
        text(&empty).contains("holds no trajectory table"),
        "{}",
        text(&empty)
    );

    write_dataset(
        &p("norows"),
        &TrajectoryTable::default(),
        Provenance::default(),
        None,
    )
    .unwrap();
    let norows = ppt_fails(&["export", "av2", &s(&p("norows")), "--out", &s(&p("o3"))]);
    assert!(text(&norows).contains("has no rows"), "{}", text(&norows));

    // Only a short log: nothing to cut, said so, exit status 1.
    let short = TrajectoryTable {
        tracks: vec![track("short", 1, 8.0)],
    };
    write_dataset(&p("short"), &short, Provenance::default(), None).unwrap();
    let out = ppt_fails(&["export", "av2", &s(&p("short")), "--out", &s(&p("o4"))]);
    let t = text(&out);
    assert!(
        t.contains("1 logs shorter than a scenario")
            && t.contains("skipped s/short: 8.00 s")
            && t.contains("no scenario could be cut"),
        "{t}"
    );

    // A good log beside a short one, with non-finite values: the good one exported, the rest
    // counted.
    let mut good = track("good", 2, 12.0);
    good.states[10].x = f64::NAN;
    good.states[20].yaw = f64::INFINITY;
    let mixed = TrajectoryTable {
        tracks: vec![good, track("short", 1, 8.0)],
    };
    write_dataset(&p("mixed"), &mixed, Provenance::default(), None).unwrap();
    let json = p("summary.json");
    let out = common::ppt(&[
        "export",
        "av2",
        &s(&p("mixed")),
        "--out",
        &s(&p("o5")),
        "--json",
        &s(&json),
    ]);
    let t = text(&out);
    assert!(
        t.contains("wrote 1 av2 scenarios")
            && t.contains("1 logs shorter than a scenario")
            && t.contains("dropped 2 non-finite states"),
        "{t}"
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(report["scenarios"], 1);
    assert_eq!(report["non_finite_states"], 2);
    assert_eq!(report["short_logs"][0]["log"], "short");
    let sc = read_scenario_parquet(&scenario_path(&p("o5"), "s_good_000000")).unwrap();
    assert_eq!(sc.tracks[0].states.len(), SCENARIO_STEPS);
    assert!(
        (sc.tracks[0].states[10].x - 1.0).abs() < 1e-9,
        "interpolated over the NaN"
    );

    // Flags out of range.
    let bad = ppt_fails(&[
        "export",
        "av2",
        &s(&p("mixed")),
        "--out",
        &s(&p("o6")),
        "--stride-s",
        "0.25",
    ]);
    assert!(text(&bad).contains("multiple of 0.1"), "{}", text(&bad));
}
