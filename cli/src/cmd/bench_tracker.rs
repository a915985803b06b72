//! `ppt bench tracker`: single-thread tracker throughput and per-frame latency on KITTI PointRCNN
//! Car and Pedestrian detections, and on synthetic scenes of 100 and 500 constant-velocity agents
//! (fixed seed), with the default (AB3DMOT) configuration or a given one.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Args;
use nalgebra::{Point3, Vector3};
use ppt_geometry::{Box3, Detection, ObjectClass, StampNs};
use ppt_kitti::KittiRoot;
use ppt_tracking::{DetectorCalibration, Tracker, TrackerConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Frame period of both the KITTI and the synthetic scenes.
const FRAME_NS: StampNs = ppt_kitti::FRAME_PERIOD_NS;

/// Arguments of `ppt bench tracker`.
#[derive(Args)]
pub struct BenchTrackerArgs {
    /// KITTI data folder; the KITTI rows are skipped when it is absent.
    #[arg(long, default_value = "../shared/data/kitti")]
    pub kitti: PathBuf,
    /// Tracker configuration TOML; default: configs/tracker/ab3dmot.toml.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Frames of each synthetic scene.
    #[arg(long, default_value_t = 300)]
    pub synthetic_frames: usize,
    /// Times the KITTI sequences are replayed (more gives steadier numbers).
    #[arg(long, default_value_t = 3)]
    pub repeats: usize,
}

/// Frames of detections, each a sequence to be tracked from a fresh tracker.
type Scenes = Vec<Vec<Vec<Detection>>>;

struct Row {
    name: String,
    frames: usize,
    mean_objects: f64,
    total_s: f64,
    median_us: f64,
    p99_us: f64,
}

fn run_scenes(
    name: &str,
    cfg: &TrackerConfig,
    calibration: &DetectorCalibration,
    scenes: &Scenes,
    repeats: usize,
) -> Result<Row> {
    let mut lat = Vec::new();
    let mut objects = 0usize;
    let mut total = 0.0;
    for _ in 0..repeats.max(1) {
        for scene in scenes {
            let mut tracker = Tracker::new(cfg.clone(), calibration.clone())?;
            for (f, dets) in scene.iter().enumerate() {
                let t0 = Instant::now();
                let out = tracker.step(f as StampNs * FRAME_NS, dets);
                let dt = t0.elapsed().as_secs_f64();
                std::hint::black_box(&out);
                total += dt;
                lat.push(dt);
                objects += dets.len();
            }
        }
    }
    lat.sort_by(f64::total_cmp);
    let q = |p: f64| {
        let i = ((lat.len() as f64 - 1.0) * p).round() as usize;
        lat.get(i).copied().unwrap_or(0.0) * 1e6
    };
    Ok(Row {
        name: name.to_string(),
        frames: lat.len(),
        mean_objects: objects as f64 / lat.len().max(1) as f64,
        total_s: total,
        median_us: q(0.5),
        p99_us: q(0.99),
    })
}

fn kitti_scenes(root: &KittiRoot, class: ObjectClass) -> Result<Scenes> {
    let mut scenes = Vec::new();
    for seq in root.sequences()? {
        let s = root
            .load_sequence(seq)
            .with_context(|| format!("loading sequence {seq:04}"))?;
        let frames = s
            .map_frames()
            .map(|f| {
                let mut dets = f.detections;
                dets.retain(|d| d.class == class);
                dets
            })
            .collect();
        scenes.push(frames);
    }
    Ok(scenes)
}

/// `n` cars at random places in a square sized for about one agent per 400 m^2, moving at
/// constant random velocities, observed with 0.1 m position noise.
fn synthetic_scene(n: usize, frames: usize, seed: u64) -> Scenes {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let side = (n as f64 * 400.0).sqrt();
    let agents: Vec<(Point3<f64>, Vector3<f64>, f64)> = (0..n)
        .map(|_| {
            let yaw: f64 = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
            let speed = rng.random_range(0.0..15.0);
            (
                Point3::new(
                    rng.random_range(0.0..side),
                    rng.random_range(0.0..side),
                    0.8,
                ),
                Vector3::new(yaw.cos() * speed, yaw.sin() * speed, 0.0),
                yaw,
            )
        })
        .collect();
    let scene = (0..frames)
        .map(|f| {
            let t = f as f64 * FRAME_NS as f64 * 1e-9;
            agents
                .iter()
                .map(|(p, v, yaw)| {
                    let noise = Vector3::new(
                        rng.random_range(-0.1..0.1),
                        rng.random_range(-0.1..0.1),
                        rng.random_range(-0.05..0.05),
                    );
                    Detection {
                        bbox: Box3::new(p + v * t + noise, Vector3::new(4.5, 1.9, 1.6), *yaw),
                        class: ObjectClass::Car,
                        score: rng.random_range(2.0..10.0),
                    }
                })
                .collect()
        })
        .collect();
    vec![scene]
}

impl BenchTrackerArgs {
    /// Runs every scene and prints the table.
    pub fn run(self) -> Result<()> {
        let cfg = match &self.config {
            Some(p) => TrackerConfig::from_file(p)?,
            None => TrackerConfig::ab3dmot()?,
        };
        // Both the KITTI and the synthetic scenes carry PointRCNN-like logit scores.
        let calibration = DetectorCalibration::resolve(ppt_kitti::DETECTOR_PROFILE)?;
        let mut rows = Vec::new();
        if self.kitti.join("oxts").is_dir() {
            let root = KittiRoot::new(&self.kitti);
            for (name, class) in [
                ("kitti car", ObjectClass::Car),
                ("kitti pedestrian", ObjectClass::Pedestrian),
            ] {
                let scenes = kitti_scenes(&root, class)?;
                rows.push(run_scenes(name, &cfg, &calibration, &scenes, self.repeats)?);
            }
        } else {
            println!(
                "KITTI data not found at {}: KITTI rows skipped",
                self.kitti.display()
            );
        }
        for n in [100, 500] {
            let scenes = synthetic_scene(n, self.synthetic_frames, 42);
            rows.push(run_scenes(
                &format!("synthetic {n}"),
                &cfg,
                &calibration,
                &scenes,
                1,
            )?);
        }
        println!(
            "tracker benchmark, config {} ({}), single thread",
            cfg.name,
            &cfg.stable_hash()[..12]
        );
        println!(
            "{:<18}{:>8}{:>10}{:>12}{:>12}{:>12}",
            "scene", "frames", "obj/frame", "frames/s", "median us", "p99 us"
        );
        for r in rows {
            println!(
                "{:<18}{:>8}{:>10.1}{:>12.0}{:>12.1}{:>12.1}",
                r.name,
                r.frames,
                r.mean_objects,
                r.frames as f64 / r.total_s.max(1e-12),
                r.median_us,
                r.p99_us
            );
        }
        Ok(())
    }
}
