//! The data of one seed of a simulated study: training worlds (labels and pseudo-labels of every
//! source) and validation worlds (labels, plus tracked pasts for the end-to-end study).

use std::collections::BTreeMap;
use std::str::FromStr;

use ppt_dataset::TrajectoryTable;
use ppt_sim::{Scenario, ScenarioConfig};
use ppt_tracking::{ConfigError, TrackerConfig};

use crate::e2e_tables::EgoPositions;
use crate::quality::HiddenStates;
use crate::sim_data::{simulate_log, SimLogSpec};
use crate::study::config::SimData;
use crate::ExperimentError;

/// Labels and pseudo-labels of one seed.
#[derive(Debug, Clone, Default)]
pub struct SeedData {
    /// Labels of the training worlds.
    pub train_gt: TrajectoryTable,
    /// Labels of the validation worlds.
    pub val_gt: TrajectoryTable,
    /// Pseudo-labels of the training worlds, by source.
    pub pseudo: BTreeMap<String, TrajectoryTable>,
    /// Tracks of the validation worlds, by source (inputs of the end-to-end study only).
    pub val_tracks: BTreeMap<String, TrajectoryTable>,
    /// Ego positions of every log.
    pub ego: EgoPositions,
    /// Labelled states of every log that the ego's sensor could not see (simulated logs only).
    pub hidden: HiddenStates,
    /// Object states of the training worlds beyond the labelling range (simulated logs only):
    /// don't-care when pseudo-labels are scored.
    pub unlabelled: TrajectoryTable,
}

/// A tracker configuration by name.
pub fn tracker_config(name: &str) -> Result<TrackerConfig, ExperimentError> {
    TrackerConfig::builtin(name).map_err(|e| match e {
        ConfigError::UnknownBuiltin { .. } => ExperimentError::InvalidInput {
            what: e.to_string(),
        },
        e => ExperimentError::Setup {
            what: format!("tracker {name}"),
            detail: e.to_string(),
        },
    })
}

/// Simulates every world of `seed`.
pub fn build_sim(sim: &SimData, seed: u64) -> Result<SeedData, ExperimentError> {
    let trackers = sim
        .trackers
        .iter()
        .map(|n| tracker_config(n).map(|c| (n.clone(), c)))
        .collect::<Result<Vec<_>, _>>()?;
    let frames = (sim.seconds * 10.0).round() as usize;
    let mut data = SeedData::default();
    for (si, name) in sim.scenarios.iter().enumerate() {
        let scenario = Scenario::from_str(name).map_err(|e| ExperimentError::InvalidInput {
            what: format!("scenario {name:?}: {e}"),
        })?;
        for (split, count, offset) in [("train", sim.train_worlds, 0), ("val", sim.val_worlds, 50)]
        {
            for w in 0..count {
                let world_seed = seed * 1000 + si as u64 * 100 + offset + w as u64;
                let log = format!("s{seed}-{name}-{split}{w}");
                let out = simulate_log(&SimLogSpec {
                    log: log.clone(),
                    world: ScenarioConfig {
                        agents: sim.agents,
                        ..ScenarioConfig::new(scenario, world_seed)
                    },
                    frames,
                    detectors: sim.detectors.clone(),
                    trackers: trackers.clone(),
                    label_range_m: sim.label_range_m,
                })?;
                data.hidden.insert(log.clone(), out.hidden);
                data.ego.insert(log, out.ego);
                let (gt, pseudo) = if split == "train" {
                    (&mut data.train_gt, &mut data.pseudo)
                } else {
                    (&mut data.val_gt, &mut data.val_tracks)
                };
                gt.extend(out.gt);
                if split == "train" {
                    data.unlabelled.extend(out.unlabelled);
                }
                for (source, table) in out.pseudo {
                    pseudo.entry(source).or_default().extend(table);
                }
            }
        }
    }
    Ok(data)
}
