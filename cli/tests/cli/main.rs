//! The `ppt` binary's integration tests that need no DDS, in one test binary: each integration
//! test binary links the whole dependency tree, so one instead of seven saves minutes of CI on two
//! cores. One module per area; `dds_pipeline` (processes over DDS, inside `scripts/netns`) stays a
//! binary of its own.

#[path = "../common/mod.rs"]
mod common;

mod bag_interop;
mod datasets;
mod eval_forecast;
mod experiments_av2;
mod experiments_quick;
mod export;
mod fuzz;
mod kitti_import;
mod models;
mod reliability;
mod render;
mod report_html;
mod run_pipeline;
mod shipped_model;
mod sim_bag;
mod tracking_kitti;
