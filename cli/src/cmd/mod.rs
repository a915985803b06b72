//! One module per subcommand. Modules adapt files and messages to the domain library and back;
//! algorithms live in the `lib/` crates.

pub mod bag;
pub mod bench;
pub mod bench_forecaster;
pub mod bench_pipeline;
pub mod bench_sim;
pub mod bench_tracker;
pub mod bench_train;
pub mod calibrate;
pub mod dataset;
pub mod e2e_forecast;
pub mod eval;
pub mod eval_detections;
pub mod eval_forecast;
pub mod eval_tracking;
pub mod experiment;
pub mod fresh;
pub mod import;
pub mod interrupt;
pub mod kitti_tracking;
pub mod launch;
pub mod node;
pub mod play;
pub mod run;
pub mod sim;
pub mod track_bag;
pub mod train;
