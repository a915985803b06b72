//! Which forecaster runs: the model shipped inside the binary, constant velocity, or a model
//! folder written by `ppt train`.

use std::path::{Path, PathBuf};

use crate::checkpoint::{load_model, load_model_from, SavedConfig};
use crate::model::ForecastModel;
use crate::registry::Registry;
use crate::ForecastError;

/// The name that picks the shipped model.
pub const SHIPPED: &str = "default";
/// The name that picks constant velocity.
pub const CONSTANT_VELOCITY: &str = "cv";

/// `config.json` of the shipped model (`models/forecaster_small`, written by
/// `scripts/train_default_model.sh` from simulated drives only).
pub const SHIPPED_CONFIG: &str = include_str!("../../../models/forecaster_small/config.json");
/// `model.safetensors` of the shipped model.
pub const SHIPPED_WEIGHTS: &[u8] =
    include_bytes!("../../../models/forecaster_small/model.safetensors");
/// `metrics.json` of the shipped model: `ppt eval forecast` on its held-out simulated drive.
pub const SHIPPED_METRICS: &str = include_str!("../../../models/forecaster_small/metrics.json");

/// A forecaster choice, as `--model` and the forecaster node's `model` parameter spell it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ModelChoice {
    /// `default`: the small model shipped inside the binary.
    Shipped,
    /// `cv`: constant velocity from the last two positions.
    ConstantVelocity,
    /// Any other value: a model folder, or a model registry folder ([`crate::registry`]),
    /// which means its live version.
    Folder(PathBuf),
}

impl std::str::FromStr for ModelChoice {
    type Err = ForecastError;

    fn from_str(s: &str) -> Result<Self, ForecastError> {
        match s {
            SHIPPED => Ok(ModelChoice::Shipped),
            CONSTANT_VELOCITY => Ok(ModelChoice::ConstantVelocity),
            "" => Err(ForecastError::Data(format!(
                "empty model: give `{SHIPPED}` (the shipped model), `{CONSTANT_VELOCITY}` \
                 (constant velocity) or a model folder"
            ))),
            dir => Ok(ModelChoice::Folder(PathBuf::from(dir))),
        }
    }
}

impl std::fmt::Display for ModelChoice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ModelChoice::Shipped => write!(f, "the shipped model"),
            ModelChoice::ConstantVelocity => write!(f, "constant velocity"),
            ModelChoice::Folder(dir) => write!(f, "{}", dir.display()),
        }
    }
}

impl ModelChoice {
    /// The model and its record, or `None` for constant velocity.
    pub fn load(&self) -> Result<Option<(ForecastModel, SavedConfig)>, ForecastError> {
        match self {
            ModelChoice::Shipped => shipped_model().map(Some),
            ModelChoice::ConstantVelocity => Ok(None),
            ModelChoice::Folder(dir) if Registry::is_registry(dir) => {
                let (_, live) = Registry::open(dir)?.current()?;
                load_model(&live).map(Some)
            }
            ModelChoice::Folder(dir) => load_model(dir).map(Some),
        }
    }

    /// The registry this choice follows, if it names one.
    pub fn registry(&self) -> Option<Registry> {
        match self {
            ModelChoice::Folder(dir) => Registry::open(dir).ok(),
            _ => None,
        }
    }
}

/// The shipped model, from the bytes compiled into the binary.
pub fn shipped_model() -> Result<(ForecastModel, SavedConfig), ForecastError> {
    load_model_from(
        SHIPPED_CONFIG,
        SHIPPED_WEIGHTS,
        Path::new("<shipped>/config.json"),
        Path::new("<shipped>/model.safetensors"),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_pick_the_choice_and_empty_is_refused() {
        assert_eq!(
            "default".parse::<ModelChoice>().unwrap(),
            ModelChoice::Shipped
        );
        assert_eq!(
            "cv".parse::<ModelChoice>().unwrap(),
            ModelChoice::ConstantVelocity
        );
        assert_eq!(
            "models/x".parse::<ModelChoice>().unwrap(),
            ModelChoice::Folder("models/x".into())
        );
        let e = "".parse::<ModelChoice>().unwrap_err().to_string();
        assert!(e.contains("default") && e.contains("cv"), "{e}");
    }

    /// The shipped model loads, is the `small` size at the default windows, and its weights
    /// are finite (loading refuses anything else).
    #[test]
    fn the_shipped_model_is_small_at_the_default_windows() {
        let (model, saved) = shipped_model().unwrap();
        let sample = crate::SampleConfig::default();
        // The stride between training scenes is a data choice, not part of the windows.
        assert_eq!(
            crate::SampleConfig {
                stride: sample.stride,
                ..saved.sample
            },
            sample
        );
        assert_eq!(model.config, crate::ModelSize::Small.config(&sample));
        assert!(model.has_anchors().unwrap());
        assert!(
            SHIPPED_WEIGHTS.len() < 400_000,
            "{} bytes",
            SHIPPED_WEIGHTS.len()
        );
    }
}
