//! A model folder: `model.safetensors` (weights) and `config.json` (sizes, windows, training).

use std::path::Path;

use candle_core::Device;
use serde::{Deserialize, Serialize};

use crate::model::{ForecastModel, ModelConfig};
use crate::scene::SampleConfig;
use crate::train::TrainConfig;
use crate::ForecastError;

/// File name of the weights in a model folder.
pub const WEIGHTS_FILE: &str = "model.safetensors";
/// File name of the config in a model folder.
pub const CONFIG_FILE: &str = "config.json";

/// Everything needed to rebuild a saved model and know how it was trained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SavedConfig {
    /// Network sizes; they must match the weights.
    pub model: ModelConfig,
    /// Window lengths and rate the model expects.
    pub sample: SampleConfig,
    /// How it was trained.
    pub train: TrainConfig,
    /// Dataset folders it was trained on.
    pub data: Vec<String>,
    /// Model folder it was initialised from (finetuning), if any.
    pub init: Option<String>,
    /// Share of labeled tracks used.
    pub labeled_fraction: f64,
    /// Epoch whose weights were kept.
    pub best_epoch: usize,
}

impl SavedConfig {
    /// The record of a model saved as initialised, without training or data.
    pub fn untrained(model: ModelConfig, sample: SampleConfig) -> Self {
        Self {
            model,
            sample,
            train: TrainConfig::default(),
            data: Vec::new(),
            init: None,
            labeled_fraction: 1.0,
            best_epoch: 0,
        }
    }
}

/// Writes weights and config into `dir` (created if missing).
pub fn save_model(
    dir: &Path,
    model: &ForecastModel,
    config: &SavedConfig,
) -> Result<(), ForecastError> {
    std::fs::create_dir_all(dir).map_err(|e| ForecastError::io(dir, e))?;
    model.params.save(&dir.join(WEIGHTS_FILE))?;
    let path = dir.join(CONFIG_FILE);
    let text = serde_json::to_string_pretty(config).map_err(|source| ForecastError::Json {
        path: path.clone(),
        source,
    })?;
    std::fs::write(&path, text + "\n").map_err(|e| ForecastError::io(&path, e))
}

/// Rebuilds a model from its folder; weights that do not fit the config are an error saying so.
pub fn load_model(dir: &Path) -> Result<(ForecastModel, SavedConfig), ForecastError> {
    let path = dir.join(CONFIG_FILE);
    let text = std::fs::read_to_string(&path).map_err(|e| ForecastError::io(&path, e))?;
    let config: SavedConfig =
        serde_json::from_str(&text).map_err(|source| ForecastError::Json {
            path: path.clone(),
            source,
        })?;
    if config.model.past_steps != config.sample.past_steps
        || config.model.future_steps != config.sample.future_steps
    {
        return Err(ForecastError::WeightMismatch {
            path,
            problem: format!(
                "model windows {}+{} differ from sample windows {}+{}",
                config.model.past_steps,
                config.model.future_steps,
                config.sample.past_steps,
                config.sample.future_steps
            ),
        });
    }
    let model = ForecastModel::new(config.model, 0, &Device::Cpu)?;
    model.params.load(&dir.join(WEIGHTS_FILE))?;
    Ok((model, config))
}
