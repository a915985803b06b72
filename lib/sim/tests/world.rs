//! World-level properties: determinism, physical plausibility of the ground truth, scale.

use std::collections::BTreeMap;

use ppt_geometry::angle_diff;
use ppt_sim::{motion_limits, Scenario, ScenarioConfig, SimError, World, FRAME_DT};

fn frames_json(config: ScenarioConfig, n: usize) -> Vec<u8> {
    let mut w = World::new(config).unwrap();
    let frames: Vec<_> = (0..n).map(|_| w.step()).collect();
    serde_json::to_vec(&frames).unwrap()
}

#[test]
fn same_seed_gives_identical_frames_and_other_seeds_differ() {
    for scenario in Scenario::ALL {
        let a = frames_json(ScenarioConfig::new(scenario, 11), 200);
        let b = frames_json(ScenarioConfig::new(scenario, 11), 200);
        let c = frames_json(ScenarioConfig::new(scenario, 12), 200);
        assert_eq!(a, b, "{scenario} is not deterministic");
        assert_ne!(a, c, "{scenario} ignores its seed");
    }
}

#[test]
fn ground_truth_is_physically_plausible() {
    for scenario in Scenario::ALL {
        let mut w = World::new(ScenarioConfig::new(scenario, 5)).unwrap();
        let mut prev: BTreeMap<u64, ppt_sim::GtObject> = BTreeMap::new();
        let mut prev_stamp = None;
        let mut max_speed_seen = BTreeMap::new();
        let mut moving = 0usize;
        for _ in 0..900 {
            let f = w.step();
            if let Some(p) = prev_stamp {
                assert_eq!(f.stamp_ns - p, 100_000_000);
            }
            prev_stamp = Some(f.stamp_ns);
            for o in &f.ground_truth {
                let lim = motion_limits(o.class);
                let speed = o.velocity.norm();
                assert!(
                    speed <= lim.max_speed + 1e-9,
                    "{scenario} {:?} speed {speed}",
                    o.class
                );
                assert!(o.bbox.validate().is_ok());
                let e = max_speed_seen.entry(o.class).or_insert(0.0f64);
                *e = e.max(speed);
                if let Some(p) = prev.get(&o.id) {
                    assert_eq!(p.class, o.class);
                    let step = (o.bbox.center - p.bbox.center).norm();
                    assert!(
                        step <= lim.max_speed * FRAME_DT + 1e-9,
                        "{scenario} {} teleported {step} m",
                        o.id
                    );
                    let yaw_rate = angle_diff(o.bbox.yaw, p.bbox.yaw).abs() / FRAME_DT;
                    assert!(
                        yaw_rate <= lim.max_yaw_rate + 1e-9,
                        "{scenario} {:?} yaw rate {yaw_rate}",
                        o.class
                    );
                    let accel = (speed - p.velocity.norm()).abs() / FRAME_DT;
                    assert!(
                        accel <= lim.max_accel.max(lim.max_decel) + 1e-6,
                        "{scenario} accel {accel}"
                    );
                    if step > 0.05 {
                        moving += 1;
                    }
                }
            }
            prev = f.ground_truth.into_iter().map(|o| (o.id, o)).collect();
        }
        assert!(moving > 1000, "{scenario}: almost nothing moves ({moving})");
        let car = max_speed_seen
            .get(&ppt_geometry::ObjectClass::Car)
            .copied()
            .unwrap_or(0.0);
        let expect = if scenario == Scenario::Highway {
            25.0
        } else {
            10.0
        };
        assert!(car > expect, "{scenario}: cars never exceed {car} m/s");
        eprintln!("{scenario}: max speeds {max_speed_seen:?}");
    }
}

#[test]
fn unknown_scenario_lists_valid_ones() {
    let err = "downtown".parse::<Scenario>().unwrap_err();
    assert!(matches!(err, SimError::UnknownScenario { .. }));
    let msg = err.to_string();
    for s in ["highway", "intersection", "urban"] {
        assert!(msg.contains(s), "{msg}");
    }
    assert_eq!("Urban".parse::<Scenario>().unwrap(), Scenario::Urban);
}

#[test]
fn five_hundred_agents_run_far_faster_than_real_time() {
    for scenario in Scenario::ALL {
        let mut config = ScenarioConfig::new(scenario, 1);
        config.agents = Some(500);
        let mut w = World::new(config).unwrap();
        assert_eq!(w.agent_count(), 500);
        let start = std::time::Instant::now();
        for _ in 0..100 {
            w.step();
        }
        let secs = start.elapsed().as_secs_f64();
        // 100 steps are 10 s of simulated time. The bound (5x real time) is loose so that a
        // loaded CI machine does not fail it; `measure_throughput` reports the real figure.
        assert!(
            secs < 10.0 / 5.0,
            "{scenario}: 10 s of 500 agents took {secs} s"
        );
    }
}

#[test]
fn throughput_is_reported_in_agent_steps_per_second() {
    let mut config = ScenarioConfig::new(Scenario::Urban, 2);
    config.agents = Some(500);
    let t = ppt_sim::measure_throughput(config, 200).unwrap();
    eprintln!("urban, 500 agents: {t:?}");
    assert_eq!(t.steps, 200);
    assert!(t.moving_agents > 300 && t.moving_agents <= 501, "{t:?}");
    assert!(t.real_time_factor > 5.0, "{t:?}");
    assert!(
        (t.agent_steps_per_second - t.moving_agents as f64 * 200.0 / t.seconds).abs()
            < 1e-6 * t.agent_steps_per_second
    );
}

/// One simulated hour with 500 agents stays plausible end to end (slow: run with --ignored).
#[test]
#[ignore = "long: one simulated hour of 500 agents"]
fn one_hour_of_five_hundred_agents() {
    for scenario in Scenario::ALL {
        let mut config = ScenarioConfig::new(scenario, 3);
        config.agents = Some(500);
        let t = ppt_sim::measure_throughput(config, 36_000).unwrap();
        eprintln!("{scenario}: {t:?}");
        assert!(t.real_time_factor > 10.0);
    }
}
