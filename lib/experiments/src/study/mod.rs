//! The study runner behind `ppt experiment`: configuration files, simulated data per seed, the
//! experiments, result tables and the written report.

pub mod config;
pub mod data;
pub mod examples;
pub mod html;
pub mod report;
pub mod run;
pub mod table;

pub use config::{StudyConfig, StudyKind};
pub use report::write_report;
pub use run::{run_study, StudyResult};
