//! The simulated world: spawns agents for a scenario and advances them at 10 Hz, producing
//! exact ground truth and the ego pose every frame.

use nalgebra::{Point3, Vector2, Vector3};
use ppt_geometry::{angle_diff, pose_from_xyz_yaw, Box3, ObjectClass, Pose, StampNs};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::classes::{motion_limits, sample_size, vehicle_params};
use crate::grid::SpatialGrid;
use crate::network::{RoadNetwork, STOP_LINE_BACK};
use crate::pedestrian::{choose_next, Pedestrian, NEIGHBOUR_RADIUS};
use crate::rng::derive_seed;
use crate::scenario::ScenarioConfig;
use crate::vehicle::{choose_successor, idm_accel, Vehicle};
use crate::SimError;

/// Simulation step and output period, seconds.
pub const FRAME_DT: f64 = 0.1;
/// Simulation step and output period, nanoseconds.
pub const FRAME_NS: StampNs = 100_000_000;
/// Steps between two lane-change decisions of the same vehicle.
const LANE_CHANGE_PERIOD: u64 = 10;

/// One object's exact state, in the map frame.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GtObject {
    /// Stable id for the whole run.
    pub id: u64,
    /// Semantic class.
    pub class: ObjectClass,
    /// Box in the map frame (geometric centre; the ground is z = 0).
    pub bbox: Box3,
    /// Velocity in the map frame, m/s.
    pub velocity: Vector3<f64>,
}

/// Everything true about one instant: when, where the ego is, and every other object.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SimFrame {
    /// Time of the frame.
    pub stamp_ns: StampNs,
    /// Pose of the ego's `base_link` (on the ground below its centre) in `map`.
    pub ego_pose: Pose,
    /// Every object except the ego, ordered by id.
    pub ground_truth: Vec<GtObject>,
}

/// A car parked at the kerb.
#[derive(Debug, Clone)]
struct Parked {
    size: Vector3<f64>,
    pos: Vector2<f64>,
    yaw: f64,
}

/// Control decided for a vehicle from the state at the start of a step.
struct Control {
    accel: f64,
    yaw_rate: f64,
    lane_change: Option<(usize, f64)>,
}

/// A deterministic driving world: same config, bit-identical frames.
#[derive(Debug, Clone)]
pub struct World {
    config: ScenarioConfig,
    net: RoadNetwork,
    /// Vehicle 0 is the ego.
    vehicles: Vec<Vehicle>,
    peds: Vec<Pedestrian>,
    parked: Vec<Parked>,
    rng: ChaCha8Rng,
    frame: u64,
    lane_lists: Vec<Vec<(f64, usize)>>,
}

impl World {
    /// Builds the scenario's network and places the ego and the agents.
    pub fn new(config: ScenarioConfig) -> Result<Self, SimError> {
        let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(config.seed, "world"));
        let scenario = config.scenario;
        let total = config.agents.unwrap_or_else(|| scenario.default_agents());
        let parked_wanted = (total as f64 * scenario.parked_fraction()).round() as usize;
        let mix = scenario.class_mix();
        let weight_sum: f64 = mix.iter().map(|m| m.1).sum();
        let mut classes: Vec<ObjectClass> = (0..total - parked_wanted.min(total))
            .map(|_| {
                let mut u = rng.random_range(0.0..weight_sum);
                for &(c, w) in mix {
                    if u < w {
                        return c;
                    }
                    u -= w;
                }
                ObjectClass::Car
            })
            .collect();
        let n_vehicles = classes.iter().filter(|c| c.is_vehicle()).count();
        let net = scenario.network(n_vehicles + 1, &mut rng);
        if net.sidewalk.is_empty() {
            for c in &mut classes {
                if *c == ObjectClass::Pedestrian {
                    *c = ObjectClass::Car;
                }
            }
        }
        let mut world = World {
            config,
            lane_lists: vec![Vec::new(); net.lanes.len()],
            net,
            vehicles: Vec::new(),
            peds: Vec::new(),
            parked: Vec::new(),
            rng,
            frame: 0,
        };
        let (ego_lane, ego_s) = scenario.ego_start(&world.net);
        world.spawn_vehicle(ObjectClass::Car, Some((ego_lane, ego_s)))?;
        for (placed, c) in classes.into_iter().enumerate() {
            let ok = if c == ObjectClass::Pedestrian {
                world.spawn_pedestrian()
            } else {
                world.spawn_vehicle(c, None).is_ok()
            };
            if !ok {
                return Err(SimError::TooManyAgents {
                    scenario: scenario.name().to_string(),
                    requested: total,
                    placed,
                });
            }
        }
        world.spawn_parked(parked_wanted);
        Ok(world)
    }

    /// The config this world was built from.
    pub fn config(&self) -> &ScenarioConfig {
        &self.config
    }

    /// Number of objects besides the ego (moving and parked).
    pub fn agent_count(&self) -> usize {
        self.vehicles.len() - 1 + self.peds.len() + self.parked.len()
    }

    /// Number of moving agents (including the ego), i.e. agent updates per step.
    pub fn moving_agents(&self) -> usize {
        self.vehicles.len() + self.peds.len()
    }

    /// Returns the current frame and advances the world by one step.
    pub fn step(&mut self) -> SimFrame {
        let frame = self.snapshot();
        self.advance();
        frame
    }

    fn time(&self) -> f64 {
        self.frame as f64 * FRAME_DT
    }

    fn spawn_vehicle(
        &mut self,
        class: ObjectClass,
        at: Option<(usize, f64)>,
    ) -> Result<(), SimError> {
        let size = sample_size(class, &mut self.rng);
        let params = vehicle_params(class);
        let lateral = if class == ObjectClass::Bicycle {
            -1.0
        } else {
            0.0
        };
        let temperament = if class == ObjectClass::Bicycle {
            self.rng.random_range(4.0..7.0)
        } else {
            self.rng.random_range(0.85..1.15)
        };
        let road: Vec<usize> = (0..self.net.lanes.len())
            .filter(|&l| !self.net.lanes[l].connector && self.net.lanes[l].path.length() > 20.0)
            .collect();
        let total_len: f64 = road.iter().map(|&l| self.net.lanes[l].path.length()).sum();
        for _ in 0..200 {
            let (lane, s) = match at {
                Some(p) => p,
                None => {
                    let mut u = self.rng.random_range(0.0..total_len.max(1.0));
                    let mut pick = road.first().copied().unwrap_or(0);
                    for &l in &road {
                        let len = self.net.lanes[l].path.length();
                        pick = l;
                        if u < len {
                            break;
                        }
                        u -= len;
                    }
                    let len = self.net.lanes[pick].path.length();
                    (pick, self.rng.random_range(5.0..(len - 5.0).max(5.1)))
                }
            };
            let Some(l) = self.net.lanes.get(lane) else {
                break;
            };
            let free = self
                .vehicles
                .iter()
                .filter(|o| o.lane == lane)
                .all(|o| (o.s - s).abs() > (o.size.x + size.x) / 2.0 + 6.0);
            if !free {
                continue;
            }
            let h = l.path.heading_at(s);
            let pos = l.path.point_at(s) + Vector2::new(-h.sin(), h.cos()) * lateral;
            let mut v = Vehicle {
                class,
                size,
                params,
                limits: motion_limits(class),
                lane,
                next: lane,
                s,
                pos,
                yaw: h,
                v: 0.0,
                temperament,
                lateral,
                cooldown: 0,
            };
            v.next = choose_successor(&self.net, lane, &mut self.rng);
            v.v = v.desired_speed(&self.net) * self.rng.random_range(0.4..0.9);
            self.vehicles.push(v);
            return Ok(());
        }
        Err(SimError::TooManyAgents {
            scenario: self.config.scenario.name().to_string(),
            requested: self.config.agents.unwrap_or(0),
            placed: self.vehicles.len(),
        })
    }

    fn spawn_pedestrian(&mut self) -> bool {
        let n = self.net.sidewalk.len();
        if n == 0 {
            return false;
        }
        let a = self.rng.random_range(0..n);
        let b = choose_next(&self.net, a, usize::MAX, &mut self.rng);
        let (pa, pb) = (self.net.sidewalk[a].pos, self.net.sidewalk[b].pos);
        let u: f64 = self.rng.random_range(0.1..0.9);
        let d = pb - pa;
        let yaw = d.y.atan2(d.x);
        let side = Vector2::new(-yaw.sin(), yaw.cos()) * self.rng.random_range(-0.4..0.4);
        let v_des = self.rng.random_range(0.9..1.6);
        self.peds.push(Pedestrian {
            size: sample_size(ObjectClass::Pedestrian, &mut self.rng),
            limits: motion_limits(ObjectClass::Pedestrian),
            pos: pa + d * u + side,
            vel: Vector2::new(yaw.cos(), yaw.sin()) * v_des,
            yaw,
            v_des,
            target: b,
            prev: a,
        });
        true
    }

    fn spawn_parked(&mut self, count: usize) {
        let mut spots = self.net.parking.clone();
        spots.shuffle(&mut self.rng);
        for spot in spots.into_iter().take(count) {
            let size = sample_size(ObjectClass::Car, &mut self.rng);
            self.parked.push(Parked {
                size,
                pos: spot.pos,
                yaw: spot.yaw,
            });
        }
    }

    fn snapshot(&self) -> SimFrame {
        let nv = self.vehicles.len() as u64;
        let np = self.peds.len() as u64;
        let boxed = |pos: Vector2<f64>, size: Vector3<f64>, yaw: f64| {
            Box3::new(Point3::new(pos.x, pos.y, size.z / 2.0), size, yaw)
        };
        let mut gt = Vec::with_capacity(self.agent_count());
        for (i, v) in self.vehicles.iter().enumerate().skip(1) {
            gt.push(GtObject {
                id: i as u64,
                class: v.class,
                bbox: boxed(v.pos, v.size, v.yaw),
                velocity: Vector3::new(v.v * v.yaw.cos(), v.v * v.yaw.sin(), 0.0),
            });
        }
        for (j, p) in self.peds.iter().enumerate() {
            gt.push(GtObject {
                id: nv + j as u64,
                class: ObjectClass::Pedestrian,
                bbox: boxed(p.pos, p.size, p.yaw),
                velocity: Vector3::new(p.vel.x, p.vel.y, 0.0),
            });
        }
        for (k, c) in self.parked.iter().enumerate() {
            gt.push(GtObject {
                id: nv + np + k as u64,
                class: ObjectClass::Car,
                bbox: boxed(c.pos, c.size, c.yaw),
                velocity: Vector3::zeros(),
            });
        }
        let ego_pose = self.vehicles.first().map_or_else(Pose::identity, |e| {
            pose_from_xyz_yaw(e.pos.x, e.pos.y, 0.0, e.yaw)
        });
        SimFrame {
            stamp_ns: self.config.start_stamp_ns + self.frame as i64 * FRAME_NS,
            ego_pose,
            ground_truth: gt,
        }
    }

    fn advance(&mut self) {
        let t = self.time();
        for list in &mut self.lane_lists {
            list.clear();
        }
        for (i, v) in self.vehicles.iter().enumerate() {
            if let Some(list) = self.lane_lists.get_mut(v.lane) {
                list.push((v.s, i));
            }
        }
        for list in &mut self.lane_lists {
            list.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        }
        let grid = SpatialGrid::build(
            self.vehicles
                .iter()
                .map(|v| v.pos)
                .chain(self.peds.iter().map(|p| p.pos)),
            10.0,
        );
        let controls: Vec<Control> = (0..self.vehicles.len())
            .map(|i| self.vehicle_control(i, t, &grid))
            .collect();
        let nv = self.vehicles.len();
        let forces: Vec<Vector2<f64>> = self
            .peds
            .iter()
            .enumerate()
            .map(|(j, p)| {
                let mut near = Vec::new();
                grid.for_each_near(p.pos, NEIGHBOUR_RADIUS, |k| {
                    if k >= nv && k - nv != j {
                        if let Some(q) = self.peds.get(k - nv) {
                            near.push(q.pos);
                        }
                    }
                });
                p.force(&self.net, near.into_iter(), p.must_wait(&self.net, t))
            })
            .collect();
        for (v, c) in self.vehicles.iter_mut().zip(controls) {
            if let Some((lane, s)) = c.lane_change {
                v.lane = lane;
                v.s = s;
                v.next = choose_successor(&self.net, lane, &mut self.rng);
                v.cooldown = 50;
            }
            v.integrate(c.accel, c.yaw_rate, FRAME_DT, &self.net, &mut self.rng);
        }
        for (p, f) in self.peds.iter_mut().zip(forces) {
            p.integrate(f, FRAME_DT, &self.net, &mut self.rng);
        }
        self.frame += 1;
    }

    /// The nearest vehicle ahead of arc length `s` on `lane` (continuing onto `next`), as
    /// (centre distance along the lanes, index).
    fn leader_on(&self, lane: usize, next: usize, s: f64, exclude: usize) -> Option<(f64, usize)> {
        let list = self.lane_lists.get(lane)?;
        let start = list.partition_point(|e| e.0 <= s);
        if let Some(&(sl, j)) = list.iter().skip(start).find(|e| e.1 != exclude) {
            return Some((sl - s, j));
        }
        let len = self.net.lanes.get(lane)?.path.length();
        let &(sl, j) = self.lane_lists.get(next)?.iter().find(|e| e.1 != exclude)?;
        Some((len - s + sl, j))
    }

    /// The nearest vehicle behind arc length `s` on `lane`, as (centre distance, index).
    fn follower_on(&self, lane: usize, s: f64, exclude: usize) -> Option<(f64, usize)> {
        let list = self.lane_lists.get(lane)?;
        let end = list.partition_point(|e| e.0 < s);
        list.iter()
            .take(end)
            .rev()
            .find(|e| e.1 != exclude)
            .map(|&(sf, j)| (s - sf, j))
    }

    fn bumper_gap(&self, i: usize, j: usize, centre_dist: f64) -> f64 {
        let (a, b) = (&self.vehicles[i], &self.vehicles[j]);
        centre_dist - (a.size.x + b.size.x) / 2.0
    }

    fn vehicle_control(&self, i: usize, t: f64, grid: &SpatialGrid) -> Control {
        let v = &self.vehicles[i];
        let p = &v.params;
        let v0 = v.desired_speed(&self.net);
        let mut accel = idm_accel(p, v.v, v0, None);
        let mut constrain =
            |gap: f64, vl: f64| accel = accel.min(idm_accel(p, v.v, v0, Some((gap, vl))));
        if let Some((d, j)) = self.leader_on(v.lane, v.next, v.s, i) {
            constrain(self.bumper_gap(i, j, d), self.vehicles[j].v);
        }
        let lane = self.net.lanes.get(v.lane);
        let len = lane.map_or(0.0, |l| l.path.length());
        if let Some(sig) = lane.and_then(|l| l.signal) {
            let d = len - STOP_LINE_BACK - v.s - v.size.x / 2.0;
            let can_stop = d > v.v * v.v / (2.0 * 4.0) || v.v < 1.0;
            if d > -0.5 && can_stop && !self.net.is_green(sig, t) {
                constrain(d.max(0.1), 0.0);
            }
        }
        let in_junction =
            lane.is_some_and(|l| l.connector || (l.signal.is_some() && len - v.s < 25.0));
        let fwd = Vector2::new(v.yaw.cos(), v.yaw.sin());
        let left = Vector2::new(-fwd.y, fwd.x);
        let reach = (v.v * 2.5).max(10.0);
        // Only pedestrians and crossing traffic in junctions are found through the grid.
        let query_radius = if in_junction || !self.peds.is_empty() {
            reach / 2.0 + 2.0
        } else {
            -1.0
        };
        grid.for_each_near(v.pos + fwd * (reach / 2.0), query_radius, |k| {
            if k == i {
                return;
            }
            if let Some(o) = self.vehicles.get(k) {
                if !in_junction {
                    return;
                }
                let crossing = angle_diff(o.yaw, v.yaw).abs();
                if !(30f64.to_radians()..150f64.to_radians()).contains(&crossing) {
                    return;
                }
                let sees = |me: &Vehicle, other: &Vehicle| {
                    let rel = other.pos - me.pos;
                    let f = Vector2::new(me.yaw.cos(), me.yaw.sin());
                    let dx = rel.dot(&f);
                    let dy = rel.dot(&Vector2::new(-f.y, f.x));
                    (dx > 0.0
                        && dx < (me.v * 2.5).max(10.0)
                        && dy.abs() < (me.size.y + other.size.x) / 2.0 + 0.3)
                        .then_some(dx)
                };
                if let Some(dx) = sees(v, o) {
                    if sees(o, v).is_none() || i > k {
                        constrain(dx - (v.size.x + o.size.y) / 2.0, 0.0);
                    }
                }
            } else if let Some(q) = self.peds.get(k - self.vehicles.len()) {
                let rel = q.pos - v.pos;
                let (dx, dy) = (rel.dot(&fwd), rel.dot(&left));
                if dx > 0.0 && dx < reach && dy.abs() < v.size.y / 2.0 + 1.0 {
                    constrain(dx - v.size.x / 2.0 - 0.5, 0.0);
                }
            }
        });
        let lane_change = if (self.frame + i as u64).is_multiple_of(LANE_CHANGE_PERIOD) {
            self.lane_change(i, v0)
        } else {
            None
        };
        Control {
            accel,
            yaw_rate: v.yaw_rate(&self.net),
            lane_change,
        }
    }

    /// MOBIL-style lane change: move to an adjacent lane when it offers a clearly better
    /// acceleration and the new follower would not have to brake hard. Slight keep-right bias.
    fn lane_change(&self, i: usize, v0: f64) -> Option<(usize, f64)> {
        let v = &self.vehicles[i];
        let lane = self.net.lanes.get(v.lane)?;
        if v.cooldown > 0 || v.class == ObjectClass::Bicycle || lane.connector {
            return None;
        }
        if v.s < 10.0 || v.s > lane.path.length() - 40.0 {
            return None;
        }
        let accel_behind = |leader: Option<(f64, usize)>| {
            let l = leader.map(|(d, j)| (self.bumper_gap(i, j, d), self.vehicles[j].v));
            idm_accel(&v.params, v.v, v0, l)
        };
        let current = accel_behind(self.leader_on(v.lane, v.next, v.s, i));
        let mut best: Option<(f64, usize, f64)> = None;
        for (cand, bias) in [(lane.left, -0.1), (lane.right, 0.3)] {
            let Some(c) = cand else { continue };
            let Some(cl) = self.net.lanes.get(c) else {
                continue;
            };
            let s = cl.path.project(v.pos, v.s - 15.0, v.s + 15.0);
            let next = cl.successors.first().copied().unwrap_or(c);
            let leader = self.leader_on(c, next, s, i);
            if leader.is_some_and(|(d, j)| self.bumper_gap(i, j, d) < 2.0 + 0.3 * v.v) {
                continue;
            }
            if let Some((d, j)) = self.follower_on(c, s, i) {
                let f = &self.vehicles[j];
                let gap = self.bumper_gap(i, j, d);
                let f_v0 = f.desired_speed(&self.net);
                if gap < 2.0 + 0.6 * f.v || idm_accel(&f.params, f.v, f_v0, Some((gap, v.v))) < -2.0
                {
                    continue;
                }
            }
            let gain = accel_behind(leader) - current + bias;
            if gain > 0.4 && best.is_none_or(|b| gain > b.0) {
                best = Some((gain, c, s));
            }
        }
        best.map(|(_, c, s)| (c, s))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;

    #[test]
    fn vehicles_stay_near_their_lanes() {
        for scenario in Scenario::ALL {
            let mut w = World::new(ScenarioConfig::new(scenario, 7)).unwrap();
            let mut sum = 0.0;
            let mut n = 0usize;
            for _ in 0..600 {
                w.step();
                for v in &w.vehicles {
                    let lane = &w.net.lanes[v.lane];
                    let off = (lane.path.lateral_offset(v.pos, v.s) - v.lateral).abs();
                    assert!(
                        off < LANE_WIDTH_TOLERANCE,
                        "{scenario}: vehicle {off} m off its lane"
                    );
                    sum += off;
                    n += 1;
                }
            }
            let mean = sum / n as f64;
            assert!(mean < 0.5, "{scenario}: mean lane offset {mean}");
        }
    }

    /// A lane change moves a vehicle one lane width over a few seconds.
    const LANE_WIDTH_TOLERANCE: f64 = crate::network::LANE_WIDTH + 0.7;

    #[test]
    fn highway_vehicles_change_lanes_and_urban_vehicles_stop_at_lights() {
        let mut w = World::new(ScenarioConfig::new(Scenario::Highway, 3)).unwrap();
        let mut changes = 0;
        for _ in 0..600 {
            let before: Vec<usize> = w.vehicles.iter().map(|v| v.lane).collect();
            w.step();
            changes += w
                .vehicles
                .iter()
                .zip(before)
                .filter(|(v, b)| v.lane != *b && !w.net.lanes[*b].successors.contains(&v.lane))
                .count();
        }
        assert!(changes > 5, "only {changes} lane changes");

        let mut w = World::new(ScenarioConfig::new(Scenario::Intersection, 3)).unwrap();
        let mut stopped_at_signal = 0;
        for _ in 0..600 {
            w.step();
            stopped_at_signal += w
                .vehicles
                .iter()
                .filter(|v| v.v < 0.1 && w.net.lanes[v.lane].signal.is_some())
                .count();
        }
        assert!(stopped_at_signal > 100, "{stopped_at_signal}");
    }
}
