//! Measures CDR encode/decode throughput for a typical tracker output: an
//! `autoware_perception_msgs/TrackedObjects` with 100 objects (one classification each,
//! 6x6 covariances, an 8-point footprint polygon).
//!
//! Run: `cargo run -p ppt-msgs --example cdr_throughput [--release]`

use std::time::Instant;

use ppt_msgs::autoware_perception_msgs::{ObjectClassification, TrackedObject, TrackedObjects};
use ppt_msgs::cdr;
use ppt_msgs::geometry_msgs::Point32;

fn main() -> Result<(), cdr::CdrError> {
    let mut object = TrackedObject {
        existence_probability: 0.9,
        classification: vec![ObjectClassification {
            label: ObjectClassification::CAR,
            probability: 0.8,
        }],
        ..TrackedObject::default()
    };
    object.shape.footprint.points = (0..8)
        .map(|i| Point32 {
            x: i as f32,
            y: -(i as f32),
            z: 0.0,
        })
        .collect();
    let msg = TrackedObjects {
        objects: vec![object; 100],
        ..TrackedObjects::default()
    };

    let iterations = 2000;
    let bytes = cdr::to_bytes(&msg)?;
    let started = Instant::now();
    for _ in 0..iterations {
        std::hint::black_box(cdr::to_bytes(std::hint::black_box(&msg))?);
    }
    let encode = started.elapsed().as_secs_f64() / iterations as f64;
    let started = Instant::now();
    for _ in 0..iterations {
        std::hint::black_box(cdr::from_bytes::<TrackedObjects>(std::hint::black_box(
            &bytes,
        ))?);
    }
    let decode = started.elapsed().as_secs_f64() / iterations as f64;
    let mb = bytes.len() as f64 / 1e6;
    println!(
        "TrackedObjects x100: {} bytes; encode {:.1} us ({:.0} MB/s); decode {:.1} us ({:.0} MB/s)",
        bytes.len(),
        encode * 1e6,
        mb / encode,
        decode * 1e6,
        mb / decode
    );
    Ok(())
}
