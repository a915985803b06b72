//! Write → read round trips: several topics, split files, metadata.yaml contents, info output.

mod common;

use common::*;
use ppt_rosbag::metadata::BagMetadata;
use ppt_rosbag::{BagError, BagReader, BagWriter, WriterOptions};

fn read_all(reader: &BagReader, topics: &[&str]) -> Vec<Expected> {
    reader
        .messages(topics)
        .map(|m| {
            let m = m.unwrap();
            (m.topic.to_string(), m.log_time_ns, m.data)
        })
        .collect()
}

#[test]
fn round_trip_with_splitting_preserves_every_message_in_order() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("split");
    let options = WriterOptions {
        max_file_size: Some(4 * 1024),
        ..small_chunks(1024)
    };
    let expected = write_two_topics(&dir, 600, options);

    let reader = BagReader::open(&dir).unwrap();
    let files = reader.files();
    assert!(
        files.len() >= 3,
        "expected several split files, got {files:?}"
    );
    for (i, f) in files.iter().enumerate() {
        assert_eq!(
            f.file_name().unwrap().to_str().unwrap(),
            format!("split_{i}.mcap")
        );
        // Split only once a file exceeds the limit; the overshoot is at most the open chunk
        // plus the summary section written when closing the file.
        let len = std::fs::metadata(f).unwrap().len();
        if i + 1 < files.len() {
            assert!(len >= 4 * 1024, "{f:?} split too early ({len} bytes)");
        }
        assert!(len < 2 * 4 * 1024, "{f:?} too big ({len} bytes)");
    }
    assert!(reader.problems().is_empty());
    assert_eq!(read_all(&reader, &[]), expected);

    let only_points: Vec<_> = expected
        .iter()
        .filter(|e| e.0 == "/points")
        .cloned()
        .collect();
    assert_eq!(read_all(&reader, &["/points"]), only_points);
    assert!(read_all(&reader, &["/nope"]).is_empty());

    let topics = reader.topics();
    assert_eq!(topics.len(), 2);
    assert_eq!(topics[0].name, "/chatter");
    assert_eq!(topics[0].ros_type, "std_msgs/msg/String");
    assert_eq!(topics[0].definition, STRING_DEF);
    assert_eq!(topics[0].schema_encoding, "ros2msg");
    assert_eq!(topics[0].serialization_format, "cdr");
    assert_eq!(topics[0].message_count, 300);
    assert_eq!(topics[1].message_count, 300);
    assert!(topics[0]
        .offered_qos_profiles
        .contains("reliability: reliable"));
}

#[test]
fn metadata_yaml_has_rosbag2_v9_layout_and_counts() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("meta");
    let options = WriterOptions {
        max_file_size: Some(2 * 1024),
        ..small_chunks(512)
    };
    let expected = write_two_topics(&dir, 200, options);
    let text = std::fs::read_to_string(dir.join("metadata.yaml")).unwrap();
    for needle in [
        "rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: mcap\n",
        "  duration:\n    nanoseconds: 199000000\n",
        "  starting_time:\n    nanoseconds_since_epoch: 1000000000\n",
        "  message_count: 200\n",
        "  - topic_metadata:\n      name: /chatter\n      type: std_msgs/msg/String\n      serialization_format: cdr\n      offered_qos_profiles:\n      - history: keep_last\n",
        "  compression_format: ''\n  compression_mode: ''\n",
        "  relative_file_paths:\n  - meta_0.mcap\n  - meta_1.mcap\n",
        "  files:\n  - path: meta_0.mcap\n    starting_time:\n      nanoseconds_since_epoch: 1000000000\n",
        "  custom_data: null\n  ros_distro: jazzy\n",
    ] {
        assert!(text.contains(needle), "metadata.yaml lacks {needle:?}:\n{text}");
    }
    let meta = BagMetadata::read(&dir).unwrap();
    let files_total: u64 = meta.files.iter().map(|f| f.message_count).sum();
    assert_eq!(files_total, 200);
    assert_eq!(meta.relative_file_paths.len(), meta.files.len());
    let chatter = &meta.topics_with_message_count[0];
    assert_eq!(chatter.message_count, 100);
    assert_eq!(chatter.topic_metadata.type_description_hash, "");
    // Per-file times agree with the messages actually in each file.
    for file in &meta.files {
        let r = BagReader::open(dir.join(&file.path)).unwrap();
        let times: Vec<u64> = r.messages(&[]).map(|m| m.unwrap().log_time_ns).collect();
        assert_eq!(times.len() as u64, file.message_count);
        assert_eq!(times[0], file.starting_time.nanoseconds_since_epoch);
        assert_eq!(times[times.len() - 1] - times[0], file.duration.nanoseconds);
    }
    assert_eq!(expected.len(), 200);
}

#[test]
fn info_matches_ros2_bag_info_layout() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("info");
    write_two_topics(&dir, 10, small_chunks(1 << 20));
    let info = BagReader::open(&dir).unwrap().info();
    let size = std::fs::metadata(dir.join("info_0.mcap")).unwrap().len();
    assert_eq!(info.bag_size, size);
    let text = info.to_string();
    let expected_head = "\nFiles:             info_0.mcap\n";
    assert!(text.starts_with(expected_head), "{text}");
    for line in [
        "Storage id:        mcap\n",
        "ROS Distro:        jazzy\n",
        "Duration:          0.009000000s\n",
        "Start:             Jan  1 1970 00:00:01.000000000 (1.000000000)\n",
        "End:               Jan  1 1970 00:00:01.009000000 (1.009000000)\n",
        "Messages:          10\n",
        "Topic information: Topic: /chatter | Type: std_msgs/msg/String | Count: 5 | Serialization Format: cdr\n",
        "                   Topic: /points | Type: geometry_msgs/msg/Point | Count: 5 | Serialization Format: cdr\n",
    ] {
        assert!(text.contains(line), "info lacks {line:?}:\n{text}");
    }
}

#[test]
fn opens_single_file_and_directory_without_metadata() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("nometa");
    let expected = write_two_topics(&dir, 50, small_chunks(256));
    let single = BagReader::open(dir.join("nometa_0.mcap")).unwrap();
    assert!(single.metadata().is_none());
    assert_eq!(read_all(&single, &[]), expected);
    std::fs::remove_file(dir.join("metadata.yaml")).unwrap();
    let reader = BagReader::open(&dir).unwrap();
    assert_eq!(read_all(&reader, &[]), expected);
    assert_eq!(reader.info().ros_distro, "");
}

#[test]
fn uncompressed_chunks_and_out_of_order_times_are_merged_by_log_time() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("order");
    let options = WriterOptions {
        compression: ppt_rosbag::ChunkCompression::None,
        max_file_size: Some(300),
        ..small_chunks(100)
    };
    let mut w = BagWriter::create(&dir, options).unwrap();
    let a = w.add_topic(&string_topic("/a")).unwrap();
    // Later files hold earlier times: the reader must merge across files.
    let times = [50u64, 10, 40, 20, 30, 10, 60, 0];
    for (i, t) in times.iter().enumerate() {
        w.write(a, *t, &string_cdr(&format!("{i:040}"))).unwrap();
    }
    let summary = w.finish().unwrap();
    assert!(summary.files.len() > 1);
    let reader = BagReader::open(&dir).unwrap();
    let got: Vec<(u64, String)> = reader
        .messages(&[])
        .map(|m| {
            let m = m.unwrap();
            (m.log_time_ns, parse_string_cdr(&m.data))
        })
        .collect();
    let mut want: Vec<(u64, String)> = times
        .iter()
        .enumerate()
        .map(|(i, t)| (*t, format!("{i:040}")))
        .collect();
    want.sort_by_key(|w| w.0); // stable: equal times keep write order
    assert_eq!(got, want);
}

#[test]
fn create_refuses_non_empty_directory_and_conflicting_topics() {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::write(tmp.path().join("x"), b"x").unwrap();
    let err = BagWriter::create(tmp.path(), WriterOptions::default())
        .err()
        .unwrap();
    assert!(matches!(err, BagError::DirectoryNotEmpty { .. }), "{err}");

    let empty = tmp.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let mut w = BagWriter::create(&empty, WriterOptions::default()).unwrap();
    let a = w.add_topic(&string_topic("/a")).unwrap();
    assert_eq!(w.add_topic(&string_topic("/a")).unwrap(), a);
    let err = w.add_topic(&point_topic("/a")).unwrap_err();
    assert!(matches!(err, BagError::ConflictingTopic { .. }), "{err}");
    let summary = w.finish().unwrap();
    assert_eq!(summary.metadata.message_count, 0);
    let reader = BagReader::open(&empty).unwrap();
    assert_eq!(reader.topics().len(), 1);
    assert_eq!(reader.messages(&[]).count(), 0);
}

#[test]
fn dropping_an_unfinished_writer_finishes_the_bag() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("dropped");
    {
        let mut w = BagWriter::create(&dir, small_chunks(1 << 20)).unwrap();
        let a = w.add_topic(&string_topic("/a")).unwrap();
        for i in 0..5 {
            w.write(a, i, &string_cdr("x")).unwrap();
        }
    }
    let reader = BagReader::open(&dir).unwrap();
    assert!(reader.problems().is_empty(), "{:?}", reader.problems());
    assert_eq!(reader.messages(&[]).count(), 5);
    assert_eq!(reader.metadata().unwrap().message_count, 5);
}
