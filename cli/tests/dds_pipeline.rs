//! Multi-process pipeline over DDS: `ppt play` of a small `ppt sim` bag -> `ppt node
//! detections` -> `ppt node tracker` -> `ppt node forecaster` and `ppt node recorder`, with
//! `ppt node echo` recording `/tracks` and `/predictions`, each a separate process, all inside
//! one `scripts/netns` loopback-only namespace.
//!
//! Checks: the live tracks, predictions and recorded dataset shards equal what `ppt run` writes
//! for the same bag, stamp by stamp and row by row (reliable QoS is lossless); a node killed and
//! restarted does not take its peers down; a recorder killed with SIGKILL mid-run leaves every
//! committed shard readable and a restarted one carries on; malformed payloads are counted in
//! the diagnostics line and dropped while the node keeps working.

#[path = "dds_support.rs"]
mod support;

use std::collections::BTreeMap;
use std::path::Path;

use ppt_msgs::autoware_perception_msgs::{PredictedObjects, TrackedObjects};
use ppt_msgs::tf2_msgs::TFMessage;
use ppt_msgs::vision_msgs::Detection3DArray;
use ppt_msgs::visualization_msgs::MarkerArray;
use ppt_msgs::RosMessage;
use ppt_rosbag::{BagReader, BagWriter, TopicInfo, WriterOptions};
use support::*;

const NODES: &str = r#"
$PPT node echo --ros-args -p output:=$T/live -p idle_timeout_s:=4.0 -p diagnostics_period_s:=1.0 >$T/echo.log 2>&1 &
E=$!
$PPT node tracker --ros-args -p diagnostics_period_s:=1.0 >$T/tracker.log 2>&1 &
TR=$!
$PPT node detections --ros-args -p use_sim_time:=true -p diagnostics_period_s:=1.0 >$T/det.log 2>&1 &
D=$!
"#;

fn sim(dir: &std::path::Path, seconds: &str) -> std::path::PathBuf {
    let bag = dir.join("sim");
    ppt_ok(&[
        "sim",
        "--scenario",
        "highway",
        "--seconds",
        seconds,
        "--seed",
        "11",
        "--detectors",
        "pointrcnn_kitti",
        "--out",
        bag.to_str().unwrap_or_default(),
    ]);
    bag
}

/// Every entry of every partition `source=S/log=L/` of a dataset folder, as its path relative
/// to the dataset.
fn partition_entries(dataset: &Path) -> Vec<String> {
    let list = |d: &Path| -> Vec<std::fs::DirEntry> {
        let mut v: Vec<_> = std::fs::read_dir(d)
            .expect("listing the dataset")
            .map(|e| e.unwrap())
            .collect();
        v.sort_by_key(|e| e.file_name());
        v
    };
    let mut out = Vec::new();
    for source in list(dataset) {
        for log in list(&source.path()) {
            for e in list(&log.path()) {
                out.push(format!(
                    "{}/{}/{}",
                    source.file_name().to_string_lossy(),
                    log.file_name().to_string_lossy(),
                    e.file_name().to_string_lossy()
                ));
            }
        }
    }
    out
}

/// Committed parts of a dataset folder, by their path in it (each read against its manifest).
fn shards(dataset: &Path) -> BTreeMap<String, ppt_dataset::TrajectoryTable> {
    let mut out = BTreeMap::new();
    for rel in partition_entries(dataset) {
        if rel
            .rsplit('/')
            .next()
            .is_some_and(|n| n.starts_with("part-"))
        {
            let (table, _) = ppt_dataset::read_dataset_tree(&dataset.join(&rel))
                .unwrap_or_else(|err| panic!("committed part {rel} unreadable: {err}"));
            out.insert(rel, table);
        }
    }
    out
}

/// Every decoded marker array of `topic` in a bag, by the stamp of its markers.
fn markers(bag: &Path, topic: &str) -> BTreeMap<i64, MarkerArray> {
    BagReader::open(bag)
        .expect("open bag")
        .messages(&[topic])
        .map(|m| {
            let m = m.expect("reading markers");
            let a: MarkerArray = ppt_msgs::cdr::from_bytes(&m.data).expect("decoding markers");
            let s = a.markers.first().map_or(0, |x| {
                x.header.stamp.sec as i64 * 1_000_000_000 + x.header.stamp.nanosec as i64
            });
            (s, a)
        })
        .collect()
}

/// Every decoded `/predictions` message of a bag, by stamp.
fn predictions(bag: &Path) -> BTreeMap<i64, PredictedObjects> {
    let reader = BagReader::open(bag).expect("opening predictions bag");
    reader
        .messages(&["/predictions"])
        .map(|m| {
            let m = m.expect("reading /predictions");
            let p = ppt_msgs::cdr::from_bytes::<PredictedObjects>(&m.data)
                .expect("decoding /predictions");
            let s =
                i64::from(p.header.stamp.sec) * 1_000_000_000 + i64::from(p.header.stamp.nanosec);
            (s, p)
        })
        .collect()
}

#[test]
fn dds_pipeline_gives_the_ppt_run_tracks_predictions_and_dataset() {
    let _serial = SERIAL.lock();
    if !netns_or_skip("dds_pipeline_gives_the_ppt_run_tracks_predictions_and_dataset") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let t = dir.path();
    let bag = sim(t, "6");
    let offline = t.join("offline");
    ppt_ok(&[
        "run",
        bag.to_str().unwrap(),
        "--out",
        offline.to_str().unwrap(),
        "--shard-seconds",
        "2",
    ]);
    // The shipped launcher: `ppt launch` with the shipped params file, as a user starts it.
    let script = format!(
        "{}/launch_scripts/pipeline.sh --bag $T/sim --rate 3 --dataset $T/live_dataset \
         --record $T/live --param recorder.shard_seconds:=2.0 --param recorder.log:=sim \
         --param forecaster.every_frame:=true
echo launch=$?
",
        root().display()
    );
    let out = in_netns(&script, t, 150);
    let logs = format!(
        "stdout: {}\nstderr: {}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("launch=0"),
        "every node stopped cleanly\n{logs}"
    );
    let want = tracks(&offline.join("bag"));
    let got = tracks(&t.join("live"));
    assert_eq!(want.len(), 60, "offline: one /tracks per frame");
    assert!(
        want.iter().map(|m| m.objects.len()).sum::<usize>() > 60,
        "the drive should have tracks"
    );
    let by_stamp = |v: &[ppt_msgs::autoware_perception_msgs::TrackedObjects]| {
        v.iter()
            .map(|m| (stamp(m), m.clone()))
            .collect::<BTreeMap<_, _>>()
    };
    let (want, got) = (by_stamp(&want), by_stamp(&got));
    assert_eq!(
        got.keys().collect::<Vec<_>>(),
        want.keys().collect::<Vec<_>>(),
        "live and offline frames differ\n{logs}"
    );
    for (s, w) in &want {
        assert_eq!(got.get(s), Some(w), "tracks at {s} ns differ");
    }

    // The forecaster node forecasts what `ppt run` forecasts, frame by frame.
    let (want_p, got_p) = (
        predictions(&offline.join("bag")),
        predictions(&t.join("live")),
    );
    assert_eq!(
        got_p.keys().collect::<Vec<_>>(),
        want_p.keys().collect::<Vec<_>>(),
        "live and offline prediction frames differ\n{logs}"
    );
    assert!(
        want_p.values().map(|p| p.objects.len()).sum::<usize>() > 30,
        "the drive should have forecasts"
    );
    for (s, w) in &want_p {
        let g = &got_p[s];
        assert_eq!(
            g.objects.len(),
            w.objects.len(),
            "objects forecast at {s} ns"
        );
        assert_eq!(g, w, "predictions at {s} ns differ");
    }

    // The tracker and forecaster nodes publish the markers `ppt run` writes, frame by frame.
    for topic in ["/tracks/markers", "/predictions/markers"] {
        let (want_m, got_m) = (
            markers(&offline.join("bag"), topic),
            markers(&t.join("live"), topic),
        );
        assert_eq!(want_m.len(), 60, "{topic}: one array per frame");
        assert_eq!(
            got_m, want_m,
            "{topic}: live and offline markers differ\n{logs}"
        );
    }

    // The recorder node commits the same parts, row for row, as `ppt run`'s recorder.
    let (want_d, got_d) = (
        shards(&offline.join("dataset")),
        shards(&t.join("live_dataset")),
    );
    assert!(want_d.len() >= 3, "6 s of stamps in 2 s parts");
    assert_eq!(
        got_d.keys().collect::<Vec<_>>(),
        want_d.keys().collect::<Vec<_>>(),
        "{logs}"
    );
    assert_eq!(got_d, want_d, "recorded rows differ");
}

#[test]
fn dds_killed_node_restarts_without_crashing_peers() {
    let _serial = SERIAL.lock();
    if !netns_or_skip("dds_killed_node_restarts_without_crashing_peers") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let t = dir.path();
    let bag = sim(t, "8");
    let last_stamp = {
        let offline = t.join("offline");
        ppt_ok(&[
            "track",
            bag.to_str().unwrap(),
            "--out",
            offline.to_str().unwrap(),
        ]);
        tracks(&offline).iter().map(stamp).max().unwrap_or(0)
    };
    let script = format!(
        "{NODES}
$PPT play $T/sim --clock --rate 2 --topics /tf,/detections --wait-subscribers 1 --start-delay 2 >$T/play.log 2>&1 &
PL=$!
sleep 3.5
kill -KILL $D
sleep 0.5
$PPT node detections --ros-args -p use_sim_time:=true >$T/det2.log 2>&1 &
D2=$!
wait $PL; P=$?
kill -0 $TR; ALIVE=$?
wait $E
kill -TERM $TR $D2
wait $TR; TRC=$?
wait $D2; DC=$?
echo play=$P alive=$ALIVE tracker=$TRC detections=$DC
"
    );
    let out = in_netns(&script, t, 150);
    let logs = format!(
        "stdout: {}\nplay:\n{}\ntracker:\n{}\ndetections (restarted):\n{}",
        String::from_utf8_lossy(&out.stdout),
        log(t, "play.log"),
        log(t, "tracker.log"),
        log(t, "det2.log"),
    );
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("play=0 alive=0 tracker=0 detections=0"),
        "{logs}"
    );
    let live = tracks(&t.join("live"));
    let stamps: Vec<i64> = live.iter().map(stamp).collect();
    // Frames before the kill and frames after the restart both reached the recorder.
    assert!(
        stamps
            .first()
            .is_some_and(|&s| s < last_stamp - 4_000_000_000),
        "{stamps:?}\n{logs}"
    );
    assert!(
        stamps.last().is_some_and(|&s| s == last_stamp),
        "{stamps:?}\n{logs}"
    );
    assert!(
        stamps.len() < 80,
        "the gap while the node was down has no frames: {stamps:?}"
    );
}

#[test]
fn dds_recorder_killed_mid_run_leaves_committed_parts_readable() {
    let _serial = SERIAL.lock();
    if !netns_or_skip("dds_recorder_killed_mid_run_leaves_committed_parts_readable") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let t = dir.path();
    sim(t, "10");
    // Shards of 1 s of stamps; the bag plays in 5 s; the recorder is killed about 2.5 s into
    // playback, then a new one is started on the same folder.
    let script = "
REC='-p output:='$T/dataset' -p shard_seconds:=1.0 -p diagnostics_period_s:=1.0'
$PPT node recorder --ros-args $REC >$T/recorder.log 2>&1 &
R=$!
$PPT node tracker >$T/tracker.log 2>&1 &
TR=$!
$PPT node detections --ros-args -p use_sim_time:=true >$T/det.log 2>&1 &
D=$!
$PPT play $T/sim --clock --rate 2 --topics /tf,/detections --wait-subscribers 1 --start-delay 2 >$T/play.log 2>&1 &
PL=$!
sleep 5
kill -KILL $R
wait $R
ls -a $T/dataset/source=*/log=*/ >$T/after_kill.txt
$PPT node recorder --ros-args $REC >$T/recorder2.log 2>&1 &
R2=$!
wait $PL; P=$?
sleep 1.5
kill -0 $TR; ALIVE=$?
kill -TERM $R2 $TR $D
wait $R2; RC=$?
wait $TR
wait $D
echo play=$P alive=$ALIVE recorder2=$RC
";
    let out = in_netns(script, t, 120);
    let logs = format!(
        "stdout: {}\nplay:\n{}\nrecorder:\n{}\nrecorder (restarted):\n{}\nafter kill:\n{}",
        String::from_utf8_lossy(&out.stdout),
        log(t, "play.log"),
        log(t, "recorder.log"),
        log(t, "recorder2.log"),
        log(t, "after_kill.txt"),
    );
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("play=0 alive=0 recorder2=0"),
        "{logs}"
    );
    let after_kill: Vec<String> = log(t, "after_kill.txt")
        .lines()
        .filter(|l| l.starts_with("part-"))
        .map(String::from)
        .collect();
    assert!(
        !after_kill.is_empty(),
        "the killed recorder had committed parts\n{logs}"
    );
    // Every committed shard reads back (read_dataset checks the manifest against the table),
    // those of the killed recorder included; nothing is left open; numbering continued.
    let all = shards(&t.join("dataset"));
    let all_names: Vec<String> = all
        .keys()
        .filter_map(|k| k.rsplit('/').next().map(String::from))
        .collect();
    println!(
        "parts committed before the SIGKILL: {}, in all: {}",
        after_kill.len(),
        all.len()
    );
    for name in &after_kill {
        assert!(all_names.contains(name), "{name} vanished\n{logs}");
    }
    assert!(
        all.len() > after_kill.len(),
        "the restarted recorder committed nothing\n{logs}"
    );
    let names: Vec<String> = (0..all.len()).map(ppt_dataset::part_file).collect();
    assert_eq!(all_names, names, "{logs}");
    // Nothing left open: only the parts and their manifests.
    let leftovers: Vec<String> = partition_entries(&t.join("dataset"))
        .into_iter()
        .filter_map(|rel| rel.rsplit('/').next().map(String::from))
        .filter(|n| !n.starts_with("part-") && !n.starts_with("_part-"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}\n{logs}");
    for (name, table) in &all {
        assert!(table.num_rows() > 0, "{name} is empty");
    }
}

#[test]
fn dds_malformed_payloads_are_counted_and_dropped() {
    let _serial = SERIAL.lock();
    if !netns_or_skip("dds_malformed_payloads_are_counted_and_dropped") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let t = dir.path();
    // A bag of three malformed payloads followed by a valid transform and frame, for the
    // tracker; and for the forecaster and recorder, three malformed /tracks payloads and one
    // well-formed frame of two invalid objects (no class; NaN velocity).
    let stamp0: i64 = 1_767_225_600_000_000_000;
    {
        let mut w = BagWriter::create(t.join("bad"), WriterOptions::default()).unwrap();
        let topic = |name: &str, info: ppt_msgs::TypeInfo| {
            let mut i = TopicInfo::new(name, info.ros_type, info.definition);
            i.type_hash = Some(info.type_hash.to_string());
            i
        };
        let det = w
            .add_topic(&topic("/detections/valid/primary", Detection3DArray::INFO))
            .unwrap();
        let tf = w.add_topic(&topic("/tf", TFMessage::INFO)).unwrap();
        let tracks_topic = w
            .add_topic(&topic("/tracks", TrackedObjects::INFO))
            .unwrap();
        let t0 = stamp0 as u64;
        for (i, garbage) in [
            vec![0x00, 0x01, 0x00, 0x00, 0xff, 0xff, 0xff, 0x7f],
            vec![0x00, 0x01, 0x00, 0x00, 0x01],
            vec![
                0x00, 0x01, 0x00, 0x00, 0x05, 0, 0, 0, b'a', b'b', b'c', b'd', 0xff, 0, 0, 0,
            ],
        ]
        .iter()
        .enumerate()
        {
            // 300 ms apart, so each is published on its own.
            w.write(det, t0 + i as u64 * 300_000_000, garbage).unwrap();
            w.write(
                tracks_topic,
                t0 + 150_000_000 + i as u64 * 300_000_000,
                garbage,
            )
            .unwrap();
        }
        let time = ppt_msgs::builtin_interfaces::Time {
            sec: (stamp0 / 1_000_000_000) as i32,
            nanosec: 0,
        };
        let header = ppt_msgs::std_msgs::Header {
            stamp: time,
            frame_id: "map".into(),
        };
        let mut transform = ppt_msgs::geometry_msgs::TransformStamped {
            header: header.clone(),
            child_frame_id: "base_link".into(),
            ..Default::default()
        };
        transform.transform.translation.x = 1.0;
        let mut nan_object = ppt_msgs::autoware_perception_msgs::TrackedObject {
            classification: vec![ppt_msgs::autoware_perception_msgs::ObjectClassification {
                label: 1,
                probability: 1.0,
            }],
            ..Default::default()
        };
        nan_object
            .kinematics
            .pose_with_covariance
            .pose
            .orientation
            .w = 1.0;
        nan_object.shape.dimensions.x = 4.0;
        nan_object.shape.dimensions.y = 1.8;
        nan_object.shape.dimensions.z = 1.5;
        nan_object.kinematics.twist_with_covariance.twist.linear.x = f64::NAN;
        let bad_tracks = TrackedObjects {
            header: header.clone(),
            objects: vec![Default::default(), nan_object],
        };
        w.write(
            tracks_topic,
            t0 + 900_000_000,
            &ppt_msgs::cdr::to_bytes(&bad_tracks).unwrap(),
        )
        .unwrap();
        let tf_msg = TFMessage {
            transforms: vec![transform],
        };
        w.write(
            tf,
            t0 + 1_000_000_000,
            &ppt_msgs::cdr::to_bytes(&tf_msg).unwrap(),
        )
        .unwrap();
        let frame = Detection3DArray {
            header: ppt_msgs::std_msgs::Header {
                frame_id: "base_link".into(),
                ..header
            },
            detections: vec![],
        };
        w.write(
            det,
            t0 + 1_100_000_000,
            &ppt_msgs::cdr::to_bytes(&frame).unwrap(),
        )
        .unwrap();
        w.finish().unwrap();
    }
    let script = "
$PPT node tracker --ros-args -p diagnostics_period_s:=0.3 >$T/tracker.log 2>&1 &
TR=$!
$PPT node forecaster >$T/forecaster.log 2>&1 &
F=$!
$PPT node recorder --ros-args -p output:=$T/dataset >$T/recorder.log 2>&1 &
R=$!
sleep 2
$PPT play $T/bad --wait-subscribers 1 --start-delay 2 >$T/play.log 2>&1
P=$?
sleep 1.5
kill -0 $TR; ALIVE=$?
kill -0 $F; FA=$?
kill -0 $R; RA=$?
kill -TERM $TR $F $R
wait $TR; TRC=$?
wait $F; FC=$?
wait $R; RC=$?
echo play=$P alive=$ALIVE tracker=$TRC forecaster=$FA,$FC recorder=$RA,$RC
";
    let out = in_netns(script, t, 90);
    let tracker = log(t, "tracker.log");
    let logs = format!(
        "stdout: {}\nplay:\n{}\ntracker:\n{tracker}",
        String::from_utf8_lossy(&out.stdout),
        log(t, "play.log"),
    );
    let logs = format!(
        "{logs}\nforecaster:\n{}\nrecorder:\n{}",
        log(t, "forecaster.log"),
        log(t, "recorder.log")
    );
    assert!(
        String::from_utf8_lossy(&out.stdout)
            .contains("play=0 alive=0 tracker=0 forecaster=0,0 recorder=0,0"),
        "{logs}"
    );
    // The forecaster and recorder dropped the malformed payloads and the invalid objects,
    // counted by reason, and kept going.
    for name in ["forecaster.log", "recorder.log"] {
        let l = log(t, name);
        let last = l
            .lines()
            .rfind(|l| l.contains("diagnostics:"))
            .unwrap_or_default();
        assert!(
            last.contains("dropped malformed_cdr=3"),
            "{name}: {last}\n{logs}"
        );
        assert!(
            last.contains("no_class=1") && last.contains("non_finite=1"),
            "{name}: {last}\n{logs}"
        );
    }
    // A periodic line (not only the final one) already showed the count.
    let lines: Vec<&str> = tracker
        .lines()
        .filter(|l| l.contains("dropped malformed_cdr=3"))
        .collect();
    assert!(lines.len() >= 2, "{logs}");
    assert!(
        tracker.contains("received /detections/valid/primary=4 /tf=1; published /tracks=1"),
        "{logs}"
    );
}

/// Interop with an independent DDS implementation, both ways: Eclipse Cyclone DDS publishes
/// `/tf` and `/detections` with the ROS 2 type names and subscribes to the nodes' `/tracks` and
/// `/predictions` (`testkit/python/cyclone_pipeline.py` checks the boxes and the forecasts).
#[test]
fn dds_cyclone_publisher_gets_tracks_and_predictions_back() {
    let _serial = SERIAL.lock();
    if !netns_or_skip("dds_cyclone_publisher_gets_tracks_and_predictions_back") {
        return;
    }
    let python = std::env::var("PPT_PYTHON")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|_| root().join(".venv/bin/python"));
    let has_cyclone = std::process::Command::new(&python)
        .args(["-c", "import cyclonedds.domain"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !has_cyclone {
        assert!(
            std::env::var_os("CI").is_none(),
            "cyclonedds is not importable by {} under CI",
            python.display()
        );
        println!(
            "SKIP dds_cyclone_publisher_gets_tracks_and_predictions_back: no cyclonedds in {}",
            python.display()
        );
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let t = dir.path();
    let script = format!(
        "
$PPT node tracker >$T/tracker.log 2>&1 &
TR=$!
$PPT node detections --ros-args -p max_age_s:=0.0 -p max_future_s:=1.0e9 >$T/det.log 2>&1 &
D=$!
$PPT node forecaster >$T/forecaster.log 2>&1 &
F=$!
{} {} 20 >$T/cyclone.log 2>&1
C=$?
kill -TERM $TR $D $F
wait $TR; TRC=$?
wait $D; DC=$?
wait $F; FC=$?
echo cyclone=$C tracker=$TRC detections=$DC forecaster=$FC
",
        python.display(),
        ppt_testkit::interop_script("cyclone_pipeline.py").display()
    );
    let out = in_netns(&script, t, 120);
    let logs = format!(
        "stdout: {}\ncyclone:\n{}\ntracker:\n{}\ndetections:\n{}\nforecaster:\n{}",
        String::from_utf8_lossy(&out.stdout),
        log(t, "cyclone.log"),
        log(t, "tracker.log"),
        log(t, "det.log"),
        log(t, "forecaster.log"),
    );
    assert!(
        String::from_utf8_lossy(&out.stdout)
            .contains("cyclone=0 tracker=0 detections=0 forecaster=0"),
        "{logs}"
    );
    let cyclone = log(t, "cyclone.log");
    assert!(cyclone.contains("received 20 tracks frames"), "{logs}");
    assert!(cyclone.contains("received 20 predictions frames"), "{logs}");
}

#[test]
fn dds_bench_pipeline_reexecs_in_a_namespace_and_prints_its_table() {
    let _serial = SERIAL.lock();
    if !netns_or_skip("dds_bench_pipeline_reexecs_in_a_namespace_and_prints_its_table") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    // Started outside any namespace: the benchmark must re-run itself under scripts/netns.
    let out = std::process::Command::new(ppt())
        .args([
            "bench",
            "pipeline",
            "--agents",
            "10",
            "--seconds",
            "3",
            "--work",
        ])
        .arg(dir.path().join("bench"))
        .env("PPT_LOG", "info,rustdds=warn,ros2_client=warn")
        .output()
        .expect("running ppt bench pipeline");
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    assert!(out.status.success(), "{stdout}\n{stderr}");
    assert!(
        stderr.contains("re-running inside a loopback-only namespace"),
        "{stderr}"
    );
    let row: Vec<&str> = stdout
        .lines()
        .find(|l| l.split_whitespace().next() == Some("10"))
        .unwrap_or_else(|| panic!("no row for 10 agents:\n{stdout}"))
        .split_whitespace()
        .collect();
    assert_eq!(row.len(), 18, "{stdout}");
    assert_eq!(row[1], "-", "no trainer\n{stdout}");
    assert_eq!(row[4], "30", "frames seen by the probe\n{stdout}");
    for (i, cell) in row.iter().enumerate().skip(5).take(6) {
        assert!(
            cell.parse::<f64>().is_ok_and(|v| v >= 0.0),
            "column {i} is not a latency: {cell}\n{stdout}"
        );
    }
}

/// SIGTERM to `ppt launch` mid-playback: every node stops gracefully (on tokio's signal
/// handling), the recorder commits its open part, and the launch exits 143.
#[test]
fn dds_launch_stops_gracefully_on_sigterm() {
    let _serial = SERIAL.lock();
    if !netns_or_skip("dds_launch_stops_gracefully_on_sigterm") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let t = dir.path();
    sim(t, "20");
    let script = "$PPT launch --bag $T/sim --dataset $T/ds --param recorder.shard_seconds:=600 &
L=$!
sleep 8
kill -TERM $L
wait $L
echo launch=$?
sleep 1
echo left=$(pgrep -f '[p]pt node' | wc -l)
";
    let out = in_netns(script, t, 60);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let logs = format!("{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("launch=143"), "{logs}");
    assert!(stdout.contains("left=0"), "no node left running\n{logs}");
    // One shard (600 s per shard), committed on the stop, with the rows seen so far.
    let got = shards(&t.join("ds"));
    assert_eq!(got.len(), 1, "{logs}");
    let rows: usize = got
        .values()
        .flat_map(|table| &table.tracks)
        .map(|track| track.states.len())
        .sum();
    assert!(rows > 0, "{logs}");
}

/// `ppt bench soak` for one minute (the CI budget of #16) on a 10 s drive looped six times:
/// every link delivers everything it sent, every frame gets its forecast, and the looped
/// drive's stamps keep increasing over the repetitions (`ppt play --loop` moves each one
/// forward), so the probe sees six drives' worth of distinct frames.
#[test]
fn dds_soak_minute_loses_nothing_over_a_looped_drive() {
    let _serial = SERIAL.lock();
    if !netns_or_skip("dds_soak_minute_loses_nothing_over_a_looped_drive") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let work = dir.path().join("soak");
    let out = std::process::Command::new(ppt())
        .args(["bench", "soak", "--minutes", "1", "--agents", "30"])
        .args([
            "--drive-seconds",
            "10",
            "--window-minutes",
            "0.25",
            "--work",
        ])
        .arg(&work)
        .env("PPT_LOG", "info,rustdds=warn,ros2_client=warn")
        .output()
        .expect("running ppt bench soak");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let logs = format!("{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "{logs}");
    let frames: usize = stdout
        .split_once(" frames, 0 without predictions")
        .and_then(|(head, _)| head.rsplit(' ').next()?.parse().ok())
        .unwrap_or_else(|| panic!("no frame count, or frames without predictions:\n{logs}"));
    assert!(frames > 500, "{frames} frames in a minute at 10 Hz\n{logs}");
    let links: Vec<&str> = stdout.lines().filter(|l| l.contains(" -> ")).collect();
    assert_eq!(links.len(), 8, "{logs}");
    for l in links {
        let cells: Vec<&str> = l.split_whitespace().collect();
        let (sent, lost) = (cells[cells.len() - 3], cells[cells.len() - 1]);
        assert!(sent.parse::<u64>().unwrap() >= frames as u64, "{l}\n{logs}");
        assert_eq!(lost, "0", "{l}\n{logs}");
    }
    // The probe received /detections with strictly increasing stamps across repetitions.
    let csv = std::fs::read_to_string(work.join("soak/probe.csv")).unwrap();
    let stamps: Vec<i64> = csv
        .lines()
        .filter(|l| l.starts_with("/detections,"))
        .map(|l| l.split(',').nth(1).unwrap().parse().unwrap())
        .collect();
    assert_eq!(stamps.len(), frames, "{logs}");
    assert!(stamps.windows(2).all(|w| w[0] < w[1]), "stamps went back");
    assert!(
        stdout.contains("RSS (MB)") && stdout.contains("e2e p99"),
        "{logs}"
    );
    // A sample a second of every process: the probe and the four nodes.
    let rss = std::fs::read_to_string(work.join("soak/rss.csv")).unwrap();
    let mut lines = rss.lines();
    assert_eq!(
        lines.next().unwrap().split(',').count(),
        6,
        "t_ns and five processes"
    );
    assert!(lines.count() >= 50, "{rss}");
}

/// The loop closed over DDS (issue #18), as `ppt launch --models` starts it: recorder ->
/// trainer -> forecaster on a simulated drive, the gate forced open. The forecaster follows the registry and switches from v0001 to the
/// trainer's versions mid-stream; every `/tracks` frame gets its `/predictions` frame, and the
/// forecaster's diagnostics count the frames each version forecast.
#[test]
fn dds_trainer_hot_swaps_the_forecasters_model_without_losing_a_frame() {
    let _serial = SERIAL.lock();
    if !netns_or_skip("dds_trainer_hot_swaps_the_forecasters_model_without_losing_a_frame") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let t = dir.path();
    // An urban drive seen by a good lidar, tracked with its profile: long tracks, so 6 s parts
    // hold whole 5 s windows.
    ppt_ok(&[
        "sim",
        "--scenario",
        "urban",
        "--seconds",
        "30",
        "--seed",
        "3",
        "--detectors",
        "lidar_good",
        "--default-detector",
        "lidar_good",
        "--out",
        t.join("sim").to_str().unwrap(),
    ]);
    // `ppt launch --models` starts the registry (the shipped model as v0001) and the trainer
    // beside the four nodes, the forecaster following the registry.
    let script = "
$PPT launch --bag $T/sim --rate 1 --dataset $T/ds --models $T/models --record $T/live \
  --param recorder.shard_seconds:=6.0 --param tracker.detector_profile:=lidar_good \
  --param forecaster.every_frame:=true --param forecaster.diagnostics_period_s:=1.0 \
  --param trainer.gate:=false --param trainer.every_parts:=2 --param trainer.epochs:=1 \
  --param trainer.poll_s:=0.3 >$T/launch.log 2>&1
echo launch=$?
";
    let out = in_netns(script, t, 150);
    let launch_log = log(t, "launch.log");
    let logs = format!(
        "stdout: {}\nlaunch:\n{launch_log}",
        String::from_utf8_lossy(&out.stdout),
    );
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("launch=0"),
        "{logs}"
    );
    let reader = BagReader::open(t.join("live")).unwrap();
    let (tracks, predictions) = (
        reader.messages(&["/tracks"]).count() as u64,
        reader.messages(&["/predictions"]).count() as u64,
    );
    assert!(tracks > 200, "{tracks} frames\n{logs}");
    assert_eq!(
        predictions, tracks,
        "a /predictions frame per /tracks frame\n{logs}"
    );
    // The forecaster's last diagnostics line: the live version and the frames of each.
    let last = launch_log
        .lines()
        .rev()
        .find(|l| l.contains("frames_v0001="))
        .unwrap_or_else(|| panic!("no model report\n{logs}"));
    // frames_vNNNN=N for every version that forecast.
    let by_version: Vec<(String, u64)> = last
        .split_whitespace()
        .filter_map(|w| w.strip_prefix("frames_v"))
        .filter_map(|w| w.split_once('='))
        .filter_map(|(v, n)| Some((format!("v{v}"), n.parse().ok()?)))
        .collect();
    let swaps: u64 = last
        .split_whitespace()
        .find_map(|w| w.strip_prefix("model_swaps="))
        .and_then(|v| v.parse().ok())
        .unwrap_or(0);
    assert!(
        by_version.len() >= 2 && by_version.iter().all(|(_, n)| *n > 0),
        "at least two versions forecast: {last}\n{logs}"
    );
    assert_eq!(by_version[0].0, "v0001", "{last}");
    assert_eq!(swaps as usize, by_version.len() - 1, "{last}");
    assert_eq!(
        by_version.iter().map(|(_, n)| n).sum::<u64>(),
        tracks,
        "every frame forecast by one version: {last}"
    );
    // The version of every frame is recorded beside it (/predictions/model, same stamps):
    // versions only go up with the gate open, and the counts are the diagnostics'.
    let stamps: Vec<i64> = self::predictions(&t.join("live")).into_keys().collect();
    let mut versions: Vec<(i64, u32)> = reader
        .messages(&["/predictions/model"])
        .map(|m| {
            let v: ppt_msgs::ppt_msgs::ModelVersion =
                ppt_msgs::cdr::from_bytes(&m.unwrap().data).unwrap();
            assert!(v.model.ends_with("models"), "{}", v.model);
            let s =
                i64::from(v.header.stamp.sec) * 1_000_000_000 + i64::from(v.header.stamp.nanosec);
            (s, v.version)
        })
        .collect();
    versions.sort();
    assert_eq!(
        versions.iter().map(|(s, _)| *s).collect::<Vec<_>>(),
        stamps,
        "one version message per /predictions frame"
    );
    assert!(
        versions.windows(2).all(|w| w[0].1 <= w[1].1),
        "{versions:?}"
    );
    let mut counted: BTreeMap<String, u64> = BTreeMap::new();
    for (_, v) in &versions {
        *counted.entry(format!("v{v:04}")).or_default() += 1;
    }
    assert_eq!(
        counted.into_iter().collect::<Vec<_>>(),
        by_version,
        "recorded versions against the diagnostics"
    );
    let decisions = std::fs::read_to_string(t.join("models/decisions.jsonl")).unwrap();
    assert!(decisions.contains("\"version\":2"), "{decisions}");
    // The training processes were stopped while frames were in flight (each round trains
    // for about a second, ten frames).
    let pauses: u64 = launch_log
        .lines()
        .rev()
        .find_map(|l| {
            l.split_whitespace()
                .find_map(|w| w.strip_prefix("pauses="))
                .and_then(|v| v.parse().ok())
        })
        .unwrap_or(0);
    assert!(pauses > 0, "no pause of the training\n{logs}");
    println!("frames by model version: {by_version:?} of {tracks}");
}

/// `ppt experiment` on an online study (issue #18), shortened: one seed's drive through the
/// live nodes with the loop (gate open) and without. Both arms forecast every frame; the loop
/// swaps versions, the report attributes every frame to one; and the arm without the loop
/// scores exactly what `ppt run` with the same model scores on the drive.
#[test]
fn online_study_runs_both_arms_through_the_live_nodes() {
    let _serial = SERIAL.lock();
    if !netns_or_skip("online_study_runs_both_arms_through_the_live_nodes") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let t = dir.path();
    std::fs::write(
        t.join("online.toml"),
        r#"
name = "online (test)"
kind = "online"
seeds = [1, 2, 3]
window_s = 10.0
[start]
scenario = "highway"
drives = 2
seconds = 15.0
epochs = 1
stride = 2
[drive]
scenario = "urban"
seconds = 30.0
detector = "lidar_good"
shard_seconds = 6.0
rate = 1.0
[trainer]
every_parts = 2
epochs = 1
gate = false
poll_s = 0.3
[quick]
seeds = [1]
"#,
    )
    .unwrap();
    let out = in_netns(
        "$PPT experiment $T/online.toml --quick --out $T/study >$T/experiment.log 2>&1\necho experiment=$?\n",
        t,
        300,
    );
    let logs = format!(
        "stdout: {}\nexperiment:\n{}",
        String::from_utf8_lossy(&out.stdout),
        log(t, "experiment.log")
    );
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("experiment=0"),
        "{logs}"
    );
    let results: serde_json::Value =
        serde_json::from_str(&log(&t.join("study"), "results.json")).unwrap();
    let run = &results["runs"][0];
    let frames: Vec<u64> = (0..4).map(|i| run["frames"][i].as_u64().unwrap()).collect();
    assert!(frames[2] > 200, "{frames:?}\n{logs}");
    assert_eq!(frames[0], frames[2], "loop: a forecast per /tracks frame");
    assert_eq!(frames[1], frames[3], "fixed: a forecast per /tracks frame");
    let by_version: u64 = run["frames_by_version"]
        .as_object()
        .unwrap()
        .values()
        .map(|v| v.as_u64().unwrap())
        .sum();
    assert_eq!(by_version, frames[0], "every frame has its version");
    let versions = run["versions"].as_array().unwrap();
    assert!(versions.len() >= 2, "a version swapped in: {run}");
    assert!(run["accepted"].as_u64().unwrap() >= 1, "{run}");
    assert_eq!(run["with_loop"].as_array().unwrap().len(), 3, "{run}");
    for f in ["report.md", "report.html", "min_ade.png", "min_fde.png"] {
        assert!(t.join("study").join(f).is_file(), "{f}");
    }
    // The fixed arm through DDS against `ppt run` in one process, same model and drive.
    let work = t.join("study/work");
    let printed = ppt_ok(&[
        "run",
        work.join("s1_drive").to_str().unwrap(),
        "--out",
        t.join("run").to_str().unwrap(),
        "--model",
        work.join("start_model").to_str().unwrap(),
        "--detector",
        "lidar_good",
    ]);
    let all = printed
        .lines()
        .find(|l| l.split_whitespace().next() == Some("all") && l.split_whitespace().count() == 9)
        .unwrap_or_else(|| panic!("no `all` row in ppt run's output:\n{printed}"));
    let cols: Vec<&str> = all.split_whitespace().collect();
    let whole = &run["whole_without"];
    assert_eq!(
        (cols[5], cols[7]),
        (
            format!("{:.3}", whole[0].as_f64().unwrap()).as_str(),
            format!("{:.3}", whole[1].as_f64().unwrap()).as_str()
        ),
        "fixed arm's whole-drive minADE6/minFDE6 against ppt run's: {all}"
    );
}
