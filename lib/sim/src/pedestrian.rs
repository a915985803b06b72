//! Pedestrian motion: a social-force model (attraction to the next sidewalk waypoint, repulsion
//! from nearby pedestrians) walking a random route over sidewalks and signalised crosswalks.

use nalgebra::{Vector2, Vector3};
use ppt_geometry::{angle_diff, wrap_angle};
use rand::Rng;

use crate::classes::MotionLimits;
use crate::network::RoadNetwork;

/// Relaxation time of the goal force, s.
const TAU: f64 = 0.5;
/// Strength (m/s^2) and range (m) of pedestrian-pedestrian repulsion.
const REPULSION_A: f64 = 2.0;
const REPULSION_B: f64 = 0.3;
/// Interaction radius beyond which neighbours are ignored, m.
pub(crate) const NEIGHBOUR_RADIUS: f64 = 3.0;
/// Distance at which a waypoint counts as reached, m.
const ARRIVAL_RADIUS: f64 = 1.0;

/// A pedestrian walking the sidewalk graph.
#[derive(Debug, Clone)]
pub(crate) struct Pedestrian {
    pub size: Vector3<f64>,
    pub limits: MotionLimits,
    pub pos: Vector2<f64>,
    pub vel: Vector2<f64>,
    pub yaw: f64,
    /// Preferred walking speed, m/s.
    pub v_des: f64,
    /// Sidewalk waypoint walked to.
    pub target: usize,
    /// Waypoint last reached (to avoid turning straight back).
    pub prev: usize,
}

impl Pedestrian {
    /// The social force on this pedestrian given its neighbours' positions and whether it is
    /// waiting at a kerb for a red light.
    pub fn force(
        &self,
        net: &RoadNetwork,
        neighbours: impl Iterator<Item = Vector2<f64>>,
        waiting: bool,
    ) -> Vector2<f64> {
        let goal = net.sidewalk.get(self.target).map_or(self.pos, |n| n.pos);
        let to_goal = goal - self.pos;
        let desired = if waiting || to_goal.norm() < 1e-6 {
            Vector2::zeros()
        } else {
            to_goal.normalize() * self.v_des.min(to_goal.norm() / TAU + 0.2)
        };
        let mut f = (desired - self.vel) / TAU;
        let heading = Vector2::new(self.yaw.cos(), self.yaw.sin());
        for q in neighbours {
            let d = self.pos - q;
            let dist = d.norm();
            if !(1e-6..=NEIGHBOUR_RADIUS).contains(&dist) {
                continue;
            }
            let n = d / dist;
            // Anisotropy: people ahead matter more than people behind.
            let cos = -n.dot(&heading);
            let w = 0.35 + 0.65 * (1.0 + cos) / 2.0;
            f += n * (REPULSION_A * ((self.size.y - dist) / REPULSION_B).exp() * w);
        }
        f
    }

    /// Whether the next leg is a crosswalk whose light is red for pedestrians.
    pub fn must_wait(&self, net: &RoadNetwork, t: f64) -> bool {
        let here = (net.sidewalk.get(self.prev).map_or(self.pos, |n| n.pos) - self.pos).norm()
            < ARRIVAL_RADIUS;
        here && net
            .sidewalk
            .get(self.prev)
            .and_then(|n| n.links.iter().find(|l| l.to == self.target))
            .and_then(|l| l.crossing)
            .is_some_and(|sig| !net.may_cross(sig, t))
    }

    /// Applies the force for `dt`, respecting speed, acceleration and turn-rate limits, then
    /// picks a new waypoint on arrival.
    pub fn integrate<R: Rng>(
        &mut self,
        force: Vector2<f64>,
        dt: f64,
        net: &RoadNetwork,
        rng: &mut R,
    ) {
        let a = if force.norm() > self.limits.max_accel {
            force.normalize() * self.limits.max_accel
        } else {
            force
        };
        let mut v = self.vel + a * dt;
        if v.norm() > self.limits.max_speed {
            v = v.normalize() * self.limits.max_speed;
        }
        self.pos += (self.vel + v) * (0.5 * dt);
        self.vel = v;
        if v.norm() > 0.2 {
            let max_turn = self.limits.max_yaw_rate * dt;
            let turn = angle_diff(v.y.atan2(v.x), self.yaw).clamp(-max_turn, max_turn);
            self.yaw = wrap_angle(self.yaw + turn);
        }
        let reached = net
            .sidewalk
            .get(self.target)
            .is_some_and(|n| (n.pos - self.pos).norm() < ARRIVAL_RADIUS);
        if reached {
            let next = choose_next(net, self.target, self.prev, rng);
            self.prev = self.target;
            self.target = next;
        }
    }
}

/// A random next waypoint from `at`, avoiding going straight back to `from` when possible.
pub(crate) fn choose_next<R: Rng>(net: &RoadNetwork, at: usize, from: usize, rng: &mut R) -> usize {
    let Some(node) = net.sidewalk.get(at) else {
        return at;
    };
    let options: Vec<usize> = node
        .links
        .iter()
        .map(|l| l.to)
        .filter(|&t| t != from)
        .collect();
    if options.is_empty() {
        return node.links.first().map_or(at, |l| l.to);
    }
    options
        .get(rng.random_range(0..options.len()))
        .copied()
        .unwrap_or(at)
}
