//! Built-in scenarios: which road network, how many agents of which classes, where the ego starts.

use std::str::FromStr;

use nalgebra::Vector2;
use ppt_geometry::{ObjectClass, StampNs};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::network::{highway_loop, EdgeSpec, GraphSpec, RoadNetwork};
use crate::SimError;

/// A kind of driving world.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "snake_case")]
pub enum Scenario {
    /// A multi-lane motorway loop: lane changes and speed differences, cars, trucks, buses.
    Highway,
    /// A signalised crossroads in a small grid: turns, stop-and-go, crossing pedestrians.
    Intersection,
    /// A small curvy street network: parked cars, pedestrians, crossings, cyclists.
    Urban,
}

impl Scenario {
    /// Every scenario, in a fixed order.
    pub const ALL: [Scenario; 3] = [Scenario::Highway, Scenario::Intersection, Scenario::Urban];

    /// The scenario's name as used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Scenario::Highway => "highway",
            Scenario::Intersection => "intersection",
            Scenario::Urban => "urban",
        }
    }

    /// Number of agents (excluding the ego) when the config does not say.
    pub fn default_agents(self) -> usize {
        match self {
            Scenario::Highway => 120,
            Scenario::Intersection => 60,
            Scenario::Urban => 150,
        }
    }

    /// Relative frequency of each moving class.
    pub(crate) fn class_mix(self) -> &'static [(ObjectClass, f64)] {
        match self {
            Scenario::Highway => &[
                (ObjectClass::Car, 0.78),
                (ObjectClass::Truck, 0.17),
                (ObjectClass::Bus, 0.05),
            ],
            Scenario::Intersection => &[
                (ObjectClass::Car, 0.55),
                (ObjectClass::Truck, 0.04),
                (ObjectClass::Bus, 0.03),
                (ObjectClass::Bicycle, 0.10),
                (ObjectClass::Pedestrian, 0.28),
            ],
            Scenario::Urban => &[
                (ObjectClass::Car, 0.50),
                (ObjectClass::Truck, 0.04),
                (ObjectClass::Bus, 0.03),
                (ObjectClass::Bicycle, 0.10),
                (ObjectClass::Pedestrian, 0.33),
            ],
        }
    }

    /// Fraction of the agents that are parked cars.
    pub(crate) fn parked_fraction(self) -> f64 {
        match self {
            Scenario::Urban => 0.25,
            Scenario::Intersection => 0.1,
            Scenario::Highway => 0.0,
        }
    }

    /// Builds the road network sized for `vehicles` moving vehicles.
    pub(crate) fn network(self, vehicles: usize, rng: &mut ChaCha8Rng) -> RoadNetwork {
        match self {
            Scenario::Highway => {
                let radius = 250.0;
                let needed = vehicles as f64 * 45.0 / 6.0;
                let straight = ((needed - 2.0 * std::f64::consts::PI * radius) / 2.0).max(1200.0);
                highway_loop(straight, radius, 3, 30.0)
            }
            Scenario::Intersection => {
                let spacing = (30.0 + vehicles as f64 * 1.2).max(110.0);
                grid_network(3, spacing, 0.0, rng, |a, b| {
                    usize::from(a == 4 || b == 4) + 1
                })
            }
            Scenario::Urban => {
                let mut k = 4usize;
                while (k * (k - 1) * 4) as f64 * 110.0 < vehicles as f64 * 35.0 {
                    k += 1;
                }
                grid_network(k, 140.0, 15.0, rng, |_, _| 1)
            }
        }
    }

    /// Lane and arc length where the ego starts.
    pub(crate) fn ego_start(self, net: &RoadNetwork) -> (usize, f64) {
        let lane = match self {
            Scenario::Highway => 1,
            Scenario::Intersection => net
                .lanes
                .iter()
                .position(|l| l.signal.is_some_and(|s| s.node == 4))
                .unwrap_or(0),
            Scenario::Urban => 0,
        };
        (lane, 5.0)
    }
}

impl std::fmt::Display for Scenario {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Scenario {
    type Err = SimError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|c| c.name() == s.trim().to_ascii_lowercase())
            .ok_or_else(|| SimError::UnknownScenario {
                name: s.to_string(),
                valid: Self::ALL.map(Scenario::name).join(", "),
            })
    }
}

/// Everything that determines a world: same config, same frames, bit for bit.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ScenarioConfig {
    /// Which world.
    pub scenario: Scenario,
    /// Seed of every random choice.
    pub seed: u64,
    /// Number of agents besides the ego (moving and parked); `None` for the scenario default.
    pub agents: Option<usize>,
    /// Stamp of the first frame.
    pub start_stamp_ns: StampNs,
}

impl ScenarioConfig {
    /// A config with the default agent count, starting at stamp 0.
    pub fn new(scenario: Scenario, seed: u64) -> Self {
        Self {
            scenario,
            seed,
            agents: None,
            start_stamp_ns: 0,
        }
    }
}

/// A k x k grid of junctions `spacing` metres apart, node positions jittered by up to `jitter`,
/// roads bulging by up to `jitter / 2`, with `lanes(a, b)` lanes per direction on each road.
fn grid_network(
    k: usize,
    spacing: f64,
    jitter: f64,
    rng: &mut ChaCha8Rng,
    lanes: impl Fn(usize, usize) -> usize,
) -> RoadNetwork {
    let mut nodes = Vec::with_capacity(k * k);
    for j in 0..k {
        for i in 0..k {
            let dx = if jitter > 0.0 {
                rng.random_range(-jitter..jitter)
            } else {
                0.0
            };
            let dy = if jitter > 0.0 {
                rng.random_range(-jitter..jitter)
            } else {
                0.0
            };
            nodes.push(Vector2::new(
                i as f64 * spacing + dx,
                j as f64 * spacing + dy,
            ));
        }
    }
    let mut edges = Vec::new();
    for j in 0..k {
        for i in 0..k {
            let a = j * k + i;
            for b in [(i + 1 < k).then_some(a + 1), (j + 1 < k).then_some(a + k)]
                .into_iter()
                .flatten()
            {
                let bulge = if jitter > 0.0 {
                    rng.random_range(-jitter..jitter) / 2.0
                } else {
                    0.0
                };
                edges.push(EdgeSpec {
                    a,
                    b,
                    lanes: lanes(a, b),
                    bulge,
                    speed_limit: 13.9,
                });
            }
        }
    }
    let offsets = (0..nodes.len())
        .map(|_| rng.random_range(0.0..60.0))
        .collect();
    GraphSpec {
        nodes,
        edges,
        sidewalks: true,
    }
    .build(offsets)
}
