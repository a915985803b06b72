//! Measures write and read throughput of `ppt-rosbag` on synthetic 1 KiB messages over two
//! topics, and how many chunks a single-topic read decompresses.
//! Run: `cargo run --release -p ppt-rosbag --example throughput [MESSAGES]`.

use std::time::Instant;

use ppt_rosbag::{BagReader, BagWriter, TopicInfo, WriterOptions};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let n: u64 = std::env::args()
        .nth(1)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(200_000);
    let tmp = tempfile::tempdir()?;
    let dir = tmp.path().join("bench");
    let payload: Vec<u8> = (0..1024u32).map(|i| (i * 7 % 251) as u8).collect();

    let start = Instant::now();
    let mut w = BagWriter::create(&dir, WriterOptions::default())?;
    let a = w.add_topic(&TopicInfo::new("/a", "std_msgs/msg/String", "string data"))?;
    let b = w.add_topic(&TopicInfo::new("/b", "std_msgs/msg/String", "string data"))?;
    for i in 0..n {
        // /b only in the last tenth, so a /b read can skip most chunks.
        w.write(if i >= n * 9 / 10 { b } else { a }, i * 1000, &payload)?;
    }
    let summary = w.finish()?;
    let write_s = start.elapsed().as_secs_f64();
    let bytes: u64 = summary
        .files
        .iter()
        .map(|f| std::fs::metadata(f).map(|m| m.len()).unwrap_or(0))
        .sum();
    let mb = (n * payload.len() as u64) as f64 / 1e6;
    println!("write: {n} msgs, {mb:.0} MB payload in {write_s:.2} s = {:.0} MB/s ({:.0} msg/s), {bytes} bytes on disk",
        mb / write_s, n as f64 / write_s);

    let start = Instant::now();
    let reader = BagReader::open(&dir)?;
    let mut all = reader.messages(&[]);
    let count = all.by_ref().filter(|m| m.is_ok()).count();
    let read_s = start.elapsed().as_secs_f64();
    println!(
        "read all: {count} msgs in {read_s:.2} s = {:.0} MB/s, {} chunks",
        mb / read_s,
        all.chunks_decompressed()
    );

    let start = Instant::now();
    let mut one = reader.messages(&["/b"]);
    let count = one.by_ref().filter(|m| m.is_ok()).count();
    println!(
        "read /b: {count} msgs in {:.2} s, {} chunks",
        start.elapsed().as_secs_f64(),
        one.chunks_decompressed()
    );
    Ok(())
}
