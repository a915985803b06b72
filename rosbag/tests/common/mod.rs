//! Helpers shared by the integration tests: hand-written schemas and CDR so the tests do not
//! depend on the message crate.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

use ppt_rosbag::{BagWriter, ChunkCompression, TopicInfo, WriterOptions};

/// `std_msgs/msg/String` definition.
pub const STRING_DEF: &str = "string data\n";

/// `geometry_msgs/msg/Point` definition.
pub const POINT_DEF: &str = "float64 x\nfloat64 y\nfloat64 z\n";

/// CDR (little endian, with encapsulation header) of a `std_msgs/msg/String`.
pub fn string_cdr(s: &str) -> Vec<u8> {
    let mut out = vec![0x00, 0x01, 0x00, 0x00];
    out.extend_from_slice(&(s.len() as u32 + 1).to_le_bytes());
    out.extend_from_slice(s.as_bytes());
    out.push(0);
    out
}

/// Inverse of [`string_cdr`].
pub fn parse_string_cdr(data: &[u8]) -> String {
    assert_eq!(&data[..4], &[0, 1, 0, 0], "little-endian CDR header");
    let len = u32::from_le_bytes(data[4..8].try_into().unwrap()) as usize;
    assert_eq!(data[8 + len - 1], 0, "NUL terminator");
    String::from_utf8(data[8..8 + len - 1].to_vec()).unwrap()
}

/// CDR of a `geometry_msgs/msg/Point`.
pub fn point_cdr(x: f64, y: f64, z: f64) -> Vec<u8> {
    let mut out = vec![0x00, 0x01, 0x00, 0x00];
    for v in [x, y, z] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

pub fn string_topic(name: &str) -> TopicInfo {
    TopicInfo::new(name, "std_msgs/msg/String", STRING_DEF)
}

pub fn point_topic(name: &str) -> TopicInfo {
    TopicInfo::new(name, "geometry_msgs/msg/Point", POINT_DEF)
}

/// Deterministic writer options: tiny chunks, no wall-clock flushing.
pub fn small_chunks(chunk_size: u64) -> WriterOptions {
    WriterOptions {
        chunk_size,
        max_chunk_interval: None,
        compression: ChunkCompression::Zstd,
        ..WriterOptions::default()
    }
}

/// One expected message: (topic, log time, payload).
pub type Expected = (String, u64, Vec<u8>);

/// Writes `n` messages alternating between `/chatter` (String) and `/points` (Point), with
/// log times 1e9 + i * 1e6, and returns what was written.
pub fn write_two_topics(dir: &Path, n: u64, options: WriterOptions) -> Vec<Expected> {
    let mut w = BagWriter::create(dir, options).unwrap();
    let chatter = w.add_topic(&string_topic("/chatter")).unwrap();
    let points = w.add_topic(&point_topic("/points")).unwrap();
    let mut expected = Vec::new();
    for i in 0..n {
        let t = 1_000_000_000 + i * 1_000_000;
        if i % 2 == 0 {
            let data = string_cdr(&format!("message number {i}"));
            w.write(chatter, t, &data).unwrap();
            expected.push(("/chatter".to_string(), t, data));
        } else {
            let data = point_cdr(i as f64, -(i as f64), 0.5);
            w.write(points, t, &data).unwrap();
            expected.push(("/points".to_string(), t, data));
        }
    }
    w.finish().unwrap();
    expected
}

/// Workspace root (parent of this crate).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}
