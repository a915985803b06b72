//! Checks against the real KITTI data in `../shared/data/kitti`; skipped where it is absent.

use std::path::PathBuf;

use ppt_kitti::{KittiRoot, KittiType};

fn data_root() -> Option<KittiRoot> {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/kitti");
    if path.join("oxts").is_dir() {
        Some(KittiRoot::new(path))
    } else {
        eprintln!("SKIP: KITTI data not found at {}", path.display());
        None
    }
}

#[test]
fn sequence_0003_loads_with_consistent_ego_motion() {
    let Some(root) = data_root() else { return };
    let seq = root.load_sequence(3).unwrap();
    assert_eq!(seq.num_frames(), 144);
    assert!(seq.skipped.is_empty(), "{:?}", seq.skipped.first());
    assert!(seq.labels.is_some() && seq.pc3t.is_some());
    // Distance travelled between frames matches the oxts speed over 0.1 s. KITTI frames are not
    // perfectly periodic (some intervals measure 0.11 s), so each step may be up to 15% long, and
    // the mean ratio must be within 5% of one.
    let mut ratios = Vec::new();
    for f in 1..seq.num_frames() {
        let step = (seq.poses[f].translation.vector - seq.poses[f - 1].translation.vector).norm();
        let r = &seq.oxts[f - 1];
        let next = &seq.oxts[f];
        let speed = 0.5
            * ((r.vn.powi(2) + r.ve.powi(2)).sqrt() + (next.vn.powi(2) + next.ve.powi(2)).sqrt());
        let ratio = step / (speed * 0.1);
        assert!(
            (0.95..1.15).contains(&ratio),
            "frame {f}: moved {step} m at {speed} m/s"
        );
        ratios.push(ratio);
    }
    let mean = ratios.iter().sum::<f64>() / ratios.len() as f64;
    assert!((mean - 1.0).abs() < 0.05, "mean ratio {mean}");
    // The vehicle heads where it drives: base_link x is aligned with the displacement.
    let d = seq.poses[10].translation.vector - seq.poses[0].translation.vector;
    let heading = seq.poses[5].rotation * nalgebra::Vector3::x();
    assert!(d.normalize().dot(&heading) > 0.99);
}

#[test]
fn detections_land_on_labels_in_map_frame() {
    let Some(root) = data_root() else { return };
    let seq = root.load_sequence(3).unwrap();
    let labels = seq.labels.as_ref().unwrap();
    // For each labeled car of frame 0, the nearest PointRCNN car is within 1 m once both are in map.
    let to_map = |o: &ppt_kitti::KittiObject| {
        seq.calib
            .cam_box_to_base(&o.cam)
            .transformed(&seq.poses[o.frame as usize])
    };
    let mut matched = 0;
    for l_frame in 0..20 {
        let cars: Vec<_> = seq
            .detections
            .iter()
            .filter(|d| d.frame == l_frame && d.kind == KittiType::Car && d.score > Some(2.0))
            .map(to_map)
            .collect();
        for l in labels
            .iter()
            .filter(|l| l.frame == l_frame && matches!(l.kind, KittiType::Car) && l.cam.z < 40.0)
        {
            let g = to_map(l);
            let best = cars
                .iter()
                .map(|c| (c.center - g.center).norm())
                .fold(f64::INFINITY, f64::min);
            assert!(
                best < 1.0,
                "label {:?} has no detection within 1 m ({best})",
                l.track_id
            );
            matched += 1;
        }
    }
    assert!(matched >= 20, "{matched}");
}

#[test]
fn missing_calib_names_the_file() {
    let Some(root) = data_root() else { return };
    let err = root.load_sequence(99).unwrap_err().to_string();
    assert!(err.contains("calib/0099.txt"), "{err}");
}
