//! Interop: a dataset written here must be readable by pandas/pyarrow with the same values.

use std::process::Command;

use ppt_dataset::{write_dataset, Provenance, State, Track, TrajectoryTable, TABLE_FILE};
use ppt_geometry::ObjectClass;

#[test]
fn pandas_reads_the_table() {
    let Some(py) = ppt_testkit::interop_python(&["pyarrow", "pandas"]) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let state = |k: i64| State {
        stamp_ns: k * 100_000_000,
        x: 1.5 * k as f64,
        y: -2.0,
        z: 0.75,
        yaw: 0.25,
        l: 4.2,
        w: 1.8,
        h: 1.5,
        vx: 15.0,
        vy: 0.0,
        score: 0.5,
    };
    let table = TrajectoryTable {
        tracks: vec![
            Track {
                source: "pc3t".into(),
                log: "0003".into(),
                track_id: 12,
                class: ObjectClass::Car,
                states: (0..3).map(state).collect(),
            },
            Track {
                source: "pc3t".into(),
                log: "0003".into(),
                track_id: 13,
                class: ObjectClass::Pedestrian,
                states: vec![state(7)],
            },
        ],
    };
    write_dataset(dir.path(), &table, Provenance::default(), None).unwrap();
    let script = r#"
import sys, json, pandas as pd, pyarrow.parquet as pq
path = sys.argv[1]
df = pd.read_parquet(path)
meta = pq.read_metadata(path).metadata
print(json.dumps({
    "rows": len(df),
    "columns": list(df.columns),
    "x_sum": float(df["x"].sum()),
    "classes": sorted(df["class"].unique().tolist()),
    "last_stamp": int(df["stamp_ns"].max()),
    "version": meta[b"ppt.schema_version"].decode(),
}))
"#;
    let out = Command::new(&py)
        .args(["-c", script])
        .arg(dir.path().join(TABLE_FILE))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["rows"], 4);
    let cols: Vec<&str> = v["columns"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_str().unwrap())
        .collect();
    assert_eq!(
        cols,
        [
            "source", "log", "track_id", "stamp_ns", "class", "x", "y", "z", "yaw", "length",
            "width", "height", "vx", "vy", "score"
        ]
    );
    assert!((v["x_sum"].as_f64().unwrap() - (0.0 + 1.5 + 3.0 + 10.5)).abs() < 1e-9);
    assert_eq!(v["classes"], serde_json::json!(["car", "pedestrian"]));
    assert_eq!(v["last_stamp"], 700_000_000);
    assert_eq!(v["version"], "1");
}
