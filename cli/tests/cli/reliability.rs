//! Faults a user or a broken disk produces (issue #16), each reproduced first: the command gives
//! a clear error or carries on, never a panic, a hang or silent loss.

use crate::common;

use std::process::{Command, Stdio};

/// Runs `ppt args` with stdout a pipe whose reader has already gone (`ppt ... | head -0`).
fn with_closed_stdout(args: &[&str]) -> std::process::Output {
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    Command::new(env!("CARGO_BIN_EXE_ppt"))
        .args(args)
        .stdout(Stdio::from(writer))
        .stderr(Stdio::piped())
        .output()
        .unwrap()
}

#[test]
fn a_closed_stdout_is_not_a_panic_and_the_work_is_finished() {
    let sample = common::workspace_root().join("bags/sample_urban");
    let out = with_closed_stdout(&["bag", "info", sample.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{:?}: {stderr}", out.status);
    assert!(!stderr.contains("panicked"), "{stderr}");

    // A command that prints while it writes: its output is complete although nobody read it.
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("t");
    let out = with_closed_stdout(&[
        "track",
        sample.to_str().unwrap(),
        "--out",
        bag.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{:?}: {stderr}", out.status);
    assert!(!stderr.contains("panicked"), "{stderr}");
    let tracks = ppt_rosbag::BagReader::open(&bag).unwrap();
    let n = tracks.messages(&["/tracks"]).count();
    assert_eq!(n, 200, "every frame of the sample tracked");
}

/// Runs `ppt args`, killing it after `limit` so that a hang fails the test instead of the suite.
fn ppt_within(args: &[&str], limit: std::time::Duration) -> std::process::Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_ppt"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = std::time::Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > limit {
            child.kill().unwrap();
            panic!("ppt {args:?} still running after {limit:?}");
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.wait_with_output().unwrap()
}

#[test]
fn a_huge_frame_number_is_a_skipped_line_not_a_hang() {
    let dir = tempfile::tempdir().unwrap();
    let (gt, tracks) = (dir.path().join("gt"), dir.path().join("tracks"));
    std::fs::create_dir_all(&gt).unwrap();
    std::fs::create_dir_all(&tracks).unwrap();
    let line = "1 Car 0 0 0 100 100 200 200 1.5 1.6 4.0 1.0 1.5 10.0 0.0";
    std::fs::write(
        gt.join("0000.txt"),
        format!("0 {line}\n1000000000 {line}\n"),
    )
    .unwrap();
    std::fs::write(
        tracks.join("0000.txt"),
        format!("0 {line} 0.9\n1000000000 {line} 0.9\n"),
    )
    .unwrap();
    let out = ppt_within(
        &[
            "eval",
            "tracking",
            "--gt",
            gt.to_str().unwrap(),
            "--tracks",
            tracks.to_str().unwrap(),
        ],
        std::time::Duration::from_secs(60),
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("0000.txt:2: frame number 1000000000 above the largest accepted"),
        "{stderr}"
    );
}

#[test]
fn outputs_that_hold_something_are_refused_not_overwritten() {
    let sample = common::workspace_root().join("bags/sample_urban");
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("run");
    common::ppt(&[
        "run",
        sample.to_str().unwrap(),
        "--out",
        run.to_str().unwrap(),
        "--model",
        "cv",
    ]);
    let before = common::files_under(&run);
    let refused = |args: &[&str], what: &str| {
        let out = Command::new(env!("CARGO_BIN_EXE_ppt"))
            .args(args)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} succeeded");
        assert!(
            stderr.contains(what) && stderr.contains("not empty: nothing is overwritten"),
            "{args:?}: {stderr}"
        );
    };
    let run_s = run.to_str().unwrap();
    refused(
        &["run", sample.to_str().unwrap(), "--out", run_s],
        "run/bag",
    );
    let table = dir.path().join("t.csv");
    std::fs::write(&table, "frame,id,x,y\n0,1,0,0\n1,1,1,0\n").unwrap();
    let dataset = run.join("dataset");
    let dataset_s = dataset.to_str().unwrap();
    refused(
        &[
            "dataset",
            "from-table",
            table.to_str().unwrap(),
            "--columns",
            "frame,id,x,y",
            "--hz",
            "10",
            "--out",
            dataset_s,
        ],
        "run/dataset",
    );
    refused(&["train", "--data", dataset_s, "--out", run_s], "--out");
    refused(
        &["track", sample.to_str().unwrap(), "--out", run_s],
        "--out",
    );
    assert_eq!(
        common::files_under(&run),
        before,
        "the first run's files changed"
    );
}

/// A full disk names its cause once ("No space left on device"), in a private mount namespace
/// with a 300 KB tmpfs (skipped where namespaces or tmpfs mounts are not allowed).
#[test]
fn a_full_disk_says_so_once() {
    let sample = common::workspace_root().join("bags/sample_urban");
    let dir = tempfile::tempdir().unwrap();
    let script = format!(
        "mount -t tmpfs -o size=300k tmpfs {d} || exit 77; {ppt} run {bag} --out {d}/r --model cv",
        d = dir.path().display(),
        ppt = env!("CARGO_BIN_EXE_ppt"),
        bag = sample.display(),
    );
    let Ok(out) = Command::new("unshare")
        .args(["--mount", "sh", "-c", &script])
        .output()
    else {
        eprintln!("SKIP: unshare is not installed");
        return;
    };
    if !matches!(out.status.code(), Some(1)) {
        eprintln!(
            "SKIP: no private tmpfs here ({:?}: {})",
            out.status,
            String::from_utf8_lossy(&out.stderr)
        );
        return;
    }
    let stderr = String::from_utf8_lossy(&out.stderr);
    let error = stderr.lines().find(|l| l.starts_with("error: ")).unwrap();
    assert!(error.contains("No space left on device"), "{stderr}");
    let parts: Vec<&str> = error.trim_start_matches("error: ").split(": ").collect();
    for (i, part) in parts.iter().enumerate() {
        assert!(
            !parts[i + 1..].contains(part),
            "{part:?} repeated in {error}"
        );
    }
}

/// `ppt track --kitti` says what it cannot use: the Car file of a sequence missing beside other
/// sequences' (only pedestrians are tracked), detections past the last oxts pose.
#[test]
fn kitti_tracking_warns_about_missing_classes_and_poses() {
    let Some(data) = common::kitti_data() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("kitti");
    for sub in [
        "calib",
        "oxts",
        "detections/pointrcnn/Car",
        "detections/pointrcnn/Pedestrian",
    ] {
        std::fs::create_dir_all(root.join(sub)).unwrap();
    }
    std::fs::copy(data.join("calib/0000.txt"), root.join("calib/0000.txt")).unwrap();
    let oxts = std::fs::read_to_string(data.join("oxts/0000.txt")).unwrap();
    let first: String = oxts.lines().take(20).map(|l| format!("{l}\n")).collect();
    std::fs::write(root.join("oxts/0000.txt"), first).unwrap();
    std::fs::copy(
        data.join("detections/pointrcnn/Pedestrian/0000.txt"),
        root.join("detections/pointrcnn/Pedestrian/0000.txt"),
    )
    .unwrap();
    // Another sequence has a Car file: this one's is missing, not the whole class.
    std::fs::write(root.join("detections/pointrcnn/Car/0001.txt"), "").unwrap();
    let out = dir.path().join("out");
    let run = common::ppt(&[
        "track",
        "--kitti",
        root.to_str().unwrap(),
        "--kitti-out",
        out.to_str().unwrap(),
        "--seqs",
        "0",
    ]);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(stderr.contains("no Car detections"), "{stderr}");
    assert!(
        stderr.contains("past the last pose") && stderr.contains("has 20 poses"),
        "{stderr}"
    );
    assert!(out.join("0000.txt").exists());
}

/// A zeroed 4 KB block inside a dataset's Parquet file is an error naming the file, not rows
/// of zeros (#16 item 14).
#[test]
fn a_damaged_dataset_part_is_an_error_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let table = dir.path().join("t.csv");
    let mut text = String::from("frame,id,x,y\n");
    for id in 0..40 {
        for f in 0..100 {
            text += &format!(
                "{f},{id},{},{}\n",
                f as f64 * 0.31 + id as f64,
                id as f64 * 1.7
            );
        }
    }
    std::fs::write(&table, text).unwrap();
    let out = dir.path().join("ds");
    common::ppt(&[
        "dataset",
        "from-table",
        table.to_str().unwrap(),
        "--columns",
        "frame,id,x,y",
        "--hz",
        "10",
        "--out",
        out.to_str().unwrap(),
    ]);
    common::ppt(&["dataset", "info", out.to_str().unwrap()]);
    let parquet = out.join("trajectories.parquet");
    let mut bytes = std::fs::read(&parquet).unwrap();
    assert!(bytes.len() > 12_288, "{} bytes", bytes.len());
    let at = bytes.len() / 2 - 2048;
    bytes[at..at + 4096].fill(0);
    std::fs::write(&parquet, bytes).unwrap();
    let info = Command::new(env!("CARGO_BIN_EXE_ppt"))
        .args(["dataset", "info", out.to_str().unwrap()])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&info.stderr);
    assert!(!info.status.success());
    assert!(
        stderr.contains("trajectories.parquet") && stderr.contains("damaged"),
        "{stderr}"
    );
}

/// The sample bag cut to `num / den` of its file, as a recorder that died leaves it, in
/// `dir/cut`.
fn cut_sample(dir: &std::path::Path, num: usize, den: usize) -> std::path::PathBuf {
    let sample = common::workspace_root().join("bags/sample_urban");
    let bag = dir.join("cut");
    std::fs::create_dir_all(&bag).unwrap();
    let whole = std::fs::read(sample.join("sample_urban_0.mcap")).unwrap();
    std::fs::write(bag.join("cut_0.mcap"), &whole[..whole.len() * num / den]).unwrap();
    bag
}

/// A bag truncated at half its size (a recorder that died) is read up to the damage by `ppt
/// run` and `ppt track`, which say what was lost; `--strict` refuses it (#16 item 11).
#[test]
fn a_truncated_bag_is_used_up_to_the_damage_unless_strict() {
    let dir = tempfile::tempdir().unwrap();
    let bag = cut_sample(dir.path(), 1, 2);
    let bag_s = bag.to_str().unwrap();
    let out = dir.path().join("run");
    let run = common::ppt(&[
        "run",
        bag_s,
        "--out",
        out.to_str().unwrap(),
        "--model",
        "cv",
    ]);
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(
        stdout.contains("1 damaged part(s) of the input skipped") && stdout.contains("lost after"),
        "{stdout}"
    );
    let (table, tree) = ppt_dataset::read_dataset_tree(&out.join("dataset")).unwrap();
    assert_eq!(tree.parts, 1);
    assert!(table.num_rows() > 1000, "{} rows", table.num_rows());
    let tracked = ppt_rosbag::BagReader::open(out.join("bag")).unwrap();
    let frames = tracked.messages(&["/tracks"]).count();
    assert!(
        (50..200).contains(&frames),
        "{frames} frames of the first half"
    );

    let t = dir.path().join("track");
    let track = common::ppt(&["track", bag_s, "--out", t.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&track.stdout).contains("damaged part(s)"));
    for args in [
        vec!["run", bag_s, "--out", "strict_run", "--strict"],
        vec!["track", bag_s, "--out", "strict_track", "--strict"],
    ] {
        let strict = Command::new(env!("CARGO_BIN_EXE_ppt"))
            .current_dir(dir.path())
            .args(&args)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&strict.stderr);
        assert!(!strict.status.success(), "{args:?}");
        assert!(stderr.contains("truncated"), "{stderr}");
    }
}

/// SIGINT stops `ppt sim` with a complete, shorter bag (metadata counting what is in it) and
/// exit 130 (#16, signals).
#[test]
fn sigint_leaves_ppt_sim_with_a_complete_shorter_bag() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("sim");
    let child = Command::new(env!("CARGO_BIN_EXE_ppt"))
        .args([
            "sim",
            "--scenario",
            "urban",
            "--seconds",
            "3600",
            "--agents",
            "40",
        ])
        .args(["--out", bag.to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Wait for the writer to have started, then stop it.
    for _ in 0..400 {
        if bag.join("metadata.yaml").exists() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(25));
    }
    std::thread::sleep(std::time::Duration::from_millis(300));
    // SAFETY: kill(2) on our own child's pid.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGINT) }, 0);
    let done = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&done.stderr);
    assert_eq!(done.status.code(), Some(130), "{stderr}");
    let reader = ppt_rosbag::BagReader::open(&bag).unwrap();
    let total = reader.messages(&[]).filter(|m| m.is_ok()).count();
    assert_eq!(
        total,
        reader.messages(&[]).count(),
        "every message reads back"
    );
    let tf = reader.messages(&["/tf"]).count();
    assert!(tf > 0 && tf < 36_000, "{tf} frames");
    let meta = std::fs::read_to_string(bag.join("metadata.yaml")).unwrap();
    assert!(meta.contains(&format!("message_count: {total}")), "{meta}");
}

/// `mcap` copied as the one file of a new bag folder `bag`, with 2000 bytes a third of the way
/// in flipped (inside a chunk; the summary stays intact). Returns `bag`.
fn damaged_copy(mcap: &std::path::Path, bag: &std::path::Path) -> std::path::PathBuf {
    std::fs::create_dir_all(bag).unwrap();
    let mut bytes = std::fs::read(mcap).unwrap();
    let at = bytes.len() / 3;
    for b in &mut bytes[at..at + 2000] {
        *b ^= 0x5a;
    }
    std::fs::write(bag.join("damaged_0.mcap"), bytes).unwrap();
    bag.to_path_buf()
}

/// A chunk damaged in the middle of a bag whose summary is intact: `bag info` says its counts
/// come from the summary, `--verify` reads what is really there and when messages were lost,
/// and `ppt run` uses the chunks after the damage too (#16 items 10 and 11).
#[test]
fn a_damaged_chunk_is_reported_with_its_time_range_and_the_rest_is_used() {
    let sample = common::workspace_root().join("bags/sample_urban");
    let dir = tempfile::tempdir().unwrap();
    let bag = damaged_copy(&sample.join("sample_urban_0.mcap"), &dir.path().join("dmg"));
    let bag_s = bag.to_str().unwrap();
    let info = common::ppt(&["bag", "info", bag_s]);
    assert!(String::from_utf8_lossy(&info.stdout).contains("counts from the files' summaries"));
    let verified = common::ppt(&["bag", "info", bag_s, "--verify"]);
    let text = String::from_utf8_lossy(&verified.stdout);
    assert!(
        text.contains("/tf: ") && text.contains("<- differs"),
        "{text}"
    );
    assert!(text.contains("messages lost from "), "{text}");
    let out = dir.path().join("run");
    let run = common::ppt(&[
        "run",
        bag_s,
        "--out",
        out.to_str().unwrap(),
        "--model",
        "cv",
    ]);
    assert!(String::from_utf8_lossy(&run.stdout).contains("messages lost from "));
    let tracks = ppt_rosbag::BagReader::open(out.join("bag")).unwrap();
    let last = tracks.messages(&["/tracks"]).last().unwrap().unwrap();
    let first = tracks.messages(&["/tracks"]).next().unwrap().unwrap();
    let span = (last.log_time_ns - first.log_time_ns) as f64 * 1e-9;
    assert!(
        span > 19.0,
        "tracks span {span} s: the chunks after the damage are used"
    );
}

/// `ppt bag reindex` turns a bag whose writer died (truncated, no summary) into a complete one
/// with every readable message, keeping the original as BAG.orig.
#[test]
fn reindex_rebuilds_a_truncated_bag_and_keeps_the_original() {
    let dir = tempfile::tempdir().unwrap();
    let bag = cut_sample(dir.path(), 2, 3);
    let readable = ppt_rosbag::BagReader::open(&bag)
        .unwrap()
        .messages(&[])
        .filter(|m| m.is_ok())
        .count();
    assert!(readable > 500, "{readable}");
    let out = common::ppt(&["bag", "reindex", bag.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains(&format!("{readable} messages")), "{text}");
    assert!(dir.path().join("cut.orig/cut_0.mcap").exists());
    let again = ppt_rosbag::BagReader::open(&bag).unwrap();
    assert!(again.problems().is_empty());
    let all: Vec<_> = again.messages(&[]).collect();
    assert_eq!(all.len(), readable);
    assert!(all.iter().all(|m| m.is_ok()));
    let meta = std::fs::read_to_string(bag.join("metadata.yaml")).unwrap();
    assert!(
        meta.contains(&format!("message_count: {readable}")),
        "{meta}"
    );
    // Reindexing twice refuses to overwrite the kept original.
    let twice = Command::new(env!("CARGO_BIN_EXE_ppt"))
        .args(["bag", "reindex", bag.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!twice.status.success());
}

/// `ppt eval` on damaged bags (#16, recovery): a chunk of the tracks bag damaged is skipped,
/// what was lost is printed, and the ground-truth frames in the lost stamp range are left out
/// instead of scored as misses, so the scores stay those of the intact frames; a damaged
/// ground-truth bag leaves out the forecasts at its lost stamps. `--strict` refuses both.
#[test]
fn eval_skips_damaged_chunks_and_the_ground_truth_frames_they_cover() {
    let sample = common::workspace_root().join("bags/sample_urban");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    common::ppt(&[
        "run",
        sample.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--model",
        "cv",
    ]);
    // The output bag with a block of one chunk in its first third flipped.
    let mcap = std::fs::read_dir(out.join("bag"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|x| x == "mcap"))
        .unwrap();
    let damaged = damaged_copy(&mcap, &dir.path().join("damaged"));

    let score = |tracks: &std::path::Path, extra: &[&str]| {
        let json = dir.path().join("scores.json");
        let mut args = vec![
            "eval",
            "tracking",
            "--gt",
            sample.to_str().unwrap(),
            "--tracks",
            tracks.to_str().unwrap(),
            "--json",
            json.to_str().unwrap(),
        ];
        args.extend(extra);
        let o = common::ppt(&args);
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        (String::from_utf8_lossy(&o.stdout).to_string(), v)
    };
    let frames = |text: &str| -> usize {
        let (_, rest) = text.split_once(") against ").unwrap();
        let (_, rest) = rest.split_once("), ").unwrap();
        rest.split(' ').next().unwrap().parse().unwrap()
    };
    let (whole_text, whole) = score(&out.join("bag"), &[]);
    let (text, part) = score(&damaged, &[]);
    assert!(
        text.contains("warning: ") && text.contains("messages lost from "),
        "{text}"
    );
    let left_out: usize = text
        .lines()
        .find_map(|l| {
            l.strip_prefix("warning: ")?
                .strip_suffix(" ground-truth frames in those ranges are not scored")?
                .parse()
                .ok()
        })
        .unwrap_or_else(|| panic!("no frames-left-out line: {text}"));
    assert!(left_out > 0, "{text}");
    assert_eq!(frames(&text) + left_out, frames(&whole_text), "{text}");
    // The intact frames score as before: sAMOTA within 0.03 of the whole bag's.
    for class in ["car", "pedestrian"] {
        let (a, b) = (
            whole[class]["samota"].as_f64().unwrap(),
            part[class]["samota"].as_f64().unwrap(),
        );
        assert!(
            (a - b).abs() < 0.03,
            "{class}: sAMOTA {a} whole, {b} damaged"
        );
    }

    // A damaged ground-truth bag: the forecasts at its lost stamps are left out.
    let gt_damaged = damaged_copy(
        &sample.join("sample_urban_0.mcap"),
        &dir.path().join("gt_damaged"),
    );
    let e2e = common::ppt(&[
        "eval",
        "forecast",
        "--gt",
        gt_damaged.to_str().unwrap(),
        "--predictions",
        out.join("bag").to_str().unwrap(),
    ]);
    let e2e_text = String::from_utf8_lossy(&e2e.stdout);
    assert!(
        e2e_text.contains("forecast frames in the ground truth's lost ranges are not scored"),
        "{e2e_text}"
    );

    for args in [
        vec![
            "eval".to_string(),
            "tracking".into(),
            "--gt".into(),
            sample.display().to_string(),
            "--tracks".into(),
            damaged.display().to_string(),
            "--strict".into(),
        ],
        vec![
            "eval".to_string(),
            "forecast".into(),
            "--gt".into(),
            gt_damaged.display().to_string(),
            "--predictions".into(),
            out.join("bag").display().to_string(),
            "--strict".into(),
        ],
    ] {
        let strict = Command::new(env!("CARGO_BIN_EXE_ppt"))
            .args(&args)
            .output()
            .unwrap();
        assert!(!strict.status.success(), "{args:?} accepted a damaged bag");
    }
}
