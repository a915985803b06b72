//! Measurements behind `ppt bench forecaster`: inference latency per scene size and training
//! throughput, on synthetic scenes so that they run anywhere.

use std::time::Instant;

use candle_core::Device;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use ppt_dataset::{State, Track, TrajectoryTable};
use ppt_geometry::ObjectClass;

use crate::batch::Batch;
use crate::forecast::{Forecaster, ModelForecaster};
use crate::live::live_scenes;
use crate::model::ForecastModel;
use crate::scene::{build_scenes, SampleConfig, Scene};
use crate::train::clip_gradients;
use crate::ForecastError;

/// `agents` vehicles on smooth random paths within 60 m of each other, `steps` steps at 10 Hz,
/// in one log: every scene has all of them.
pub fn synthetic_table(agents: usize, steps: usize, seed: u64) -> TrajectoryTable {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let tracks = (0..agents)
        .map(|id| {
            let (mut x, mut y) = (rng.random_range(-30.0..30.0), rng.random_range(-30.0..30.0));
            let mut yaw: f64 = rng.random_range(-3.1..3.1);
            let speed: f64 = rng.random_range(0.5..15.0);
            let turn: f64 = rng.random_range(-0.3..0.3);
            let states = (0..steps)
                .map(|k| {
                    yaw += turn * 0.1;
                    x += speed * yaw.cos() * 0.1;
                    y += speed * yaw.sin() * 0.1;
                    State {
                        stamp_ns: k as i64 * 100_000_000,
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
    let table = synthetic_table(tracks.max(1), sample.past_steps + 1, 1);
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
    let table = synthetic_table(agents.max(1), cfg.past_steps + cfg.future_steps + 1, 1);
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
    let table = synthetic_table(
        agents,
        sample.past_steps + sample.future_steps + batch_scenes,
        2,
    );
    let scenes: Vec<Scene> = build_scenes(&table, sample);
    let refs: Vec<&Scene> = scenes.iter().take(batch_scenes.max(1)).collect();
    let batch = Batch::new(&refs, sample, &Device::Cpu)?;
    let vars = model.params.vars();
    let mut opt = candle_nn::AdamW::new(vars.clone(), candle_nn::ParamsAdamW::default())?;
    let t = Instant::now();
    let mut targets = 0usize;
    for _ in 0..steps.max(1) {
        let out = model.forward(&batch)?;
        let (loss, n) = model.loss(&batch, &out)?;
        let mut grads = loss.backward()?;
        clip_gradients(&mut grads, &vars, 1.0)?;
        opt.step(&grads)?;
        targets += n;
    }
    Ok(targets as f64 / t.elapsed().as_secs_f64().max(1e-9))
}
