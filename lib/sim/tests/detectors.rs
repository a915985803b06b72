//! Detector behaviour: profiles load and fail loudly, detectors are independent and
//! deterministic, latency delays output, and measured statistics match the profile.

use ppt_geometry::ObjectClass;
use ppt_sim::{
    detector_stats, stats_frame, Detector, DetectorProfile, Scenario, ScenarioConfig, SimError,
    Simulation, StatsConfig, World,
};

const GOOD: &str = include_str!("../../../profiles/detectors/lidar_good.toml");

#[test]
fn unknown_field_is_named() {
    let bad = GOOD.replacen("flip_prob = ", "flip_probability = ", 1);
    let msg = DetectorProfile::from_toml(&bad, "bad.toml")
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("flip_probability") && msg.contains("bad.toml"),
        "{msg}"
    );
}

#[test]
fn out_of_range_field_is_named() {
    let bad = GOOD.replacen("recall_max = 0.99", "recall_max = 1.5", 1);
    let err = DetectorProfile::from_toml(&bad, "bad.toml").unwrap_err();
    assert!(matches!(err, SimError::InvalidField { .. }));
    let msg = err.to_string();
    assert!(
        msg.contains("classes.car.recall_max") && msg.contains("1.5"),
        "{msg}"
    );
    let bad = GOOD.replacen("fov_deg = 360.0", "fov_deg = -3.0", 1);
    assert!(DetectorProfile::from_toml(&bad, "x")
        .unwrap_err()
        .to_string()
        .contains("fov_deg"));
    let bad = GOOD.replacen("[classes.car]", "[classes.spaceship]", 1);
    assert!(DetectorProfile::from_toml(&bad, "x")
        .unwrap_err()
        .to_string()
        .contains("spaceship"));
}

#[test]
fn missing_file_names_the_path() {
    let msg = DetectorProfile::load(std::path::Path::new("/nonexistent/p.toml"))
        .unwrap_err()
        .to_string();
    assert!(msg.contains("/nonexistent/p.toml"), "{msg}");
}

#[test]
fn adding_a_detector_does_not_change_the_others_and_runs_repeat() {
    let config = ScenarioConfig::new(Scenario::Urban, 4);
    let run = |names: &[&str]| {
        let mut sim = Simulation::with_builtin(config.clone(), names).unwrap();
        let out: Vec<_> = (0..100).map(|_| sim.step()).collect();
        out
    };
    let one = run(&["lidar_good"]);
    let two = run(&["radar_noisy", "lidar_good"]);
    let again = run(&["radar_noisy", "lidar_good"]);
    assert_eq!(
        serde_json::to_vec(&two).unwrap(),
        serde_json::to_vec(&again).unwrap()
    );
    for (a, b) in one.iter().zip(&two) {
        assert_eq!(a.frame, b.frame);
        assert_eq!(a.detections[0], b.detections[1]);
        assert_eq!(b.detections[0].detector, "radar_noisy");
    }
    assert!(
        one.iter()
            .map(|o| o.detections[0].detections.len())
            .sum::<usize>()
            > 100
    );
}

#[test]
fn latency_delays_output_by_whole_frames() {
    let config = ScenarioConfig::new(Scenario::Intersection, 2);
    let mut sim = Simulation::with_builtin(config, &["lidar_good", "camera_poor"]).unwrap();
    let first = sim.step();
    assert_eq!(
        first.detections.len(),
        1,
        "camera_poor has one frame of latency"
    );
    let second = sim.step();
    let cam = second
        .detections
        .iter()
        .find(|d| d.detector == "camera_poor")
        .unwrap();
    assert_eq!(cam.stamp_ns, first.frame.stamp_ns);
    let lidar = second
        .detections
        .iter()
        .find(|d| d.detector == "lidar_good")
        .unwrap();
    assert_eq!(lidar.stamp_ns, second.frame.stamp_ns);
}

/// A profile whose figures have closed forms, checked against a long measured run.
#[test]
fn measured_statistics_match_the_profile() {
    let text = GOOD
        .replacen("yaw_sigma_deg = 1.5", "yaw_sigma_deg = 4.0", 1)
        .replacen("flip_prob = 0.005", "flip_prob = 0.1", 1)
        .replacen("pos_sigma_m = 0.05", "pos_sigma_m = 0.2", 1)
        .replacen("pos_sigma_per_m = 0.002", "pos_sigma_per_m = 0.005", 1)
        .replacen("pos_outlier_prob = 0.01", "pos_outlier_prob = 0.0", 1)
        .replacen("ghost_prob = 0.002", "ghost_prob = 0.0", 1)
        .replacen("recall_max = 0.99", "recall_max = 0.8", 1)
        .replacen("rate_per_frame = 0.05", "rate_per_frame = 2.0", 1)
        .replacen(
            "classes = { car = 0.6, pedestrian = 0.4 }",
            "classes = { car = 1.0 }",
            1,
        );
    let profile = DetectorProfile::from_toml(&text, "test").unwrap();
    let car = profile.classes.get(&ObjectClass::Car).unwrap().clone();
    let mut config = ScenarioConfig::new(Scenario::Urban, 9);
    config.agents = Some(250);
    let mut world = World::new(config).unwrap();
    let mut det = Detector::new("test", profile, 9);
    // Label only unoccluded objects so that recall is that of the range curve alone.
    let (mut unoccluded, mut all) = (Vec::new(), Vec::new());
    for _ in 0..3000 {
        let f = world.step();
        let d = det.observe(&f);
        unoccluded.push(stats_frame(&f, d.clone(), 0.05));
        all.push(stats_frame(&f, d, 2.0));
    }
    let stats = detector_stats(&unoccluded, &StatsConfig::default());
    let all = detector_stats(&all, &StatsConfig::default());
    let c = stats.class(ObjectClass::Car).unwrap();
    assert!(c.tp > 5000, "too few matches: {}", c.tp);
    let within = |what: &str, got: f64, want: f64, tol: f64| {
        assert!(
            (got - want).abs() <= tol * want,
            "{what}: measured {got}, profile says {want}"
        );
    };
    within("flip rate", c.flip_rate, car.flip_prob, 0.15);
    within("median |yaw error|", c.yaw_err_deg.p50, 0.6745 * 4.0, 0.1);
    // Rayleigh median of 2D Gaussian noise is 1.1774 sigma; bin 10-20 m centres near 15 m.
    let bin = &c.by_range[1];
    within(
        "median position error 10-20 m",
        bin.pos_err.p50,
        1.1774 * (0.2 + 0.005 * 15.0),
        0.1,
    );
    let logistic =
        |r: f64| 1.0 / (1.0 + ((r - car.recall_range_half_m) / car.recall_range_width_m).exp());
    within(
        "recall 10-20 m",
        bin.recall,
        car.recall_max * logistic(15.0),
        0.05,
    );
    // Clutter is uniform over the 100 m disc; the evaluated region is the 80 m disc.
    // (With every object labelled, so that detections of occluded objects are not counted.)
    let fp = all.class(ObjectClass::Car).unwrap().fp_per_frame;
    within("fp per frame", fp, 2.0 * 0.64, 0.1);
    within("size error l", c.size_err[0], 0.03 * 4.5 * 0.798, 0.15);
    assert!(
        c.score_tp.p50 > c.score_fp.p50,
        "scores must separate true from false positives"
    );
}
