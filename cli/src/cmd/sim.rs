//! `ppt sim`: a simulated drive written as a rosbag2 bag with the same topics and frames as a
//! KITTI import, observed by a suite of simulated detectors.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use nalgebra::{Translation3, UnitQuaternion, Vector3};
use ppt_geometry::{Pose, StampNs};
use ppt_msgs::ppt_msgs::{GroundTruthVisibility, ObjectVisibility};
use ppt_msgs::tf2_msgs::TFMessage;
use ppt_sim::{
    builtin_names, DetectorProfile, GtObject, Scenario, ScenarioConfig, SimFrame, Simulation,
    VisibilityRule, FRAME_NS,
};

use ppt_pipeline::bagio::{latched_qos_yaml, offline_options, TypedBagWriter};
use ppt_pipeline::convert::{
    detection_array_msg, header, tracked_objects_msg, transform_msg, uuid_of_id, TrackedState,
};
use ppt_pipeline::names::{
    BASE_FRAME, CAMERA_FRAME, DETECTIONS_TOPIC, GROUND_TRUTH_TOPIC, MAP_FRAME, TF_STATIC_TOPIC,
    TF_TOPIC,
};

/// First stamp of every simulated bag: 2026-01-01T00:00:00Z.
pub const SIM_EPOCH_NS: StampNs = 1_767_225_600 * 1_000_000_000;

/// Visibility of each ground-truth object to the ego's ideal sensor
/// ([`VisibilityRule::IDEAL`]), one [`GroundTruthVisibility`] per `/ground_truth` message.
pub const GROUND_TRUTH_VISIBILITY_TOPIC: &str = "/ground_truth/visibility";

/// Detector whose output is also published on `/detections` unless `--default-detector` says.
const DEFAULT_DETECTOR: &str = "pointrcnn_kitti";

/// Arguments of `ppt sim`.
#[derive(Args)]
pub struct SimArgs {
    /// Scenario: highway, intersection or urban.
    #[arg(long)]
    scenario: String,
    /// Simulated duration in seconds (10 frames per second).
    #[arg(long, default_value_t = 30.0)]
    seconds: f64,
    /// Seed of every random choice: same seed, same bag, bit for bit.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Number of agents besides the ego (default: the scenario's).
    #[arg(long)]
    agents: Option<usize>,
    /// Built-in detector profiles to simulate (default: all of them).
    #[arg(long, value_delimiter = ',')]
    detectors: Vec<String>,
    /// Extra detector profile files (TOML); each is named after its file stem.
    #[arg(long = "profile")]
    profiles: Vec<PathBuf>,
    /// Detector republished on `/detections` (default: pointrcnn_kitti, else the first).
    #[arg(long)]
    default_detector: Option<String>,
    /// Output bag directory.
    #[arg(long)]
    out: PathBuf,
}

impl SimArgs {
    /// Simulates and writes the bag.
    pub fn run(self) -> anyhow::Result<()> {
        let scenario: Scenario = self.scenario.parse()?;
        anyhow::ensure!(
            self.seconds.is_finite() && self.seconds > 0.0,
            "--seconds must be positive"
        );
        let names: Vec<String> = if self.detectors.is_empty() && self.profiles.is_empty() {
            builtin_names().into_iter().map(String::from).collect()
        } else {
            self.detectors.clone()
        };
        let mut detectors = Vec::new();
        for name in &names {
            detectors.push((name.clone(), DetectorProfile::builtin(name)?));
        }
        for path in &self.profiles {
            let name = path
                .file_stem()
                .and_then(|s| s.to_str())
                .with_context(|| format!("profile file name {}", path.display()))?
                .to_string();
            detectors.push((name, DetectorProfile::load(path)?));
        }
        anyhow::ensure!(!detectors.is_empty(), "no detectors to simulate");
        let default = match &self.default_detector {
            Some(d) => {
                anyhow::ensure!(
                    detectors.iter().any(|(n, _)| n == d),
                    "--default-detector {d} is not among the simulated detectors"
                );
                d.clone()
            }
            None if detectors.iter().any(|(n, _)| n == DEFAULT_DETECTOR) => {
                DEFAULT_DETECTOR.to_string()
            }
            None => detectors
                .first()
                .map(|(n, _)| n.clone())
                .context("no detectors to simulate")?,
        };

        let config = ScenarioConfig {
            agents: self.agents,
            start_stamp_ns: SIM_EPOCH_NS,
            ..ScenarioConfig::new(scenario, self.seed)
        };
        let mut sim = Simulation::new(config, detectors)?;
        let frames = (self.seconds * 1e9 / FRAME_NS as f64).round() as usize;
        // Whole 1 MiB chunks (no 1 s chunk interval, which only matters while recording live)
        // compress the repetitive ground truth several times better.
        let mut bag = TypedBagWriter::create(&self.out, offline_options())?;
        bag.add_topic_with_qos::<TFMessage>(TF_STATIC_TOPIC, &latched_qos_yaml())?;
        bag.write(
            TF_STATIC_TOPIC,
            SIM_EPOCH_NS,
            &TFMessage {
                transforms: vec![transform_msg(
                    SIM_EPOCH_NS,
                    BASE_FRAME,
                    CAMERA_FRAME,
                    &camera_mount(),
                )],
            },
        )?;
        let (mut n_gt, mut n_det, mut n_visible, mut max_visible) = (0usize, 0usize, 0usize, 0);
        super::interrupt::install();
        let mut written = 0usize;
        for _ in 0..frames {
            if super::interrupt::received().is_some() {
                break;
            }
            written += 1;
            let out = sim.step();
            let stamp = out.frame.stamp_ns;
            bag.write(
                TF_TOPIC,
                stamp,
                &TFMessage {
                    transforms: vec![transform_msg(
                        stamp,
                        MAP_FRAME,
                        BASE_FRAME,
                        &out.frame.ego_pose,
                    )],
                },
            )?;
            for d in &out.detections {
                let msg = detection_array_msg(d.stamp_ns, BASE_FRAME, &d.detections);
                bag.write(&format!("/detections/{}", d.detector), stamp, &msg)?;
                if d.detector == default {
                    bag.write(DETECTIONS_TOPIC, stamp, &msg)?;
                    n_det += d.detections.len();
                }
            }
            let states: Vec<TrackedState> = out.frame.ground_truth.iter().map(gt_state).collect();
            n_gt += states.len();
            bag.write(
                GROUND_TRUTH_TOPIC,
                stamp,
                &tracked_objects_msg(stamp, MAP_FRAME, &states),
            )?;
            let visibility = visibility_msg(&out.frame, &VisibilityRule::IDEAL);
            let visible = visibility.objects.iter().filter(|o| o.visible).count();
            n_visible += visible;
            max_visible = max_visible.max(visible);
            bag.write(GROUND_TRUTH_VISIBILITY_TOPIC, stamp, &visibility)?;
        }
        let summary = bag.finish()?;
        let frames = written;
        println!(
            "{}: {} s of {} (seed {}), {} agents, {frames} frames, {n_gt} ground-truth boxes ({:.1} visible per frame, at most {max_visible}), {n_det} detections on /detections ({default}), {} messages",
            self.out.display(),
            self.seconds,
            scenario.name(),
            self.seed,
            sim.world().agent_count(),
            n_visible as f64 / frames.max(1) as f64,
            summary.metadata.message_count,
        );
        match super::interrupt::received() {
            Some(stop) => Err(stop.into()),
            None => Ok(()),
        }
    }
}

/// The visibility of each ground-truth object of `frame` under `rule`, in `/ground_truth` order.
fn visibility_msg(frame: &SimFrame, rule: &VisibilityRule) -> GroundTruthVisibility {
    let objects = frame
        .ground_truth
        .iter()
        .zip(rule.assess_frame(frame))
        .map(|(o, v)| ObjectVisibility {
            object_id: uuid_of_id(o.id),
            range_m: v.range_m as f32,
            bearing_rad: v.bearing_rad as f32,
            in_fov: v.in_fov,
            occluded_fraction: v.occluded_fraction as f32,
            visible: v.visible,
        })
        .collect();
    GroundTruthVisibility {
        header: header(frame.stamp_ns, BASE_FRAME),
        max_range_m: rule.max_range_m as f32,
        fov_deg: rule.fov_deg as f32,
        max_occluded_fraction: rule.max_occluded_fraction as f32,
        objects,
    }
}

/// A ground-truth object as a tracked state (existence probability 1).
fn gt_state(o: &GtObject) -> TrackedState {
    TrackedState {
        id: o.id,
        class: o.class,
        bbox: o.bbox,
        velocity: o.velocity,
        score: 1.0,
        pose_covariance: [0.0; 36],
        twist_covariance: [0.0; 36],
    }
}

/// Where the simulated ego carries its camera: 1.5 m ahead of base_link, 1.65 m up, in the
/// optical convention KITTI uses (z forward, x right, y down).
fn camera_mount() -> Pose {
    let optical =
        UnitQuaternion::from_basis_unchecked(&[-Vector3::y(), -Vector3::z(), Vector3::x()]);
    Pose::from_parts(Translation3::new(1.5, 0.0, 1.65), optical)
}
