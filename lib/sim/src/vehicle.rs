//! Vehicle motion: IDM car following along the lane, pure-pursuit steering on the lane centre
//! line, and a kinematic bicycle model, with lane transitions at lane ends.

use nalgebra::{Vector2, Vector3};
use ppt_geometry::{angle_diff, wrap_angle, ObjectClass};
use rand::Rng;

use crate::classes::{MotionLimits, VehicleParams};
use crate::network::RoadNetwork;

/// A vehicle (or cyclist) driving along lanes.
#[derive(Debug, Clone)]
pub(crate) struct Vehicle {
    pub class: ObjectClass,
    pub size: Vector3<f64>,
    pub params: VehicleParams,
    pub limits: MotionLimits,
    /// Lane currently followed.
    pub lane: usize,
    /// Lane chosen to follow after this one.
    pub next: usize,
    /// Arc length along `lane`.
    pub s: f64,
    pub pos: Vector2<f64>,
    pub yaw: f64,
    pub v: f64,
    /// Desired speed relative to the speed limit (driver temperament).
    pub temperament: f64,
    /// Offset from the lane centre (negative = right), used by cyclists keeping to the kerb.
    pub lateral: f64,
    /// Steps left before another lane change is considered.
    pub cooldown: u32,
}

/// IDM acceleration for speed `v`, desired speed `v0` and an optional leader (bumper gap,
/// leader speed).
pub(crate) fn idm_accel(p: &VehicleParams, v: f64, v0: f64, leader: Option<(f64, f64)>) -> f64 {
    let free = 1.0 - (v / v0.max(0.1)).powi(4);
    let interaction = leader.map_or(0.0, |(gap, vl)| {
        let s_star = p.min_gap
            + (v * p.headway + v * (v - vl) / (2.0 * (p.accel * p.decel).sqrt())).max(0.0);
        (s_star / gap.max(0.1)).powi(2)
    });
    p.accel * (free - interaction)
}

impl Vehicle {
    /// Point and heading `d` metres ahead along the lane and its chosen successor.
    pub fn lane_point_ahead(&self, net: &RoadNetwork, d: f64) -> (Vector2<f64>, f64) {
        let Some(lane) = net.lanes.get(self.lane) else {
            return (self.pos, self.yaw);
        };
        let target = self.s + d;
        let (path, s) = if target <= lane.path.length() {
            (&lane.path, target)
        } else {
            match net.lanes.get(self.next) {
                Some(n) => (&n.path, (target - lane.path.length()).min(n.path.length())),
                None => (&lane.path, lane.path.length()),
            }
        };
        let h = path.heading_at(s);
        let p = path.point_at(s) + Vector2::new(-h.sin(), h.cos()) * self.lateral;
        (p, h)
    }

    /// Desired speed: the limit scaled by temperament, lowered for the sharpest curve within
    /// the next few seconds of driving.
    pub fn desired_speed(&self, net: &RoadNetwork) -> f64 {
        let limit = net.lanes.get(self.lane).map_or(10.0, |l| l.speed_limit);
        let mut v0 = if self.class == ObjectClass::Bicycle {
            self.temperament
        } else {
            limit * self.temperament * self.params.speed_factor
        };
        let horizon = (self.v * 4.0).max(15.0);
        let mut d = 0.0;
        while d <= horizon {
            let k = self.curvature_ahead(net, d);
            if k > 1e-4 {
                // Allow for braking over the distance still to go.
                let v_curve = (self.params.lat_accel / k).sqrt();
                v0 = v0.min((v_curve * v_curve + 2.0 * self.params.decel * d).sqrt());
            }
            d += 5.0;
        }
        v0.min(self.limits.max_speed)
    }

    fn curvature_ahead(&self, net: &RoadNetwork, d: f64) -> f64 {
        let Some(lane) = net.lanes.get(self.lane) else {
            return 0.0;
        };
        let target = self.s + d;
        if target <= lane.path.length() {
            lane.path.curvature_at(target)
        } else {
            net.lanes
                .get(self.next)
                .map_or(0.0, |n| n.path.curvature_at(target - lane.path.length()))
        }
    }

    /// Pure pursuit on the lane centre line through a kinematic bicycle: the yaw rate that
    /// steers towards a look-ahead point, limited by the steering angle and the class's limit.
    pub fn yaw_rate(&self, net: &RoadNetwork) -> f64 {
        let look = (0.8 * self.v + 3.0).clamp(4.0, 25.0);
        let (target, _) = self.lane_point_ahead(net, look);
        let rel = target - self.pos;
        let alpha = angle_diff(rel.y.atan2(rel.x), self.yaw);
        let dist = rel.norm().max(1.0);
        let curvature = 2.0 * alpha.sin() / dist;
        let wheelbase = self.size.x * self.params.wheelbase_frac;
        let steer = (curvature * wheelbase)
            .atan()
            .clamp(-self.params.max_steer, self.params.max_steer);
        let rate = self.v * steer.tan() / wheelbase;
        rate.clamp(-self.limits.max_yaw_rate, self.limits.max_yaw_rate)
    }

    /// Advances the state by `dt` with acceleration `accel` and yaw rate `yaw_rate`, then tracks
    /// progress along the lane, moving to the chosen successor at the lane end.
    pub fn integrate<R: Rng>(
        &mut self,
        accel: f64,
        yaw_rate: f64,
        dt: f64,
        net: &RoadNetwork,
        rng: &mut R,
    ) {
        let a = accel.clamp(-self.limits.max_decel, self.limits.max_accel);
        let v_new = (self.v + a * dt).clamp(0.0, self.limits.max_speed);
        let v_mid = 0.5 * (self.v + v_new);
        let yaw_mid = self.yaw + 0.5 * yaw_rate * dt;
        self.pos += Vector2::new(yaw_mid.cos(), yaw_mid.sin()) * (v_mid * dt);
        self.yaw = wrap_angle(self.yaw + yaw_rate * dt);
        self.v = v_new;
        self.cooldown = self.cooldown.saturating_sub(1);
        self.advance_along_lane(net, rng);
    }

    fn advance_along_lane<R: Rng>(&mut self, net: &RoadNetwork, rng: &mut R) {
        let Some(lane) = net.lanes.get(self.lane) else {
            return;
        };
        let len = lane.path.length();
        self.s = lane.path.project(self.pos, self.s - 1.0, self.s + 6.0);
        if self.s < len - 0.05 {
            return;
        }
        let (_, end) = lane.path.endpoints();
        let over = (self.pos - end)
            .dot(&Vector2::new(self.yaw.cos(), self.yaw.sin()))
            .max(0.0);
        self.lane = self.next;
        let Some(next) = net.lanes.get(self.lane) else {
            return;
        };
        self.s = next.path.project(self.pos, 0.0, over + 6.0);
        self.next = choose_successor(net, self.lane, rng);
    }
}

/// Picks uniformly among the successors of `lane` (itself if it has none).
pub(crate) fn choose_successor<R: Rng>(net: &RoadNetwork, lane: usize, rng: &mut R) -> usize {
    match net.lanes.get(lane).map(|l| l.successors.as_slice()) {
        Some([]) | None => lane,
        Some(succ) => succ
            .get(rng.random_range(0..succ.len()))
            .copied()
            .unwrap_or(lane),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::classes::vehicle_params;

    #[test]
    fn idm_free_road_and_standstill() {
        let p = vehicle_params(ObjectClass::Car);
        // At rest on a free road: full acceleration.
        assert!((idm_accel(&p, 0.0, 14.0, None) - p.accel).abs() < 1e-9);
        // At the desired speed on a free road: no acceleration.
        assert!(idm_accel(&p, 14.0, 14.0, None).abs() < 1e-9);
        // Closing fast on a stopped car 10 m ahead: hard braking.
        assert!(idm_accel(&p, 14.0, 14.0, Some((10.0, 0.0))) < -5.0);
    }
}
