//! The forecasting interface shared by the learned model and the baseline.

use std::sync::atomic::{AtomicUsize, Ordering};

use candle_core::Device;
use ppt_geometry::ObjectClass;

use crate::batch::{constant_velocity, Batch};
use crate::model::ForecastModel;
use crate::plausible::{bound_path, limits};
use crate::scene::{Pose2, SampleConfig, Scene};
use crate::ForecastError;

/// K trajectories and their probabilities for one agent, in the agent's own frame.
#[derive(Debug, Clone, PartialEq)]
pub struct AgentForecast {
    /// Track id of the agent.
    pub track_id: i64,
    /// Its class.
    pub class: ObjectClass,
    /// Its pose at `t0`: the frame of `modes`.
    pub origin: Pose2,
    /// K trajectories of `future_steps` positions, metres.
    pub modes: Vec<Vec<[f64; 2]>>,
    /// Probability of each mode, summing to 1.
    pub probabilities: Vec<f64>,
}

/// Anything that forecasts every agent of a scene.
pub trait Forecaster {
    /// One forecast per agent of each scene, in agent order.
    fn forecast(&self, scenes: &[Scene]) -> Result<Vec<Vec<AgentForecast>>, ForecastError>;

    /// The windows and rate of its forecasts (one position per `1 / hz` seconds).
    fn sample(&self) -> SampleConfig;
}

/// The constant-velocity baseline: one mode with probability 1.
pub struct ConstantVelocity {
    /// Window lengths and rate.
    pub sample: SampleConfig,
}

impl Forecaster for ConstantVelocity {
    fn sample(&self) -> SampleConfig {
        self.sample
    }

    fn forecast(&self, scenes: &[Scene]) -> Result<Vec<Vec<AgentForecast>>, ForecastError> {
        Ok(scenes
            .iter()
            .map(|s| {
                s.agents
                    .iter()
                    .map(|a| AgentForecast {
                        track_id: a.track_id,
                        class: a.class,
                        origin: a.origin,
                        modes: vec![constant_velocity(a, &self.sample)],
                        probabilities: vec![1.0],
                    })
                    .collect()
            })
            .collect())
    }
}

/// Scenes per forward pass for live frames: one, so that even a frame of two scenes (65-128
/// tracks, see [`crate::live_scenes`]) gives every core of a two-core machine a batch, and the
/// lanes balance scene by scene. A scene of tens of agents already amortises the per-op
/// overhead: with two per batch, 117 tracks a frame ran in one batch on one core and the
/// end-to-end p99 of `ppt bench pipeline` at 100 agents was 27.4 ms, against 23.5-24.7 ms.
pub const LIVE_SCENES_PER_BATCH: usize = 1;

/// The learned model as a [`Forecaster`], running scenes in batches.
pub struct ModelForecaster<'a> {
    /// The network.
    pub model: &'a ForecastModel,
    /// Window lengths it was trained with.
    pub sample: SampleConfig,
    /// Scenes per forward pass.
    pub batch_scenes: usize,
    /// Threads that run forward passes beside the caller's (`None`: one after the other on the
    /// caller's thread). The batches are the same either way, so the forecasts are too. A pool rather
    /// than threads spawned per call: fresh threads start with empty allocator heaps, and
    /// faulting their pages in cost a third of a live frame.
    pub pool: Option<&'a rayon::ThreadPool>,
}

impl ModelForecaster<'_> {
    /// Forecasts one batch of scenes, every mode brought within its class's speed and
    /// acceleration bounds ([`bound_path`]; the training penalty keeps this rare).
    fn forecast_batch(&self, scenes: &[&Scene]) -> Result<Vec<Vec<AgentForecast>>, ForecastError> {
        let batch = Batch::new(scenes, &self.sample, &Device::Cpu)?;
        let out = self.model.forward(&batch)?;
        let probs = ForecastModel::probabilities(&out)?
            .flatten_all()?
            .to_vec1::<f32>()?;
        let traj = out.traj.flatten_all()?.to_vec1::<f32>()?;
        let (a, k, f) = (
            batch.num_agents,
            self.model.config.modes,
            self.model.config.future_steps,
        );
        let dt = 1.0 / self.sample.hz;
        Ok(scenes
            .iter()
            .enumerate()
            .map(|(si, s)| {
                s.agents
                    .iter()
                    .enumerate()
                    .map(|(ai, agent)| {
                        let idx = si * a + ai;
                        let lim = limits(agent.class);
                        let modes = (0..k)
                            .map(|m| {
                                let o = (idx * k + m) * f * 2;
                                let mut path: Vec<[f64; 2]> = traj
                                    .get(o..o + f * 2)
                                    .unwrap_or_default()
                                    .chunks(2)
                                    .map(|c| {
                                        [
                                            f64::from(c.first().copied().unwrap_or(0.0)),
                                            f64::from(c.get(1).copied().unwrap_or(0.0)),
                                        ]
                                    })
                                    .collect();
                                bound_path(&mut path, dt, lim);
                                path
                            })
                            .collect();
                        let probabilities = probs
                            .get(idx * k..(idx + 1) * k)
                            .unwrap_or_default()
                            .iter()
                            .map(|p| f64::from(*p))
                            .collect();
                        AgentForecast {
                            track_id: agent.track_id,
                            class: agent.class,
                            origin: agent.origin,
                            modes,
                            probabilities,
                        }
                    })
                    .collect()
            })
            .collect())
    }
}

/// The pool for [`ModelForecaster::pool`] that makes `threads` lanes with the caller's thread
/// (`None` for one lane), its threads named `forecast-<i>`.
pub fn forecast_pool(threads: usize) -> Result<Option<rayon::ThreadPool>, ForecastError> {
    if threads <= 1 {
        return Ok(None);
    }
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads - 1)
        .thread_name(|i| format!("forecast-{i}"))
        .build()
        .map(Some)
        .map_err(|e| ForecastError::Data(format!("starting {threads} forecasting threads: {e}")))
}

/// The forecasts of one batch of scenes, per scene.
type BatchResult = Result<Vec<Vec<AgentForecast>>, ForecastError>;

impl Forecaster for ModelForecaster<'_> {
    fn sample(&self) -> SampleConfig {
        self.sample
    }

    /// Scenes are batched in order of size (a batch is padded to its largest scene), and the
    /// forecasts returned in the order of `scenes`.
    fn forecast(&self, scenes: &[Scene]) -> Result<Vec<Vec<AgentForecast>>, ForecastError> {
        let mut order: Vec<usize> = (0..scenes.len()).collect();
        order.sort_by_key(|&i| scenes.get(i).map_or(0, |s| s.agents.len()));
        let chunks: Vec<&[usize]> = order.chunks(self.batch_scenes.max(1)).collect();
        let run = |chunk: &[usize]| {
            let refs: Vec<&Scene> = chunk.iter().filter_map(|&i| scenes.get(i)).collect();
            self.forecast_batch(&refs)
        };
        let results: Vec<BatchResult> = match self.pool {
            Some(pool) if chunks.len() > 1 => {
                // The calling thread and as many pool threads as there are other batches each
                // take the largest batch not yet started until none is left, so a lane slowed
                // down by another process does less of the frame, and one frame wakes no more
                // threads than it needs (waking an idle core costs milliseconds on a virtual
                // machine). Which lane runs a batch does not change its result.
                let lanes = (pool.current_num_threads() + 1).min(chunks.len());
                let started = AtomicUsize::new(0);
                let take = |share: &mut Vec<(usize, BatchResult)>| loop {
                    let n = started.fetch_add(1, Ordering::Relaxed);
                    // Batches are sorted by size: the largest goes first.
                    let Some(i) = chunks.len().checked_sub(n + 1) else {
                        break;
                    };
                    if let Some(chunk) = chunks.get(i) {
                        share.push((i, run(chunk)));
                    }
                };
                let mut shares: Vec<Vec<(usize, BatchResult)>> =
                    (0..lanes).map(|_| Vec::new()).collect();
                pool.in_place_scope(|scope| {
                    let (own, others) = shares.split_at_mut(1);
                    for share in others {
                        let take = &take;
                        scope.spawn(move |_| take(share));
                    }
                    if let Some(share) = own.first_mut() {
                        take(share);
                    }
                });
                let mut results: Vec<Option<BatchResult>> =
                    (0..chunks.len()).map(|_| None).collect();
                for (i, result) in shares.into_iter().flatten() {
                    if let Some(slot) = results.get_mut(i) {
                        *slot = Some(result);
                    }
                }
                results
                    .into_iter()
                    .map(|r| {
                        r.unwrap_or_else(|| {
                            Err(ForecastError::Data(
                                "a forecasting batch did not run".into(),
                            ))
                        })
                    })
                    .collect()
            }
            _ => chunks.iter().map(|c| run(c)).collect(),
        };
        let mut out: Vec<Vec<AgentForecast>> = vec![Vec::new(); scenes.len()];
        for (chunk, result) in chunks.iter().zip(results) {
            for (&i, f) in chunk.iter().zip(result?) {
                if let Some(slot) = out.get_mut(i) {
                    *slot = f;
                }
            }
        }
        Ok(out)
    }
}
