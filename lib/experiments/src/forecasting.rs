//! Training and scoring the forecaster the way every PPT experiment does: from scratch or from
//! pretrained weights (finetuning with a scaled learning rate), validation-based early stopping,
//! and the AV2 metrics on held-out labelled scenes.

use ppt_dataset::TrajectoryTable;
use ppt_forecast::metrics::MetricsRow;
use ppt_forecast::train::{distill, Progress};
use ppt_forecast::{
    build_scenes, evaluate, Device, ForecastModel, ModelConfig, ModelForecaster, SampleConfig,
    Scene, TrainConfig,
};
use serde::{Deserialize, Serialize};

use crate::ExperimentError;

/// Windows, network and optimiser of a study.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ForecastSetup {
    /// How scenes are cut.
    pub sample: SampleConfig,
    /// Network sizes.
    pub model: ModelConfig,
    /// Optimiser; `epochs` and `lr` are those of pretraining and training from scratch.
    pub train: TrainConfig,
    /// Epochs of finetuning.
    pub finetune_epochs: usize,
    /// Learning-rate factor of finetuning (the paper: 0.1).
    pub finetune_lr_scale: f64,
    /// Finetune with the pretrained model as a teacher ([`ppt_forecast::distill`]), so that a
    /// few labels refine the pretrained forecasts instead of pulling the model away from them.
    pub finetune_distill: bool,
}

/// Scenes of a table under a setup, as evaluation cuts them (every step, one grid phase).
pub fn scenes(table: &TrajectoryTable, setup: &ForecastSetup) -> Vec<Scene> {
    build_scenes(table, &setup.sample.for_evaluation())
}

/// Training scenes of a table under a setup: on its stride and grid phases.
pub fn training_scenes(table: &TrajectoryTable, setup: &ForecastSetup) -> Vec<Scene> {
    build_scenes(table, &setup.sample)
}

/// Trains a model: from scratch (`init = None`) with the setup's epochs and learning rate, or
/// finetuned from `init` with `finetune_epochs` and `lr * finetune_lr_scale` (and `init` as
/// the teacher with `finetune_distill`). With no
/// forecasting target at all in `train_scenes` (a tiny label share of short tracks) there is
/// nothing to learn from: the model is returned as initialised (random, or `init`'s weights).
pub fn fit(
    train_scenes: &[Scene],
    val_scenes: &[Scene],
    setup: &ForecastSetup,
    init: Option<&ForecastModel>,
    seed: u64,
) -> Result<ForecastModel, ExperimentError> {
    let mut model = ForecastModel::new(setup.model, seed, &Device::Cpu)?;
    let mut cfg = TrainConfig {
        seed,
        ..setup.train
    };
    if let Some(pre) = init {
        let weights = pre.params.snapshot()?;
        model
            .params
            .restore(&weights, std::path::Path::new("<pretrained>"))?;
        cfg.epochs = setup.finetune_epochs;
        cfg.lr *= setup.finetune_lr_scale;
    }
    if train_scenes.iter().all(|s| s.num_targets() == 0) {
        tracing::warn!("no forecasting target in the training scenes; model left as initialised");
        return Ok(model);
    }
    let mut quiet = |_: Progress| {};
    let teacher = init.filter(|_| setup.finetune_distill);
    distill(
        &mut model,
        teacher,
        &setup.sample,
        train_scenes,
        val_scenes,
        &cfg,
        &mut quiet,
    )?;
    Ok(model)
}

/// AV2 metrics of a model over scenes.
pub fn score(
    model: &ForecastModel,
    setup: &ForecastSetup,
    scenes: &[Scene],
) -> Result<MetricsRow, ExperimentError> {
    let f = ModelForecaster {
        model,
        sample: setup.sample,
        batch_scenes: 32,
        pool: None,
    };
    Ok(evaluate(&f, scenes)?.overall)
}
