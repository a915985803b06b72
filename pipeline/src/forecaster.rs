//! The `forecaster` stage: `TrackedObjects` in `map` in, `PredictedObjects` out, with K
//! `PredictedPath`s per object (`confidence` = mode probability, `time_step` = the model's step).
//!
//! The stage keeps each track's recent states (the model's past window) and forecasts every
//! track present in a frame from its past only, with a learned model or constant velocity.

use std::collections::BTreeMap;

use ppt_dataset::Track;
use ppt_forecast::{
    forecast_pool, live_scenes, AgentForecast, ConstantVelocity, ForecastModel, Forecaster,
    ModelChoice, ModelForecaster, SampleConfig, LIVE_SCENES_PER_BATCH,
};
use ppt_msgs::autoware_perception_msgs::{
    PredictedObject, PredictedObjectKinematics, PredictedObjects, PredictedPath, TrackedObject,
    TrackedObjects,
};
use ppt_msgs::builtin_interfaces::Duration;
use ppt_msgs::geometry_msgs;

use crate::convert;
use crate::error::{PipelineError, Result};
use crate::Counters;

/// What forecasts.
pub enum ForecastBackend {
    /// One mode with probability 1 (the baseline).
    ConstantVelocity,
    /// A trained model.
    Model(Box<ForecastModel>),
}

/// The stage.
pub struct ForecasterStage {
    backend: ForecastBackend,
    sample: SampleConfig,
    /// Recent states per track id, oldest first, with the track's class and latest message.
    history: BTreeMap<u64, Track>,
    /// Most paths published per object (most probable first); `None`: every mode.
    max_modes: Option<usize>,
    /// Most poses per published path; `None`: the whole forecast.
    horizon_steps: Option<usize>,
    /// Scenes per forward pass of a model.
    scenes_per_batch: usize,
    /// Threads running forward passes of a model at once (`None`: the stage's own thread).
    pool: Option<rayon::ThreadPool>,
    /// The registry whose live version the stage follows, with the version it runs.
    follow: Option<Follow>,
    /// The `model` parameter (or choice) the stage was made from, for its version messages.
    model: String,
    counters: Counters,
}

/// A model registry followed between frames ([`ForecasterStage::handle_tracks`]).
struct Follow {
    registry: ppt_forecast::registry::Registry,
    /// The version forecasting.
    version: u32,
    /// The newest version looked at: the running one, or one that did not load or fit (not
    /// tried again until `current` names another).
    seen: u32,
    checked: std::time::Instant,
    /// Frames forecast by each version.
    frames: BTreeMap<u32, u64>,
    /// A version being loaded on its own thread.
    pending: Option<(u32, std::sync::mpsc::Receiver<LoadedModel>)>,
}

/// A model loaded for a swap, or why it did not load.
type LoadedModel =
    std::result::Result<(ForecastModel, ppt_forecast::SavedConfig), ppt_forecast::ForecastError>;

/// How often a followed registry's `current` is looked at.
const FOLLOW_EVERY: std::time::Duration = std::time::Duration::from_millis(200);

/// Every core this process may use.
pub fn all_cores() -> usize {
    std::thread::available_parallelism().map_or(1, usize::from)
}

impl ForecasterStage {
    /// A constant-velocity stage with the default windows (2 s past, 3 s future at 10 Hz).
    pub fn constant_velocity() -> Self {
        Self::new(ForecastBackend::ConstantVelocity, SampleConfig::default())
    }

    /// A stage around the chosen forecaster (a model with the windows it was trained with).
    pub fn from_choice(choice: &ModelChoice) -> Result<Self> {
        let loading = |source| PipelineError::Forecast {
            what: format!("loading model {choice}"),
            source,
        };
        let Some((model, saved)) = choice.load().map_err(loading)? else {
            return Ok(Self::constant_velocity());
        };
        let frozen = model.frozen().map_err(loading)?;
        let mut stage = Self::new(ForecastBackend::Model(Box::new(frozen)), saved.sample);
        stage.model = choice.to_string();
        stage.set_parallelism(LIVE_SCENES_PER_BATCH, 0)?;
        if let Some(registry) = choice.registry() {
            let (version, _) = registry.current().map_err(loading)?;
            stage.follow = Some(Follow {
                registry,
                version,
                seen: version,
                checked: std::time::Instant::now(),
                frames: BTreeMap::new(),
                pending: None,
            });
        }
        Ok(stage)
    }

    /// The stage the `forecaster` parameters describe: the model (or constant velocity), the
    /// output limits, the scene size and the parallelism.
    pub fn from_params(p: &crate::config::ForecasterParams) -> Result<Self> {
        let choice: ModelChoice = p.model.parse().map_err(|source| PipelineError::Forecast {
            what: "forecaster.model".into(),
            source,
        })?;
        let mut stage = Self::from_choice(&choice)?;
        stage.model.clone_from(&p.model);
        let horizon_s = p.horizon()?;
        let horizon_steps =
            (horizon_s > 0.0).then(|| ((horizon_s * stage.sample.hz).round() as usize).max(1));
        stage.set_output_limits((p.modes > 0).then_some(p.modes), horizon_steps)?;
        stage.set_max_agents(p.max_agents);
        stage.set_parallelism(p.scenes_per_batch, p.threads)?;
        Ok(stage)
    }

    /// What forecasts and with which windows, for a start-up log line.
    pub fn describe(&self) -> String {
        format!(
            "{} ({} Hz, {} past / {} future steps)",
            match self.backend {
                ForecastBackend::ConstantVelocity => "constant velocity",
                ForecastBackend::Model(_) => "a trained model",
            },
            self.sample.hz,
            self.sample.past_steps,
            self.horizon_steps.unwrap_or(self.sample.future_steps),
        )
    }

    fn new(backend: ForecastBackend, sample: SampleConfig) -> Self {
        Self {
            backend,
            sample,
            history: BTreeMap::new(),
            max_modes: None,
            horizon_steps: None,
            scenes_per_batch: LIVE_SCENES_PER_BATCH,
            pool: None,
            follow: None,
            model: ppt_forecast::CONSTANT_VELOCITY.into(),
            counters: Counters::default(),
        }
    }

    /// The registry version the stage runs (`None`: not following a registry).
    pub fn model_version(&self) -> Option<u32> {
        self.follow.as_ref().map(|f| f.version)
    }

    /// The `ppt_msgs/ModelVersion` of a frame of forecasts this stage just made: its header,
    /// the registry version that made it (0 when not following a registry) and the `model`
    /// parameter the stage was made from.
    pub fn version_msg(&self, predictions: &PredictedObjects) -> ppt_msgs::ppt_msgs::ModelVersion {
        ppt_msgs::ppt_msgs::ModelVersion {
            header: predictions.header.clone(),
            version: self.model_version().unwrap_or(0),
            model: self.model.clone(),
        }
    }

    /// Frames forecast by each registry version so far, oldest version first.
    pub fn frames_by_version(&self) -> Vec<(u32, u64)> {
        self.follow
            .as_ref()
            .map(|f| f.frames.iter().map(|(v, n)| (*v, *n)).collect())
            .unwrap_or_default()
    }

    /// `model=vNNNN frames_vNNNN=N ...` for the diagnostics line (empty when not following a
    /// registry): the live version and the frames each version forecast.
    pub fn model_report(&self) -> String {
        let Some(v) = self.model_version() else {
            return String::new();
        };
        let mut s = format!("model={}", ppt_forecast::registry::version_name(v));
        for (v, n) in self.frames_by_version() {
            s.push_str(&format!(
                " frames_{}={n}",
                ppt_forecast::registry::version_name(v)
            ));
        }
        s
    }

    /// Between frames: when the followed registry's live version changed, loads it whole on a
    /// thread of its own (the frames go on with the running model meanwhile) and swaps it in at
    /// the first frame after the load finished, so a frame is forecast by one model from start
    /// to end and no frame waits for a load. A version that does not load, or has other windows
    /// than the running one, is logged and counted, and the running model stays.
    fn follow_registry(&mut self) {
        let Some(follow) = &mut self.follow else {
            return;
        };
        if let Some((version, rx)) = &follow.pending {
            let version = *version;
            let loaded = match rx.try_recv() {
                Ok(loaded) => loaded,
                Err(std::sync::mpsc::TryRecvError::Empty) => return,
                Err(std::sync::mpsc::TryRecvError::Disconnected) => Err(
                    ppt_forecast::ForecastError::Data("the loading thread died".into()),
                ),
            };
            follow.pending = None;
            follow.seen = version;
            let was = follow.version;
            match loaded {
                Ok((model, saved))
                    if ppt_forecast::SampleConfig {
                        max_agents: self.sample.max_agents,
                        stride: self.sample.stride,
                        ..saved.sample
                    } == self.sample
                        || matches!(self.backend, ForecastBackend::ConstantVelocity) =>
                {
                    tracing::info!(
                        "forecaster: model {} live (was {})",
                        ppt_forecast::registry::version_name(version),
                        ppt_forecast::registry::version_name(was)
                    );
                    self.backend = ForecastBackend::Model(Box::new(model));
                    follow.version = version;
                    self.counters.inc("model_swaps");
                }
                Ok(_) => {
                    tracing::warn!(
                        "model registry: version {version} has other windows than the running model; kept the running one"
                    );
                    self.counters.inc("model_rejected_windows");
                }
                Err(e) => {
                    tracing::warn!("model registry: version {version} does not load: {e}");
                    self.counters.inc("model_load_error");
                }
            }
            return;
        }
        if follow.checked.elapsed() < FOLLOW_EVERY {
            return;
        }
        follow.checked = std::time::Instant::now();
        let (version, dir) = match follow.registry.current() {
            Ok(v) => v,
            Err(e) => {
                tracing::warn!("model registry: {e}");
                self.counters.inc("model_registry_error");
                return;
            }
        };
        if version == follow.seen {
            return;
        }
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let loaded =
                ppt_forecast::load_model(&dir).and_then(|(m, saved)| Ok((m.frozen()?, saved)));
            let _ = tx.send(loaded);
        });
        follow.pending = Some((version, rx));
    }

    /// The windows and rate the stage forecasts with.
    pub fn sample(&self) -> &SampleConfig {
        &self.sample
    }

    /// Puts at most `n` objects in one scene (default 64); a frame with more is split into
    /// scenes of nearby objects, all forecast in one batch.
    pub fn set_max_agents(&mut self, n: usize) {
        self.sample.max_agents = n.max(1);
    }

    /// Runs a model on `scenes_per_batch` scenes per forward pass, on `threads` threads counting
    /// the stage's own (0: every core), which also build the output messages. The forecasts
    /// depend on the batches only, not on the threads.
    pub fn set_parallelism(&mut self, scenes_per_batch: usize, threads: usize) -> Result<()> {
        self.scenes_per_batch = scenes_per_batch.max(1);
        let threads = if threads == 0 { all_cores() } else { threads };
        // The stage's own thread is one of the `threads`.
        self.pool = match self.backend {
            ForecastBackend::Model(_) => {
                forecast_pool(threads).map_err(|source| PipelineError::Forecast {
                    what: format!("starting {threads} forecasting threads"),
                    source,
                })?
            }
            ForecastBackend::ConstantVelocity => None,
        };
        Ok(())
    }

    /// Publishes at most `modes` paths per object (the most probable first) and at most
    /// `horizon_steps` poses per path; `None` keeps everything. Constant velocity forecasts
    /// exactly `horizon_steps`; a model cannot forecast further than it was trained to.
    pub fn set_output_limits(
        &mut self,
        modes: Option<usize>,
        horizon_steps: Option<usize>,
    ) -> Result<()> {
        if modes == Some(0) || horizon_steps == Some(0) {
            return Err(PipelineError::Forecaster(
                "modes and horizon must be at least 1".into(),
            ));
        }
        if let Some(steps) = horizon_steps {
            match self.backend {
                ForecastBackend::ConstantVelocity => self.sample.future_steps = steps,
                ForecastBackend::Model(_) if steps > self.sample.future_steps => {
                    return Err(PipelineError::Forecaster(format!(
                        "the model forecasts {} steps, fewer than the {steps} asked for",
                        self.sample.future_steps
                    )));
                }
                ForecastBackend::Model(_) => {}
            }
        }
        self.max_modes = modes;
        self.horizon_steps = horizon_steps;
        Ok(())
    }

    /// Frames in/out, forecasts made and drops by reason so far.
    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// Appends each valid object of `msg` to its track's history, drops what fell out of the
    /// past window, and returns the objects of this frame by track id (with their height).
    fn update_history<'m>(
        &mut self,
        msg: &'m TrackedObjects,
    ) -> BTreeMap<i64, (&'m TrackedObject, f64)> {
        let stamp = convert::stamp_of(&msg.header.stamp);
        let window_ns = self.sample.step_ns() * (self.sample.past_steps as i64 + 1);
        let mut ids = BTreeMap::new();
        for object in &msg.objects {
            let state = match convert::tracked_state_of(object) {
                Ok(s) => s,
                Err(e) => {
                    self.counters.inc(crate::detections::reason_of(&e));
                    continue;
                }
            };
            let track = self.history.entry(state.id).or_insert_with(|| Track {
                source: "live".into(),
                log: "live".into(),
                track_id: state.id as i64,
                class: state.class,
                states: Vec::new(),
            });
            if track.states.last().is_some_and(|s| s.stamp_ns >= stamp) {
                // A repeated or older stamp for this track: the tracker reset; start it over.
                track.states.clear();
                self.counters.inc("history_reset");
            }
            track.states.push(crate::dataset_state(stamp, &state));
            track.states.retain(|s| s.stamp_ns > stamp - window_ns);
            ids.insert(state.id as i64, (object, state.bbox.center.z));
        }
        // Forget tracks not seen within the past window.
        self.history.retain(|_, t| {
            t.states
                .last()
                .is_some_and(|s| s.stamp_ns > stamp - window_ns)
        });

        ids
    }

    /// Adds one frame of tracks to the histories without forecasting it: for a frame that a
    /// newer one has already superseded (a burst faster than the forecaster), so the next
    /// forecast still sees every observed step of each past.
    pub fn observe_tracks(&mut self, msg: &TrackedObjects) {
        self.counters.inc("frames_in");
        self.counters.inc("frames_superseded");
        self.update_history(msg);
    }

    /// Forecasts every object of one frame of tracks.
    pub fn handle_tracks(&mut self, msg: &TrackedObjects) -> Vec<PredictedObjects> {
        self.counters.inc("frames_in");
        self.follow_registry();
        if let Some(f) = &mut self.follow {
            *f.frames.entry(f.version).or_default() += 1;
        }
        let stamp = convert::stamp_of(&msg.header.stamp);
        let ids = self.update_history(msg);
        let present: Vec<&Track> = self
            .history
            .values()
            .filter(|t| ids.contains_key(&t.track_id))
            .collect();
        let scenes = live_scenes("live", &present, stamp, &self.sample);
        let forecasts = match &self.backend {
            ForecastBackend::ConstantVelocity => ConstantVelocity {
                sample: self.sample,
            }
            .forecast(&scenes),
            ForecastBackend::Model(model) => ModelForecaster {
                model,
                sample: self.sample,
                batch_scenes: self.scenes_per_batch,
                pool: self.pool.as_ref(),
            }
            .forecast(&scenes),
        };
        let forecasts: Vec<AgentForecast> = match forecasts {
            Ok(f) => f.into_iter().flatten().collect(),
            Err(e) => {
                tracing::warn!("forecast failed at {stamp} ns: {e}");
                self.counters.inc("forecast_error");
                Vec::new()
            }
        };
        let step = Duration {
            sec: 0,
            nanosec: u32::try_from(self.sample.step_ns()).unwrap_or(u32::MAX),
        };
        let limits = (self.max_modes, self.horizon_steps);
        let build = |part: &[AgentForecast]| -> Vec<PredictedObject> {
            part.iter()
                .filter_map(|f| {
                    ids.get(&f.track_id)
                        .map(|(o, z)| predicted_object(o, f, *z, &step, limits))
                })
                .collect()
        };
        // Tens of thousands of poses a frame: with a pool, its first thread builds the second
        // half of the messages while this thread builds the first.
        let objects: Vec<PredictedObject> = match &self.pool {
            Some(pool) if forecasts.len() >= 32 => {
                let (head, tail) = forecasts.split_at(forecasts.len() / 2);
                let mut second = Vec::new();
                let mut objects = Vec::new();
                pool.in_place_scope(|scope| {
                    let (build, second) = (&build, &mut second);
                    scope.spawn(move |_| *second = build(tail));
                    objects = build(head);
                });
                objects.append(&mut second);
                objects
            }
            _ => build(&forecasts),
        };
        self.counters.add("objects_forecast", objects.len() as u64);
        self.counters.add(
            "objects_skipped_short_past",
            (msg.objects.len() - objects.len()) as u64,
        );
        self.counters.inc("frames_out");
        vec![PredictedObjects {
            header: msg.header.clone(),
            objects,
        }]
    }
}

/// The rotation about z by the angle whose cosine and sine are `(c, s)` (a unit vector), without
/// trigonometry: `(w, z)` is `(1 + c, s)` normalised, the half-angle rotation. This runs for
/// every pose of every path, 26k times a frame at 150 objects.
fn half_angle_quaternion(c: f64, s: f64) -> geometry_msgs::Quaternion {
    let (w, z) = (1.0 + c, s);
    let norm = w.hypot(z);
    let (w, z) = if norm > 1e-12 {
        (w / norm, z / norm)
    } else {
        (0.0, 1.0) // a half turn
    };
    geometry_msgs::Quaternion {
        x: 0.0,
        y: 0.0,
        z,
        w,
    }
}

/// One object's forecast as a `PredictedObject`: the tracked state plus one path per mode, in
/// `map`, each pose heading along its path; `(max_modes, horizon_steps)` limit what is kept.
fn predicted_object(
    tracked: &ppt_msgs::autoware_perception_msgs::TrackedObject,
    f: &AgentForecast,
    z: f64,
    step: &Duration,
    (max_modes, horizon_steps): (Option<usize>, Option<usize>),
) -> PredictedObject {
    let mut modes: Vec<(&Vec<[f64; 2]>, f64)> = f
        .modes
        .iter()
        .zip(f.probabilities.iter().copied())
        .collect();
    if let Some(k) = max_modes {
        modes.sort_by(|a, b| b.1.total_cmp(&a.1));
        modes.truncate(k);
    }
    let frame = f.origin.map_frame();
    let heading0 = half_angle_quaternion(frame.cos, frame.sin);
    let paths = modes
        .into_iter()
        .map(|(mode, p)| {
            let mut prev = [f.origin.x, f.origin.y];
            let path = mode
                .iter()
                .take(horizon_steps.unwrap_or(usize::MAX))
                .map(|local| {
                    let [x, y] = frame.to_map(*local);
                    let (dx, dy) = (x - prev[0], y - prev[1]);
                    let norm = dx.hypot(dy);
                    // Heading along the path; the agent's own where it does not move.
                    let orientation = if norm > 1e-3 {
                        half_angle_quaternion(dx / norm, dy / norm)
                    } else {
                        heading0.clone()
                    };
                    prev = [x, y];
                    geometry_msgs::Pose {
                        position: geometry_msgs::Point { x, y, z },
                        orientation,
                    }
                })
                .collect();
            PredictedPath {
                path,
                time_step: step.clone(),
                confidence: p as f32,
            }
        })
        .collect();
    let k = &tracked.kinematics;
    PredictedObject {
        object_id: tracked.object_id.clone(),
        existence_probability: tracked.existence_probability,
        classification: tracked.classification.clone(),
        kinematics: PredictedObjectKinematics {
            initial_pose_with_covariance: k.pose_with_covariance.clone(),
            initial_twist_with_covariance: k.twist_with_covariance.clone(),
            initial_acceleration_with_covariance: k.acceleration_with_covariance.clone(),
            predicted_paths: paths,
        },
        shape: tracked.shape.clone(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::convert::{test_car, tracked_objects_msg, TrackedState};
    use nalgebra::{Point3, UnitQuaternion, Vector3};
    use ppt_forecast::{save_model, Device, ModelConfig, SavedConfig};

    /// The windows of [`tiny_model`].
    fn tiny_sample() -> SampleConfig {
        SampleConfig {
            past_steps: 4,
            future_steps: 6,
            ..Default::default()
        }
    }

    /// An untrained small model (seed `seed`) at [`tiny_sample`]'s windows, saved in `dir`.
    fn tiny_model(dir: &std::path::Path, seed: u64) {
        let sample = tiny_sample();
        let config = ModelConfig {
            d_model: 32,
            ..ModelConfig::for_samples(&sample)
        };
        let model = ForecastModel::new(config, seed, &Device::Cpu).unwrap();
        save_model(dir, &model, &SavedConfig::untrained(config, sample)).unwrap();
    }

    /// A model-backed stage publishes the same objects, in the same order and with the same
    /// paths, whether it runs on its own thread or spreads batches and messages over a pool.
    #[test]
    fn model_forecasts_do_not_depend_on_the_threads() {
        let sample = tiny_sample();
        let dir = tempfile::tempdir().unwrap();
        tiny_model(dir.path(), 7);
        // 150 cars on a 10 x 15 grid, 8 m apart, driving along x: several scenes a frame.
        let frame = |k: i64| {
            let stamp = k * sample.step_ns();
            let states: Vec<TrackedState> = (0..150u64)
                .map(|id| {
                    let (x, y) = ((id % 10) as f64 * 8.0, (id / 10) as f64 * 8.0);
                    test_car(id, Point3::new(x + k as f64, y, 0.8))
                })
                .collect();
            tracked_objects_msg(stamp, "map", &states)
        };
        let run = |threads: usize| {
            let mut stage =
                ForecasterStage::from_choice(&ModelChoice::Folder(dir.path().into())).unwrap();
            stage.set_parallelism(1, threads).unwrap();
            (0..6)
                .flat_map(|k| stage.handle_tracks(&frame(k)))
                .collect::<Vec<_>>()
        };
        let alone = run(1);
        let last = alone.last().unwrap();
        assert_eq!(last.objects.len(), 150);
        assert!(last
            .objects
            .iter()
            .all(|o| o.kinematics.predicted_paths.len() == 6));
        assert_eq!(run(3), alone);
    }

    /// Frames a burst superseded still extend the pasts: forecasting only the newest frame
    /// gives exactly the forecast of forecasting every frame.
    #[test]
    fn superseded_frames_still_feed_the_histories() {
        let sample = ForecasterStage::constant_velocity().sample;
        // Accelerating cars, so a missing step would change the velocity estimate.
        let frame = |k: i64| {
            let states: Vec<TrackedState> = (0..5u64)
                .map(|id| {
                    let x = 0.3 * (k * k) as f64 + id as f64 * 10.0;
                    test_car(id, Point3::new(x, id as f64 * 4.0, 0.8))
                })
                .collect();
            tracked_objects_msg(k * sample.step_ns(), "map", &states)
        };
        let mut every = ForecasterStage::constant_velocity();
        let all: Vec<_> = (0..6)
            .flat_map(|k| every.handle_tracks(&frame(k)))
            .collect();
        let mut newest = ForecasterStage::constant_velocity();
        (0..5).for_each(|k| newest.observe_tracks(&frame(k)));
        let last = newest.handle_tracks(&frame(5));
        assert_eq!(last.len(), 1);
        assert_eq!(last.last(), all.last());
        assert_eq!(last[0].objects.len(), 5);
        assert_eq!(newest.counters().get("frames_superseded"), 5);
        assert_eq!(newest.counters().get("frames_out"), 1);
        // Without the superseded frames the pasts are shorter and the forecasts differ.
        let mut cold = ForecasterStage::constant_velocity();
        let alone = cold.handle_tracks(&frame(5));
        assert_ne!(alone.last(), all.last());
    }

    /// A stage given a model registry follows its live version between frames: every frame is
    /// forecast (by one version), a new version takes over within the follow period, a
    /// rollback is followed too, and a version that does not load leaves the running one.
    #[test]
    fn a_followed_registry_swaps_versions_between_frames() {
        use ppt_forecast::registry::{Registry, VersionRecord};
        let sample = tiny_sample();
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a"), dir.path().join("b"));
        tiny_model(&a, 1);
        tiny_model(&b, 2);
        let root = dir.path().join("models");
        let reg = Registry::init(&root, &a, "first").unwrap();
        let frame = |k: i64| {
            let states: Vec<TrackedState> = (0..4u64)
                .map(|id| test_car(id, Point3::new(k as f64, id as f64 * 5.0, 0.8)))
                .collect();
            tracked_objects_msg(k * sample.step_ns(), "map", &states)
        };
        let mut stage = ForecasterStage::from_choice(&ModelChoice::Folder(root.clone())).unwrap();
        let mut out = Vec::new();
        for k in 0..6 {
            out.extend(stage.handle_tracks(&frame(k)));
        }
        assert_eq!(stage.model_version(), Some(1));
        let record = |note: &str| VersionRecord {
            version: 0,
            parent: Some(1),
            created_unix_s: 0.0,
            trained_on: vec![],
            held_out: vec![],
            min_ade: None,
            parent_min_ade: None,
            note: note.into(),
        };
        reg.commit(&b, record("second")).unwrap();
        // The frame after the follow period starts the load; the running model forecasts it and
        // the frames until the load is done, the new one the frames after.
        let settle = std::time::Duration::from_millis(600);
        std::thread::sleep(FOLLOW_EVERY + std::time::Duration::from_millis(50));
        out.extend(stage.handle_tracks(&frame(6)));
        assert_eq!(stage.model_version(), Some(1));
        std::thread::sleep(settle);
        for k in 7..12 {
            out.extend(stage.handle_tracks(&frame(k)));
        }
        assert_eq!(stage.model_version(), Some(2));
        assert_eq!(stage.frames_by_version(), [(1, 7), (2, 5)]);
        assert_eq!(out.len(), 12, "no frame lost");
        assert_eq!(stage.counters().get("model_swaps"), 1);
        assert!(stage
            .model_report()
            .starts_with("model=v0002 frames_v0001=7"));
        // A different model forecasts the same frame differently.
        let mut only_a = ForecasterStage::from_choice(&ModelChoice::Folder(a.clone())).unwrap();
        let from_a: Vec<_> = (0..12)
            .flat_map(|k| only_a.handle_tracks(&frame(k)))
            .collect();
        assert_eq!(from_a[6], out[6]);
        assert_ne!(from_a[11], out[11]);
        // Rollback, then a broken version: the stage follows the first and keeps v1 on the second.
        reg.set_current(1).unwrap();
        std::thread::sleep(FOLLOW_EVERY + std::time::Duration::from_millis(50));
        stage.handle_tracks(&frame(12));
        std::thread::sleep(settle);
        stage.handle_tracks(&frame(13));
        assert_eq!(stage.model_version(), Some(1));
        let n = reg.commit(&b, record("broken")).unwrap();
        std::fs::write(root.join(format!("v{n:04}/model.safetensors")), b"junk").unwrap();
        std::thread::sleep(FOLLOW_EVERY + std::time::Duration::from_millis(50));
        stage.handle_tracks(&frame(14));
        std::thread::sleep(settle);
        assert_eq!(stage.handle_tracks(&frame(15)).len(), 1);
        assert_eq!(stage.counters().get("model_load_error"), 1);
        assert_eq!(stage.counters().get("model_swaps"), 2);
        // The frames after it are v1's, not the broken version's, and it is not tried again.
        std::thread::sleep(FOLLOW_EVERY + std::time::Duration::from_millis(50));
        stage.handle_tracks(&frame(16));
        assert_eq!(stage.model_version(), Some(1));
        assert!(
            stage.frames_by_version().iter().all(|(v, _)| *v != n),
            "{:?}",
            stage.frames_by_version()
        );
        assert_eq!(stage.counters().get("model_load_error"), 1);
    }

    #[test]
    fn half_angle_quaternion_is_the_rotation_about_z() {
        for i in -16..=16 {
            let yaw = std::f64::consts::PI * f64::from(i) / 16.0;
            let q = half_angle_quaternion(yaw.cos(), yaw.sin());
            let want = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
            // q and -q are the same rotation.
            let same = |sign: f64| {
                (q.w - sign * want.w).abs() < 1e-12 && (q.z - sign * want.k).abs() < 1e-12
            };
            assert!(same(1.0) || same(-1.0), "yaw {yaw}: {q:?} vs {want:?}");
            assert_eq!((q.x, q.y), (0.0, 0.0));
        }
    }
}
