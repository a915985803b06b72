//! `ppt eval ...`: one variant per kind of evaluation, each implemented in its own module.

use clap::Subcommand;

/// What to evaluate.
#[derive(Subcommand)]
pub enum EvalCommand {
    /// KITTI 3D MOT evaluation of tracking results (sAMOTA, CLEAR MOT, HOTA).
    Tracking(super::eval_tracking::EvalTrackingArgs),
    /// Detector statistics of PointRCNN on KITTI (and optionally a simulated profile).
    Detections(super::eval_detections::EvalDetectionsArgs),
    /// Forecasting metrics (minADE6, minFDE6, MR@2m, Brier-minFDE) of a model or `cv`.
    Forecast(super::eval_forecast::EvalForecastArgs),
}

impl EvalCommand {
    /// Runs the chosen evaluation.
    pub fn run(self) -> anyhow::Result<()> {
        match self {
            EvalCommand::Tracking(a) => a.run(),
            EvalCommand::Detections(a) => a.run(),
            EvalCommand::Forecast(a) => super::eval_forecast::run(a),
        }
    }
}
