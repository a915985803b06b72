//! `ppt eval detections`: measures the real PointRCNN detections against the KITTI train-split
//! labels (camera field of view, DontCare dropped), and optionally a simulated detector profile
//! in KITTI-like scenarios, so that the profile can be checked against the real figures.

use std::path::{Path, PathBuf};

use anyhow::Context;
use ppt_geometry::{Detection, ObjectClass};
use ppt_kitti::{KittiRoot, Sequence};
use ppt_sim::{
    compare_stats, detector_stats, format_table, kitti_like_configs, simulate_detector_stats,
    DetectorProfile, DetectorStats, StatsConfig, StatsFrame, KITTI_LABEL_MAX_OCCLUSION,
};

/// Classes PointRCNN reports on KITTI, the ones compared with a simulated profile.
pub const KITTI_CLASSES: [ObjectClass; 2] = [ObjectClass::Car, ObjectClass::Pedestrian];

/// Arguments of `ppt eval detections`.
#[derive(clap::Args)]
pub struct EvalDetectionsArgs {
    /// KITTI tracking data folder (e.g. ../shared/data/kitti).
    #[arg(long)]
    kitti: PathBuf,
    /// Sequences to measure (default: every labelled sequence).
    #[arg(long, value_delimiter = ',', num_args = 1..)]
    seqs: Vec<u32>,
    /// Also write the figures as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Also simulate this detector profile (built-in name or TOML file) in KITTI-like scenarios
    /// and compare it figure by figure.
    #[arg(long)]
    compare_profile: Option<String>,
    /// Frames per simulated scenario for --compare-profile.
    #[arg(long, default_value_t = 1500)]
    sim_frames: usize,
}

/// Measurement frames of one sequence: labels and PointRCNN detections in `base_link`.
pub fn kitti_stats_frames(seq: &Sequence) -> anyhow::Result<Vec<StatsFrame>> {
    let labels = seq
        .labels
        .as_ref()
        .with_context(|| format!("sequence {:04} has no labels", seq.id))?;
    let mut frames = vec![StatsFrame::default(); seq.num_frames()];
    for o in labels {
        let (Some(class), Some(frame)) = (o.kind.object_class(), frames.get_mut(o.frame as usize))
        else {
            continue;
        };
        frame
            .ground_truth
            .push((class, seq.calib.cam_box_to_base(&o.cam)));
    }
    for o in &seq.detections {
        let (Some(class), Some(frame)) = (o.kind.object_class(), frames.get_mut(o.frame as usize))
        else {
            continue;
        };
        frame.detections.push(Detection {
            bbox: seq.calib.cam_box_to_base(&o.cam),
            class,
            score: o.score.unwrap_or(0.0),
        });
    }
    Ok(frames)
}

/// Measures PointRCNN on the given sequences (all labelled ones when empty).
pub fn kitti_detector_stats(root: &Path, seqs: &[u32]) -> anyhow::Result<DetectorStats> {
    let root = KittiRoot::new(root);
    let seqs = if seqs.is_empty() {
        root.labeled_sequences()
            .context("listing labelled KITTI sequences")?
    } else {
        seqs.to_vec()
    };
    let mut frames = Vec::new();
    for id in seqs {
        let seq = root.load_sequence(id).with_context(|| {
            format!(
                "loading KITTI sequence {id:04} from {}",
                root.path().display()
            )
        })?;
        for s in &seq.skipped {
            tracing::warn!("skipped {s:?}");
        }
        frames.extend(kitti_stats_frames(&seq)?);
    }
    Ok(detector_stats(&frames, &StatsConfig::kitti_camera()))
}

fn load_profile(spec: &str) -> anyhow::Result<DetectorProfile> {
    let path = Path::new(spec);
    Ok(if path.extension().is_some_and(|e| e == "toml") {
        DetectorProfile::load(path)?
    } else {
        DetectorProfile::builtin(spec)?
    })
}

impl EvalDetectionsArgs {
    /// Runs the measurement and prints the table(s).
    pub fn run(self) -> anyhow::Result<()> {
        let real = kitti_detector_stats(&self.kitti, &self.seqs)?;
        println!("PointRCNN on KITTI ({})", self.kitti.display());
        print!("{}", format_table(&real));
        let mut json = serde_json::json!({ "kitti": real });
        if let Some(spec) = &self.compare_profile {
            let profile = load_profile(spec)?;
            let sim = simulate_detector_stats(
                &kitti_like_configs(1),
                spec,
                &profile,
                self.sim_frames,
                &StatsConfig::kitti_camera(),
                KITTI_LABEL_MAX_OCCLUSION,
            )?;
            println!("\nsimulated {spec} in KITTI-like scenarios");
            print!("{}", format_table(&sim));
            println!(
                "\n{:<11} {:<15} {:>10} {:>10} {:>8}",
                "class", "figure", "kitti", "sim", "diff"
            );
            let cmp = compare_stats(&real, &sim, &KITTI_CLASSES);
            for c in &cmp {
                println!(
                    "{:<11} {:<15} {:>10.3} {:>10.3} {:>7.1}%",
                    c.class.name(),
                    c.figure,
                    c.reference,
                    c.candidate,
                    100.0 * c.relative_diff
                );
            }
            json["simulated"] = serde_json::to_value(&sim)?;
            json["comparison"] = serde_json::to_value(&cmp)?;
        }
        if let Some(path) = &self.json {
            std::fs::write(path, serde_json::to_string_pretty(&json)?)
                .with_context(|| format!("writing {}", path.display()))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn kitti_root() -> Option<PathBuf> {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/kitti");
        if root.join("labels").is_dir() {
            Some(root)
        } else {
            eprintln!("skipping: KITTI data not found at {}", root.display());
            None
        }
    }

    /// The figures the PointRCNN profile must reproduce within 20% (precision also depends on how
    /// crowded the scenes are, so it is reported but not fitted).
    const FITTED: [&str; 9] = [
        "recall",
        "fp_per_frame",
        "pos_err_mean",
        "pos_err_median",
        "yaw_err_median",
        "flip_rate",
        "size_err_l",
        "size_err_w",
        "size_err_h",
    ];

    #[test]
    fn kitti_measurement_has_known_shape() {
        let Some(root) = kitti_root() else { return };
        let stats = kitti_detector_stats(&root, &[0]).unwrap();
        let car = stats.class(ObjectClass::Car).unwrap();
        // Sequence 0000 has 154 frames; PointRCNN finds most labelled cars, well placed.
        assert_eq!(stats.frames, 154);
        assert!(
            car.gt > 100 && car.recall > 0.6 && car.recall <= 1.0,
            "{car:?}"
        );
        assert!(car.pos_err.p50 > 0.0 && car.pos_err.p50 < 0.5, "{car:?}");
    }

    #[test]
    fn pointrcnn_profile_reproduces_kitti_within_20_percent() {
        let Some(root) = kitti_root() else { return };
        let real = kitti_detector_stats(&root, &[]).unwrap();
        let profile = DetectorProfile::builtin("pointrcnn_kitti").unwrap();
        let config = StatsConfig::kitti_camera();
        let sim = simulate_detector_stats(
            &kitti_like_configs(1),
            "pointrcnn_kitti",
            &profile,
            1500,
            &config,
            KITTI_LABEL_MAX_OCCLUSION,
        )
        .unwrap();
        let cmp = compare_stats(&real, &sim, &KITTI_CLASSES);
        assert_eq!(cmp.len(), KITTI_CLASSES.len() * 10);
        let bad: Vec<_> = cmp
            .iter()
            .filter(|c| {
                FITTED.contains(&c.figure)
                    && !matches!(
                        c.relative_diff.abs().partial_cmp(&0.2),
                        Some(std::cmp::Ordering::Less | std::cmp::Ordering::Equal)
                    )
            })
            .collect();
        assert!(bad.is_empty(), "figures off by more than 20%: {bad:#?}");
    }
}
