//! Training: AdamW with warmup + cosine learning-rate schedule, global-norm gradient clipping,
//! validation after every epoch and early stopping that keeps the best epoch's weights.

use std::time::Instant;

use candle_core::backprop::GradStore;
use candle_core::{Device, Var};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::anchors::{fit_anchors, Anchors};
use crate::batch::Batch;
use crate::forecast::{Forecaster, ModelForecaster};
use crate::metrics::{evaluate, MetricsReport};
use crate::model::ForecastModel;
use crate::scene::{SampleConfig, Scene};
use crate::ForecastError;

/// Optimisation settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// Most passes over the training scenes.
    pub epochs: usize,
    /// Peak learning rate.
    pub lr: f64,
    /// AdamW decoupled weight decay.
    pub weight_decay: f64,
    /// Scenes per optimisation step.
    pub batch_scenes: usize,
    /// Share of all steps spent warming the learning rate up linearly.
    pub warmup_fraction: f64,
    /// Final learning rate as a share of the peak (cosine decay target).
    pub min_lr_fraction: f64,
    /// Gradients are rescaled so their global L2 norm is at most this.
    pub clip_norm: f64,
    /// Seed of initialisation and shuffling.
    pub seed: u64,
    /// Stop after this many epochs without a better validation minADE.
    pub patience: usize,
    /// Train each scene mirrored with probability one half ([`Scene::mirrored`]).
    #[serde(default = "yes")]
    pub mirror: bool,
    /// Share of training agents given to the network as unknown ([`Batch::drop_classes`]), so
    /// that the class-agnostic forecast, which a class missing from the training data gets
    /// ([`crate::anchors::Anchors::own_class`]), is trained. Models saved before it: 0.
    #[serde(default)]
    pub class_dropout: f64,
}

fn yes() -> bool {
    true
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            epochs: 30,
            lr: 1e-3,
            weight_decay: 1e-4,
            batch_scenes: 16,
            warmup_fraction: 0.05,
            min_lr_fraction: 0.05,
            clip_norm: 1.0,
            seed: 0,
            patience: 10,
            mirror: true,
            class_dropout: 0.1,
        }
    }
}

/// Learning rate at `step` of `total`: linear warmup, then cosine decay to `min_lr_fraction`.
pub fn learning_rate(cfg: &TrainConfig, step: usize, total: usize) -> f64 {
    let total = total.max(1) as f64;
    let warm = (cfg.warmup_fraction * total).max(1.0);
    let s = step as f64;
    if s < warm {
        return cfg.lr * (s + 1.0) / warm;
    }
    let progress = ((s - warm) / (total - warm).max(1.0)).clamp(0.0, 1.0);
    let floor = cfg.lr * cfg.min_lr_fraction;
    floor + (cfg.lr - floor) * 0.5 * (1.0 + (std::f64::consts::PI * progress).cos())
}

/// Rescales the gradients of `vars` so that their global L2 norm is at most `max_norm`;
/// returns the norm before clipping.
pub fn clip_gradients(
    grads: &mut GradStore,
    vars: &[Var],
    max_norm: f64,
) -> Result<f64, ForecastError> {
    let mut sq = 0f64;
    for v in vars {
        if let Some(g) = grads.get(v.as_tensor()) {
            sq += f64::from(g.sqr()?.sum_all()?.to_scalar::<f32>()?);
        }
    }
    let norm = sq.sqrt();
    if norm > max_norm && norm.is_finite() {
        let scale = max_norm / norm;
        for v in vars {
            if let Some(g) = grads.remove(v.as_tensor()) {
                grads.insert(v.as_tensor(), (g * scale)?);
            }
        }
    }
    Ok(norm)
}

/// What one epoch achieved.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EpochStats {
    /// 1-based epoch number.
    pub epoch: usize,
    /// Mean training loss over the epoch's steps.
    pub train_loss: f64,
    /// Validation minADE6 (AV2 definition), metres.
    pub val_min_ade: f64,
    /// Validation minFDE6 (AV2 definition), metres.
    pub val_min_fde: f64,
    /// Learning rate at the end of the epoch.
    pub lr: f64,
    /// Training targets per second during the epoch.
    pub samples_per_s: f64,
}

/// Progress events for a bar or a log.
pub enum Progress {
    /// One optimisation step finished.
    Step {
        /// Steps taken so far, over all epochs.
        done: usize,
        /// Steps planned over all epochs.
        total: usize,
        /// Training loss of this step.
        loss: f64,
    },
    /// One epoch finished (after validation).
    Epoch(EpochStats),
}

/// The curves and the epoch whose weights were kept.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrainReport {
    /// Every epoch run.
    pub epochs: Vec<EpochStats>,
    /// Epoch (1-based) with the best validation minADE; its weights are in the model.
    pub best_epoch: usize,
    /// Its validation minADE.
    pub best_val_min_ade: f64,
}

/// Batches per pool of [`size_bucketed`].
const BUCKET_POOL_BATCHES: usize = 32;

/// Cuts a shuffled scene order into batches of similar scene size: consecutive pools of
/// [`BUCKET_POOL_BATCHES`] batches are sorted by agent count, cut into batches, and the batches
/// of a pool shuffled again. A batch is padded to its largest scene, so mixing a 60-agent scene
/// with 3-agent ones multiplies the work of the small ones; bucketing keeps most of the order's
/// randomness while cutting that padding.
pub fn size_bucketed(
    order: &[usize],
    size: impl Fn(usize) -> usize,
    batch: usize,
    rng: &mut ChaCha8Rng,
) -> Vec<Vec<usize>> {
    let batch = batch.max(1);
    let mut out = Vec::with_capacity(order.len().div_ceil(batch));
    for pool in order.chunks(batch * BUCKET_POOL_BATCHES) {
        let mut pool = pool.to_vec();
        pool.sort_by_key(|&i| size(i));
        let mut batches: Vec<Vec<usize>> = pool.chunks(batch).map(<[usize]>::to_vec).collect();
        batches.shuffle(rng);
        out.extend(batches);
    }
    out
}

/// What [`TrainData::epoch`] hands each batch to: the batch's scenes and the generator the
/// trainer draws its mirror flips from.
pub type BatchStep<'a> = dyn FnMut(&[&Scene], &mut ChaCha8Rng) -> Result<(), ForecastError> + 'a;

/// Training and validation data as the trainer takes it: scenes in memory ([`train`]) or a
/// dataset streamed from disk ([`crate::stream::DatasetStream`]).
pub trait TrainData {
    /// Training scenes per epoch (for the learning-rate schedule).
    fn train_scenes(&self) -> usize;

    /// Training targets per epoch.
    fn train_targets(&self) -> usize;

    /// Anchors for a new model, fitted on the training targets
    /// ([`crate::anchors::fit_anchors`]).
    fn fit_anchors(&mut self, modes: usize, seed: u64) -> Result<Anchors, ForecastError>;

    /// Hands one epoch's batches to `step` in training order, with `rng` (the trainer draws
    /// its mirror flips from it).
    fn epoch(
        &mut self,
        epoch: usize,
        rng: &mut ChaCha8Rng,
        batch: usize,
        step: &mut BatchStep<'_>,
    ) -> Result<(), ForecastError>;

    /// Scores `forecaster` on every validation scene.
    fn validate(&mut self, forecaster: &dyn Forecaster) -> Result<MetricsReport, ForecastError>;
}

/// Scenes in memory: each epoch shuffles them all (from their order in `train`, as a streamed
/// window does).
struct InMemory<'a> {
    sample: SampleConfig,
    train: &'a [Scene],
    val: &'a [Scene],
}

impl TrainData for InMemory<'_> {
    fn train_scenes(&self) -> usize {
        self.train.len()
    }

    fn train_targets(&self) -> usize {
        self.train.iter().map(Scene::num_targets).sum()
    }

    fn fit_anchors(&mut self, modes: usize, seed: u64) -> Result<Anchors, ForecastError> {
        Ok(fit_anchors(self.train, &self.sample, modes, seed))
    }

    fn epoch(
        &mut self,
        _epoch: usize,
        rng: &mut ChaCha8Rng,
        batch: usize,
        step: &mut BatchStep<'_>,
    ) -> Result<(), ForecastError> {
        let mut order: Vec<usize> = (0..self.train.len()).collect();
        order.shuffle(rng);
        let train = self.train;
        let batches = size_bucketed(
            &order,
            |i| train.get(i).map_or(0, |s| s.agents.len()),
            batch,
            rng,
        );
        for chunk in &batches {
            let scenes: Vec<&Scene> = chunk.iter().filter_map(|&i| train.get(i)).collect();
            step(&scenes, rng)?;
        }
        Ok(())
    }

    fn validate(&mut self, forecaster: &dyn Forecaster) -> Result<MetricsReport, ForecastError> {
        evaluate(forecaster, self.val)
    }
}

/// Trains `model` on `train` scenes, validating on `val` after each epoch; leaves the best
/// epoch's weights in the model. A model without anchors (a new one) first gets them fitted on
/// `train` ([`crate::anchors::fit_anchors`]); a pretrained model keeps its own, so finetuning
/// refines the same modes. Deterministic for a given seed and data.
pub fn train(
    model: &mut ForecastModel,
    sample: &SampleConfig,
    train: &[Scene],
    val: &[Scene],
    cfg: &TrainConfig,
    progress: &mut dyn FnMut(Progress),
) -> Result<TrainReport, ForecastError> {
    distill(model, None, sample, train, val, cfg, progress)
}

/// [`train`] with a teacher to distil from ([`distill_on`]).
pub fn distill(
    model: &mut ForecastModel,
    teacher: Option<&ForecastModel>,
    sample: &SampleConfig,
    train: &[Scene],
    val: &[Scene],
    cfg: &TrainConfig,
    progress: &mut dyn FnMut(Progress),
) -> Result<TrainReport, ForecastError> {
    let mut data = InMemory {
        sample: *sample,
        train,
        val,
    };
    distill_on(model, teacher, sample, &mut data, cfg, progress)
}

/// [`train`] on any [`TrainData`]: the same steps, schedule, validation and early stopping.
pub fn train_on(
    model: &mut ForecastModel,
    sample: &SampleConfig,
    data: &mut dyn TrainData,
    cfg: &TrainConfig,
    progress: &mut dyn FnMut(Progress),
) -> Result<TrainReport, ForecastError> {
    distill_on(model, None, sample, data, cfg, progress)
}

/// [`train_on`], and with a `teacher` (a trained model of the same windows and modes, any
/// size) distillation: each step's loss adds [`ForecastModel::distillation_loss`] of the
/// model's forecasts against the teacher's on the same batch to the loss on the data. The
/// model takes the teacher's anchors (one without anchors) so that its modes are the
/// teacher's; a model with other anchors is refused.
pub fn distill_on(
    model: &mut ForecastModel,
    teacher: Option<&ForecastModel>,
    sample: &SampleConfig,
    data: &mut dyn TrainData,
    cfg: &TrainConfig,
    progress: &mut dyn FnMut(Progress),
) -> Result<TrainReport, ForecastError> {
    if data.train_targets() == 0 {
        return Err(ForecastError::Data(
            "no training scene has a forecasting target".into(),
        ));
    }
    if let Some(t) = teacher {
        let (mc, tc) = (&model.config, &t.config);
        if (mc.modes, mc.past_steps, mc.future_steps) != (tc.modes, tc.past_steps, tc.future_steps)
        {
            return Err(ForecastError::Data(format!(
                "the teacher forecasts {} modes over {} past + {} future steps, the model {} over \
                 {} + {}: they must agree",
                tc.modes, tc.past_steps, tc.future_steps, mc.modes, mc.past_steps, mc.future_steps
            )));
        }
        if !t.has_anchors()? {
            return Err(ForecastError::Data(
                "the teacher has no anchors: it was never trained".into(),
            ));
        }
        let anchors = t.anchors()?;
        if !model.has_anchors()? {
            model.set_anchors(&anchors)?;
        } else if model.anchors()? != anchors {
            return Err(ForecastError::Data(
                "the model's anchors are not the teacher's, so their modes do not correspond: \
                 distil into a new model or one trained with this teacher"
                    .into(),
            ));
        }
    }
    if !model.has_anchors()? {
        let anchors = data.fit_anchors(model.config.modes, cfg.seed)?;
        model.set_anchors(&anchors)?;
    }
    // The teacher only infers: its frozen copy records no graph and runs the fused kernels.
    let teacher = teacher.map(ForecastModel::frozen).transpose()?;
    let vars = model.trainable_vars();
    let mut opt = AdamW::new(
        vars.clone(),
        ParamsAdamW {
            lr: cfg.lr,
            weight_decay: cfg.weight_decay,
            ..Default::default()
        },
    )?;
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed.wrapping_add(0x5eed));
    let bs = cfg.batch_scenes.max(1);
    // A streamed epoch cuts a partial batch at the end of each window, so it may take a few
    // steps more than this; those run at the schedule's floor.
    let steps_per_epoch = data.train_scenes().div_ceil(bs);
    let total = steps_per_epoch * cfg.epochs.max(1);
    let mut step = 0usize;
    let mut best: Option<(
        usize,
        f64,
        std::collections::HashMap<String, candle_core::Tensor>,
    )> = None;
    let mut epochs = Vec::new();
    for epoch in 1..=cfg.epochs {
        let start = Instant::now();
        let (mut loss_sum, mut loss_n, mut targets) = (0f64, 0usize, 0usize);
        data.epoch(epoch, &mut rng, bs, &mut |chunk, rng| {
            let mirrored: Vec<Scene>;
            let mut scenes: Vec<&Scene> = chunk.to_vec();
            if cfg.mirror {
                let flips: Vec<bool> = scenes.iter().map(|_| rng.random_bool(0.5)).collect();
                mirrored = scenes
                    .iter()
                    .zip(&flips)
                    .filter(|(_, f)| **f)
                    .map(|(s, _)| s.mirrored())
                    .collect();
                let mut m = mirrored.iter();
                for (s, f) in scenes.iter_mut().zip(&flips) {
                    if *f {
                        if let Some(x) = m.next() {
                            *s = x;
                        }
                    }
                }
            }
            let lr = learning_rate(cfg, step, total);
            opt.set_learning_rate(lr);
            step += 1;
            let mut batch = Batch::new(&scenes, sample, &Device::Cpu)?;
            if !batch.target_host.iter().any(|t| *t) {
                return Ok(());
            }
            // The teacher sees every class; the model some as unknown.
            let taught = teacher.as_ref().map(|t| t.forward(&batch)).transpose()?;
            batch.drop_classes(cfg.class_dropout, rng)?;
            let out = model.forward(&batch)?;
            let (mut loss, n) = model.loss(&batch, &out)?;
            if let Some(taught) = &taught {
                loss = (loss + model.distillation_loss(&batch, &out, taught)?)?;
            }
            let mut grads = loss.backward()?;
            clip_gradients(&mut grads, &vars, cfg.clip_norm)?;
            opt.step(&grads)?;
            let l = f64::from(loss.to_scalar::<f32>()?);
            loss_sum += l;
            loss_n += 1;
            targets += n;
            progress(Progress::Step {
                done: step,
                total,
                loss: l,
            });
            Ok(())
        })?;
        let secs = start.elapsed().as_secs_f64();
        let metrics = data.validate(&ModelForecaster {
            model,
            sample: *sample,
            batch_scenes: bs * 2,
            pool: None,
        })?;
        let stats = EpochStats {
            epoch,
            train_loss: loss_sum / loss_n.max(1) as f64,
            val_min_ade: metrics.overall.min_ade,
            val_min_fde: metrics.overall.min_fde,
            lr: learning_rate(cfg, step.saturating_sub(1), total),
            samples_per_s: targets as f64 / secs.max(1e-9),
        };
        progress(Progress::Epoch(stats));
        epochs.push(stats);
        let better = best.as_ref().is_none_or(|(_, b, _)| stats.val_min_ade < *b);
        if better && stats.val_min_ade.is_finite() {
            best = Some((epoch, stats.val_min_ade, model.params.snapshot()?));
        } else if let Some((be, _, _)) = &best {
            if epoch - be >= cfg.patience.max(1) {
                break;
            }
        }
    }
    let (best_epoch, best_val_min_ade) = match best {
        Some((e, v, weights)) => {
            model
                .params
                .restore(&weights, std::path::Path::new("<best epoch>"))?;
            (e, v)
        }
        None => (epochs.len(), f64::NAN),
    };
    Ok(TrainReport {
        epochs,
        best_epoch,
        best_val_min_ade,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn size_bucketing_keeps_every_scene_once_and_groups_sizes() {
        let sizes: Vec<usize> = (0..1000).map(|i| (i * 37) % 61 + 1).collect();
        let mut order: Vec<usize> = (0..sizes.len()).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        order.shuffle(&mut rng);
        let batches = size_bucketed(&order, |i| sizes[i], 16, &mut rng.clone());
        let mut seen: Vec<usize> = batches.iter().flatten().copied().collect();
        seen.sort_unstable();
        assert_eq!(seen, (0..sizes.len()).collect::<Vec<_>>());
        assert!(batches.iter().all(|b| !b.is_empty() && b.len() <= 16));
        // Padding: sum over batches of (largest size x batch length) against the plain cut.
        let padded = |bs: &[Vec<usize>]| -> usize {
            bs.iter()
                .map(|b| b.iter().map(|&i| sizes[i]).max().unwrap_or(0) * b.len())
                .sum()
        };
        let plain: Vec<Vec<usize>> = order.chunks(16).map(<[usize]>::to_vec).collect();
        assert!(
            padded(&batches) * 10 < padded(&plain) * 6,
            "{} vs {}",
            padded(&batches),
            padded(&plain)
        );
        assert_eq!(
            batches,
            size_bucketed(&order, |i| sizes[i], 16, &mut rng.clone())
        );
    }

    #[test]
    fn schedule_warms_up_then_decays() {
        let cfg = TrainConfig {
            lr: 1.0,
            warmup_fraction: 0.1,
            min_lr_fraction: 0.1,
            ..Default::default()
        };
        assert!((learning_rate(&cfg, 0, 100) - 0.1).abs() < 1e-12);
        assert!((learning_rate(&cfg, 9, 100) - 1.0).abs() < 1e-12);
        assert!((learning_rate(&cfg, 10, 100) - 1.0).abs() < 1e-12);
        assert!((learning_rate(&cfg, 55, 100) - 0.55).abs() < 1e-9);
        assert!((learning_rate(&cfg, 100, 100) - 0.1).abs() < 1e-12);
    }

    #[test]
    fn clipping_rescales_to_max_norm() {
        let dev = Device::Cpu;
        let a = Var::new(&[3f32, 0.0], &dev).unwrap();
        let b = Var::new(&[4f32], &dev).unwrap();
        let loss = ((a.as_tensor().sum_all().unwrap() * 3.0).unwrap()
            + (b.as_tensor().sum_all().unwrap() * 4.0).unwrap())
        .unwrap();
        // Gradients: a -> [3, 3], b -> [4]; norm sqrt(9 + 9 + 16) = sqrt(34).
        let mut grads = loss.backward().unwrap();
        let vars = vec![a.clone(), b.clone()];
        let norm = clip_gradients(&mut grads, &vars, 1.0).unwrap();
        assert!((norm - 34f64.sqrt()).abs() < 1e-5);
        let after = clip_gradients(&mut grads, &vars, 100.0).unwrap();
        assert!((after - 1.0).abs() < 1e-5, "{after}");
    }
}
