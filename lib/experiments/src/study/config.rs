//! Study configuration files (`experiments/*.toml`): which experiment, its seeds, the simulated
//! worlds or KITTI split, the forecaster, and the smaller `[quick]` variant.

use serde::{Deserialize, Serialize};

use crate::ExperimentError;

/// The experiments of the PPT paper this runner reproduces.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StudyKind {
    /// Pseudo-label quality per (detector, tracker) source, plus tracking metrics.
    Quality,
    /// No pretraining vs PPT (pretrain, finetune on a share of labels) vs PPT without finetuning.
    AnnotationEfficiency,
    /// A fixed number of pretraining tracks from 1, 2 or 4 sources; leave-best/worst-out.
    Diversity,
    /// Pretraining on raw vs causally vs offline smoothed pseudo-labels.
    Postprocessing,
    /// mAP_f of forecasts from tracked pasts: model trained on labels vs on pseudo-labels only.
    E2e,
    /// Pretrain on one domain's pseudo-labels, finetune and evaluate on the other's labels.
    CrossDomain,
}

/// Where the labels and pseudo-labels come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Domain {
    /// Simulated worlds with simulated detectors (`[sim]`).
    #[default]
    Sim,
    /// KITTI tracking with PointRCNN, PC3T and human labels (`[kitti]`).
    Kitti,
}

/// The KITTI data of a study.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KittiData {
    /// Data folder, relative to the working directory.
    #[serde(default = "default_kitti_root")]
    pub root: String,
    /// Labelled sequences held out for validation (the rest of the train split is trained on).
    pub val_sequences: Vec<u32>,
    /// Our trackers run on PointRCNN (PC3T tracks are always used).
    pub trackers: Vec<String>,
}

fn default_kitti_root() -> String {
    "../shared/data/kitti".into()
}

/// The simulated data of a study.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimData {
    /// Scenario names (`highway`, `intersection`, `urban`).
    pub scenarios: Vec<String>,
    /// Training worlds per scenario and seed (pseudo-labels and labels).
    pub train_worlds: usize,
    /// Validation worlds per scenario and seed (labels only, never pseudo-labelled).
    pub val_worlds: usize,
    /// Length of each world, seconds.
    pub seconds: f64,
    /// Agents per world (`None`: scenario default).
    pub agents: Option<usize>,
    /// Built-in detector profiles.
    pub detectors: Vec<String>,
    /// Trackers: `ab3dmot` or `centerpoint`.
    pub trackers: Vec<String>,
    /// Labelling range around the ego, metres.
    pub label_range_m: f64,
}

/// Forecaster windows and optimisation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ForecastParams {
    /// Grid rate, Hz (2 Hz = the 0.5 s steps of the AV2 end-to-end protocol).
    pub hz: f64,
    /// Past steps including the current one.
    pub past_steps: usize,
    /// Future steps.
    pub future_steps: usize,
    /// Model size (`small`, `base`, `large`; default `small`).
    #[serde(default = "small")]
    pub size: ppt_forecast::ModelSize,
    /// Embedding width, if not the size's (the `--quick` runs shrink it).
    #[serde(default)]
    pub d_model: Option<usize>,
    /// Forecast modes.
    pub modes: usize,
    /// Epochs of pretraining / training from scratch.
    pub epochs: usize,
    /// Epochs of finetuning.
    pub finetune_epochs: usize,
    /// Peak learning rate.
    pub lr: f64,
    /// Learning-rate factor when finetuning.
    pub finetune_lr_scale: f64,
    /// Finetune with the pretrained model as a teacher (distillation; default false, the
    /// paper's plain finetuning).
    #[serde(default)]
    pub finetune_distill: bool,
    /// Scenes per step.
    pub batch_scenes: usize,
    /// Early-stopping patience, epochs.
    pub patience: usize,
    /// Distance between scene times, steps.
    pub stride: usize,
    /// Grid phases the training scenes are cut on (`ppt_forecast::SampleConfig::phases`;
    /// default 1). Evaluation always cuts on the one grid.
    #[serde(default = "one")]
    pub phases: usize,
}

fn one() -> usize {
    1
}

impl ForecastParams {
    /// The network sizes of these settings for the windows of `sample`: the size's, with this
    /// `d_model` (if set) and number of modes.
    pub fn model_config(&self, sample: &ppt_forecast::SampleConfig) -> ppt_forecast::ModelConfig {
        let sized = self.size.config(sample);
        ppt_forecast::ModelConfig {
            d_model: self.d_model.unwrap_or(sized.d_model),
            modes: self.modes,
            ..sized
        }
    }
}

fn small() -> ppt_forecast::ModelSize {
    ppt_forecast::ModelSize::Small
}

/// Overrides applied with `--quick`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QuickOverrides {
    /// Seeds to run.
    pub seeds: Option<Vec<u64>>,
    /// World length, seconds.
    pub seconds: Option<f64>,
    /// Scenarios.
    pub scenarios: Option<Vec<String>>,
    /// Agents per world.
    pub agents: Option<usize>,
    /// Training worlds per scenario.
    pub train_worlds: Option<usize>,
    /// Detectors.
    pub detectors: Option<Vec<String>>,
    /// Trackers.
    pub trackers: Option<Vec<String>>,
    /// Pretraining epochs.
    pub epochs: Option<usize>,
    /// Finetuning epochs.
    pub finetune_epochs: Option<usize>,
    /// Embedding width.
    pub d_model: Option<usize>,
}

/// One study file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudyConfig {
    /// Title of the report.
    pub name: String,
    /// Which experiment.
    pub kind: StudyKind,
    /// Seeds: worlds, label subsets and initialisations are drawn from each.
    pub seeds: Vec<u64>,
    /// Data of the study (`cross_domain` uses both).
    #[serde(default)]
    pub domain: Domain,
    /// Simulated data.
    #[serde(default)]
    pub sim: Option<SimData>,
    /// KITTI data.
    #[serde(default)]
    pub kitti: Option<KittiData>,
    /// Forecaster.
    pub forecast: ForecastParams,
    /// Shares of the labels used for finetuning / training from scratch.
    #[serde(default = "default_fractions")]
    pub fractions: Vec<f64>,
    /// Label share finetuned on where a study uses a single one.
    #[serde(default = "default_finetune_fraction")]
    pub finetune_fraction: f64,
    /// Pretraining tracks per configuration (diversity study); 0 = as many as the smallest
    /// configuration has.
    #[serde(default)]
    pub pretrain_tracks: usize,
    /// Pseudo-label source whose tracks feed the end-to-end study (`detector+tracker`).
    #[serde(default)]
    pub e2e_source: Option<String>,
    /// `--quick` overrides.
    #[serde(default)]
    pub quick: QuickOverrides,
}

fn default_fractions() -> Vec<f64> {
    vec![0.01, 0.1, 1.0]
}

fn default_finetune_fraction() -> f64 {
    0.1
}

impl StudyConfig {
    /// Parses a study file; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, ExperimentError> {
        let cfg: StudyConfig = toml::from_str(text).map_err(|e| ExperimentError::Setup {
            what: format!("study config {origin}"),
            detail: e.to_string(),
        })?;
        if cfg.seeds.len() < 3 {
            return Err(ExperimentError::InvalidInput {
                what: format!(
                    "{origin}: a study runs at least 3 seeds, got {}",
                    cfg.seeds.len()
                ),
            });
        }
        let needs_sim = cfg.domain == Domain::Sim || cfg.kind == StudyKind::CrossDomain;
        let needs_kitti = cfg.domain == Domain::Kitti || cfg.kind == StudyKind::CrossDomain;
        if (needs_sim && cfg.sim.is_none()) || (needs_kitti && cfg.kitti.is_none()) {
            return Err(ExperimentError::InvalidInput {
                what: format!(
                    "{origin}: the study needs a [sim] and/or [kitti] section for its domain"
                ),
            });
        }
        let phases = cfg.forecast.phases;
        if !(1..=ppt_forecast::MAX_PHASES).contains(&phases) {
            return Err(ExperimentError::InvalidInput {
                what: format!(
                    "{origin}: [forecast] phases {phases} must be in 1..={}",
                    ppt_forecast::MAX_PHASES
                ),
            });
        }
        Ok(cfg)
    }

    /// The configuration with the `[quick]` overrides applied.
    pub fn quick(&self) -> Self {
        let q = &self.quick;
        let mut c = self.clone();
        if let Some(v) = &q.seeds {
            c.seeds = v.clone();
        }
        if let Some(sim) = c.sim.as_mut() {
            if let Some(v) = q.seconds {
                sim.seconds = v;
            }
            if let Some(v) = &q.scenarios {
                sim.scenarios = v.clone();
            }
            if let Some(v) = q.agents {
                sim.agents = Some(v);
            }
            if let Some(v) = q.train_worlds {
                sim.train_worlds = v;
            }
            if let Some(v) = &q.detectors {
                sim.detectors = v.clone();
            }
            if let Some(v) = &q.trackers {
                sim.trackers = v.clone();
            }
        }
        if let Some(v) = q.epochs {
            c.forecast.epochs = v;
        }
        if let Some(v) = q.finetune_epochs {
            c.forecast.finetune_epochs = v;
        }
        if let Some(v) = q.d_model {
            c.forecast.d_model = Some(v);
        }
        c
    }
}
