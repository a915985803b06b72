//! A model folder: `model.safetensors` (weights) and `config.json` (sizes, windows, training).

use std::collections::BTreeMap;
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
    /// Model folder it was distilled from ([`crate::train::distill_on`]), if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub teacher: Option<String>,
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
            teacher: None,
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

/// Largest `past_steps` or `future_steps` a saved model may have (1000 s at 10 Hz).
pub const MAX_STEPS: usize = 10_000;
/// Largest embedding width a saved model may have.
pub const MAX_D_MODEL: usize = 4096;
/// Largest number of forecast modes a saved model may have.
pub const MAX_MODES: usize = 64;
/// Largest number of temporal or of social layers a saved model may have.
pub const MAX_LAYERS: usize = 64;
/// Highest window rate a saved model may have, Hz.
pub const MAX_HZ: f64 = 1000.0;

/// Rebuilds a model from its folder. Refused, each with an error naming the file:
/// - a config whose windows differ between `model` and `sample`;
/// - a config that needs more parameters than the weights file holds (checked from the file's
///   header, before the model is built: nothing beyond the file's own size is allocated, where a
///   corrupt `past_steps` would otherwise allocate gigabytes first);
/// - config values out of range: windows of 1 to 10 000 steps, `d_model` up to 4096, 1 to 64
///   modes, up to 64 temporal and 64 social layers, rates up to 1000 Hz;
/// - weights whose names or shapes do not fit the config, or that hold NaN or infinity.
pub fn load_model(dir: &Path) -> Result<(ForecastModel, SavedConfig), ForecastError> {
    let path = dir.join(CONFIG_FILE);
    let text = std::fs::read_to_string(&path).map_err(|e| ForecastError::io(&path, e))?;
    let weights = dir.join(WEIGHTS_FILE);
    let bytes = std::fs::read(&weights).map_err(|e| ForecastError::io(&weights, e))?;
    load_model_from(&text, &bytes, &path, &weights)
}

/// [`load_model`] from the contents of the two files; `path` and `weights` name them in errors.
pub fn load_model_from(
    text: &str,
    bytes: &[u8],
    path: &Path,
    weights: &Path,
) -> Result<(ForecastModel, SavedConfig), ForecastError> {
    let path = path.to_path_buf();
    let config: SavedConfig = serde_json::from_str(text).map_err(|source| ForecastError::Json {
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
    let held = weights_header(bytes, weights)?
        .iter()
        .map(|t| t.elements)
        .fold(0u64, u64::saturating_add);
    let needed = min_parameters(&config.model);
    if needed > held {
        let m = &config.model;
        return Err(ForecastError::WeightMismatch {
            path: weights.to_path_buf(),
            problem: format!(
                "{CONFIG_FILE} (past_steps {}, future_steps {}, d_model {}, modes {}, \
                 layers {}+{}) needs at least {needed} parameters, the file holds {held}",
                m.past_steps,
                m.future_steps,
                m.d_model,
                m.modes,
                m.temporal_layers,
                m.social_layers
            ),
        });
    }
    check_ranges(&config).map_err(|problem| ForecastError::InvalidConfig { path, problem })?;
    let model = ForecastModel::new(config.model, 0, &Device::Cpu)?;
    model.params.load_buffer(bytes, weights)?;
    Ok((model, config))
}

/// The first config value no sensible model has, as a message.
fn check_ranges(config: &SavedConfig) -> Result<(), String> {
    let m = &config.model;
    let hz = config.sample.hz;
    let checks = [
        (
            (1..=MAX_STEPS).contains(&m.past_steps),
            format!("past_steps {} is not in 1..={MAX_STEPS}", m.past_steps),
        ),
        (
            (1..=MAX_STEPS).contains(&m.future_steps),
            format!("future_steps {} is not in 1..={MAX_STEPS}", m.future_steps),
        ),
        (
            (1..=MAX_D_MODEL).contains(&m.d_model),
            format!("d_model {} is not in 1..={MAX_D_MODEL}", m.d_model),
        ),
        (
            m.heads > 0 && m.d_model.is_multiple_of(m.heads),
            format!("heads {} does not divide d_model {}", m.heads, m.d_model),
        ),
        (
            (1..=MAX_MODES).contains(&m.modes),
            format!("modes {} is not in 1..={MAX_MODES}", m.modes),
        ),
        (
            m.temporal_layers <= MAX_LAYERS && m.social_layers <= MAX_LAYERS,
            format!(
                "layers {}+{} exceed {MAX_LAYERS}",
                m.temporal_layers, m.social_layers
            ),
        ),
        (
            hz.is_finite() && hz > 0.0 && hz <= MAX_HZ,
            format!("sample rate {hz} Hz is not in (0, {MAX_HZ}]"),
        ),
    ];
    match checks.into_iter().find(|(ok, _)| !ok) {
        Some((_, problem)) => Err(problem),
        None => Ok(()),
    }
}

/// A lower bound on the parameters of a model built from `m`, computed without building it: the
/// weight matrices of the time embedding, mode queries, trajectory head, anchors and every attention
/// block (biases, norms and the small input layers left out). Saturates instead of overflowing.
fn min_parameters(m: &ModelConfig) -> u64 {
    let n = |v: usize| v as u64;
    let d = n(m.d_model);
    let time = n(m.past_steps.max(1)).saturating_mul(d);
    let modes = n(m.modes).saturating_mul(d);
    // The trajectory head's hidden layer, the anchors and their embedding (the two last grow
    // with the horizon).
    let path = n(m.future_steps).saturating_mul(2);
    let traj = d
        .saturating_mul(d.saturating_mul(2))
        .saturating_add(
            path.saturating_mul(n(crate::batch::NUM_CLASSES).saturating_mul(n(m.modes))),
        )
        .saturating_add(path.saturating_mul(d));
    // Per block: q, k, v, o (d x d each) and the feed-forward d -> 2d -> d.
    let blocks = n(m.temporal_layers)
        .saturating_add(n(m.social_layers))
        .saturating_add(1)
        .saturating_mul(d.saturating_mul(d).saturating_mul(8));
    time.saturating_add(modes)
        .saturating_add(traj)
        .saturating_add(blocks)
}

/// One tensor of a safetensors header.
struct TensorHeader {
    /// Number of values.
    elements: u64,
}

/// Reads only the header of a safetensors file: its tensors and their element counts, each
/// checked against the bytes it claims, so the counts are bounded by the file's size.
fn weights_header(bytes: &[u8], path: &Path) -> Result<Vec<TensorHeader>, ForecastError> {
    #[derive(Deserialize)]
    struct Entry {
        dtype: String,
        shape: Vec<u64>,
        data_offsets: [u64; 2],
    }
    let bad = |problem: String| ForecastError::BadWeightsFile {
        path: path.to_path_buf(),
        problem,
    };
    let file_len = bytes.len() as u64;
    let len: [u8; 8] = bytes
        .get(..8)
        .and_then(|b| b.try_into().ok())
        .ok_or_else(|| bad("cannot read the header length: file shorter than 8 bytes".into()))?;
    let header_len = u64::from_le_bytes(len);
    let data_len = file_len
        .checked_sub(8)
        .and_then(|rest| rest.checked_sub(header_len))
        .ok_or_else(|| {
            bad(format!(
                "header of {header_len} bytes is longer than the file ({file_len} bytes)"
            ))
        })?;
    let header = bytes
        .get(8..8 + header_len as usize)
        .ok_or_else(|| bad("cannot read the header".into()))?;
    let entries: BTreeMap<String, serde_json::Value> =
        serde_json::from_slice(header).map_err(|e| bad(format!("header: {e}")))?;
    entries
        .into_iter()
        .filter(|(name, _)| name != "__metadata__")
        .map(|(name, value)| {
            let e: Entry = serde_json::from_value(value)
                .map_err(|err| bad(format!("header entry `{name}`: {err}")))?;
            let width = dtype_bytes(&e.dtype)
                .ok_or_else(|| bad(format!("tensor `{name}` has unknown dtype {}", e.dtype)))?;
            let elements = e
                .shape
                .iter()
                .try_fold(1u64, |acc, &dim| acc.checked_mul(dim))
                .ok_or_else(|| bad(format!("tensor `{name}` has shape {:?}", e.shape)))?;
            let [begin, end] = e.data_offsets;
            if begin > end || end > data_len || elements.checked_mul(width) != Some(end - begin) {
                return Err(bad(format!(
                    "tensor `{name}` of shape {:?} ({}) claims bytes {begin}..{end} of {data_len}",
                    e.shape, e.dtype
                )));
            }
            Ok(TensorHeader { elements })
        })
        .collect()
}

/// Bytes per value of a safetensors dtype name.
fn dtype_bytes(dtype: &str) -> Option<u64> {
    Some(match dtype {
        "BOOL" | "U8" | "I8" | "F8_E5M2" | "F8_E4M3" => 1,
        "I16" | "U16" | "F16" | "BF16" => 2,
        "I32" | "U32" | "F32" => 4,
        "I64" | "U64" | "F64" => 8,
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use std::collections::HashMap;
    use std::time::{Duration, Instant};

    use candle_core::Tensor;

    use super::*;

    fn sample() -> SampleConfig {
        SampleConfig {
            hz: 2.0,
            past_steps: 4,
            future_steps: 6,
            ..SampleConfig::default()
        }
    }

    /// A freshly initialised model saved in a new temporary folder.
    fn saved(model: ModelConfig, sample: SampleConfig) -> tempfile::TempDir {
        let dir = tempfile::tempdir().unwrap();
        let m = ForecastModel::new(model, 3, &Device::Cpu).unwrap();
        save_model(dir.path(), &m, &SavedConfig::untrained(model, sample)).unwrap();
        dir
    }

    /// Rewrites the weights file with `edit` applied to the named tensor's values.
    fn poison(dir: &Path, tensor: &str, edit: impl Fn(&mut [f32])) {
        let path = dir.join(WEIGHTS_FILE);
        let mut values: HashMap<String, Tensor> =
            candle_core::safetensors::load(&path, &Device::Cpu).unwrap();
        let t = &values[tensor];
        let mut data = t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        edit(&mut data);
        let poisoned = Tensor::from_vec(data, t.dims(), &Device::Cpu).unwrap();
        values.insert(tensor.to_string(), poisoned);
        candle_core::safetensors::save(&values, &path).unwrap();
    }

    /// Rewrites config.json through `edit` on its JSON.
    fn edit_config(dir: &Path, edit: impl Fn(&mut serde_json::Value)) {
        let path = dir.join(CONFIG_FILE);
        let mut v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        edit(&mut v);
        std::fs::write(&path, v.to_string()).unwrap();
    }

    fn load_err(dir: &Path) -> ForecastError {
        match load_model(dir) {
            Ok(_) => panic!("{} loaded", dir.display()),
            Err(e) => e,
        }
    }

    #[test]
    fn saved_model_loads_with_the_same_weights() {
        let cfg = ModelConfig::for_samples(&sample());
        let dir = saved(cfg, sample());
        let (m, saved) = load_model(dir.path()).unwrap();
        assert_eq!(saved.model, cfg);
        let fresh = ForecastModel::new(cfg, 3, &Device::Cpu).unwrap();
        for ((na, a), (nb, b)) in m.params.named().zip(fresh.params.named()) {
            assert_eq!(na, nb);
            let diff = (a.as_tensor() - b.as_tensor()).unwrap().abs().unwrap();
            let max = diff.flatten_all().unwrap().max(0).unwrap();
            assert_eq!(max.to_scalar::<f32>().unwrap(), 0.0, "{na}");
        }
    }

    #[test]
    fn nan_weights_are_refused_naming_file_and_tensor() {
        let dir = saved(ModelConfig::for_samples(&sample()), sample());
        poison(dir.path(), "decoder.att.q.weight", |v| {
            v[0] = f32::NAN;
            v[5] = f32::NAN;
            v[7] = f32::NAN;
        });
        let err = load_err(dir.path());
        match &err {
            ForecastError::NonFinite {
                path,
                tensor,
                count,
            } => {
                assert_eq!(path, &dir.path().join(WEIGHTS_FILE));
                assert_eq!(tensor, "decoder.att.q.weight");
                assert_eq!(*count, 3);
            }
            other => panic!("wrong error: {other}"),
        }
        let text = err.to_string();
        assert!(
            text.contains("model.safetensors: tensor `decoder.att.q.weight` has 3 non-finite"),
            "{text}"
        );
    }

    #[test]
    fn infinite_weights_are_refused() {
        let dir = saved(ModelConfig::for_samples(&sample()), sample());
        poison(dir.path(), "time_embedding", |v| {
            v[1] = f32::NEG_INFINITY;
        });
        let text = load_err(dir.path()).to_string();
        assert!(
            text.contains("tensor `time_embedding` has 1 non-finite"),
            "{text}"
        );
    }

    #[test]
    fn huge_past_steps_is_refused_before_allocating() {
        let dir = saved(ModelConfig::for_samples(&sample()), sample());
        edit_config(dir.path(), |v| {
            v["model"]["past_steps"] = 100_000_000.into();
            v["sample"]["past_steps"] = 100_000_000.into();
        });
        let start = Instant::now();
        let err = load_err(dir.path());
        assert!(
            start.elapsed() < Duration::from_millis(500),
            "{:?}",
            start.elapsed()
        );
        assert!(
            matches!(err, ForecastError::WeightMismatch { .. }),
            "wrong error: {err}"
        );
        let text = err.to_string();
        assert!(
            text.contains("weights do not match the model config")
                && text.contains("past_steps 100000000")
                && text.contains("model.safetensors"),
            "{text}"
        );
    }

    #[test]
    fn small_shape_mismatch_names_the_tensor() {
        let dir = saved(ModelConfig::for_samples(&sample()), sample());
        edit_config(dir.path(), |v| {
            v["model"]["past_steps"] = 5.into();
            v["sample"]["past_steps"] = 5.into();
        });
        let text = load_err(dir.path()).to_string();
        assert!(
            text.contains("time_embedding") && text.contains("[4, 32]"),
            "{text}"
        );
    }

    #[test]
    fn out_of_range_config_is_refused() {
        let cfg = ModelConfig {
            modes: MAX_MODES + 1,
            ..ModelConfig::for_samples(&sample())
        };
        let dir = saved(cfg, sample());
        let err = load_err(dir.path());
        assert!(
            matches!(err, ForecastError::InvalidConfig { .. }),
            "wrong error: {err}"
        );
        assert!(
            err.to_string().contains("modes 65 is not in 1..=64"),
            "{err}"
        );

        let dir = saved(ModelConfig::for_samples(&sample()), sample());
        edit_config(dir.path(), |v| v["sample"]["hz"] = (-2.0).into());
        let text = load_err(dir.path()).to_string();
        assert!(text.contains("sample rate -2 Hz"), "{text}");
    }

    #[test]
    fn corrupt_weights_file_is_refused_naming_it() {
        let dir = saved(ModelConfig::for_samples(&sample()), sample());
        let path = dir.path().join(WEIGHTS_FILE);
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() - 10]).unwrap();
        let err = load_err(dir.path());
        assert!(
            matches!(err, ForecastError::BadWeightsFile { .. }),
            "wrong error: {err}"
        );
        assert!(err.to_string().contains("model.safetensors"), "{err}");
        std::fs::write(&path, b"1234").unwrap();
        let text = load_err(dir.path()).to_string();
        assert!(text.contains("not a valid safetensors file"), "{text}");
    }

    #[test]
    fn parameter_lower_bound_holds_for_built_models() {
        for (d, modes, t, s, past, future) in [
            (32, 6, 1, 1, 20, 30),
            (16, 6, 1, 1, 4, 6),
            (64, 3, 2, 0, 1, 60),
            (8, 1, 0, 3, 50, 1),
        ] {
            let mut cfg = ModelConfig::for_samples(&sample());
            cfg.d_model = d;
            cfg.heads = 4.min(d);
            cfg.modes = modes;
            cfg.temporal_layers = t;
            cfg.social_layers = s;
            cfg.past_steps = past;
            cfg.future_steps = future;
            let actual = ForecastModel::new(cfg, 0, &Device::Cpu)
                .unwrap()
                .params
                .num_parameters() as u64;
            let bound = min_parameters(&cfg);
            assert!(
                bound <= actual && 2 * bound >= actual,
                "{cfg:?}: bound {bound}, actual {actual}"
            );
        }
        // Absurd sizes (a damaged config) saturate instead of overflowing (the fuzzer found
        // `d_model` = 2^64 - 1 panicking here in debug builds).
        let mut cfg = ModelConfig::for_samples(&sample());
        cfg.d_model = usize::MAX;
        cfg.modes = usize::MAX;
        assert_eq!(min_parameters(&cfg), u64::MAX);
    }
}
