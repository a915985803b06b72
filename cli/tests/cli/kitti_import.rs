//! `ppt import kitti` on real KITTI data: frame counts, detections per frame and ego motion are
//! checked against the source files, read independently here.

use crate::common;

use std::collections::BTreeMap;

use ppt_msgs::sensor_msgs::CameraInfo;
use ppt_msgs::tf2_msgs::TFMessage;
use ppt_msgs::vision_msgs::Detection3DArray;
use ppt_msgs::{cdr, RosMessage};
use ppt_rosbag::BagReader;

fn decode_topic<M: RosMessage>(bag: &BagReader, topic: &str) -> Vec<(u64, M)> {
    bag.messages(&[topic])
        .map(|m| {
            let m = m.expect("read message");
            (
                m.log_time_ns,
                cdr::from_bytes::<M>(&m.data).expect("decode"),
            )
        })
        .collect()
}

#[test]
fn sequence_0003_matches_source_files() {
    let Some(data) = common::kitti_data() else {
        return;
    };
    let out = tempfile::tempdir().unwrap();
    let out_dir = out.path().to_str().unwrap();
    common::ppt(&[
        "import",
        "kitti",
        "--data",
        data.to_str().unwrap(),
        "--seq",
        "3",
        "--out",
        out_dir,
    ]);
    let bag = BagReader::open(out.path().join("kitti_0003")).unwrap();

    // 144 frames: one /tf and one /detections message each, 10 Hz stamps.
    let detections = decode_topic::<Detection3DArray>(&bag, "/detections");
    let tf = decode_topic::<TFMessage>(&bag, "/tf");
    assert_eq!(detections.len(), 144);
    assert_eq!(tf.len(), 144);
    for w in detections.windows(2) {
        assert_eq!(w[1].0 - w[0].0, 100_000_000);
    }
    assert_eq!(decode_topic::<TFMessage>(&bag, "/tf_static").len(), 1);
    // The camera's projection is P2 of the calib file, in the camera frame of /tf_static.
    let camera = decode_topic::<CameraInfo>(&bag, "/camera_info");
    assert_eq!(camera.len(), 1);
    let p2: Vec<f64> = std::fs::read_to_string(data.join("calib/0003.txt"))
        .unwrap()
        .lines()
        .find_map(|l| l.strip_prefix("P2:"))
        .unwrap()
        .split_whitespace()
        .map(|v| v.parse().unwrap())
        .collect();
    assert_eq!(camera[0].1.p.to_vec(), p2);
    assert_eq!((camera[0].1.width, camera[0].1.height), (1242, 375));
    let statics = &decode_topic::<TFMessage>(&bag, "/tf_static")[0]
        .1
        .transforms;
    assert_eq!(statics[0].child_frame_id, camera[0].1.header.frame_id);
    let gt = bag.messages(&["/ground_truth"]).count();
    assert_eq!(gt, 144);

    // Per-frame detection counts equal the source files' (first column is the frame).
    let mut expected: BTreeMap<usize, usize> = BTreeMap::new();
    for class in ["Car", "Pedestrian"] {
        let text =
            std::fs::read_to_string(data.join(format!("detections/pointrcnn/{class}/0003.txt")))
                .unwrap();
        for line in text.lines().filter(|l| !l.trim().is_empty()) {
            let frame: usize = line.split(',').next().unwrap().parse().unwrap();
            *expected.entry(frame).or_default() += 1;
        }
    }
    for (f, (_, msg)) in detections.iter().enumerate() {
        assert_eq!(msg.header.frame_id, "base_link");
        assert_eq!(
            msg.detections.len(),
            expected.get(&f).copied().unwrap_or(0),
            "frame {f}"
        );
    }

    // Ego positions follow the oxts speeds: distance between frames ~ speed x 0.1 s (KITTI
    // intervals jitter by up to ~12%, see lib/kitti's tests).
    let oxts: Vec<Vec<f64>> = std::fs::read_to_string(data.join("oxts/0003.txt"))
        .unwrap()
        .lines()
        .map(|l| l.split_whitespace().map(|v| v.parse().unwrap()).collect())
        .collect();
    let positions: Vec<[f64; 3]> = tf
        .iter()
        .map(|(_, m)| {
            let t = &m.transforms[0];
            assert_eq!(
                (t.header.frame_id.as_str(), t.child_frame_id.as_str()),
                ("map", "base_link")
            );
            [
                t.transform.translation.x,
                t.transform.translation.y,
                t.transform.translation.z,
            ]
        })
        .collect();
    let mut total_ratio = 0.0;
    for f in 1..positions.len() {
        let d = (0..3)
            .map(|i| (positions[f][i] - positions[f - 1][i]).powi(2))
            .sum::<f64>()
            .sqrt();
        let speed = |r: &Vec<f64>| (r[6] * r[6] + r[7] * r[7]).sqrt();
        let v = 0.5 * (speed(&oxts[f - 1]) + speed(&oxts[f]));
        let ratio = d / (v * 0.1);
        assert!((0.95..1.15).contains(&ratio), "frame {f}: {d} m at {v} m/s");
        total_ratio += ratio;
    }
    let mean = total_ratio / (positions.len() - 1) as f64;
    assert!((mean - 1.0).abs() < 0.05, "mean ratio {mean}");
}

#[test]
fn missing_sequence_is_a_clear_error() {
    let Some(data) = common::kitti_data() else {
        return;
    };
    let out = tempfile::tempdir().unwrap();
    let result = std::process::Command::new(env!("CARGO_BIN_EXE_ppt"))
        .args([
            "import",
            "kitti",
            "--data",
            data.to_str().unwrap(),
            "--seq",
            "77",
            "--out",
        ])
        .arg(out.path())
        .output()
        .unwrap();
    assert!(!result.status.success());
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert!(stderr.contains("calib/0077.txt"), "{stderr}");
}
