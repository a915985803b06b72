//! A world plus a set of detectors stepped together, and the helpers that measure a simulated
//! detector with the same statistics as a real one.

use ppt_geometry::{Box3, Detection};

use crate::detector::{ground_truth_in_base, Detector, DetectorFrame};
use crate::occlusion::occluded_fractions;
use crate::profile::DetectorProfile;
use crate::scenario::{Scenario, ScenarioConfig};
use crate::stats::{detector_stats, DetectorStats, StatsConfig, StatsFrame};
use crate::world::{SimFrame, World};
use crate::SimError;

/// One step of a [`Simulation`]: the truth and what each detector reported.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SimOutput {
    /// Ground truth and ego pose.
    pub frame: SimFrame,
    /// Detector outputs in the order the detectors were given; a detector with latency has no
    /// entry until its first output is due.
    pub detections: Vec<DetectorFrame>,
}

/// A world and its detectors, stepped at 10 Hz.
#[derive(Debug, Clone)]
pub struct Simulation {
    world: World,
    detectors: Vec<Detector>,
}

impl Simulation {
    /// A world for `config` observed by `detectors` (name, profile), each with its own random
    /// stream derived from the config's seed and its name.
    pub fn new(
        config: ScenarioConfig,
        detectors: Vec<(String, DetectorProfile)>,
    ) -> Result<Self, SimError> {
        let seed = config.seed;
        Ok(Self {
            world: World::new(config)?,
            detectors: detectors
                .into_iter()
                .map(|(n, p)| Detector::new(n, p, seed))
                .collect(),
        })
    }

    /// A simulation with built-in detector profiles, by name.
    pub fn with_builtin(config: ScenarioConfig, names: &[&str]) -> Result<Self, SimError> {
        let detectors = names
            .iter()
            .map(|n| DetectorProfile::builtin(n).map(|p| (n.to_string(), p)))
            .collect::<Result<_, _>>()?;
        Self::new(config, detectors)
    }

    /// The world being simulated.
    pub fn world(&self) -> &World {
        &self.world
    }

    /// The detectors, in output order.
    pub fn detectors(&self) -> &[Detector] {
        &self.detectors
    }

    /// Advances one frame.
    pub fn step(&mut self) -> SimOutput {
        let frame = self.world.step();
        let detections = self
            .detectors
            .iter_mut()
            .filter_map(|d| d.process(&frame))
            .collect();
        SimOutput { frame, detections }
    }
}

/// A measurement frame from a simulated frame and detections in `base_link` at the same time.
///
/// Like a human annotator working from the ego's sensors, the ground truth keeps only objects
/// whose occluded fraction (seen from the ego) is below `label_max_occlusion`; pass a value
/// above 1 to keep every object.
pub fn stats_frame(
    frame: &SimFrame,
    detections: Vec<Detection>,
    label_max_occlusion: f64,
) -> StatsFrame {
    let gt = ground_truth_in_base(frame);
    let boxes: Vec<Box3> = gt.iter().map(|g| g.2).collect();
    let occlusion = occluded_fractions(&boxes);
    StatsFrame {
        ground_truth: gt
            .into_iter()
            .zip(occlusion)
            .filter(|(_, occ)| *occ < label_max_occlusion)
            .map(|((_, c, b), _)| (c, b))
            .collect(),
        detections,
    }
}

/// Scenarios resembling KITTI's train split: mostly town driving with parked cars and
/// pedestrians, some faster arterial/highway driving.
pub fn kitti_like_configs(seed: u64) -> Vec<ScenarioConfig> {
    let mut urban = ScenarioConfig::new(Scenario::Urban, seed);
    urban.agents = Some(300);
    let mut junction = ScenarioConfig::new(Scenario::Intersection, seed.wrapping_add(1));
    junction.agents = Some(120);
    let highway = ScenarioConfig::new(Scenario::Highway, seed.wrapping_add(2));
    vec![urban, junction, highway]
}

/// Runs each config for `frames` frames with one detector and measures it (ground truth
/// filtered as in [`stats_frame`]): the simulated counterpart of `ppt eval detections`.
pub fn simulate_detector_stats(
    configs: &[ScenarioConfig],
    name: &str,
    profile: &DetectorProfile,
    frames: usize,
    stats: &StatsConfig,
    label_max_occlusion: f64,
) -> Result<DetectorStats, SimError> {
    let mut all = Vec::with_capacity(configs.len() * frames);
    for config in configs {
        let mut world = World::new(config.clone())?;
        let mut detector = Detector::new(name, profile.clone(), config.seed);
        for _ in 0..frames {
            let frame = world.step();
            let dets = detector.observe(&frame);
            all.push(stats_frame(&frame, dets, label_max_occlusion));
        }
    }
    Ok(detector_stats(&all, stats))
}

/// Throughput of the world alone.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct SimThroughput {
    /// Moving agents updated per step (including the ego).
    pub moving_agents: usize,
    /// Steps run.
    pub steps: usize,
    /// Wall-clock seconds.
    pub seconds: f64,
    /// Agent updates per wall-clock second.
    pub agent_steps_per_second: f64,
    /// Simulated seconds per wall-clock second.
    pub real_time_factor: f64,
}

/// Steps a world `steps` times and reports agent-steps per second.
pub fn measure_throughput(config: ScenarioConfig, steps: usize) -> Result<SimThroughput, SimError> {
    let mut world = World::new(config)?;
    let start = std::time::Instant::now();
    for _ in 0..steps {
        std::hint::black_box(world.step());
    }
    let seconds = start.elapsed().as_secs_f64().max(1e-9);
    let moving = world.moving_agents();
    Ok(SimThroughput {
        moving_agents: moving,
        steps,
        seconds,
        agent_steps_per_second: (moving * steps) as f64 / seconds,
        real_time_factor: steps as f64 * crate::FRAME_DT / seconds,
    })
}
