//! Reading one topic uses the chunk index: chunks without that topic are not decompressed.

mod common;

use common::*;
use ppt_rosbag::{BagReader, BagWriter};

/// Chunks (by the file's own summary) that contain a message on `topic`.
fn chunks_with_topic(file: &std::path::Path, topic: &str) -> (usize, usize) {
    let bytes = std::fs::read(file).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let channel = summary
        .channels
        .values()
        .find(|c| c.topic == topic)
        .unwrap()
        .id;
    let with = summary
        .chunk_indexes
        .iter()
        .filter(|c| c.message_index_offsets.contains_key(&channel))
        .count();
    (with, summary.chunk_indexes.len())
}

#[test]
fn reading_one_topic_skips_chunks_without_it() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("idx");
    let mut w = BagWriter::create(&dir, small_chunks(2048)).unwrap();
    let big = w.add_topic(&string_topic("/big")).unwrap();
    let rare = w.add_topic(&string_topic("/rare")).unwrap();
    let payload = "p".repeat(200);
    for i in 0..400u64 {
        w.write(big, i * 10, &string_cdr(&payload)).unwrap();
        if i % 100 == 50 {
            w.write(rare, i * 10 + 1, &string_cdr("rare")).unwrap();
        }
    }
    w.finish().unwrap();

    let file = dir.join("idx_0.mcap");
    let (rare_chunks, total_chunks) = chunks_with_topic(&file, "/rare");
    assert_eq!(rare_chunks, 4, "each rare message sits in its own chunk");
    assert!(total_chunks > 20, "only {total_chunks} chunks");

    let reader = BagReader::open(&dir).unwrap();
    let mut it = reader.messages(&["/rare"]);
    let times: Vec<u64> = it.by_ref().map(|m| m.unwrap().log_time_ns).collect();
    assert_eq!(times, vec![501, 1501, 2501, 3501]);
    assert_eq!(it.chunks_decompressed(), rare_chunks as u64);

    let mut all = reader.messages(&[]);
    assert_eq!(all.by_ref().count(), 404);
    assert_eq!(all.chunks_decompressed(), total_chunks as u64);

    let mut none = reader.messages(&["/absent"]);
    assert_eq!(none.by_ref().count(), 0);
    assert_eq!(none.chunks_decompressed(), 0);
}

#[test]
fn recovered_files_also_skip_chunks_without_the_topic() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("rec");
    let mut w = BagWriter::create(&dir, small_chunks(1024)).unwrap();
    let big = w.add_topic(&string_topic("/big")).unwrap();
    let rare = w.add_topic(&string_topic("/rare")).unwrap();
    for i in 0..200u64 {
        w.write(big, i, &string_cdr(&"q".repeat(100))).unwrap();
    }
    w.write(rare, 1000, &string_cdr("rare")).unwrap();
    w.flush().unwrap();
    // Simulate a killed process: no finish, no Drop, no summary.
    std::mem::forget(w);
    let reader = BagReader::open(&dir).unwrap();
    assert_eq!(reader.problems().len(), 1);
    let mut it = reader.messages(&["/rare"]);
    let got: Vec<_> = it.by_ref().collect();
    assert_eq!(got.len(), 2, "one message, then the truncation error");
    assert_eq!(got[0].as_ref().unwrap().log_time_ns, 1000);
    assert!(got[1].as_ref().unwrap_err().is_truncation());
    assert_eq!(it.chunks_decompressed(), 1);
}
