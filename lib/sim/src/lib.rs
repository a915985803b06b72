//! A synthetic driving world with simulated 3D detectors of known quality.
//!
//! PPT pretrains forecasters on trajectories from several detectors of different quality. This
//! crate provides the world ([`World`]: highway, intersection and urban scenarios with IDM car
//! following, pure-pursuit bicycle-model vehicles and social-force pedestrians), detectors
//! defined by error profiles ([`DetectorProfile`], [`Detector`]), a [`Simulation`] that ties them
//! together frame by frame, and the detector statistics ([`detector_stats`]) used both to
//! measure a real detector and to check that a simulated one reproduces it.

mod classes;
mod error;
mod grid;
mod network;
mod path;
mod pedestrian;
mod rng;
mod scenario;
mod vehicle;
mod world;

pub use classes::{motion_limits, MotionLimits};
pub use error::SimError;
pub use rng::derive_seed;
pub use scenario::{Scenario, ScenarioConfig};
pub use world::{GtObject, SimFrame, World, FRAME_DT, FRAME_NS};
