//! `ppt run` over the bundled sample bag: deterministic output, the same tracks as the offline
//! `ppt track`, forecasts for tracked objects, and a dataset that survives SIGKILL.

use crate::common;

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use ppt_msgs::autoware_perception_msgs::{PredictedObjects, TrackedObjects};
use ppt_msgs::cdr;
use ppt_msgs::vision_msgs::Detection3DArray;
use ppt_rosbag::BagReader;

fn sample() -> std::path::PathBuf {
    common::workspace_root().join("bags/sample_urban")
}

fn topic_bytes(bag: &Path, topic: &str) -> Vec<(u64, Vec<u8>)> {
    BagReader::open(bag)
        .unwrap()
        .messages(&[topic])
        .map(|m| {
            let m = m.unwrap();
            (m.log_time_ns, m.data)
        })
        .collect()
}

#[test]
fn run_is_deterministic_and_matches_offline_tracking() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b, t) = (
        dir.path().join("a"),
        dir.path().join("b"),
        dir.path().join("t"),
    );
    let bag = sample();
    let out = common::ppt(&[
        "run",
        bag.to_str().unwrap(),
        "--out",
        a.to_str().unwrap(),
        "--shard-seconds",
        "10",
    ]);
    let summary = String::from_utf8_lossy(&out.stdout);
    assert!(
        summary.contains("track boxes") && summary.contains("forecasts"),
        "{summary}"
    );
    // The sample has ground truth and visibility: the run scores itself as ppt eval tracking.
    assert!(
        summary.contains("scored: ground truth visible to the ego's sensor")
            && summary.contains("car         sAMOTA")
            && summary.contains("pedestrian  sAMOTA"),
        "{summary}"
    );
    // ... and the forecasts end to end: matched to visible ground truth, minADE6/minFDE6/MR@2m.
    let forecast_row = |class: &str| {
        summary
            .lines()
            .find(|l| {
                l.trim_start().starts_with(&format!("{class} "))
                    && l.split_whitespace().count() == 9
            })
            .map(|l| {
                l.split_whitespace()
                    .skip(1)
                    .map(str::to_string)
                    .collect::<Vec<_>>()
            })
    };
    assert!(
        summary.contains("forecast quality against /ground_truth"),
        "{summary}"
    );
    for class in ["car", "pedestrian", "all"] {
        let row = forecast_row(class).unwrap_or_else(|| panic!("no {class} row: {summary}"));
        let n = |i: usize| row[i].parse::<f64>().unwrap();
        // forecasts = matched + unmatched + don't-care; some matched and scored, errors finite.
        assert_eq!(n(0), n(1) + n(2) + n(3), "{class}: {row:?}");
        assert!(
            n(1) > 0.0 && n(4) > 0.0 && n(6) >= 0.0 && (0.0..=1.0).contains(&n(7)),
            "{class}: {row:?}"
        );
        assert!(n(5) <= n(1), "{class}: {row:?}");
    }
    common::ppt(&[
        "run",
        bag.to_str().unwrap(),
        "--out",
        b.to_str().unwrap(),
        "--shard-seconds",
        "10",
    ]);
    assert_eq!(
        common::files_under(&a),
        common::files_under(&b),
        "two runs differ"
    );

    common::ppt(&["track", bag.to_str().unwrap(), "--out", t.to_str().unwrap()]);
    let online = topic_bytes(&a.join("bag"), "/tracks");
    let offline = topic_bytes(&t, "/tracks");
    assert!(!online.is_empty());
    assert_eq!(online, offline, "ppt run and ppt track disagree");

    // Every forecast frame follows a track frame; objects carry K paths with probabilities.
    let predictions = topic_bytes(&a.join("bag"), "/predictions");
    assert_eq!(predictions.len(), online.len());
    let mut forecast_objects = 0;
    for ((_, p), (_, t)) in predictions.iter().zip(&online) {
        let p: PredictedObjects = cdr::from_bytes(p).unwrap();
        let t: TrackedObjects = cdr::from_bytes(t).unwrap();
        assert_eq!(p.header, t.header);
        for o in &p.objects {
            assert!(t.objects.iter().any(|x| x.object_id == o.object_id));
            let paths = &o.kinematics.predicted_paths;
            assert!(!paths.is_empty());
            let total: f32 = paths.iter().map(|q| q.confidence).sum();
            assert!((total - 1.0).abs() < 1e-3, "{total}");
            assert_eq!(paths[0].path.len(), 30);
            assert_eq!(paths[0].time_step.nanosec, 100_000_000);
            forecast_objects += 1;
        }
    }
    assert!(forecast_objects > 100, "{forecast_objects}");
    markers_match_tracks_and_forecasts(&bag, &a.join("bag"), &online, &predictions);
    viewer_configs_show_the_runs_topics(&a.join("bag"));

    // 20 s at 10 s per part: two committed parts of one partition, each with its manifest.
    let entries: Vec<String> = common::partition_entries(&a.join("dataset"))
        .into_iter()
        .map(|(_, n)| n)
        .collect();
    assert_eq!(
        entries,
        [
            "_part-00000.manifest.json",
            "_part-00001.manifest.json",
            "part-00000.parquet",
            "part-00001.parquet"
        ],
        "{entries:?}"
    );
}

/// The run's bag shows the scene on its own: it carries the input's transforms, and markers
/// that rosbags decodes with its own ROS 2 Jazzy definitions (as RViz and Foxglove would): per
/// frame a DELETEALL first, then one box per track, one line strip per forecast mode, one
/// outline per detection and per ground-truth object, with a lifetime.
fn markers_match_tracks_and_forecasts(
    input: &Path,
    bag: &Path,
    tracks: &[(u64, Vec<u8>)],
    predictions: &[(u64, Vec<u8>)],
) {
    let (track_topic, forecast_topic) = ("/tracks/markers", "/predictions/markers");
    let (detection_topic, gt_topic) = ("/detections/markers", "/ground_truth/markers");
    assert_eq!(topic_bytes(bag, track_topic).len(), tracks.len());
    assert_eq!(topic_bytes(bag, forecast_topic).len(), predictions.len());
    for copied in ["/tf", "/tf_static"] {
        assert_eq!(
            topic_bytes(bag, copied),
            topic_bytes(input, copied),
            "{copied}"
        );
    }
    let detections = topic_bytes(input, "/detections");
    let ground_truth = topic_bytes(input, "/ground_truth");
    assert_eq!(topic_bytes(bag, detection_topic).len(), detections.len());
    assert_eq!(topic_bytes(bag, gt_topic).len(), ground_truth.len());
    let Some(python) = common::python() else {
        return;
    };
    const FRAMES: usize = 40;
    let report: serde_json::Value = serde_json::from_str(&common::interop_script(
        &python,
        "rosbags_markers.py",
        &[
            bag,
            Path::new(&FRAMES.to_string()),
            Path::new(track_topic),
            Path::new(forecast_topic),
            Path::new(detection_topic),
            Path::new(gt_topic),
        ],
    ))
    .unwrap();
    let count =
        |frame: &serde_json::Value, key: &str| frame["by_ns_type"][key].as_u64().unwrap_or(0);
    for topic in [track_topic, forecast_topic, detection_topic, gt_topic] {
        let r = &report[topic];
        assert_eq!(r["rihs01"], r["bag_type_hash"], "{topic}: type hash");
        let frames = r["frames"].as_array().unwrap();
        assert_eq!(frames.len(), FRAMES, "{topic}");
        for f in frames {
            let f = &f[1];
            assert_eq!(f["first_action"], 3, "{topic}: DELETEALL first: {f}");
            let frame = if topic == detection_topic {
                "base_link"
            } else {
                "map"
            };
            let ids = f["frame_ids"].as_array().unwrap();
            assert!(ids.iter().all(|i| i == frame), "{topic}: {f}");
            // A frame with nothing to draw holds the DELETEALL only.
            let lifetimes = f["lifetime_ns"].as_array().unwrap();
            assert!(
                lifetimes.is_empty() || *lifetimes == [serde_json::json!(1_000_000_000u64)],
                "{topic}: {f}"
            );
            assert_eq!(f["finite"], true, "{topic}: {f}");
        }
    }
    let frames = |topic: &str| report[topic]["frames"].as_array().unwrap().clone();
    for (f, (time, raw)) in frames(track_topic).iter().zip(tracks) {
        let t: TrackedObjects = cdr::from_bytes(raw).unwrap();
        assert_eq!(f[0].as_u64(), Some(*time));
        // CUBE = 1, TEXT_VIEW_FACING = 9: a box and a label per track, and the ego.
        assert_eq!(count(&f[1], "tracks/1"), t.objects.len() as u64, "{f}");
        assert_eq!(
            count(&f[1], "track_labels/9"),
            t.objects.len() as u64,
            "{f}"
        );
        assert_eq!(count(&f[1], "ego/1"), 1, "{f}");
    }
    for (f, (time, raw)) in frames(detection_topic).iter().zip(&detections) {
        let d: Detection3DArray = cdr::from_bytes(raw).unwrap();
        assert_eq!(f[0].as_u64(), Some(*time));
        // LINE_LIST = 5: the 12 edges of each box.
        assert_eq!(
            count(&f[1], "detections/5"),
            d.detections.len() as u64,
            "{f}"
        );
    }
    for (f, (_, raw)) in frames(gt_topic).iter().zip(&ground_truth) {
        let g: TrackedObjects = cdr::from_bytes(raw).unwrap();
        assert_eq!(
            count(&f[1], "ground_truth/5"),
            g.objects.len() as u64,
            "{f}"
        );
    }
    for (f, (_, raw)) in frames(forecast_topic).iter().zip(predictions) {
        let p: PredictedObjects = cdr::from_bytes(raw).unwrap();
        let modes: usize = p
            .objects
            .iter()
            .map(|o| o.kinematics.predicted_paths.len())
            .sum();
        // LINE_STRIP = 4: one per mode.
        assert_eq!(count(&f[1], "forecast_modes/4"), modes as u64, "{f}");
    }
}

/// The shipped Foxglove layout and RViz config draw what a run's bag holds: every topic they
/// show is in it, the frames they use are on its `/tf`, and RViz uses stock displays only.
fn viewer_configs_show_the_runs_topics(bag: &Path) {
    let reader = BagReader::open(bag).unwrap();
    let topics: Vec<String> = reader.topics().iter().map(|t| t.name.to_string()).collect();
    let root = common::workspace_root().join("launch_scripts");
    let layout: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(root.join("foxglove_layout.json")).unwrap())
            .unwrap();
    let panels = layout["configById"].as_object().unwrap();
    let three = &panels["3D!ppt"];
    assert_eq!(three["followTf"], "base_link");
    let shown: Vec<&String> = three["topics"]
        .as_object()
        .unwrap()
        .iter()
        .filter(|(_, v)| v["visible"] == true)
        .map(|(k, _)| k)
        .collect();
    assert_eq!(shown.len(), 4, "{shown:?}");
    for t in shown {
        assert!(
            topics.contains(t),
            "the layout shows {t}, not in {topics:?}"
        );
    }
    for (id, panel) in panels.iter().filter(|(id, _)| id.starts_with("Plot!")) {
        for path in panel["paths"].as_array().unwrap() {
            let topic = path["value"].as_str().unwrap().split('.').next().unwrap();
            assert!(topics.iter().any(|t| t == topic), "{id} plots {topic}");
        }
    }
    let rviz: serde_yaml::Value =
        serde_yaml::from_str(&std::fs::read_to_string(root.join("ppt.rviz")).unwrap()).unwrap();
    let manager = &rviz["Visualization Manager"];
    assert_eq!(
        manager["Global Options"]["Fixed Frame"].as_str(),
        Some("map")
    );
    assert_eq!(
        manager["Views"]["Current"]["Target Frame"].as_str(),
        Some("base_link")
    );
    let displays = manager["Displays"].as_sequence().unwrap();
    let mut marker_topics = Vec::new();
    for d in displays {
        let class = d["Class"].as_str().unwrap();
        assert!(class.starts_with("rviz_default_plugins/"), "{class}");
        if class == "rviz_default_plugins/MarkerArray" {
            marker_topics.push(d["Topic"]["Value"].as_str().unwrap().to_string());
        }
    }
    assert_eq!(marker_topics.len(), 4);
    for t in &marker_topics {
        assert!(topics.contains(t), "RViz shows {t}, not in {topics:?}");
    }
    // Both follow base_link in map: the bag's /tf must hold map -> base_link.
    let tf = topic_bytes(bag, "/tf");
    let first: ppt_msgs::tf2_msgs::TFMessage = cdr::from_bytes(&tf[0].1).unwrap();
    assert!(first
        .transforms
        .iter()
        .any(|t| t.header.frame_id == "map" && t.child_frame_id == "base_link"));
}

/// A 600 s highway drive with 60 agents (one detector) at `bag`, long enough to stop part way.
fn long_sim(bag: &Path) {
    common::ppt(&[
        "sim",
        "--scenario",
        "highway",
        "--seconds",
        "600",
        "--seed",
        "3",
        "--agents",
        "60",
        "--detectors",
        "lidar_good",
        "--out",
        bag.to_str().unwrap(),
    ]);
}

/// Waits (up to 10 s) until `dataset` holds a committed part.
fn wait_for_a_committed_part(dataset: &Path) {
    for _ in 0..400 {
        let committed = common::partition_entries(dataset)
            .iter()
            .any(|(_, n)| n.starts_with("part-"));
        if committed {
            return;
        }
        std::thread::sleep(Duration::from_millis(25));
    }
}

/// SIGKILL at 100 random moments of a `ppt run` (#16): every time, each committed part reads
/// back whole (checksum, rows), no open part is visible under a committed name, and the output
/// bag, whose writer died without its summary, is rebuilt by `ppt bag reindex` into a bag that
/// reads to the end and holds no more than the uninterrupted run.
#[test]
fn sigkill_at_100_random_moments_leaves_shards_readable_and_the_bag_reindexable() {
    use rand::{Rng, SeedableRng};
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("drive");
    common::ppt(&[
        "sim",
        "--scenario",
        "highway",
        "--seconds",
        "40",
        "--seed",
        "3",
        "--agents",
        "30",
        "--detectors",
        "lidar_good",
        "--out",
        bag.to_str().unwrap(),
    ]);
    let run = |out: &Path| {
        Command::new(env!("CARGO_BIN_EXE_ppt"))
            .args(["run", bag.to_str().unwrap(), "--out", out.to_str().unwrap()])
            .args(["--shard-seconds", "2", "--model", "cv"])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap()
    };
    // The uninterrupted run: its length sets the range of kill times, its bag the upper bound.
    let whole = dir.path().join("whole");
    let started = std::time::Instant::now();
    assert!(run(&whole).wait().unwrap().success());
    let span = started.elapsed();
    let whole_count = BagReader::open(whole.join("bag"))
        .unwrap()
        .messages(&[])
        .count();

    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(16);
    let (mut with_shards, mut with_bag) = (0, 0);
    for i in 0..100 {
        let out = dir.path().join(format!("kill{i}"));
        let at = span.mul_f64(rng.random_range(0.0..1.0));
        let mut child = run(&out);
        std::thread::sleep(at);
        child.kill().unwrap(); // SIGKILL (or nothing if the run already ended)
        child.wait().unwrap();
        let what = format!("kill {i} after {:.0} ms", at.as_secs_f64() * 1e3);

        let dataset = out.join("dataset");
        let mut shards = 0;
        for (dir, name) in common::partition_entries(&dataset) {
            if name.starts_with("part-") {
                let (table, _) = ppt_dataset::read_dataset_tree(&dir.join(&name))
                    .unwrap_or_else(|e| panic!("{what}: {name}: {e}"));
                let manifest = ppt_dataset::Manifest::read(&dir.join(format!(
                    "_{}.manifest.json",
                    name.trim_end_matches(".parquet")
                )))
                .unwrap_or_else(|e| panic!("{what}: {name}'s manifest: {e}"));
                assert_eq!(manifest.rows, table.num_rows(), "{what}: {name}");
                shards += 1;
            } else {
                // An open part, or the manifest of a part whose rename the kill cut off (no
                // reader looks at a manifest without its part).
                assert!(
                    name.starts_with(".open-") || name.starts_with("_part-"),
                    "{what}: unexpected {name}"
                );
            }
        }
        with_shards += usize::from(shards > 0);

        let out_bag = out.join("bag");
        if out_bag.exists() {
            with_bag += 1;
            let re = Command::new(env!("CARGO_BIN_EXE_ppt"))
                .args(["bag", "reindex", out_bag.to_str().unwrap()])
                .output()
                .unwrap();
            assert!(
                re.status.success(),
                "{what}: reindex failed:\n{}",
                String::from_utf8_lossy(&re.stderr)
            );
            let reader = BagReader::open(&out_bag).unwrap();
            let mut n = 0;
            for m in reader.messages(&[]) {
                m.unwrap_or_else(|e| panic!("{what}: reindexed bag: {e}"));
                n += 1;
            }
            let meta = std::fs::read_to_string(out_bag.join("metadata.yaml")).unwrap();
            assert!(
                meta.contains(&format!("message_count: {n}")),
                "{what}: {meta}"
            );
            assert!(n <= whole_count, "{what}: {n} > {whole_count} messages");
        }
        if out.exists() {
            std::fs::remove_dir_all(&out).unwrap();
        }
    }
    // The kills spread over the run: some before anything was committed, most after.
    assert!(
        with_bag > 50 && with_shards > 30,
        "{with_bag} bags, {with_shards} with shards"
    );
}

/// SIGINT and SIGTERM stop `ppt run` cleanly: exit 130 / 143, the open part committed, the
/// bag finished with its summary and metadata, and every frame that was tracked recorded.
#[test]
fn sigint_and_sigterm_commit_the_open_shard_and_the_bag() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("long");
    long_sim(&bag);
    for (signal, code) in [(libc::SIGINT, 130), (libc::SIGTERM, 143)] {
        let out = dir.path().join(format!("run{signal}"));
        let child = Command::new(env!("CARGO_BIN_EXE_ppt"))
            .args(["run", bag.to_str().unwrap(), "--out", out.to_str().unwrap()])
            .args(["--shard-seconds", "5"])
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let dataset = out.join("dataset");
        wait_for_a_committed_part(&dataset);
        // SAFETY: kill(2) on our own child's pid.
        assert_eq!(unsafe { libc::kill(child.id() as i32, signal) }, 0);
        let done = child.wait_with_output().unwrap();
        let stdout = String::from_utf8_lossy(&done.stdout);
        let stderr = String::from_utf8_lossy(&done.stderr);
        assert_eq!(done.status.code(), Some(code), "{stdout}\n{stderr}");
        assert!(
            stderr.contains("after committing what was done"),
            "{stderr}"
        );
        // The bag is complete: its metadata counts what a reader finds.
        let reader = BagReader::open(out.join("bag")).unwrap();
        let tracks = reader.messages(&["/tracks"]).count() as u64;
        let meta = std::fs::read_to_string(out.join("bag/metadata.yaml")).unwrap();
        let total: u64 = reader.messages(&[]).count() as u64;
        assert!(
            tracks > 0 && tracks < 6000,
            "stopped part way: {tracks} frames"
        );
        assert!(meta.contains(&format!("message_count: {total}")), "{meta}");
        // Every tracked frame is in a committed part, none left open.
        let mut rows = 0;
        for (dir, name) in common::partition_entries(&dataset) {
            assert!(!name.starts_with(".open"), "{name} left open");
            if name.starts_with("part-") {
                let (table, _) = ppt_dataset::read_dataset_tree(&dir.join(&name)).unwrap();
                rows += table.num_rows();
            }
        }
        assert!(
            stdout.contains(&format!("frames_in={tracks} "))
                && stdout.contains(&format!(" rows={rows})")),
            "{stdout}"
        );
    }
}

/// `ppt run --params-file` reads the nodes' params file: the shipped one (defaults for every
/// stage parameter) changes nothing, and a stage parameter set there reaches the stage.
#[test]
fn params_file_configures_the_stages_as_the_nodes() {
    let dir = tempfile::tempdir().unwrap();
    let bag = sample();
    let run = |out: &Path, extra: &[&str]| {
        let mut args = vec!["run", bag.to_str().unwrap(), "--out", out.to_str().unwrap()];
        args.extend_from_slice(extra);
        common::ppt(&args);
    };
    let (plain, shipped, custom) = (
        dir.path().join("plain"),
        dir.path().join("shipped"),
        dir.path().join("custom"),
    );
    let shipped_params = common::workspace_root().join("launch_scripts/params.yaml");
    run(&plain, &[]);
    run(
        &shipped,
        &["--params-file", shipped_params.to_str().unwrap()],
    );
    assert_eq!(
        common::files_under(&plain.join("bag")),
        common::files_under(&shipped.join("bag")),
        "the shipped params file holds the defaults"
    );

    let params = dir.path().join("params.yaml");
    std::fs::write(
        &params,
        "tracker:\n  ros__parameters:\n    output_topic: /tracks_x\n\
         forecaster:\n  ros__parameters:\n    horizon_s: 1.5\n    output_topic: /paths\n",
    )
    .unwrap();
    run(&custom, &["--params-file", params.to_str().unwrap()]);
    let tracks = topic_bytes(&custom.join("bag"), "/tracks_x");
    assert_eq!(tracks, topic_bytes(&plain.join("bag"), "/tracks"));
    let paths = topic_bytes(&custom.join("bag"), "/paths");
    assert_eq!(paths.len(), tracks.len());
    let p: PredictedObjects = cdr::from_bytes(&paths[paths.len() - 1].1).unwrap();
    assert!(!p.objects.is_empty());
    assert_eq!(p.objects[0].kinematics.predicted_paths[0].path.len(), 15);

    // A typo is an error naming the stage, the parameter and the known ones.
    std::fs::write(&params, "tracker:\n  ros__parameters:\n    max_pendng: 3\n").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_ppt"))
        .args(["run", bag.to_str().unwrap(), "--out"])
        .arg(dir.path().join("typo"))
        .args(["--params-file", params.to_str().unwrap()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("tracker: unknown parameter \"max_pendng\"") && err.contains("max_pending"),
        "{err}"
    );
}
