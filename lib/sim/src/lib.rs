//! A synthetic driving world with simulated 3D detectors of known quality.
//!
//! PPT pretrains forecasters on trajectories from several detectors of different quality. This
//! crate provides the world ([`World`]: highway, intersection and urban scenarios with IDM car
//! following, pure-pursuit bicycle-model vehicles and social-force pedestrians), detectors
//! defined by error profiles ([`DetectorProfile`], [`Detector`]), a [`Simulation`] that ties them
//! together frame by frame, and the detector statistics ([`detector_stats`]) used both to
//! measure a real detector and to check that a simulated one reproduces it. [`VisibilityRule`]
//! says which ground-truth objects the ego's sensor could see: the one rule behind both the bag
//! writer (`ppt sim`'s `/ground_truth/visibility`) and the simulated studies' tracking scores.

#![deny(missing_docs)]

mod classes;
mod detector;
mod error;
mod grid;
mod network;
mod occlusion;
mod path;
mod pedestrian;
mod profile;
mod rng;
mod scenario;
mod simulation;
mod stats;
mod vehicle;
mod visibility;
mod world;

pub use classes::{motion_limits, MotionLimits};
pub use detector::{ground_truth_in_base, Detector, DetectorFrame};
pub use error::SimError;
pub use profile::{builtin_names, ClassProfile, ClutterProfile, DetectorProfile};
pub use rng::derive_seed;
pub use scenario::{Scenario, ScenarioConfig};
pub use simulation::{
    kitti_like_configs, measure_throughput, simulate_detector_stats, stats_frame, SimOutput,
    SimThroughput, Simulation,
};
pub use stats::{
    compare_stats, detector_stats, format_table, match_radius, ClassStats, DetectorStats,
    FigureComparison, RangeBin, StatsConfig, StatsFrame, Summary,
};
pub use visibility::{Visibility, VisibilityRule, KITTI_LABEL_MAX_OCCLUSION};
pub use world::{GtObject, SimFrame, World, FRAME_DT, FRAME_NS};
