//! The forecaster: a small transformer of the AutoBot/Wayformer family.
//!
//! per-step MLP -> attention over time per agent -> attention across agents with pair-pose terms
//! -> K mode queries (learned, plus an embedding of the class's anchor paths) cross-attending to
//! the agent's context -> K trajectories + K logits. Mode k's trajectory is the constant-velocity
//! extrapolation plus the class's anchor k ([`crate::anchors`]) plus a learned correction, in the
//! agent's own frame.

use std::path::Path;

use candle_core::{Device, Tensor};
use serde::{Deserialize, Serialize};

use ppt_geometry::ObjectClass;

use crate::anchors::Anchors;
use crate::batch::{Batch, NUM_CLASSES, PAIR_FEATURES, POS_SCALE, STEP_INPUT};
use crate::nn::{
    log_softmax, softmax, Attention, LayerNorm, Linear, Mlp, PairAttention, PairTerms,
};
use crate::params::ParamStore;
use crate::plausible::limits;
use crate::{ForecastError, SampleConfig};

type Result<T> = std::result::Result<T, ForecastError>;

/// Sizes of the network. Saved beside the weights; loading checks they agree.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ModelConfig {
    /// Embedding width.
    pub d_model: usize,
    /// Attention heads (must divide `d_model`).
    pub heads: usize,
    /// Number of forecast modes K.
    pub modes: usize,
    /// Self-attention layers over time.
    pub temporal_layers: usize,
    /// Attention layers across agents.
    pub social_layers: usize,
    /// Past steps the time embedding covers.
    pub past_steps: usize,
    /// Future steps the decoder emits.
    pub future_steps: usize,
}

/// Embedding width of [`ModelConfig::for_samples`] (the `small` size).
pub const DEFAULT_D_MODEL: usize = 32;

/// Named model sizes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ModelSize {
    /// The live forecaster: width 32, one temporal and one social layer (about 40 k parameters
    /// at 2 s / 3 s, 10 Hz), sized for the node's latency budget.
    Small,
    /// For offline pretraining (AutoBot-sized, about 1.4 M parameters): width 160, three
    /// temporal and two social layers.
    Base,
    /// Width 256, four temporal and four social layers (5.5 M parameters at 2 s / 3 s, 10 Hz).
    Large,
}

impl std::str::FromStr for ModelSize {
    type Err = ForecastError;

    fn from_str(s: &str) -> Result<Self> {
        Self::ALL
            .into_iter()
            .find(|size| size.name() == s)
            .ok_or_else(|| {
                ForecastError::Data(format!(
                    "unknown model size {s:?} (known: small, base, large)"
                ))
            })
    }
}

impl ModelSize {
    /// Every size, smallest first.
    pub const ALL: [ModelSize; 3] = [ModelSize::Small, ModelSize::Base, ModelSize::Large];

    /// Its name on the command line and in configs.
    pub fn name(self) -> &'static str {
        match self {
            ModelSize::Small => "small",
            ModelSize::Base => "base",
            ModelSize::Large => "large",
        }
    }

    /// The network sizes of this size for the windows of `sample`.
    pub fn config(self, sample: &SampleConfig) -> ModelConfig {
        let (d_model, heads, temporal_layers, social_layers) = match self {
            ModelSize::Small => (DEFAULT_D_MODEL, 4, 1, 1),
            ModelSize::Base => (160, 8, 3, 2),
            ModelSize::Large => (256, 8, 4, 4),
        };
        ModelConfig {
            d_model,
            heads,
            modes: 6,
            temporal_layers,
            social_layers,
            past_steps: sample.past_steps,
            future_steps: sample.future_steps,
        }
    }
}

impl ModelConfig {
    /// The `small` sizes for the window lengths of `sample`. The width, 32, is sized for the
    /// live forecaster node: trained on the KITTI pseudo-labels at 10 Hz for 8 epochs it reaches
    /// val minADE6 1.241 m against 1.201 m at width 64, at half the inference cost, which keeps
    /// `ppt bench pipeline`'s end-to-end p99 at 100 objects under its 25 ms target (15-21 ms
    /// over seven runs, where width 64 gave 24-29 ms).
    pub fn for_samples(sample: &SampleConfig) -> Self {
        ModelSize::Small.config(sample)
    }
}

/// Degree of the Bezier curve of a mode's learned correction (fewer for shorter horizons). A free
/// correction per step (degree 12 at 12 steps) gave 2% of the pedestrian modes beyond their
/// bounds and no better accuracy (docs/forecaster.md).
const CURVE_DEGREE: usize = 5;

pub(crate) fn curve_degree(future_steps: usize) -> usize {
    CURVE_DEGREE.min(future_steps).max(1)
}

/// `[n, F]` Bernstein polynomials of degree `n` at `s = k / F`, `k = 1..=F`, without the first
/// (control point 0 is the agent's position, where the correction is zero).
pub(crate) fn bernstein_basis(n: usize, future_steps: usize) -> Vec<f32> {
    let choose = |n: usize, j: usize| -> f64 {
        (0..j).fold(1.0, |acc, i| acc * (n - i) as f64 / (i + 1) as f64)
    };
    let mut out = Vec::with_capacity(n * future_steps);
    for j in 1..=n {
        for k in 1..=future_steps {
            let s = k as f64 / future_steps as f64;
            let v = choose(n, j) * s.powi(j as i32) * (1.0 - s).powi((n - j) as i32);
            out.push(v as f32);
        }
    }
    out
}

/// Name of the (not trained) anchor tensor among the parameters.
pub const ANCHORS: &str = "anchors";
/// Name of the (not trained) `[NUM_CLASSES, NUM_CLASSES]` class map among the parameters: row
/// c is the one-hot of the class the network is given for class c, set with the anchors
/// ([`crate::anchors::Anchors::own_class`]); the identity in a new model and in models saved before
/// it existed.
pub const CLASS_INPUT: &str = "class_input";

/// Whether the parameter `name` is trained: all are but the anchors and the class map, which
/// [`ForecastModel::set_anchors`] sets from data.
pub fn is_trained(name: &str) -> bool {
    name != ANCHORS && name != CLASS_INPUT
}
/// Weight of the penalty on modes beyond their class's speed and acceleration bounds. At 10 it
/// dominated the loss on noisy pseudo-labels and cost accuracy (pedestrian minADE6 0.484 against
/// 0.457 m at 1, docs/forecaster.md) for no fewer implausible modes.
const PLAUSIBILITY_WEIGHT: f64 = 1.0;

/// The class map ([`CLASS_INPUT`]) that gives each class marked in `own_class` as itself and
/// every other as unknown. `[NUM_CLASSES, NUM_CLASSES]` flattened.
fn class_map(own_class: &[bool; NUM_CLASSES]) -> Vec<f32> {
    let unknown = ObjectClass::Unknown.label() as usize;
    let mut map = vec![0f32; NUM_CLASSES * NUM_CLASSES];
    for (c, own) in own_class.iter().enumerate() {
        let to = if *own { c } else { unknown };
        if let Some(v) = map.get_mut(c * NUM_CLASSES + to) {
            *v = 1.0;
        }
    }
    map
}

/// Per agent `[B * A]`, 1 / its class's speed and acceleration bounds ([`crate::plausible`])
/// for targets, 0 for agents not scored (which the penalty leaves out).
fn inverse_bounds(batch: &Batch) -> (Vec<f32>, Vec<f32>) {
    let n = batch.num_scenes * batch.num_agents;
    let (mut inv_speed, mut inv_acc) = (vec![0f32; n], vec![0f32; n]);
    for (idx, is_target) in batch.target_host.iter().enumerate() {
        if !is_target {
            continue;
        }
        let c = batch.class_host.get(idx).copied().unwrap_or(0);
        let lim = limits(
            ppt_geometry::ObjectClass::from_label(c).unwrap_or(ppt_geometry::ObjectClass::Unknown),
        );
        if let (Some(s), Some(ac)) = (inv_speed.get_mut(idx), inv_acc.get_mut(idx)) {
            *s = (1.0 / lim.speed) as f32;
            *ac = (1.0 / lim.acceleration) as f32;
        }
    }
    (inv_speed, inv_acc)
}

/// Pre-norm residual block: attention then feed-forward.
struct Block<A> {
    ln1: LayerNorm,
    /// Separate normalisation of keys/values, for cross-attention only.
    ln_kv: Option<LayerNorm>,
    att: A,
    ln2: LayerNorm,
    ffn: Mlp,
}

impl<A> Block<A> {
    fn parts(p: &mut ParamStore, name: &str, d: usize, att: A, cross: bool) -> Result<Self> {
        Ok(Self {
            ln1: LayerNorm::new(p, &format!("{name}.ln1"), d)?,
            ln_kv: if cross {
                Some(LayerNorm::new(p, &format!("{name}.ln_kv"), d)?)
            } else {
                None
            },
            att,
            ln2: LayerNorm::new(p, &format!("{name}.ln2"), d)?,
            ffn: Mlp::new(p, &format!("{name}.ffn"), d, 2 * d, d)?,
        })
    }

    fn feed_forward(&self, x: Tensor) -> Result<Tensor> {
        let y = self.ffn.forward(&self.ln2.forward(&x)?)?;
        Ok((x + y)?)
    }
}

/// Model outputs for a batch.
pub struct ModelOutput {
    /// `[B, A, K, F, 2]` trajectories in metres, each agent's own frame.
    pub traj: Tensor,
    /// `[B, A, K]` mode logits.
    pub logits: Tensor,
}

/// The network and its parameters.
pub struct ForecastModel {
    /// Sizes it was built with.
    pub config: ModelConfig,
    /// Its parameters (seeded, name-ordered).
    pub params: ParamStore,
    input: Mlp,
    time: Tensor,
    class: Linear,
    temporal: Vec<Block<Attention>>,
    pair: Mlp,
    social: Vec<Block<PairAttention>>,
    mode_queries: Tensor,
    anchors: Tensor,
    class_input: Tensor,
    anchor_embedding: Linear,
    decoder: Block<Attention>,
    traj_head: Mlp,
    /// `[n, F]` Bernstein basis: row j is control point j+1's weight at each future step.
    basis: Tensor,
    logit_head: Linear,
}

impl ForecastModel {
    /// Builds a freshly initialised model; the same seed gives the same weights.
    pub fn new(config: ModelConfig, seed: u64, device: &Device) -> Result<Self> {
        Self::build(config, ParamStore::new(seed, device))
    }

    /// The same network with the same weights, for inference only: its forward pass records no
    /// graph and runs the fused kernels (same outputs, several times faster on CPU).
    pub fn frozen(&self) -> Result<Self> {
        let model = Self::build(self.config, ParamStore::frozen(self.params.device()))?;
        model
            .params
            .restore(&self.params.snapshot()?, Path::new("(in memory)"))?;
        Ok(model)
    }

    /// Creates the modules' parameters in `p`, in a fixed order.
    fn build(config: ModelConfig, mut p: ParamStore) -> Result<Self> {
        if config.heads == 0 || !config.d_model.is_multiple_of(config.heads) || config.modes == 0 {
            return Err(ForecastError::Data(format!(
                "invalid model config {config:?}: heads must divide d_model and modes > 0"
            )));
        }
        let d = config.d_model;
        let input = Mlp::new(&mut p, "input", STEP_INPUT, d, d)?;
        let time = p.uniform("time_embedding", &[config.past_steps.max(1), d], 0.1)?;
        let class = Linear::new(&mut p, "class_embedding", NUM_CLASSES, d)?;
        let temporal = (0..config.temporal_layers)
            .map(|i| {
                let att = Attention::new(&mut p, &format!("temporal{i}.att"), d, config.heads)?;
                Block::parts(&mut p, &format!("temporal{i}"), d, att, false)
            })
            .collect::<Result<Vec<_>>>()?;
        let pair = Mlp::new(
            &mut p,
            "pair",
            PAIR_FEATURES,
            d,
            2 * d * config.social_layers.max(1),
        )?;
        let social = (0..config.social_layers)
            .map(|i| {
                let att = PairAttention::new(&mut p, &format!("social{i}.att"), d, config.heads)?;
                Block::parts(&mut p, &format!("social{i}"), d, att, false)
            })
            .collect::<Result<Vec<_>>>()?;
        let mode_queries = p.uniform("mode_queries", &[config.modes, d], 1.0)?;
        let path = config.future_steps * 2;
        let anchors = p.constant(ANCHORS, &[NUM_CLASSES, config.modes * path], 0.0)?;
        let class_input = p.optional(
            CLASS_INPUT,
            class_map(&[true; NUM_CLASSES]),
            &[NUM_CLASSES, NUM_CLASSES],
        )?;
        let anchor_embedding = Linear::new(&mut p, "anchor_embedding", path, d)?;
        let dec_att = Attention::new(&mut p, "decoder.att", d, config.heads)?;
        let decoder = Block::parts(&mut p, "decoder", d, dec_att, true)?;
        let degree = curve_degree(config.future_steps);
        let traj_head = Mlp::new(&mut p, "traj_head", d, 2 * d, degree * 2)?;
        let basis = Tensor::from_vec(
            bernstein_basis(degree, config.future_steps),
            (degree, config.future_steps),
            p.device(),
        )?;
        let logit_head = Linear::new(&mut p, "logit_head", d, 1)?;
        Ok(Self {
            config,
            params: p,
            input,
            time,
            class,
            temporal,
            pair,
            social,
            mode_queries,
            anchors,
            class_input,
            anchor_embedding,
            decoder,
            traj_head,
            basis,
            logit_head,
        })
    }

    /// Runs the network on a batch.
    pub fn forward(&self, batch: &Batch) -> Result<ModelOutput> {
        let (b, a) = (batch.num_scenes, batch.num_agents);
        let (d, k, f) = (
            self.config.d_model,
            self.config.modes,
            self.config.future_steps,
        );
        let p = self.config.past_steps.max(1);
        // The class the network is given (unknown for a class without anchors of its own).
        let class = batch
            .class
            .reshape((b * a, NUM_CLASSES))?
            .matmul(&self.class_input.detach())?;
        // Per-step encoding plus time and class embeddings.
        let x = self.input.forward(&batch.past)?; // [B, A, P, d]
        let x = x.broadcast_add(&self.time)?;
        let cls = self
            .class
            .forward(&class.reshape((b, a, NUM_CLASSES))?)?
            .unsqueeze(2)?; // [B, A, 1, d]
        let mut x = x.broadcast_add(&cls)?.reshape((b * a, p, d))?;
        for blk in &self.temporal {
            let n = blk.ln1.forward(&x)?;
            x = (&x + blk.att.forward(&n, &n, &batch.past_bias)?)?;
            x = blk.feed_forward(x)?;
        }
        // Agent embedding: the token at t0 (always observed).
        let mut h = x.narrow(1, p - 1, 1)?.reshape((b, a, d))?;
        let z = self.pair.hidden(&batch.pairs)?; // [B, A, A, d]
        for (i, blk) in self.social.iter().enumerate() {
            let (wk, _) = self.pair.output_columns(2 * d * i, d)?;
            let (wv, bv) = self.pair.output_columns(2 * d * i + d, d)?;
            let terms = PairTerms { z: &z, wk, wv, bv };
            let n = blk.ln1.forward(&h)?;
            h = (&h + blk.att.forward(&n, &terms, &batch.pair_bias)?)?;
            h = blk.feed_forward(h)?;
        }
        // Mode queries attend to the agent's temporal tokens and its social embedding.
        let h_flat = h.reshape((b * a, 1, d))?;
        let ctx = Tensor::cat(&[&x, &h_flat], 1)?; // [B*A, P+1, d]
        let dev = batch.past.device();
        let ctx_bias = Tensor::cat(
            &[
                &batch.past_bias,
                &Tensor::zeros((b * a, 1, 1), candle_core::DType::F32, dev)?,
            ],
            2,
        )?;
        // Each agent's class anchors, [B*A, K, F*2] metres, and their embeddings, computed per
        // class ([NUM_CLASSES, K, d]) and picked by the class one-hot.
        let anchors = self.anchors.detach();
        let anchor = class.matmul(&anchors)?.reshape((b * a, k, f * 2))?;
        let per_class = self
            .anchor_embedding
            .forward(&(anchors.reshape((NUM_CLASSES, k, f * 2))? / f64::from(POS_SCALE))?)?
            .reshape((NUM_CLASSES, k * d))?;
        let anchor_emb = class.matmul(&per_class)?.reshape((b * a, k, d))?;
        let mut q = self
            .mode_queries
            .unsqueeze(0)?
            .broadcast_add(&h_flat)?
            .add(&anchor_emb)?; // [B*A, K, d]
        let n = self.decoder.ln1.forward(&q)?;
        let kv = match &self.decoder.ln_kv {
            Some(ln) => ln.forward(&ctx)?,
            None => ctx,
        };
        q = (&q + self.decoder.att.forward(&n, &kv, &ctx_bias)?)?;
        q = self.decoder.feed_forward(q)?;
        // The correction is a Bezier curve from the agent's position: smooth by construction.
        let n = self.basis.dim(0)?;
        let control = (self.traj_head.forward(&q)? * f64::from(POS_SCALE))?
            .reshape((b * a * k, n, 2))?
            .transpose(1, 2)?
            .contiguous()?
            .reshape((b * a * k * 2, n))?;
        let residual = control
            .matmul(&self.basis)?
            .reshape((b * a * k, 2, f))?
            .transpose(1, 2)?
            .contiguous()?
            .reshape((b, a, k, f, 2))?;
        let traj = (residual + anchor.reshape((b, a, k, f, 2))?)?
            .broadcast_add(&batch.cv.unsqueeze(2)?)?;
        let logits = self.logit_head.forward(&q)?.reshape((b, a, k))?;
        Ok(ModelOutput { traj, logits })
    }

    /// The variables the optimiser updates: every parameter but the anchors and the class map,
    /// which [`ForecastModel::set_anchors`] sets from data.
    pub fn trainable_vars(&self) -> Vec<candle_core::Var> {
        self.params
            .named()
            .filter(|(name, _)| is_trained(name))
            .map(|(_, v)| v.clone())
            .collect()
    }

    /// The anchors and the classes given as themselves (read back from the class map).
    pub fn anchors(&self) -> Result<Anchors> {
        let values = self.anchors.flatten_all()?.to_vec1::<f32>()?;
        let map = self.class_input.flatten_all()?.to_vec1::<f32>()?;
        let mut own_class = [false; NUM_CLASSES];
        for (c, f) in own_class.iter_mut().enumerate() {
            *f = map.get(c * NUM_CLASSES + c).is_some_and(|v| *v > 0.5);
        }
        Ok(Anchors { values, own_class })
    }

    /// Whether anchors were set (a new model has none: all zero).
    pub fn has_anchors(&self) -> Result<bool> {
        Ok(self.anchors()?.values.iter().any(|v| *v != 0.0))
    }

    /// Sets the anchors (as [`crate::anchors::fit_anchors`] returns them) and the class map:
    /// a class not marked [`Anchors::own_class`] is given to the network as unknown.
    pub fn set_anchors(&self, anchors: &Anchors) -> Result<()> {
        self.set_constant(ANCHORS, &anchors.values)?;
        self.set_constant(CLASS_INPUT, &class_map(&anchors.own_class))
    }

    /// Sets the untrained tensor `name` to `values` (its shape, all finite).
    fn set_constant(&self, name: &str, values: &[f32]) -> Result<()> {
        let var = self
            .params
            .named()
            .find(|(n, _)| n.as_str() == name)
            .map(|(_, v)| v.clone())
            .ok_or_else(|| ForecastError::Data(format!("model has no tensor {name:?}")))?;
        let shape = var.as_tensor().shape().clone();
        if values.len() != shape.elem_count() || values.iter().any(|v| !v.is_finite()) {
            return Err(ForecastError::Data(format!(
                "{name}: {} values for shape {shape:?}, or not all finite",
                values.len()
            )));
        }
        var.set(&Tensor::from_slice(
            values,
            shape,
            var.as_tensor().device(),
        )?)?;
        Ok(())
    }

    /// The mode whose prediction is nearest to each target's truth (summed distance over the
    /// steps), `[B * A]` (`None` for non-targets).
    pub fn winners(&self, batch: &Batch, traj: &Tensor) -> Result<Vec<Option<usize>>> {
        let (k, f) = (self.config.modes, self.config.future_steps);
        let traj_host = traj.flatten_all()?.to_vec1::<f32>()?;
        Ok(batch
            .target_host
            .iter()
            .enumerate()
            .map(|(idx, is_target)| {
                if !is_target {
                    return None;
                }
                let gt = batch
                    .future_host
                    .get(idx * f * 2..(idx + 1) * f * 2)
                    .unwrap_or_default();
                (0..k)
                    .map(|m| {
                        let o = (idx * k + m) * f * 2;
                        let pred = traj_host.get(o..o + f * 2).unwrap_or_default();
                        let err: f32 = pred
                            .chunks(2)
                            .zip(gt.chunks(2))
                            .map(|(p, g)| {
                                let at = |v: &[f32], i: usize| v.get(i).copied().unwrap_or(0.0);
                                (at(p, 0) - at(g, 0)).hypot(at(p, 1) - at(g, 1))
                            })
                            .sum();
                        (m, err)
                    })
                    .min_by(|x, y| x.1.total_cmp(&y.1).then(x.0.cmp(&y.0)))
                    .map(|(m, _)| m)
            })
            .collect())
    }

    /// The training loss, averaged over targets: winner-takes-all Smooth-L1 regression of the
    /// mode nearest to the truth ([`ForecastModel::winners`]), cross-entropy pushing the
    /// probabilities towards that mode, and a penalty on every mode of every target for speed and acceleration
    /// beyond its class's bounds ([`crate::plausible`]); the regression and the penalty are one
    /// kernel ([`crate::fused`]). Returns the loss and the number of targets.
    pub fn loss(&self, batch: &Batch, out: &ModelOutput) -> Result<(Tensor, usize)> {
        let (b, a) = (batch.num_scenes, batch.num_agents);
        let k = self.config.modes;
        let assigned = self.winners(batch, &out.traj)?;
        let mut winner = vec![0f32; b * a * k];
        let mut targets = 0usize;
        for (idx, m) in assigned.iter().enumerate() {
            if let Some(m) = m {
                targets += 1;
                if let Some(w) = winner.get_mut(idx * k + m) {
                    *w = 1.0;
                }
            }
        }
        if targets == 0 {
            return Err(ForecastError::Data(
                "batch has no forecasting target".into(),
            ));
        }
        let dev = out.traj.device();
        let w = Tensor::from_vec(winner.clone(), (b, a, k), dev)?;
        let ce = (log_softmax(&out.logits)? * &w)?.sum_all()?.neg()?;
        let (inv_speed, inv_acc) = inverse_bounds(batch);
        let trajectory = crate::fused::trajectory_loss(
            &out.traj,
            crate::fused::TrajectoryLoss {
                future: batch.future_host.clone(),
                winner,
                inv_speed,
                inv_acc,
                dt: batch.dt.max(1e-6) as f32,
                weight: PLAUSIBILITY_WEIGHT as f32,
                modes: k,
                steps: self.config.future_steps,
            },
        )?;
        let loss = ((trajectory + ce)? / targets as f64)?;
        Ok((loss, targets))
    }

    /// The distillation loss of this model's output `out` against a teacher's output on the
    /// same batch, per target: the cross-entropy of this model's mode probabilities to the
    /// teacher's, plus the mean absolute distance (x and y summed, averaged over the steps) of
    /// each of its paths to the teacher's path of the same mode, weighted by the teacher's
    /// probability of that mode. Modes correspond only between models with the same anchors
    /// ([`crate::train::distill_on`] gives the student the teacher's).
    pub fn distillation_loss(
        &self,
        batch: &Batch,
        out: &ModelOutput,
        teacher: &ModelOutput,
    ) -> Result<Tensor> {
        let (b, a) = (batch.num_scenes, batch.num_agents);
        let targets = batch.target_host.iter().filter(|t| **t).count();
        if targets == 0 {
            return Err(ForecastError::Data(
                "batch has no forecasting target".into(),
            ));
        }
        if out.traj.dims() != teacher.traj.dims() {
            return Err(ForecastError::Data(format!(
                "the teacher's forecasts {:?} are not shaped as the student's {:?}",
                teacher.traj.dims(),
                out.traj.dims()
            )));
        }
        let dev = out.traj.device();
        let mask: Vec<f32> = batch
            .target_host
            .iter()
            .map(|t| if *t { 1.0 } else { 0.0 })
            .collect();
        let mask = Tensor::from_vec(mask, (b, a, 1), dev)?;
        // [B, A, K]: the teacher's mode probabilities on targets, zero elsewhere.
        let w = softmax(&teacher.logits.detach())?
            .detach()
            .broadcast_mul(&mask)?;
        let ce = (log_softmax(&out.logits)? * &w)?.sum_all()?.neg()?;
        let gap = (&out.traj - teacher.traj.detach())?
            .abs()?
            .sum(4)?
            .mean(3)?;
        let paths = (gap * &w)?.sum_all()?;
        Ok(((ce + paths)? / targets as f64)?)
    }

    /// Mode probabilities `[B, A, K]` from the logits.
    pub fn probabilities(out: &ModelOutput) -> Result<Tensor> {
        softmax(&out.logits)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{build_scenes, tests::straight_track};
    use candle_core::backprop::GradStore;
    use ppt_dataset::TrajectoryTable;

    pub(crate) fn tiny_setup() -> (SampleConfig, Vec<crate::Scene>) {
        let cfg = SampleConfig {
            past_steps: 4,
            future_steps: 3,
            ..Default::default()
        };
        let mut curving = straight_track(3, 12, 0.0, 4.0, 2.0, 0.0);
        for (i, s) in curving.states.iter_mut().enumerate() {
            s.y += 0.05 * (i * i) as f64;
        }
        let table = TrajectoryTable {
            tracks: vec![
                straight_track(1, 12, 0.0, 0.0, 3.0, 0.0),
                straight_track(2, 12, 10.0, 0.0, 0.0, 1.0),
                curving,
            ],
        };
        (cfg, build_scenes(&table, &cfg))
    }

    #[test]
    fn every_parameter_receives_a_gradient() {
        let (cfg, scenes) = tiny_setup();
        let model = ForecastModel::new(
            ModelConfig {
                temporal_layers: 1,
                social_layers: 2,
                ..ModelConfig::for_samples(&cfg)
            },
            1,
            &Device::Cpu,
        )
        .unwrap();
        // Anchors fitted as training fits them, so the anchor embedding has an input.
        let anchors = crate::anchors::fit_anchors(&scenes, &cfg, model.config.modes, 0);
        assert!(anchors.values.iter().any(|v| *v != 0.0));
        model.set_anchors(&anchors).unwrap();
        let refs: Vec<&crate::Scene> = scenes.iter().take(3).collect();
        let batch = Batch::new(&refs, &cfg, &Device::Cpu).unwrap();
        let out = model.forward(&batch).unwrap();
        assert_eq!(out.traj.dims(), &[3, 3, 6, 3, 2]);
        let (loss, n) = model.loss(&batch, &out).unwrap();
        assert!(n >= 3);
        every_trainable_parameter_learns(&model, &loss.backward().unwrap());
    }

    /// Every parameter but the anchors and the class map has a finite, non-zero gradient.
    fn every_trainable_parameter_learns(model: &ForecastModel, grads: &GradStore) {
        for (name, var) in model.params.named().filter(|(n, _)| is_trained(n)) {
            let g = grads
                .get(var.as_tensor())
                .unwrap_or_else(|| panic!("{name} has no gradient"));
            let norm = g
                .sqr()
                .unwrap()
                .sum_all()
                .unwrap()
                .to_scalar::<f32>()
                .unwrap();
            assert!(
                norm > 0.0 && norm.is_finite(),
                "{name}: gradient norm {norm}"
            );
        }
    }

    /// Anchors fitted on many cars and a few trucks: cars keep their own, trucks (and every
    /// class without targets) are given to the network as unknown, so a truck's forecast is
    /// exactly that of the same agent marked unknown; with trucks given as themselves (the
    /// identity map of a model saved before the map) it is not. The map reads back, travels
    /// with the weights, and a weights file without it loads as the identity.
    #[test]
    fn a_class_without_anchors_of_its_own_is_forecast_as_unknown() {
        let cfg = SampleConfig {
            past_steps: 4,
            future_steps: 3,
            ..Default::default()
        };
        let mut tracks: Vec<_> = (0..12)
            .map(|i| straight_track(i, 12, 0.0, 6.0 * i as f64, 2.0 + 0.3 * i as f64, 0.0))
            .collect();
        let mut truck = straight_track(99, 12, 5.0, -8.0, 1.0, 0.5);
        truck.class = ObjectClass::Truck;
        tracks.push(truck);
        let scenes = build_scenes(&TrajectoryTable { tracks }, &cfg);
        let anchors = crate::anchors::fit_anchors(&scenes, &cfg, 6, 0);
        let car = ObjectClass::Car.label() as usize;
        let truck = ObjectClass::Truck.label() as usize;
        assert!(anchors.own_class[car] && !anchors.own_class[truck]);
        assert!(anchors.own_class[ObjectClass::Unknown.label() as usize]);
        assert!(anchors.as_unknown().contains(&ObjectClass::Truck));
        assert!(!anchors.as_unknown().contains(&ObjectClass::Car));
        assert!(!anchors.as_unknown().contains(&ObjectClass::Unknown));

        let model = ForecastModel::new(ModelConfig::for_samples(&cfg), 3, &Device::Cpu).unwrap();
        let scene = scenes
            .iter()
            .find(|s| s.agents.iter().any(|a| a.class == ObjectClass::Truck))
            .expect("a scene with the truck")
            .clone();
        let mut unknown = scene.clone();
        for a in &mut unknown.agents {
            if a.class == ObjectClass::Truck {
                a.class = ObjectClass::Unknown;
            }
        }
        let traj = |m: &ForecastModel, s: &crate::Scene| -> Vec<f32> {
            let batch = Batch::new(&[s], &cfg, &Device::Cpu).unwrap();
            let out = m.forward(&batch).unwrap();
            out.traj.flatten_all().unwrap().to_vec1::<f32>().unwrap()
        };
        // Given as itself (identity map), a truck is not an unknown agent.
        let mut as_itself = anchors.clone();
        as_itself.own_class = [true; NUM_CLASSES];
        model.set_anchors(&as_itself).unwrap();
        assert_ne!(traj(&model, &scene), traj(&model, &unknown));
        model.set_anchors(&anchors).unwrap();
        assert_eq!(model.anchors().unwrap(), anchors);
        assert_eq!(traj(&model, &scene), traj(&model, &unknown));
        // The frozen (fused) model applies the same map.
        let frozen = model.frozen().unwrap();
        let (a, b) = (traj(&frozen, &scene), traj(&model, &scene));
        assert!(a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-4));

        // Saved and loaded, the map comes back; without its tensor, a file loads as identity.
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("w.safetensors");
        model.params.save(&path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let loaded = ForecastModel::new(model.config, 0, &Device::Cpu).unwrap();
        loaded.params.load_buffer(&bytes, &path).unwrap();
        assert_eq!(loaded.anchors().unwrap(), anchors);
        let mut old: std::collections::HashMap<String, Tensor> = model.params.snapshot().unwrap();
        old.remove(CLASS_INPUT);
        candle_core::safetensors::save(&old, &path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let loaded = ForecastModel::new(model.config, 0, &Device::Cpu).unwrap();
        loaded.params.load_buffer(&bytes, &path).unwrap();
        assert_eq!(loaded.anchors().unwrap().own_class, [true; NUM_CLASSES]);
        assert_eq!(loaded.anchors().unwrap().values, anchors.values);
        // Any other tensor missing is still refused.
        old.remove(ANCHORS);
        candle_core::safetensors::save(&old, &path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let err = loaded.params.load_buffer(&bytes, &path).unwrap_err();
        assert!(err.to_string().contains("\"anchors\" is missing"), "{err}");
    }

    /// The distillation loss against a plain reference on the host: cross-entropy to the
    /// teacher's probabilities plus their weighting of the mean absolute path gaps, per target;
    /// against itself only the entropy is left. Every parameter learns from it.
    #[test]
    fn distillation_loss_matches_its_reference_and_reaches_every_parameter() {
        let (cfg, scenes) = tiny_setup();
        let config = ModelConfig {
            temporal_layers: 1,
            social_layers: 2,
            ..ModelConfig::for_samples(&cfg)
        };
        let student = ForecastModel::new(config, 1, &Device::Cpu).unwrap();
        let teacher = ForecastModel::new(config, 2, &Device::Cpu).unwrap();
        let anchors = crate::anchors::fit_anchors(&scenes, &cfg, config.modes, 0);
        student.set_anchors(&anchors).unwrap();
        teacher.set_anchors(&anchors).unwrap();
        // Scenes of different sizes, so that padding agents must be left out.
        let refs: Vec<&crate::Scene> = scenes.iter().take(5).collect();
        let batch = Batch::new(&refs, &cfg, &Device::Cpu).unwrap();
        let (s, t) = (
            student.forward(&batch).unwrap(),
            teacher.forward(&batch).unwrap(),
        );
        let host = |x: &Tensor| x.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let (k, f) = (config.modes, config.future_steps);
        let reference = |s: &ModelOutput, t: &ModelOutput| -> f64 {
            let (sl, tl, sp, tp) = (
                host(&s.logits),
                host(&t.logits),
                host(&s.traj),
                host(&t.traj),
            );
            let (mut total, mut n) = (0f64, 0usize);
            for (i, _) in batch.target_host.iter().enumerate().filter(|(_, t)| **t) {
                n += 1;
                let probs = |l: &[f32]| -> Vec<f64> {
                    let top = l.iter().fold(f32::MIN, |m, v| m.max(*v));
                    let e: Vec<f64> = l.iter().map(|v| f64::from(v - top).exp()).collect();
                    let z: f64 = e.iter().sum();
                    e.iter().map(|v| v / z).collect()
                };
                let (ps, pt) = (probs(&sl[i * k..][..k]), probs(&tl[i * k..][..k]));
                for m in 0..k {
                    let base = (i * k + m) * f * 2;
                    let gap: f64 = (0..f * 2)
                        .map(|j| f64::from((sp[base + j] - tp[base + j]).abs()))
                        .sum::<f64>()
                        / f as f64;
                    total += pt[m] * (gap - ps[m].ln());
                }
            }
            total / n as f64
        };
        let scalar = |x: &Tensor| f64::from(x.to_scalar::<f32>().unwrap());
        let loss = student.distillation_loss(&batch, &s, &t).unwrap();
        let want = reference(&s, &t);
        assert!(
            (scalar(&loss) - want).abs() < 1e-4 * want.max(1.0),
            "{} {want}",
            scalar(&loss)
        );
        let own = scalar(&student.distillation_loss(&batch, &s, &s).unwrap());
        assert!((own - reference(&s, &s)).abs() < 1e-4, "{own}");
        assert!(own < scalar(&loss), "a model is its own best teacher");
        let grads = loss.backward().unwrap();
        every_trainable_parameter_learns(&student, &grads);
        // The teacher's output is a constant of the student's loss.
        for (_, var) in teacher.params.named() {
            assert!(grads.get(var.as_tensor()).is_none());
        }
    }

    /// The frozen copy runs the fused kernels yet computes the same forecasts, padding and
    /// masked steps included, and records no graph.
    #[test]
    fn frozen_model_matches_the_trainable_one() {
        let (cfg, scenes) = tiny_setup();
        let model = ForecastModel::new(
            ModelConfig {
                temporal_layers: 2,
                social_layers: 2,
                ..ModelConfig::for_samples(&cfg)
            },
            7,
            &Device::Cpu,
        )
        .unwrap();
        let frozen = model.frozen().unwrap();
        // Scenes of different sizes in one batch, so some agents are padding.
        let refs: Vec<&crate::Scene> = scenes.iter().take(5).collect();
        let batch = Batch::new(&refs, &cfg, &Device::Cpu).unwrap();
        let (a, b) = (
            model.forward(&batch).unwrap(),
            frozen.forward(&batch).unwrap(),
        );
        assert!(a.traj.track_op() && !b.traj.track_op());
        let host = |t: &Tensor| t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        for (x, y) in [(&a.traj, &b.traj), (&a.logits, &b.logits)] {
            let (x, y) = (host(x), host(y));
            assert_eq!(x.len(), y.len());
            let worst = x
                .iter()
                .zip(&y)
                .map(|(p, q)| (p - q).abs() / p.abs().max(1.0))
                .fold(0f32, f32::max);
            assert!(worst < 1e-4, "largest relative difference {worst}");
        }
        let (pa, pb) = (
            host(&ForecastModel::probabilities(&a).unwrap()),
            host(&ForecastModel::probabilities(&b).unwrap()),
        );
        for (p, q) in pa.iter().zip(&pb) {
            assert!((p - q).abs() < 1e-5);
        }
    }

    #[test]
    fn bernstein_basis_starts_at_the_agent_and_ends_at_the_last_control_point() {
        let (n, f) = (5, 12);
        let b = bernstein_basis(n, f);
        assert_eq!(b.len(), n * f);
        for k in 0..f {
            let s = (k + 1) as f64 / f as f64;
            let sum: f64 = (0..n).map(|j| f64::from(b[j * f + k])).sum();
            // Without the first polynomial the rest sums to 1 - (1 - s)^n.
            assert!((sum - (1.0 - (1.0 - s).powi(n as i32))).abs() < 1e-6);
        }
        // At the last step only the last control point counts.
        assert!((b[(n - 1) * f + f - 1] - 1.0).abs() < 1e-6);
        assert!((0..n - 1).all(|j| b[j * f + f - 1].abs() < 1e-6));
        assert_eq!(curve_degree(3), 3);
        assert_eq!(curve_degree(30), CURVE_DEGREE);
    }
}
