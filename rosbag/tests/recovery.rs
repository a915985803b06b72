//! Damaged files: truncation at many offsets (a killed writer), random corruption and random
//! bytes. The reader must never panic, must return every message stored in a complete chunk
//! before the damage, and its errors must name the file.

mod common;

use std::collections::BTreeSet;
use std::path::Path;

use common::*;
use ppt_rosbag::{BagReader, BagWriter};
use rand::{Rng, SeedableRng};

/// A finished single-file bag and, per chunk, its byte range and messages.
struct Reference {
    bytes: Vec<u8>,
    chunks: Vec<(u64, Vec<Expected>)>,
    /// Where each chunk record starts.
    starts: Vec<u64>,
    summary_start: u64,
    all: BTreeSet<Expected>,
}

fn reference_bag(dir: &Path) -> Reference {
    write_two_topics(dir, 300, small_chunks(700));
    let bytes = std::fs::read(dir.join(format!(
        "{}_0.mcap",
        dir.file_name().unwrap().to_str().unwrap()
    )))
    .unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let mut chunks = Vec::new();
    let starts = summary
        .chunk_indexes
        .iter()
        .map(|i| i.chunk_start_offset)
        .collect();
    for index in &summary.chunk_indexes {
        let messages: Vec<Expected> = summary
            .stream_chunk(&bytes, index)
            .unwrap()
            .map(|m| {
                let m = m.unwrap();
                (m.channel.topic.clone(), m.log_time, m.data.into_owned())
            })
            .collect();
        chunks.push((index.chunk_start_offset + index.chunk_length, messages));
    }
    assert!(chunks.len() > 15, "want many chunks, got {}", chunks.len());
    let summary_start = mcap::read::footer(&bytes).unwrap().summary_start;
    let all = chunks.iter().flat_map(|c| c.1.clone()).collect();
    Reference {
        bytes,
        chunks,
        starts,
        summary_start,
        all,
    }
}

/// Reads everything, returning the messages and the error texts.
fn read_damaged(path: &Path) -> Result<(Vec<Expected>, Vec<String>), String> {
    let reader = BagReader::open(path).map_err(|e| e.to_string())?;
    let _ = reader.info().to_string();
    let _ = reader.topics();
    let mut ok = Vec::new();
    let mut errors = Vec::new();
    for item in reader.messages(&[]) {
        match item {
            Ok(m) => ok.push((m.topic.to_string(), m.log_time_ns, m.data)),
            Err(e) => errors.push(e.to_string()),
        }
    }
    Ok((ok, errors))
}

#[test]
fn truncation_at_fifty_offsets_keeps_every_complete_chunk() {
    let tmp = tempfile::tempdir().unwrap();
    let r = reference_bag(&tmp.path().join("full"));
    let len = r.bytes.len() as u64;
    let mut cuts: BTreeSet<u64> = (0..40).map(|k| k * len / 40 + k % 7).collect();
    // Exact record boundaries and one byte either side of them.
    for (end, _) in r.chunks.iter().step_by(4) {
        cuts.extend([*end - 1, *end, *end + 1]);
    }
    cuts.extend([0, 3, 8, 9, r.summary_start - 1, r.summary_start, len - 1]);
    cuts.retain(|c| *c < len);
    assert!(cuts.len() >= 50, "{} cuts", cuts.len());

    let file = tmp.path().join("cut.mcap");
    for cut in cuts {
        std::fs::write(&file, &r.bytes[..cut as usize]).unwrap();
        let expected: Vec<Expected> = r
            .chunks
            .iter()
            .filter(|(end, _)| *end <= cut)
            .flat_map(|(_, m)| m.clone())
            .collect();
        match read_damaged(&file) {
            Err(e) => {
                panic!("cut at {cut}: open failed ({e}), truncation must still open");
            }
            Ok((got, errors)) => {
                assert_eq!(got, expected, "cut at {cut}");
                if cut < r.summary_start {
                    assert_eq!(errors.len(), 1, "cut at {cut}: {errors:?}");
                } else {
                    assert!(errors.is_empty(), "cut at {cut}: {errors:?}");
                }
                for e in &errors {
                    assert!(
                        e.contains("cut.mcap"),
                        "cut at {cut}: error without file: {e}"
                    );
                    assert!(
                        e.contains("byte"),
                        "cut at {cut}: error without offset: {e}"
                    );
                }
            }
        }
    }
}

#[test]
fn random_corruption_never_panics_and_never_invents_messages() {
    let tmp = tempfile::tempdir().unwrap();
    let r = reference_bag(&tmp.path().join("orig"));
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0x5eed);
    let file = tmp.path().join("corrupt.mcap");
    let mut with_errors = 0;
    for round in 0..150 {
        let mut bytes = r.bytes.clone();
        for _ in 0..rng.random_range(1..=6) {
            let at = rng.random_range(0..bytes.len());
            bytes[at] = rng.random();
        }
        if round % 10 == 0 {
            // Also cut some of them short.
            let keep = rng.random_range(0..bytes.len());
            bytes.truncate(keep);
        }
        std::fs::write(&file, &bytes).unwrap();
        match read_damaged(&file) {
            Err(e) => assert!(e.contains("corrupt.mcap"), "round {round}: {e}"),
            Ok((got, errors)) => {
                for m in &got {
                    assert!(r.all.contains(m), "round {round}: invented message {m:?}");
                }
                for e in &errors {
                    assert!(e.contains("corrupt.mcap"), "round {round}: {e}");
                }
                with_errors += usize::from(!errors.is_empty());
            }
        }
    }
    assert!(
        with_errors > 50,
        "corruption detected in only {with_errors} rounds"
    );
}

#[test]
fn arbitrary_bytes_never_panic() {
    let tmp = tempfile::tempdir().unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let file = tmp.path().join("noise.mcap");
    for round in 0..100 {
        let n = rng.random_range(0..4096);
        let mut bytes: Vec<u8> = (0..n).map(|_| rng.random()).collect();
        if round % 2 == 0 {
            // Valid magic, garbage records.
            let mut with_magic = mcap::MAGIC.to_vec();
            with_magic.append(&mut bytes);
            bytes = with_magic;
        }
        std::fs::write(&file, &bytes).unwrap();
        if let Err(e) = read_damaged(&file) {
            assert!(e.contains("noise.mcap"), "{e}");
        }
    }
}

#[test]
fn killed_writer_leaves_every_flushed_message_readable() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("killed");
    let mut w = BagWriter::create(&dir, small_chunks(512)).unwrap();
    let a = w.add_topic(&string_topic("/a")).unwrap();
    for i in 0..100u64 {
        w.write(a, i, &string_cdr(&format!("{i:030}"))).unwrap();
    }
    w.flush().unwrap();
    for i in 100..103u64 {
        w.write(a, i, &string_cdr("unflushed")).unwrap();
    }
    std::mem::forget(w);
    let reader = BagReader::open(&dir).unwrap();
    let problems = reader.problems();
    assert_eq!(problems.len(), 1);
    assert!(problems[0].is_truncation());
    assert!(problems[0].to_string().contains("killed_0.mcap"));
    let got: Vec<_> = reader.messages(&["/a"]).collect();
    let ok: Vec<u64> = got
        .iter()
        .filter_map(|m| m.as_ref().ok().map(|m| m.log_time_ns))
        .collect();
    assert!(ok.len() >= 100, "only {} messages recovered", ok.len());
    assert_eq!(ok[..100], (0..100).collect::<Vec<u64>>()[..]);
    assert!(got.last().unwrap().is_err());
    assert_eq!(reader.topics()[0].message_count, ok.len() as u64);
}

/// A file listed twice in `metadata.yaml` is read once, and an unlisted `.mcap` that is no
/// later split of the bag (a copy) is left out; an unlisted later split (a writer killed after
/// its last metadata update) is read.
#[test]
fn files_are_read_once_and_only_the_bags_own() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("b");
    write_two_topics(&dir, 300, small_chunks(700));
    let count = || BagReader::open(&dir).unwrap().messages(&[]).count();
    let n = count();
    assert!(n > 0);
    let meta_path = dir.join("metadata.yaml");
    let meta = std::fs::read_to_string(&meta_path).unwrap();
    let listed = "  - b_0.mcap\n";
    assert!(meta.contains(listed), "{meta}");
    std::fs::write(&meta_path, meta.replace(listed, &listed.repeat(2))).unwrap();
    assert_eq!(count(), n, "listed twice");
    std::fs::copy(dir.join("b_0.mcap"), dir.join("b_0 copy.mcap")).unwrap();
    std::fs::copy(dir.join("b_0.mcap"), dir.join("extra.mcap")).unwrap();
    assert_eq!(count(), n, "unlisted copies");
    std::fs::copy(dir.join("b_0.mcap"), dir.join("b_1.mcap")).unwrap();
    assert_eq!(count(), 2 * n, "an unlisted later split");
}

/// A bag whose writer died (no summary) with damage in the middle, as a bad disk block leaves
/// it: the scan goes past the damage to the next intact chunk and keeps every chunk after it,
/// whether the damage hits a chunk's body or the length in its record header.
#[test]
fn damage_inside_a_bag_without_summary_skips_to_the_next_intact_chunk() {
    let tmp = tempfile::tempdir().unwrap();
    let r = reference_bag(&tmp.path().join("full"));
    let end = r.chunks.last().unwrap().0 as usize;
    let file = tmp.path().join("damaged.mcap");
    let k = 5;
    let (start, stop) = (r.starts[k] as usize, r.starts[k + 1] as usize);
    for (what, range) in [
        ("body", start + 60..start + 124),
        ("record length", start + 1..start + 9),
    ] {
        let mut bytes = r.bytes[..end].to_vec();
        for b in &mut bytes[range] {
            *b = 0xff;
        }
        std::fs::write(&file, &bytes).unwrap();
        let (got, errors) = read_damaged(&file).unwrap();
        let expected: Vec<Expected> = r
            .chunks
            .iter()
            .enumerate()
            .filter(|(i, _)| *i != k)
            .flat_map(|(_, c)| c.1.clone())
            .collect();
        assert_eq!(got, expected, "{what}: every chunk but the damaged one");
        assert_eq!(errors.len(), 2, "{what}: {errors:?}");
        assert!(
            errors[0].contains(&format!("byte {start}"))
                && errors[0].contains(&format!("next intact chunk at byte {stop}")),
            "{what}: {}",
            errors[0]
        );
        assert!(
            errors[1].contains("without a DataEnd"),
            "{what}: {}",
            errors[1]
        );
    }
}
