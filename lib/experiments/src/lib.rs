//! The PPT experiments: end-to-end forecasting mAP ([`e2e`]), pseudo-label quality
//! ([`quality`]), track smoothing ([`smoothing`]) and the study runner behind `ppt experiment`
//! ([`study`]) over simulated worlds ([`sim_data`]), and the online-loop study's configuration and
//! report ([`online`]).

#![deny(missing_docs)]

pub mod e2e;
pub mod e2e_tables;
mod error;
pub mod forecasting;
pub mod kitti_data;
pub mod online;
pub mod quality;
pub mod sim_data;
pub mod smoothing;
pub mod study;

pub use error::ExperimentError;
