//! Every study file in `experiments/` parses, runs at least three seeds, and its quick variant
//! is smaller than the full one (an online study's quick variant may run one seed: it plays
//! its drives in real time).

use std::path::Path;

use ppt_experiments::online::OnlineStudyConfig;
use ppt_experiments::study::StudyConfig;

#[test]
fn every_experiment_config_parses() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../experiments");
    let mut names = Vec::new();
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().and_then(|e| e.to_str()) != Some("toml") {
            continue;
        }
        let text = std::fs::read_to_string(&path).unwrap();
        names.push(path.file_stem().unwrap().to_string_lossy().to_string());
        if ppt_experiments::online::is_online(&text) {
            let cfg = OnlineStudyConfig::from_toml(&text, &path.display().to_string())
                .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            let quick = cfg.quick().unwrap();
            assert!(quick.drive.seconds <= cfg.drive.seconds);
            assert!(quick.start.seconds <= cfg.start.seconds);
            assert!(!quick.seeds.is_empty());
            continue;
        }
        let cfg = StudyConfig::from_toml(&text, &path.display().to_string())
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let quick = cfg.quick();
        assert!(quick.seeds.len() >= 3, "{}", path.display());
        assert!(quick.forecast.epochs <= cfg.forecast.epochs);
        if let (Some(q), Some(f)) = (&quick.sim, &cfg.sim) {
            assert!(q.seconds <= f.seconds);
        }
    }
    names.sort();
    assert_eq!(
        names,
        [
            "annotation_efficiency_kitti",
            "annotation_efficiency_kitti_base",
            "annotation_efficiency_sim",
            "cross_domain",
            "diversity_sim",
            "e2e_kitti",
            "e2e_sim",
            "online",
            "postprocessing_sim",
            "quality",
            "quality_kitti",
        ]
    );
}

#[test]
fn fewer_than_three_seeds_is_refused() {
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../experiments/quality.toml"),
    )
    .unwrap()
    .replace("seeds = [1, 2, 3]", "seeds = [1, 2]");
    assert!(StudyConfig::from_toml(&text, "quality.toml").is_err());
}

#[test]
fn grid_phases_out_of_range_are_refused() {
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../experiments/annotation_efficiency_kitti_base.toml"),
    )
    .unwrap();
    let cfg = StudyConfig::from_toml(&text, "base").unwrap();
    assert_eq!(
        (cfg.forecast.phases, cfg.forecast.finetune_distill),
        (5, true)
    );
    for bad in ["phases = 0", "phases = 101"] {
        let e = StudyConfig::from_toml(&text.replace("phases = 5", bad), "base")
            .unwrap_err()
            .to_string();
        assert!(e.contains("phases"), "{bad}: {e}");
    }
}
