//! Measurements behind `ppt bench forecaster` (inference latency per scene size and training
//! throughput) and `ppt bench train` (training steps timed phase by phase, and the inputs and
//! reference outputs of the PyTorch twin in `bench/torch_twin/`), on synthetic scenes so that
//! they run anywhere.

use std::collections::HashMap;
use std::path::Path;
use std::time::Instant;

use candle_core::{Device, Tensor};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use ppt_dataset::{State, Track, TrajectoryTable};
use ppt_geometry::ObjectClass;

use crate::batch::Batch;
use crate::forecast::{Forecaster, ModelForecaster};
use crate::live::live_scenes;
use crate::model::{ForecastModel, ModelConfig};
use crate::scene::{build_scenes, SampleConfig, Scene};
use crate::train::{clip_gradients, TrainConfig};
use crate::ForecastError;
use serde::{Deserialize, Serialize};

/// `agents` vehicles on smooth random paths within 60 m of each other, `steps` steps at 10 Hz,
/// in one log: every scene has all of them.
pub fn synthetic_table(agents: usize, steps: usize, seed: u64) -> TrajectoryTable {
    synthetic_table_at(agents, steps, 100_000_000, seed)
}

/// [`synthetic_table`] with `step_ns` between states (the same paths at 0.1 s), so that a model
/// of any rate finds its windows in `steps` states.
pub fn synthetic_table_at(agents: usize, steps: usize, step_ns: i64, seed: u64) -> TrajectoryTable {
    let dt = step_ns.max(1) as f64 / 1e9;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let tracks = (0..agents)
        .map(|id| {
            let (mut x, mut y) = (rng.random_range(-30.0..30.0), rng.random_range(-30.0..30.0));
            let mut yaw: f64 = rng.random_range(-3.1..3.1);
            let speed: f64 = rng.random_range(0.5..15.0);
            let turn: f64 = rng.random_range(-0.3..0.3);
            let states = (0..steps)
                .map(|k| {
                    yaw += turn * dt;
                    x += speed * yaw.cos() * dt;
                    y += speed * yaw.sin() * dt;
                    State {
                        stamp_ns: k as i64 * step_ns,
                        x,
                        y,
                        z: 0.0,
                        yaw,
                        l: 4.5,
                        w: 1.8,
                        h: 1.6,
                        vx: speed * yaw.cos(),
                        vy: speed * yaw.sin(),
                        score: 1.0,
                    }
                })
                .collect();
            Track {
                source: "synthetic".into(),
                log: "bench".into(),
                track_id: id as i64,
                class: ObjectClass::Car,
                states,
            }
        })
        .collect();
    TrajectoryTable { tracks }
}

/// Median and 99th percentile of a set of durations, milliseconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Latency {
    /// Median duration, milliseconds.
    pub median_ms: f64,
    /// 99th-percentile duration (nearest rank), milliseconds.
    pub p99_ms: f64,
}

fn percentiles(mut ms: Vec<f64>) -> Latency {
    ms.sort_by(f64::total_cmp);
    let at = |q: f64| {
        let i = ((ms.len() as f64 - 1.0) * q).round() as usize;
        ms.get(i).copied().unwrap_or(f64::NAN)
    };
    Latency {
        median_ms: at(0.5),
        p99_ms: at(0.99),
    }
}

/// Latency of forecasting one live frame of `tracks` tracks the way the forecaster node does:
/// split into scenes of at most `sample.max_agents` nearby agents, `scenes_per_batch` scenes per
/// forward pass, up to `threads` passes at once. Returns the latency and the scene sizes.
pub fn frame_latency(
    model: &ForecastModel,
    sample: &SampleConfig,
    tracks: usize,
    (scenes_per_batch, threads): (usize, usize),
    iters: usize,
) -> Result<(Latency, Vec<usize>), ForecastError> {
    let table = synthetic_table_at(tracks.max(1), sample.past_steps + 1, sample.step_ns(), 1);
    let refs: Vec<&Track> = table.tracks.iter().collect();
    let t0 = sample.past_steps as i64 * sample.step_ns();
    let scenes = live_scenes("bench", &refs, t0, sample);
    let pool = crate::forecast::forecast_pool(threads)?;
    let fc = ModelForecaster {
        model,
        sample: *sample,
        batch_scenes: scenes_per_batch,
        pool: pool.as_ref(),
    };
    let mut ms = Vec::with_capacity(iters);
    for i in 0..iters + 2 {
        let t = Instant::now();
        fc.forecast(&scenes)?;
        if i >= 2 {
            ms.push(t.elapsed().as_secs_f64() * 1e3);
        }
    }
    Ok((
        percentiles(ms),
        scenes.iter().map(|s| s.agents.len()).collect(),
    ))
}

/// Latency of forecasting one scene of `agents` agents (batch building included), `iters` runs
/// after two warm-up runs.
pub fn inference_latency(
    model: &ForecastModel,
    sample: &SampleConfig,
    agents: usize,
    iters: usize,
) -> Result<Latency, ForecastError> {
    let cfg = SampleConfig {
        max_agents: agents.max(1),
        ..*sample
    };
    let table = synthetic_table_at(
        agents.max(1),
        cfg.past_steps + cfg.future_steps + 1,
        cfg.step_ns(),
        1,
    );
    let scenes = build_scenes(&table, &cfg);
    let scene = scenes
        .into_iter()
        .next()
        .ok_or_else(|| ForecastError::Data("synthetic table produced no scene".into()))?;
    let fc = ModelForecaster {
        model,
        sample: cfg,
        batch_scenes: 1,
        pool: None,
    };
    let one = [scene];
    let mut ms = Vec::with_capacity(iters);
    for i in 0..iters + 2 {
        let t = Instant::now();
        fc.forecast(&one)?;
        if i >= 2 {
            ms.push(t.elapsed().as_secs_f64() * 1e3);
        }
    }
    Ok(percentiles(ms))
}

/// Training targets per second of full optimisation steps (forward, backward, clipping,
/// AdamW) on batches of `batch_scenes` synthetic scenes with `agents` agents each.
pub fn training_throughput(
    model: &ForecastModel,
    sample: &SampleConfig,
    agents: usize,
    batch_scenes: usize,
    steps: usize,
) -> Result<f64, ForecastError> {
    use candle_nn::Optimizer;
    let table = synthetic_table_at(
        agents,
        sample.past_steps + sample.future_steps + batch_scenes,
        sample.step_ns(),
        2,
    );
    let scenes: Vec<Scene> = build_scenes(&table, sample);
    let refs: Vec<&Scene> = scenes.iter().take(batch_scenes.max(1)).collect();
    let batch = Batch::new(&refs, sample, &Device::Cpu)?;
    // The variables and optimiser settings of `train::train`.
    let vars = model.trainable_vars();
    let cfg = crate::TrainConfig::default();
    let mut opt = candle_nn::AdamW::new(
        vars.clone(),
        candle_nn::ParamsAdamW {
            lr: cfg.lr,
            weight_decay: cfg.weight_decay,
            ..Default::default()
        },
    )?;
    let t = Instant::now();
    let mut targets = 0usize;
    for _ in 0..steps.max(1) {
        let out = model.forward(&batch)?;
        let (loss, n) = model.loss(&batch, &out)?;
        let mut grads = loss.backward()?;
        clip_gradients(&mut grads, &vars, cfg.clip_norm)?;
        opt.step(&grads)?;
        targets += n;
    }
    Ok(targets as f64 / t.elapsed().as_secs_f64().max(1e-9))
}

/// Synthetic training scenes for `ppt bench train`: `count` consecutive scenes of one log of
/// `agents` vehicles ([`synthetic_table`]), every agent a target.
pub fn synthetic_training_scenes(
    sample: &SampleConfig,
    agents: usize,
    count: usize,
    seed: u64,
) -> Vec<Scene> {
    let table = synthetic_table_at(
        agents.max(1),
        sample.past_steps + sample.future_steps + count.max(1),
        sample.step_ns(),
        seed,
    );
    build_scenes(&table, sample)
        .into_iter()
        .filter(|s| s.num_targets() > 0)
        .take(count.max(1))
        .collect()
}

/// `count` batches of `batch_scenes` scenes each, cut from `scenes` in order (scenes without a
/// target left out). Fails when the scenes do not fill one batch.
pub fn training_batches(
    scenes: &[Scene],
    sample: &SampleConfig,
    batch_scenes: usize,
    count: usize,
) -> Result<Vec<Batch>, ForecastError> {
    let usable: Vec<&Scene> = scenes.iter().filter(|s| s.num_targets() > 0).collect();
    let bs = batch_scenes.max(1);
    let batches: Vec<Batch> = usable
        .chunks_exact(bs)
        .take(count.max(1))
        .map(|chunk| Batch::new(chunk, sample, &Device::Cpu))
        .collect::<Result<_, _>>()?;
    if batches.is_empty() {
        return Err(ForecastError::Data(format!(
            "{} scenes with targets do not fill one batch of {bs}",
            usable.len()
        )));
    }
    Ok(batches)
}

/// Wall time of each phase of the timed training steps, seconds summed over the steps.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepPhases {
    /// [`ForecastModel::forward`].
    pub forward: f64,
    /// [`ForecastModel::loss`] (the winners picked on the host included) and reading the loss.
    pub loss: f64,
    /// `loss.backward()`.
    pub backward: f64,
    /// Global-norm gradient clipping ([`clip_gradients`]).
    pub clip: f64,
    /// The AdamW step.
    pub optimizer: f64,
}

/// What [`time_training`] measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrainTiming {
    /// Timed steps.
    pub steps: usize,
    /// Training targets over the timed steps.
    pub targets: usize,
    /// Wall time of the timed steps, seconds.
    pub seconds: f64,
    /// The same time split by phase.
    pub phases: StepPhases,
    /// Loss of the last step.
    pub last_loss: f64,
}

impl TrainTiming {
    /// Training targets per second.
    pub fn samples_per_s(&self) -> f64 {
        self.targets as f64 / self.seconds.max(1e-9)
    }
}

/// The AdamW optimiser of [`crate::train::train`] over the model's trainable variables, at the
/// peak learning rate of `cfg` (the benchmark keeps it constant).
fn optimiser(model: &ForecastModel, cfg: &TrainConfig) -> Result<candle_nn::AdamW, ForecastError> {
    use candle_nn::Optimizer;
    Ok(candle_nn::AdamW::new(
        model.trainable_vars(),
        candle_nn::ParamsAdamW {
            lr: cfg.lr,
            weight_decay: cfg.weight_decay,
            ..Default::default()
        },
    )?)
}

/// Times full training steps as [`crate::train::train`] takes them (forward, loss, backward,
/// clipping at `cfg.clip_norm`, AdamW with `cfg`'s learning rate and weight decay, the loss read
/// back), cycling through `batches`: `warmup` steps untimed, then `steps` timed. Trains `model`.
pub fn time_training(
    model: &ForecastModel,
    batches: &[Batch],
    cfg: &TrainConfig,
    warmup: usize,
    steps: usize,
) -> Result<TrainTiming, ForecastError> {
    use candle_nn::Optimizer;
    if batches.is_empty() {
        return Err(ForecastError::Data("no batch to train on".into()));
    }
    let vars = model.trainable_vars();
    let mut opt = optimiser(model, cfg)?;
    let mut phases = StepPhases::default();
    let (mut targets, mut last_loss) = (0usize, f64::NAN);
    let mut total = 0f64;
    for (i, batch) in batches.iter().cycle().take(warmup + steps).enumerate() {
        let t0 = Instant::now();
        let out = model.forward(batch)?;
        let t1 = Instant::now();
        let (loss, n) = model.loss(batch, &out)?;
        let t2 = Instant::now();
        let mut grads = loss.backward()?;
        let t3 = Instant::now();
        clip_gradients(&mut grads, &vars, cfg.clip_norm)?;
        let t4 = Instant::now();
        opt.step(&grads)?;
        let t5 = Instant::now();
        last_loss = f64::from(loss.to_scalar::<f32>()?);
        let t6 = Instant::now();
        if i >= warmup {
            let s = |a: Instant, b: Instant| (b - a).as_secs_f64();
            phases.forward += s(t0, t1);
            phases.loss += s(t1, t2) + s(t5, t6);
            phases.backward += s(t2, t3);
            phases.clip += s(t3, t4);
            phases.optimizer += s(t4, t5);
            total += s(t0, t6);
            targets += n;
        }
    }
    Ok(TrainTiming {
        steps,
        targets,
        seconds: total,
        phases,
        last_loss,
    })
}

/// Weights file of the twin inputs ([`write_twin_inputs`]).
pub const TWIN_WEIGHTS: &str = "weights.safetensors";
/// Reference outputs file of the twin inputs.
pub const TWIN_REFERENCE: &str = "reference.safetensors";
/// Settings file of the twin inputs.
pub const TWIN_META: &str = "meta.json";

/// File name of batch `i` among the twin inputs.
pub fn twin_batch_file(i: usize) -> String {
    format!("batch{i:03}.safetensors")
}

/// Per-agent reciprocal speed and acceleration bounds, `[B, A]` each (zero for non-targets), as
/// the loss's plausibility penalty uses them.
fn inverse_limits(batch: &Batch) -> (Vec<f32>, Vec<f32>) {
    batch
        .target_host
        .iter()
        .zip(&batch.class_host)
        .map(|(&is_target, &c)| {
            if !is_target {
                return (0.0, 0.0);
            }
            let lim = crate::plausible::limits(
                ppt_geometry::ObjectClass::from_label(c).unwrap_or(ObjectClass::Unknown),
            );
            ((1.0 / lim.speed) as f32, (1.0 / lim.acceleration) as f32)
        })
        .unzip()
}

/// The weight of the plausibility penalty in [`ForecastModel::loss`], read off the loss itself
/// (model.rs keeps it private) on `batch`: every mode of every target moving straight at twice
/// its class's speed bound makes the penalty exactly one per target and mode (no acceleration),
/// and stretching the batch's step `dt` a billionfold makes it vanish while the regression and
/// cross-entropy terms, which do not depend on `dt`, stay as they were. The difference of the two
/// losses is then the weight times the number of modes.
pub fn plausibility_weight(model: &ForecastModel, batch: &Batch) -> Result<f64, ForecastError> {
    let (b, a) = (batch.num_scenes, batch.num_agents);
    let (k, f) = (model.config.modes, model.config.future_steps);
    let (inv_speed, _) = inverse_limits(batch);
    let mut traj = vec![0f32; b * a * k * f * 2];
    for (idx, inv) in inv_speed.iter().enumerate() {
        if *inv <= 0.0 {
            continue;
        }
        let step = 2.0 / f64::from(*inv) * batch.dt;
        for m in 0..k {
            for s in 0..f {
                if let Some(x) = traj.get_mut(((idx * k + m) * f + s) * 2) {
                    *x = (step * (s + 1) as f64) as f32;
                }
            }
        }
    }
    let dev = batch.past.device();
    let out = crate::model::ModelOutput {
        traj: Tensor::from_vec(traj, (b, a, k, f, 2), dev)?,
        logits: Tensor::zeros((b, a, k), candle_core::DType::F32, dev)?,
    };
    let (fast, _) = model.loss(batch, &out)?;
    let slow_batch = Batch {
        dt: batch.dt * 1e9,
        ..batch.clone()
    };
    let (slow, _) = model.loss(&slow_batch, &out)?;
    let diff = f64::from(fast.to_scalar::<f32>()?) - f64::from(slow.to_scalar::<f32>()?);
    Ok(diff / k as f64)
}

/// Writes a batch as safetensors: its tensors under their field names, `class_label` (u8,
/// `[B, A]`), `inv_speed` and `inv_acc` (`[B, A]`, the plausibility bounds' reciprocals, zero for
/// non-targets) and `dt` (f64, `[1]`).
pub fn save_batch(batch: &Batch, path: &Path) -> Result<(), ForecastError> {
    let (b, a) = (batch.num_scenes, batch.num_agents);
    let dev = batch.past.device();
    let (inv_speed, inv_acc) = inverse_limits(batch);
    let mut map: HashMap<String, Tensor> = HashMap::new();
    for (name, t) in [
        ("past", &batch.past),
        ("past_bias", &batch.past_bias),
        ("class", &batch.class),
        ("pairs", &batch.pairs),
        ("pair_bias", &batch.pair_bias),
        ("cv", &batch.cv),
        ("future", &batch.future),
        ("target_mask", &batch.target_mask),
    ] {
        map.insert(name.to_string(), t.clone());
    }
    map.insert(
        "class_label".into(),
        Tensor::from_slice(&batch.class_host, (b, a), dev)?,
    );
    map.insert(
        "inv_speed".into(),
        Tensor::from_vec(inv_speed, (b, a), dev)?,
    );
    map.insert("inv_acc".into(), Tensor::from_vec(inv_acc, (b, a), dev)?);
    map.insert("dt".into(), Tensor::from_slice(&[batch.dt], 1, dev)?);
    candle_core::safetensors::save(&map, path)?;
    Ok(())
}

/// Reads a batch written by [`save_batch`].
pub fn load_batch(path: &Path) -> Result<Batch, ForecastError> {
    let bad = |problem: String| ForecastError::BadWeightsFile {
        path: path.to_path_buf(),
        problem,
    };
    let map = candle_core::safetensors::load(path, &Device::Cpu).map_err(|e| bad(e.to_string()))?;
    let get = |name: &str| -> Result<Tensor, ForecastError> {
        map.get(name)
            .cloned()
            .ok_or_else(|| bad(format!("tensor {name:?} is missing")))
    };
    let past = get("past")?;
    let (b, a, _, _) = past.dims4()?;
    let future = get("future")?;
    let target_mask = get("target_mask")?;
    let cv = get("cv")?;
    let host =
        |t: &Tensor| -> Result<Vec<f32>, ForecastError> { Ok(t.flatten_all()?.to_vec1::<f32>()?) };
    let dt = get("dt")?
        .to_vec1::<f64>()?
        .first()
        .copied()
        .ok_or_else(|| bad("tensor \"dt\" is empty".into()))?;
    Ok(Batch {
        past,
        past_bias: get("past_bias")?,
        class: get("class")?,
        pairs: get("pairs")?,
        pair_bias: get("pair_bias")?,
        future_host: host(&future)?,
        target_host: host(&target_mask)?.iter().map(|v| *v > 0.5).collect(),
        cv_host: host(&cv)?,
        class_host: get("class_label")?.flatten_all()?.to_vec1::<u8>()?,
        cv,
        future,
        target_mask,
        dt,
        num_scenes: b,
        num_agents: a,
    })
}

/// Settings the twin needs beside the tensors, written as [`TWIN_META`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TwinMeta {
    /// Sizes of the network.
    pub model: ModelConfig,
    /// Number of batch files.
    pub batches: usize,
    /// Learning rate (constant over the benchmark).
    pub lr: f64,
    /// AdamW decoupled weight decay.
    pub weight_decay: f64,
    /// Global gradient-norm bound.
    pub clip_norm: f64,
    /// Metres per network unit ([`crate::batch::POS_SCALE`]).
    pub pos_scale: f64,
    /// Weight of the plausibility penalty in the loss ([`plausibility_weight`]).
    pub plausibility_weight: f64,
}

/// Writes what the PyTorch twin (`bench/torch_twin/twin.py`) needs into `dir`: the model's
/// weights ([`TWIN_WEIGHTS`], the names and shapes of `model.safetensors`), each batch
/// ([`twin_batch_file`], [`save_batch`]), the settings ([`TWIN_META`]) and, on the first batch,
/// candle's reference ([`TWIN_REFERENCE`]): `traj`, `logits`, `loss`, every trainable
/// parameter's gradient before clipping (`grad.NAME`), the gradient norm (`grad_norm`) and the
/// loss on the same batch after one optimiser step (`loss_after_step`). The model's weights are
/// restored afterwards.
pub fn write_twin_inputs(
    dir: &Path,
    model: &ForecastModel,
    batches: &[Batch],
    cfg: &TrainConfig,
) -> Result<(), ForecastError> {
    use candle_nn::Optimizer;
    let first = batches
        .first()
        .ok_or_else(|| ForecastError::Data("no batch to export".into()))?;
    std::fs::create_dir_all(dir).map_err(|e| ForecastError::io(dir, e))?;
    model.params.save(&dir.join(TWIN_WEIGHTS))?;
    for (i, b) in batches.iter().enumerate() {
        save_batch(b, &dir.join(twin_batch_file(i)))?;
    }
    let meta = TwinMeta {
        model: model.config,
        batches: batches.len(),
        lr: cfg.lr,
        weight_decay: cfg.weight_decay,
        clip_norm: cfg.clip_norm,
        pos_scale: f64::from(crate::batch::POS_SCALE),
        plausibility_weight: plausibility_weight(model, first)?,
    };
    let path = dir.join(TWIN_META);
    let text = serde_json::to_string_pretty(&meta).map_err(|source| ForecastError::Json {
        path: path.clone(),
        source,
    })?;
    std::fs::write(&path, text + "\n").map_err(|e| ForecastError::io(&path, e))?;

    let initial = model.params.snapshot()?;
    let out = model.forward(first)?;
    let (loss, _) = model.loss(first, &out)?;
    let mut grads = loss.backward()?;
    let mut reference: HashMap<String, Tensor> = HashMap::new();
    for (name, var) in model
        .params
        .named()
        .filter(|(n, _)| crate::model::is_trained(n))
    {
        if let Some(g) = grads.get(var.as_tensor()) {
            reference.insert(format!("grad.{name}"), g.copy()?);
        }
    }
    let vars = model.trainable_vars();
    let norm = clip_gradients(&mut grads, &vars, cfg.clip_norm)?;
    let mut opt = optimiser(model, cfg)?;
    opt.step(&grads)?;
    let after = model.forward(first)?;
    let (loss_after, _) = model.loss(first, &after)?;
    let dev = Device::Cpu;
    reference.insert("traj".into(), out.traj.detach());
    reference.insert("logits".into(), out.logits.detach());
    reference.insert("loss".into(), loss.detach().reshape(1)?);
    reference.insert(
        "grad_norm".into(),
        Tensor::from_slice(&[norm as f32], 1, &dev)?,
    );
    reference.insert("loss_after_step".into(), loss_after.detach().reshape(1)?);
    candle_core::safetensors::save(&reference, dir.join(TWIN_REFERENCE))?;
    model
        .params
        .restore(&initial, Path::new("(initial weights)"))?;
    Ok(())
}

/// The number of threads candle's CPU matrix products run on: `RAYON_NUM_THREADS`, else the
/// cores the process may use (`ppt` sets it to 1 unless told otherwise).
pub fn candle_threads() -> usize {
    candle_core::utils::get_num_threads()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::ModelSize;

    fn tiny() -> (SampleConfig, ForecastModel, Vec<Batch>) {
        let sample = SampleConfig {
            past_steps: 4,
            future_steps: 3,
            ..Default::default()
        };
        let scenes = synthetic_training_scenes(&sample, 5, 6, 3);
        let batches = training_batches(&scenes, &sample, 3, 2).unwrap();
        let model = ForecastModel::new(ModelSize::Small.config(&sample), 1, &Device::Cpu).unwrap();
        let anchors = crate::anchors::fit_anchors(&scenes, &sample, model.config.modes, 0);
        model.set_anchors(&anchors).unwrap();
        (sample, model, batches)
    }

    fn host(t: &Tensor) -> Vec<f32> {
        t.flatten_all().unwrap().to_vec1::<f32>().unwrap()
    }

    /// What the twin reads is the batch the model trained on: the same forward outputs, host
    /// copies and loss after a save and a load.
    #[test]
    fn exported_batches_round_trip() {
        let (_, model, batches) = tiny();
        assert_eq!(batches.len(), 2);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(twin_batch_file(0));
        save_batch(&batches[0], &path).unwrap();
        let back = load_batch(&path).unwrap();
        let orig = &batches[0];
        assert_eq!(
            (back.num_scenes, back.num_agents),
            (orig.num_scenes, orig.num_agents)
        );
        assert_eq!(back.future_host, orig.future_host);
        assert_eq!(back.target_host, orig.target_host);
        assert_eq!(back.cv_host, orig.cv_host);
        assert_eq!(back.class_host, orig.class_host);
        assert_eq!(back.dt, orig.dt);
        let (a, b) = (model.forward(orig).unwrap(), model.forward(&back).unwrap());
        assert_eq!(host(&a.traj), host(&b.traj));
        assert_eq!(host(&a.logits), host(&b.logits));
        let la = model.loss(orig, &a).unwrap().0.to_scalar::<f32>().unwrap();
        let lb = model.loss(&back, &b).unwrap().0.to_scalar::<f32>().unwrap();
        assert_eq!(la, lb);
        let map = candle_core::safetensors::load(&path, &Device::Cpu).unwrap();
        let inv = host(&map["inv_speed"]);
        assert!(
            inv.iter().all(|v| (*v - 1.0 / 70.0).abs() < 1e-7),
            "{inv:?}"
        );
    }

    /// The twin's inputs are complete, and writing them leaves the model's weights as they were.
    #[test]
    fn twin_inputs_hold_weights_batches_and_reference() {
        let (_, model, batches) = tiny();
        let before = model.params.snapshot().unwrap();
        let dir = tempfile::tempdir().unwrap();
        write_twin_inputs(dir.path(), &model, &batches, &TrainConfig::default()).unwrap();
        for (name, t) in before {
            let now = model.params.named().find(|(n, _)| **n == name).unwrap().1;
            assert_eq!(host(&t), host(now.as_tensor()), "{name} changed");
        }
        let meta: TwinMeta =
            serde_json::from_str(&std::fs::read_to_string(dir.path().join(TWIN_META)).unwrap())
                .unwrap();
        assert_eq!(meta.batches, 2);
        assert_eq!(meta.model, model.config);
        assert!(dir.path().join(twin_batch_file(1)).exists());
        let weights =
            candle_core::safetensors::load(dir.path().join(TWIN_WEIGHTS), &Device::Cpu).unwrap();
        assert_eq!(weights.len(), model.params.named().count());
        let reference =
            candle_core::safetensors::load(dir.path().join(TWIN_REFERENCE), &Device::Cpu).unwrap();
        let grads = reference.keys().filter(|k| k.starts_with("grad.")).count();
        assert_eq!(grads, model.trainable_vars().len());
        let (l0, l1) = (
            host(&reference["loss"])[0],
            host(&reference["loss_after_step"])[0],
        );
        assert!(l0.is_finite() && l1.is_finite() && l1 != l0, "{l0} {l1}");
        assert_eq!(reference["traj"].dims(), &[3, 5, 6, 3, 2]);
    }

    /// The probe reads the weight that model.rs uses: an output whose only implausibility is
    /// known gives back the loss it was computed from.
    #[test]
    fn plausibility_weight_is_read_off_the_loss() {
        let (_, model, batches) = tiny();
        let w = plausibility_weight(&model, &batches[0]).unwrap();
        assert!(w > 0.0 && w.is_finite(), "{w}");
        // Rounded to a power of ten, which is what the model has held so far.
        let rounded = 10f64.powf(w.log10().round());
        assert!((w - rounded).abs() < 1e-4 * rounded, "{w}");
    }

    #[test]
    fn timing_counts_only_the_timed_steps() {
        let (_, model, batches) = tiny();
        let t = time_training(&model, &batches, &TrainConfig::default(), 1, 3).unwrap();
        assert_eq!(t.steps, 3);
        assert_eq!(t.targets, 3 * 3 * 5);
        let p = t.phases;
        let sum = p.forward + p.loss + p.backward + p.clip + p.optimizer;
        assert!((sum - t.seconds).abs() < 1e-6 && t.samples_per_s() > 0.0);
        assert!(t.last_loss.is_finite());
    }

    /// A model of any rate finds its windows in the synthetic scenes: a 2 Hz model (4 past, 6
    /// future steps: 5 s) is timed like a 10 Hz one (the 10 Hz table had 1.1 s for it).
    #[test]
    fn a_2_hz_model_is_timed() {
        let sample = SampleConfig {
            hz: 2.0,
            past_steps: 4,
            future_steps: 6,
            ..Default::default()
        };
        let model = ForecastModel::new(
            ModelConfig {
                d_model: 16,
                ..ModelSize::Small.config(&sample)
            },
            0,
            &Device::Cpu,
        )
        .unwrap();
        let lat = inference_latency(&model, &sample, 8, 1).unwrap();
        assert!(lat.median_ms > 0.0);
        let (frame, sizes) = frame_latency(&model, &sample, 8, (4, 1), 1).unwrap();
        assert!(
            frame.median_ms > 0.0 && sizes.iter().sum::<usize>() == 8,
            "{sizes:?}"
        );
        assert!(training_throughput(&model, &sample, 4, 2, 1).unwrap() > 0.0);
        assert_eq!(synthetic_training_scenes(&sample, 4, 3, 0).len(), 3);
        // At 10 Hz the table is the one of before: states 0.1 s apart.
        let t = synthetic_table(1, 3, 0);
        assert_eq!(
            t.tracks[0]
                .states
                .iter()
                .map(|s| s.stamp_ns)
                .collect::<Vec<_>>(),
            vec![0, 100_000_000, 200_000_000]
        );
    }
}
