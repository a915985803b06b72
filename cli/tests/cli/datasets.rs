//! Datasets in any layout for `ppt dataset info` and `ppt train` (issue #17 parts 2 and 3): a
//! run's shards, a Hive tree, and training streamed from disk with bounded memory.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use ppt_dataset::{read_dataset_tree, write_parquet, TrajectoryTable};

use crate::common;

/// `ppt run` on the sample bag with 5-second shards (tracks split over several shards), and
/// `extra` options.
fn run_dataset(dir: &Path, name: &str, extra: &[&str]) -> PathBuf {
    let bag = common::workspace_root().join("bags/sample_urban");
    let mut args = vec!["--shard-seconds", "5"];
    args.extend(extra);
    common::run_cv(&bag, &dir.join(name), &args)
}

/// `copies` copies of `table` under log names `copy000`..., one Hive part each.
fn hive_copies(table: &TrajectoryTable, copies: usize, root: &Path) {
    for c in 0..copies {
        let mut t = table.clone();
        let log = format!("copy{c:03}");
        for track in &mut t.tracks {
            track.log = log.clone();
        }
        let dir = root.join(format!("source=sim/log={log}"));
        std::fs::create_dir_all(&dir).unwrap();
        write_parquet(&dir.join("part-00000.parquet"), &t).unwrap();
    }
}

fn line<'a>(text: &'a str, key: &str) -> &'a str {
    text.lines()
        .find_map(|l| l.strip_prefix(key))
        .unwrap_or_else(|| panic!("no `{key}` line in\n{text}"))
        .trim()
}

#[test]
fn dataset_info_and_train_read_shards_and_hive_trees() {
    let dir = tempfile::tempdir().unwrap();
    let shards = run_dataset(dir.path(), "run", &["--detector", "lidar_good"]);
    let (table, report) = read_dataset_tree(&shards).unwrap();
    assert!(report.parts >= 3 && report.folders == 0, "{report:?}");
    let info = common::ppt(&["dataset", "info", shards.to_str().unwrap()]);
    let info = String::from_utf8_lossy(&info.stdout).into_owned();
    assert_eq!(line(&info, "rows:"), table.num_rows().to_string());
    let mut joined = table.clone();
    let pieces = joined.merge_split_tracks();
    assert!(pieces > 0, "5-second shards split some tracks");
    assert_eq!(
        line(&info, "tracks:"),
        format!(
            "{} ({pieces} pieces split over several tables joined)",
            joined.tracks.len()
        )
    );
    assert!(line(&info, "columns:").starts_with("source, log, track_id, stamp_ns, class, x, y"));
    // `--detector` names the rows' source and the provenance's detector.
    assert_eq!(
        line(&info, "source lidar_good+ab3dmot:"),
        format!("{} rows", table.num_rows())
    );
    let manifest = std::fs::read_to_string(
        shards.join("source=lidar_good+ab3dmot/log=sample_urban/_part-00000.manifest.json"),
    )
    .unwrap();
    assert!(
        manifest.contains("\"detector\": \"lidar_good\""),
        "{manifest}"
    );
    // The recorder's `source` parameter is the whole column (ppt-fleet's partition name).
    let params = dir.path().join("params.yaml");
    std::fs::write(
        &params,
        "recorder:\n  ros__parameters:\n    source: \"fleet-src\"\n",
    )
    .unwrap();
    let named = run_dataset(
        dir.path(),
        "named",
        &["--params-file", params.to_str().unwrap()],
    );
    let info_named = common::ppt(&["dataset", "info", named.to_str().unwrap()]);
    let info_named = String::from_utf8_lossy(&info_named.stdout).into_owned();
    assert!(info_named.contains("source fleet-src: "), "{info_named}");

    let hive = dir.path().join("hive");
    hive_copies(&joined, 3, &hive);
    let info = common::ppt(&["dataset", "info", hive.to_str().unwrap()]);
    let info = String::from_utf8_lossy(&info.stdout).into_owned();
    assert_eq!(line(&info, "tables:"), "3 (0 dataset folders, 3 parts)");
    assert_eq!(line(&info, "rows:"), (3 * table.num_rows()).to_string());
    assert_eq!(line(&info, "logs:"), "3");

    // Training on the tree, in windows of one log, is reproducible for a seed.
    let train = |out: &str, window: &str| {
        let out = dir.path().join(out);
        let o = common::ppt(&[
            "train",
            "--data",
            hive.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--val-logs",
            "copy002",
            "--epochs",
            "1",
            "--stride",
            "10",
            "--window-rows",
            window,
        ]);
        let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
        assert!(stderr.contains("3 tables in 3 groups"), "{stderr}");
        std::fs::read(out.join("model.safetensors")).unwrap()
    };
    let a = train("m1", "1");
    let b = train("m2", "1");
    assert!(a == b, "same seed, same data: same weights");

    // Object storage: refused before any request without credentials (every AWS_ variable
    // removed, so nothing is contacted), and a scheme other than s3:// is named.
    for (args, want) in [
        (
            vec!["dataset", "info", "s3://bucket/ds"],
            "missing credentials: AWS_ACCESS_KEY_ID",
        ),
        (
            vec![
                "train",
                "--data",
                "gs://bucket/ds",
                "--out",
                "/nonexistent/m",
            ],
            "gs:// is not supported",
        ),
    ] {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_ppt"));
        cmd.args(&args);
        for (k, _) in std::env::vars_os() {
            if k.to_string_lossy().starts_with("AWS_") {
                cmd.env_remove(k);
            }
        }
        let out = cmd.output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && stderr.contains(want),
            "{args:?}: {stderr}"
        );
    }
}

/// Peak resident memory of `ppt train` on 1x and 8x the same data (copies of the sample run's
/// tracks as separate logs): streamed in windows, the 8x run's peak is within 25 % of the 1x
/// run's. Measured with wait4's ru_maxrss of each child.
#[test]
fn train_memory_does_not_grow_with_the_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let shards = run_dataset(dir.path(), "run", &[]);
    let (mut table, _) = read_dataset_tree(&shards).unwrap();
    table.merge_split_tracks();
    let window = 4 * table.num_rows();
    let mut peaks = Vec::new();
    for copies in [12, 96] {
        let root = dir.path().join(format!("x{copies}"));
        hive_copies(&table, copies, &root);
        let out = dir.path().join(format!("model{copies}"));
        let log = dir.path().join(format!("train{copies}.log"));
        // Waited for below with wait4, which also reports its peak memory.
        #[allow(clippy::zombie_processes)]
        let child = Command::new(env!("CARGO_BIN_EXE_ppt"))
            .args([
                "train",
                "--data",
                root.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
                "--epochs",
                "1",
                "--stride",
                "20",
                "--window-rows",
                &window.to_string(),
            ])
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log).unwrap())
            .spawn()
            .unwrap();
        let mut status = 0;
        // SAFETY: an all-zero rusage is a valid value; wait4 fills it for our own child.
        let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
        let pid = child.id() as libc::pid_t;
        // SAFETY: waits for the child spawned above, which is not waited for elsewhere.
        let r = unsafe { libc::wait4(pid, &mut status, 0, &mut usage) };
        assert_eq!(r, pid);
        let text = std::fs::read_to_string(&log).unwrap();
        assert!(
            libc::WIFEXITED(status) && libc::WEXITSTATUS(status) == 0,
            "ppt train on {copies} copies failed:\n{text}"
        );
        assert!(
            text.contains(&format!("{copies} tables in {copies} groups")),
            "{text}"
        );
        peaks.push(usage.ru_maxrss as f64 / 1024.0);
    }
    let (one, eight) = (peaks[0], peaks[1]);
    eprintln!(
        "ppt train peak RSS: 1x {one:.1} MB, 8x {eight:.1} MB ({:+.1} %)",
        100.0 * (eight / one - 1.0)
    );
    assert!(eight <= 1.25 * one, "1x {one:.1} MB, 8x {eight:.1} MB");
}

/// The fleet's end-to-end checks, with `PPT_FLEET_PYTHON` (a Python with
/// testkit/python/requirements-fleet.txt and pyarrow): testkit/python/s3_check.py (a local
/// moto S3 server: the fleet job into s3://, the dataset read back by pyarrow, Polars, DuckDB
/// and `ppt dataset info`, `ppt train` streamed from the bucket) and testkit/python/fleet_check.py
/// (a local Ray cluster, 12 bags, one corrupted). Both run inside scripts/netns. Skipped without
/// the variable.
#[test]
fn fleet_checks_on_ray_and_s3() {
    let Some(python) = std::env::var_os("PPT_FLEET_PYTHON").map(PathBuf::from) else {
        eprintln!(
            "SKIP: the fleet checks not run: set PPT_FLEET_PYTHON to a Python with \
             testkit/python/requirements-fleet.txt (and pyarrow) installed"
        );
        return;
    };
    let root = common::workspace_root();
    let work = tempfile::tempdir().unwrap();
    for script in ["s3_check.py", "fleet_check.py"] {
        let out = Command::new(&python)
            .arg(root.join("testkit/python").join(script))
            .args(["--ppt", env!("CARGO_BIN_EXE_ppt"), "--work"])
            .arg(work.path().join(script))
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&out.stdout).into_owned()
            + &String::from_utf8_lossy(&out.stderr);
        assert!(
            out.status.success() && text.contains("all checks passed"),
            "{script}:\n{text}"
        );
        eprintln!("{}", text.lines().last().unwrap_or(""));
    }
}
