//! Bags written by `ppt` are read by the independent Python `rosbags` library, which decodes
//! every message using only the schemas stored in the bag and re-encodes it to identical bytes.

use crate::common;

use std::path::Path;

use ppt_msgs::{cdr, RosMessage};
use ppt_rosbag::{BagReader, BagWriter, TopicInfo, WriterOptions};

/// Asserts that `rosbags` reads the whole bag and returns its per-topic counts.
fn rosbags_counts(python: &Path, bag: &Path) -> serde_json::Value {
    let json = common::interop_script(python, "rosbags_read.py", &[bag]);
    let value: serde_json::Value = serde_json::from_str(&json).expect("json");
    let reader = BagReader::open(bag).unwrap();
    let ours = reader.messages(&[]).count() as u64;
    assert_eq!(
        value["total"].as_u64(),
        Some(ours),
        "rosbags and ppt disagree on the message count"
    );
    value
}

#[test]
fn every_message_type_is_read_by_rosbags() {
    let Some(python) = common::python() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let bag_dir = dir.path().join("all_types");
    let mut writer = BagWriter::create(&bag_dir, WriterOptions::default()).unwrap();
    let mut n = 0u64;
    // Types without fields (std_msgs/Empty) have an empty schema, which rosbags reads as "no
    // definition"; the CDR round-trip tests of ppt-msgs cover them instead.
    macro_rules! write_one {
        ($t:ty) => {{
            if !<$t as RosMessage>::definition().trim().is_empty() {
                let info = TopicInfo {
                    type_hash: Some(<$t as RosMessage>::type_hash().to_string()),
                    ..TopicInfo::new(
                        format!("/t{n}"),
                        <$t as RosMessage>::ROS_TYPE,
                        <$t as RosMessage>::definition(),
                    )
                };
                let id = writer.add_topic(&info).unwrap();
                let bytes = cdr::to_bytes(&<$t>::default()).unwrap();
                writer.write(id, 1_000 + n, &bytes).unwrap();
                n += 1;
            }
        }};
    }
    ppt_msgs::for_each_message!(write_one);
    writer.finish().unwrap();
    let counts = rosbags_counts(&python, &bag_dir);
    assert_eq!(counts["total"].as_u64(), Some(n));
    assert!(n >= 30, "only {n} message types");
}

#[test]
fn imported_kitti_bag_is_read_by_rosbags() {
    let (Some(python), Some(data)) = (common::python(), common::kitti_data()) else {
        return;
    };
    let out = tempfile::tempdir().unwrap();
    common::ppt(&[
        "import",
        "kitti",
        "--data",
        data.to_str().unwrap(),
        "--seq",
        "3",
        "--out",
        out.path().to_str().unwrap(),
    ]);
    let counts = rosbags_counts(&python, &out.path().join("kitti_0003"));
    assert_eq!(counts["topics"]["/detections"]["count"].as_u64(), Some(144));
    assert_eq!(
        counts["topics"]["/ground_truth"]["type"].as_str(),
        Some("autoware_perception_msgs/msg/TrackedObjects")
    );
}

#[test]
fn unknown_types_are_listed_not_fatal() {
    let dir = tempfile::tempdir().unwrap();
    let bag_dir = dir.path().join("mixed");
    let mut writer = BagWriter::create(&bag_dir, WriterOptions::default()).unwrap();
    let known = writer
        .add_topic(&TopicInfo::new(
            "/clock",
            "rosgraph_msgs/msg/Clock",
            ppt_msgs::rosgraph_msgs::Clock::definition(),
        ))
        .unwrap();
    let unknown = writer
        .add_topic(&TopicInfo::new(
            "/weird",
            "acme_msgs/msg/Widget",
            "int32 spin",
        ))
        .unwrap();
    writer
        .write(
            known,
            10,
            &cdr::to_bytes(&ppt_msgs::rosgraph_msgs::Clock::default()).unwrap(),
        )
        .unwrap();
    writer
        .write(unknown, 11, &[0, 1, 0, 0, 7, 0, 0, 0])
        .unwrap();
    writer.finish().unwrap();
    let out = common::ppt(&["bag", "info", bag_dir.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("Unknown type (skipped by ppt): /weird [acme_msgs/msg/Widget]"),
        "{text}"
    );
    assert!(
        !text.contains("Unknown type (skipped by ppt): /clock"),
        "{text}"
    );
}
