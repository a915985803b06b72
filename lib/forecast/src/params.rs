//! A seeded, name-ordered parameter store. candle's `VarMap` initialises from an unseeded RNG and
//! keeps variables in hash order, so two runs differ; here every tensor is drawn from a ChaCha
//! stream in creation order and exposed sorted by name.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::Path;

use candle_core::{DType, Device, Tensor, Var};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::ForecastError;

/// Named trainable tensors plus the RNG that initialised them.
pub struct ParamStore {
    vars: BTreeMap<String, Var>,
    /// Tensors that weights written before they existed lack ([`ParamStore::optional`]).
    optional: BTreeSet<String>,
    rng: ChaCha8Rng,
    device: Device,
    frozen: bool,
}

impl ParamStore {
    /// An empty store whose initialisation is fully determined by `seed`.
    pub fn new(seed: u64, device: &Device) -> Self {
        Self {
            vars: BTreeMap::new(),
            optional: BTreeSet::new(),
            rng: ChaCha8Rng::seed_from_u64(seed),
            device: device.clone(),
            frozen: false,
        }
    }

    /// The device its tensors live on.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// A store for inference: it holds, saves and loads its variables like any other, but hands
    /// modules plain tensors sharing their storage, so a forward pass records no graph and the
    /// modules take their fused paths. Nothing built on it can be trained.
    pub fn frozen(device: &Device) -> Self {
        Self {
            frozen: true,
            ..Self::new(0, device)
        }
    }

    fn insert(
        &mut self,
        name: &str,
        data: Vec<f32>,
        shape: &[usize],
    ) -> Result<Tensor, ForecastError> {
        let var = Var::from_tensor(&Tensor::from_vec(data, shape, &self.device)?)?;
        let t = if self.frozen {
            var.as_tensor().detach()
        } else {
            var.as_tensor().clone()
        };
        self.vars.insert(name.to_string(), var);
        Ok(t)
    }

    /// A tensor drawn uniformly from `[-bound, bound]`.
    pub fn uniform(
        &mut self,
        name: &str,
        shape: &[usize],
        bound: f32,
    ) -> Result<Tensor, ForecastError> {
        let n: usize = shape.iter().product();
        let data = (0..n)
            .map(|_| self.rng.random_range(-bound..=bound))
            .collect();
        self.insert(name, data, shape)
    }

    /// A tensor filled with `value`.
    pub fn constant(
        &mut self,
        name: &str,
        shape: &[usize],
        value: f32,
    ) -> Result<Tensor, ForecastError> {
        let n: usize = shape.iter().product();
        self.insert(name, vec![value; n], shape)
    }

    /// A tensor holding `data`, added to the model after weights were first saved: restoring
    /// from weights that lack it keeps `data`, so older model files still load.
    pub fn optional(
        &mut self,
        name: &str,
        data: Vec<f32>,
        shape: &[usize],
    ) -> Result<Tensor, ForecastError> {
        self.optional.insert(name.to_string());
        self.insert(name, data, shape)
    }

    /// The variables sorted by name, for the optimiser.
    pub fn vars(&self) -> Vec<Var> {
        self.vars.values().cloned().collect()
    }

    /// (name, variable) pairs sorted by name.
    pub fn named(&self) -> impl Iterator<Item = (&String, &Var)> {
        self.vars.iter()
    }

    /// Total number of scalar parameters.
    pub fn num_parameters(&self) -> usize {
        self.vars.values().map(|v| v.as_tensor().elem_count()).sum()
    }

    /// Copies of the current values, e.g. to keep the best epoch's weights.
    pub fn snapshot(&self) -> Result<HashMap<String, Tensor>, ForecastError> {
        self.vars
            .iter()
            .map(|(k, v)| Ok((k.clone(), v.as_tensor().copy()?)))
            .collect()
    }

    /// Sets every variable from `values`, which must hold exactly the same names and shapes
    /// (an [`ParamStore::optional`] tensor may be missing: it keeps its value).
    pub fn restore(
        &self,
        values: &HashMap<String, Tensor>,
        path: &Path,
    ) -> Result<(), ForecastError> {
        let mismatch = |problem: String| ForecastError::WeightMismatch {
            path: path.to_path_buf(),
            problem,
        };
        for (name, var) in &self.vars {
            let Some(t) = values.get(name) else {
                if self.optional.contains(name) {
                    continue;
                }
                return Err(mismatch(format!("tensor {name:?} is missing")));
            };
            if t.dims() != var.as_tensor().dims() {
                return Err(mismatch(format!(
                    "tensor {name:?} has shape {:?}, the config needs {:?}",
                    t.dims(),
                    var.as_tensor().dims()
                )));
            }
            var.set(&t.to_dtype(DType::F32)?)?;
        }
        if let Some(extra) = values.keys().find(|k| !self.vars.contains_key(*k)) {
            return Err(mismatch(format!("unexpected tensor {extra:?}")));
        }
        Ok(())
    }

    /// Writes the weights as safetensors.
    pub fn save(&self, path: &Path) -> Result<(), ForecastError> {
        let map: HashMap<String, Tensor> = self
            .vars
            .iter()
            .map(|(k, v)| (k.clone(), v.as_tensor().clone()))
            .collect();
        candle_core::safetensors::save(&map, path)?;
        Ok(())
    }

    /// Reads the bytes of a safetensors file into this store; `path` names it in errors. Names and shapes must match, and every value
    /// must be finite: a tensor holding NaN or infinity is refused ([`ForecastError::NonFinite`],
    /// naming the first such tensor in name order), since it would only forecast NaN.
    pub fn load_buffer(&self, bytes: &[u8], path: &Path) -> Result<(), ForecastError> {
        let values = candle_core::safetensors::load_buffer(bytes, &self.device).map_err(|e| {
            ForecastError::BadWeightsFile {
                path: path.to_path_buf(),
                problem: e.to_string(),
            }
        })?;
        let mut names: Vec<&String> = values.keys().collect();
        names.sort();
        for name in names {
            let count = non_finite_count(&values[name])?;
            if count > 0 {
                return Err(ForecastError::NonFinite {
                    path: path.to_path_buf(),
                    tensor: name.clone(),
                    count,
                });
            }
        }
        self.restore(&values, path)
    }
}

/// Number of NaN or infinite values in `t` (as f32, the dtype the store holds).
fn non_finite_count(t: &Tensor) -> Result<usize, ForecastError> {
    let values = t.to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>()?;
    Ok(values.iter().filter(|v| !v.is_finite()).count())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_values_and_name_order() {
        let dev = Device::Cpu;
        let mut a = ParamStore::new(7, &dev);
        let mut b = ParamStore::new(7, &dev);
        let mut c = ParamStore::new(8, &dev);
        for s in [&mut a, &mut b, &mut c] {
            s.uniform("z.w", &[3, 2], 0.5).unwrap();
            s.uniform("a.w", &[4], 0.5).unwrap();
        }
        let names: Vec<&String> = a.named().map(|(k, _)| k).collect();
        assert_eq!(names, vec!["a.w", "z.w"]);
        let va = a.vars()[1]
            .as_tensor()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        let vb = b.vars()[1]
            .as_tensor()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        let vc = c.vars()[1]
            .as_tensor()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        assert_eq!(va, vb);
        assert_ne!(va, vc);
        assert!(va.iter().all(|v| v.abs() <= 0.5));
    }
}
