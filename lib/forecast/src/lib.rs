//! Multi-modal motion forecasting for ppt-ros: scenes cut from trajectory tables, a small
//! transformer forecaster in candle (CPU), its training (pretraining on pseudo-labels and
//! finetuning on labels), AV2-style metrics and a constant-velocity baseline.

#![deny(missing_docs)]

pub mod anchors;
pub mod batch;
pub mod bench;
mod checkpoint;
mod choice;
pub mod e2e;
mod error;
mod forecast;
mod fused;
pub mod grid;
mod live;
pub mod metrics;
pub mod model;
pub mod nn;
pub mod params;
pub mod plausible;
mod plot;
mod predictions;
pub mod registry;
pub mod scene;
pub mod split;
pub mod stream;
pub mod train;

pub use batch::{constant_velocity, Batch};
/// The candle device type, re-exported so that callers need no candle dependency.
pub use candle_core::Device;
pub use checkpoint::{
    load_model, load_model_from, save_model, SavedConfig, CONFIG_FILE, MAX_HZ, MAX_STEPS,
    WEIGHTS_FILE,
};
pub use choice::{
    shipped_model, ModelChoice, CONSTANT_VELOCITY, SHIPPED, SHIPPED_CONFIG, SHIPPED_METRICS,
};
pub use e2e::{
    evaluate_end_to_end, E2eConfig, E2eReport, E2eRow, ForecastObject, ForecastPath, GtAgent,
};
pub use error::ForecastError;
pub use forecast::{
    forecast_pool, AgentForecast, ConstantVelocity, Forecaster, ModelForecaster,
    LIVE_SCENES_PER_BATCH,
};
pub use live::live_scenes;
pub use metrics::{evaluate, MetricsReport, MetricsRow};
pub use model::{ForecastModel, ModelConfig, ModelSize, DEFAULT_D_MODEL};
pub use plot::plot_curves;
pub use predictions::write_predictions;
pub use scene::{build_scenes, MapFrame, Pose2, SampleConfig, Scene, SceneAgent, MAX_PHASES};
pub use split::{pick_val_logs, select_tracks, split_by_logs};
pub use stream::{DatasetStream, StreamOptions, StreamSummary};
pub use train::{
    distill, distill_on, train, train_on, EpochStats, TrainConfig, TrainData, TrainReport,
};
