//! Interoperability with the independent Python `rosbags` library, both directions.
//! Needs a Python with `rosbags` (see testkit/python/requirements.txt) at `$PPT_PYTHON` or
//! `<workspace>/.venv/bin/python`; skips with a message when absent, fails when `CI` is set.

mod common;

use std::path::PathBuf;
use std::process::Command;

use common::*;
use ppt_rosbag::{BagReader, BagWriter, TopicInfo, WriterOptions};
use serde_json::Value;

fn run_script(python: &PathBuf, script: &str, arg: &std::path::Path) -> Value {
    let script = ppt_testkit::interop_script(script);
    let out = Command::new(python).arg(&script).arg(arg).output().unwrap();
    assert!(
        out.status.success(),
        "{} failed:\n{}",
        script.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

const POINT_STAMPED_DEF: &str = "std_msgs/Header header
geometry_msgs/Point point

================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id

================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec

================================================================================
MSG: geometry_msgs/Point
float64 x
float64 y
float64 z
";

/// CDR of a `geometry_msgs/msg/PointStamped`, alignment relative to the payload start.
fn point_stamped_cdr(sec: i32, nanosec: u32, frame: &str, p: [f64; 3]) -> Vec<u8> {
    let mut body = Vec::new();
    body.extend_from_slice(&sec.to_le_bytes());
    body.extend_from_slice(&nanosec.to_le_bytes());
    body.extend_from_slice(&(frame.len() as u32 + 1).to_le_bytes());
    body.extend_from_slice(frame.as_bytes());
    body.push(0);
    while body.len() % 8 != 0 {
        body.push(0);
    }
    for v in p {
        body.extend_from_slice(&v.to_le_bytes());
    }
    let mut out = vec![0, 1, 0, 0];
    out.extend(body);
    out
}

#[test]
fn rosbags_reads_what_we_write() {
    let Some(python) = ppt_testkit::interop_python(&["rosbags"]) else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ours");
    let options = WriterOptions {
        max_file_size: Some(3000),
        ..small_chunks(800)
    };
    let mut w = BagWriter::create(&dir, options).unwrap();
    let chatter = w.add_topic(&string_topic("/chatter")).unwrap();
    let stamped = w
        .add_topic(&TopicInfo::new(
            "/stamped",
            "geometry_msgs/msg/PointStamped",
            POINT_STAMPED_DEF,
        ))
        .unwrap();
    let mut want: Vec<(String, u64, String)> = Vec::new();
    for i in 0..120u64 {
        let t = 1_700_000_000_000_000_000 + i * 10_000_000;
        let (topic, id, data) = if i % 3 == 0 {
            let frame = "f".repeat(i as usize % 5);
            let cdr = point_stamped_cdr(i as i32, 7, &frame, [i as f64, 0.25, -1.0]);
            ("/stamped", stamped, cdr)
        } else {
            ("/chatter", chatter, string_cdr(&format!("msg {i}")))
        };
        w.write(id, t, &data).unwrap();
        want.push((topic.to_string(), t, hex(&data)));
    }
    let summary = w.finish().unwrap();
    assert!(summary.files.len() > 1, "test should cover split bags");

    let got = run_script(&python, "rosbags_read.py", &dir);
    assert_eq!(got["total"], 120);
    assert_eq!(got["topics"]["/chatter"]["count"], 80);
    assert_eq!(got["topics"]["/stamped"]["count"], 40);
    assert_eq!(
        got["topics"]["/stamped"]["type"],
        "geometry_msgs/msg/PointStamped"
    );
    for (topic, t, data) in &want {
        let messages = got["topics"][topic]["messages"].as_array().unwrap();
        assert!(
            messages
                .iter()
                .any(|m| m[0].as_u64() == Some(*t) && m[1].as_str() == Some(data)),
            "rosbags lacks {topic} @ {t}"
        );
    }
    // A single storage file opens too (rosbags' MCAP reader requires summary + footer).
    let single = run_script(&python, "rosbags_read.py", &summary.files[0]);
    assert!(single["total"].as_u64().unwrap() > 0);
}

#[test]
fn we_read_what_rosbags_writes() {
    let Some(python) = ppt_testkit::interop_python(&["rosbags"]) else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("theirs");
    let expected = run_script(&python, "rosbags_write.py", &dir);
    let reader = BagReader::open(&dir).unwrap();
    assert!(reader.problems().is_empty());
    let topics = reader.topics();
    assert_eq!(topics.len(), 2);
    for t in &topics {
        assert_eq!(expected["topics"][&t.name]["type"], t.ros_type.as_str());
        assert_eq!(t.serialization_format, "cdr");
        assert_eq!(t.schema_encoding, "ros2msg");
        assert!(!t.definition.is_empty());
    }
    let got: Vec<_> = reader.messages(&[]).map(|m| m.unwrap()).collect();
    assert_eq!(got.len() as u64, expected["total"].as_u64().unwrap());
    assert!(got.windows(2).all(|w| w[0].log_time_ns <= w[1].log_time_ns));
    for topic in ["/chatter", "/points"] {
        let theirs: Vec<(u64, String)> = expected["topics"][topic]["messages"]
            .as_array()
            .unwrap()
            .iter()
            .map(|m| (m[0].as_u64().unwrap(), m[1].as_str().unwrap().to_string()))
            .collect();
        let ours: Vec<(u64, String)> = got
            .iter()
            .filter(|m| &*m.topic == topic)
            .map(|m| (m.log_time_ns, hex(&m.data)))
            .collect();
        assert_eq!(ours, theirs, "{topic}");
    }
    let strings: Vec<String> = got
        .iter()
        .filter(|m| &*m.topic == "/chatter")
        .map(|m| parse_string_cdr(&m.data))
        .collect();
    let want: Vec<String> = expected["strings"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s.as_str().unwrap().to_string())
        .collect();
    assert_eq!(strings, want);
    let first_point = got.iter().find(|m| &*m.topic == "/points").unwrap();
    assert_eq!(first_point.data, point_cdr(1.0, -2.5, 3.25));
    let info = reader.info();
    assert_eq!(info.message_count, 7);
    assert_eq!(info.ros_distro, "rosbags");
}

fn hex(data: &[u8]) -> String {
    data.iter().map(|b| format!("{b:02x}")).collect()
}
