//! Road networks: lanes with successors and neighbours, traffic signals, sidewalks with
//! crossings, and parking spots. Built from a small node/edge graph (or a closed loop for the
//! highway) so that every scenario shares one representation.

use nalgebra::Vector2;
use ppt_geometry::angle_diff;

use crate::path::{bezier, Path};

/// Lane width in metres.
pub const LANE_WIDTH: f64 = 3.5;
/// Distance from a road's edge to the middle of its sidewalk.
const SIDEWALK_OUTSET: f64 = 2.6;
/// Distance from a road's edge to the middle of a parked car.
const PARKING_OUTSET: f64 = 1.0;
/// Duration of a full signal cycle (two green phases, each followed by all-red).
const SIGNAL_CYCLE_S: f64 = 60.0;
/// Green duration of each phase.
const SIGNAL_GREEN_S: f64 = 26.0;
/// Where vehicles stop for a red light, measured back from the end of the approach lane.
pub const STOP_LINE_BACK: f64 = 5.0;

/// A signal controlling an approach: which junction, and which of its two phase groups.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Signal {
    /// Junction (graph node) index.
    pub node: usize,
    /// Phase group: 0 for roughly east-west approaches, 1 for north-south.
    pub group: u8,
}

/// One lane: a centre-line path vehicles follow, plus its topology.
#[derive(Debug, Clone)]
pub struct Lane {
    /// Centre line, in the direction of travel.
    pub path: Path,
    /// Lanes a vehicle may continue on at the end of this one.
    pub successors: Vec<usize>,
    /// Adjacent lane to the left with the same direction, if any.
    pub left: Option<usize>,
    /// Adjacent lane to the right with the same direction, if any.
    pub right: Option<usize>,
    /// Speed limit in m/s.
    pub speed_limit: f64,
    /// True for lanes inside a junction (turns and straight connectors).
    pub connector: bool,
    /// Signal at the end of this lane, for approaches to signalised junctions.
    pub signal: Option<Signal>,
}

/// A waypoint of the pedestrian network with the ways on from it.
#[derive(Debug, Clone)]
pub struct SidewalkNode {
    /// Position in the map frame.
    pub pos: Vector2<f64>,
    /// Reachable waypoints.
    pub links: Vec<SidewalkLink>,
}

/// A walkable connection between sidewalk waypoints.
#[derive(Debug, Clone, Copy)]
pub struct SidewalkLink {
    /// Destination waypoint.
    pub to: usize,
    /// For crosswalks: the vehicle signal whose red phase allows crossing.
    pub crossing: Option<Signal>,
}

/// A place at the kerb where a car can be parked.
#[derive(Debug, Clone, Copy)]
pub struct ParkingSpot {
    /// Centre of the parked car.
    pub pos: Vector2<f64>,
    /// Heading of the parked car.
    pub yaw: f64,
}

/// Everything static in a scenario: lanes, signal timing, sidewalks and parking.
#[derive(Debug, Clone, Default)]
pub struct RoadNetwork {
    /// All lanes, roads and connectors.
    pub lanes: Vec<Lane>,
    /// Signal cycle offset (seconds) per graph node.
    pub signal_offsets: Vec<f64>,
    /// Pedestrian waypoints.
    pub sidewalk: Vec<SidewalkNode>,
    /// Kerbside parking spots.
    pub parking: Vec<ParkingSpot>,
}

impl RoadNetwork {
    /// Whether vehicles of `signal`'s group may enter its junction at time `t` (seconds).
    pub fn is_green(&self, signal: Signal, t: f64) -> bool {
        let offset = self.signal_offsets.get(signal.node).copied().unwrap_or(0.0);
        let phase = (t + offset).rem_euclid(SIGNAL_CYCLE_S);
        let start = f64::from(signal.group) * SIGNAL_CYCLE_S / 2.0;
        phase >= start && phase < start + SIGNAL_GREEN_S
    }

    /// Whether pedestrians may start crossing a road whose vehicles obey `signal`: its group is
    /// red and stays red for long enough to cross.
    pub fn may_cross(&self, signal: Signal, t: f64) -> bool {
        (0..=8).all(|k| !self.is_green(signal, t + f64::from(k)))
    }
}

/// An undirected road between two graph nodes.
#[derive(Debug, Clone, Copy)]
pub struct EdgeSpec {
    /// Start node.
    pub a: usize,
    /// End node.
    pub b: usize,
    /// Lanes per direction.
    pub lanes: usize,
    /// Sideways bulge of the road's middle (metres, positive to the left of a->b).
    pub bulge: f64,
    /// Speed limit in m/s.
    pub speed_limit: f64,
}

/// A road graph to turn into a [`RoadNetwork`].
#[derive(Debug, Clone)]
pub struct GraphSpec {
    /// Node positions.
    pub nodes: Vec<Vector2<f64>>,
    /// Roads.
    pub edges: Vec<EdgeSpec>,
    /// Whether to build sidewalks, crosswalks and parking.
    pub sidewalks: bool,
}

/// Sidewalk corner waypoint of an edge side at a node, used to link corners and crossings.
struct Corner {
    node: usize,
    edge: usize,
    side: usize,
    waypoint: usize,
}

fn trim_for_degree(degree: usize, lanes: usize) -> f64 {
    if degree >= 3 {
        9.0 + LANE_WIDTH * lanes as f64
    } else {
        12.0
    }
}

fn centreline(nodes: &[Vector2<f64>], e: &EdgeSpec) -> Option<Path> {
    let (a, b) = (*nodes.get(e.a)?, *nodes.get(e.b)?);
    let d = b - a;
    let n = Vector2::new(-d.y, d.x).normalize();
    let pts = (0..=24)
        .map(|k| {
            let t = f64::from(k) / 24.0;
            a + d * t + n * (e.bulge * (std::f64::consts::PI * t).sin())
        })
        .collect();
    Path::new(pts)
}

impl GraphSpec {
    /// Builds lanes (with junction connectors), signals, sidewalks and parking from the graph.
    pub fn build(&self, signal_offsets: Vec<f64>) -> RoadNetwork {
        let mut degree = vec![0usize; self.nodes.len()];
        let mut max_lanes = vec![1usize; self.nodes.len()];
        for e in &self.edges {
            for n in [e.a, e.b] {
                if let Some(d) = degree.get_mut(n) {
                    *d += 1;
                }
                if let Some(m) = max_lanes.get_mut(n) {
                    *m = (*m).max(e.lanes);
                }
            }
        }
        let trim = |n: usize| trim_for_degree(degree[n], max_lanes[n]);
        let mut net = RoadNetwork {
            signal_offsets,
            ..RoadNetwork::default()
        };
        // (edge, dir) -> lane ids, leftmost first. dir 0 = a->b, 1 = b->a.
        let mut road_lanes: Vec<[Vec<usize>; 2]> = Vec::new();
        let mut trimmed: Vec<Option<Path>> = Vec::new();
        for e in &self.edges {
            let Some(full) = centreline(&self.nodes, e) else {
                road_lanes.push([Vec::new(), Vec::new()]);
                trimmed.push(None);
                continue;
            };
            let core = full.slice(trim(e.a), full.length() - trim(e.b));
            let mut dirs: [Vec<usize>; 2] = [Vec::new(), Vec::new()];
            if let Some(core) = &core {
                for (dir, lanes_of_dir) in dirs.iter_mut().enumerate() {
                    let base = if dir == 0 {
                        Some(core.clone())
                    } else {
                        reversed(core)
                    };
                    let Some(base) = base else { continue };
                    for k in 0..e.lanes {
                        let off = -(k as f64 + 0.5) * LANE_WIDTH;
                        if let Some(path) = base.offset(off, 2.0) {
                            lanes_of_dir.push(net.lanes.len());
                            net.lanes.push(Lane {
                                path,
                                successors: Vec::new(),
                                left: None,
                                right: None,
                                speed_limit: e.speed_limit,
                                connector: false,
                                signal: None,
                            });
                        }
                    }
                    link_neighbours(&mut net.lanes, lanes_of_dir);
                }
            }
            road_lanes.push(dirs);
            trimmed.push(core);
        }
        self.build_connectors(&mut net, &road_lanes, &degree);
        if self.sidewalks {
            self.build_sidewalks(&mut net, &road_lanes, &trimmed, &degree);
        }
        net
    }

    fn build_connectors(
        &self,
        net: &mut RoadNetwork,
        road_lanes: &[[Vec<usize>; 2]],
        degree: &[usize],
    ) {
        for node in 0..self.nodes.len() {
            // Incoming (lanes ending at node) and outgoing (lanes starting at node).
            let mut incoming: Vec<(usize, &Vec<usize>)> = Vec::new();
            let mut outgoing: Vec<(usize, &Vec<usize>)> = Vec::new();
            for (ei, e) in self.edges.iter().enumerate() {
                let Some(dirs) = road_lanes.get(ei) else {
                    continue;
                };
                if e.b == node {
                    incoming.push((ei, &dirs[0]));
                    outgoing.push((ei, &dirs[1]));
                }
                if e.a == node {
                    incoming.push((ei, &dirs[1]));
                    outgoing.push((ei, &dirs[0]));
                }
            }
            let junction = degree.get(node).copied().unwrap_or(0) >= 3;
            for &(ein, lin) in &incoming {
                for &(eout, lout) in &outgoing {
                    if ein == eout && incoming.len() > 1 {
                        continue;
                    }
                    let (Some(&fin), Some(&fout)) = (lin.first(), lout.first()) else {
                        continue;
                    };
                    let h_in = net.lanes[fin].path.heading_at(net.lanes[fin].path.length());
                    let h_out = net.lanes[fout].path.heading_at(0.0);
                    let turn = angle_diff(h_out, h_in);
                    let pairs: Vec<(usize, usize)> = if !junction || turn.abs() < 35f64.to_radians()
                    {
                        lin.iter().zip(lout.iter()).map(|(&a, &b)| (a, b)).collect()
                    } else if turn > 0.0 {
                        vec![(fin, fout)]
                    } else {
                        match (lin.last(), lout.last()) {
                            (Some(&a), Some(&b)) => vec![(a, b)],
                            _ => Vec::new(),
                        }
                    };
                    for (a, b) in pairs {
                        let (pa, pb) = (&net.lanes[a].path, &net.lanes[b].path);
                        let (_, end) = pa.endpoints();
                        let (start, _) = pb.endpoints();
                        let Some(path) = bezier(
                            end,
                            pa.heading_at(pa.length()),
                            start,
                            pb.heading_at(0.0),
                            1.0,
                        ) else {
                            continue;
                        };
                        let id = net.lanes.len();
                        net.lanes.push(Lane {
                            path,
                            successors: vec![b],
                            left: None,
                            right: None,
                            speed_limit: net.lanes[b].speed_limit,
                            connector: true,
                            signal: None,
                        });
                        net.lanes[a].successors.push(id);
                    }
                }
                if junction {
                    for &l in lin {
                        let h = net.lanes[l].path.heading_at(net.lanes[l].path.length());
                        let group = u8::from(h.cos().abs() < h.sin().abs());
                        net.lanes[l].signal = Some(Signal { node, group });
                    }
                }
            }
        }
    }

    fn build_sidewalks(
        &self,
        net: &mut RoadNetwork,
        road_lanes: &[[Vec<usize>; 2]],
        trimmed: &[Option<Path>],
        degree: &[usize],
    ) {
        let mut corners: Vec<Corner> = Vec::new();
        for (ei, e) in self.edges.iter().enumerate() {
            let Some(Some(core)) = trimmed.get(ei) else {
                continue;
            };
            let half = e.lanes as f64 * LANE_WIDTH;
            for (side, sign) in [(0usize, 1.0), (1usize, -1.0)] {
                let Some(walk) = core
                    .slice(2.0, core.length() - 2.0)
                    .and_then(|p| p.offset(sign * (half + SIDEWALK_OUTSET), 2.0))
                else {
                    continue;
                };
                let n = (walk.length() / 15.0).ceil().max(1.0) as usize;
                let first = net.sidewalk.len();
                for k in 0..=n {
                    let pos = walk.point_at(walk.length() * k as f64 / n as f64);
                    net.sidewalk.push(SidewalkNode {
                        pos,
                        links: Vec::new(),
                    });
                }
                for k in first..first + n {
                    link_both(&mut net.sidewalk, k, k + 1, None);
                }
                corners.push(Corner {
                    node: e.a,
                    edge: ei,
                    side,
                    waypoint: first,
                });
                corners.push(Corner {
                    node: e.b,
                    edge: ei,
                    side,
                    waypoint: first + n,
                });
                // Parking on the kerb of each direction, between the road and the sidewalk.
                let park_off = sign * (half + PARKING_OUTSET);
                if let Some(strip) = core
                    .slice(8.0, core.length() - 8.0)
                    .and_then(|p| p.offset(park_off, 2.0))
                {
                    let count = (strip.length() / 7.0).floor() as usize;
                    for k in 0..count {
                        let s = 3.5 + 7.0 * k as f64;
                        // Kerb side 0 (left of a->b) is the right side of b->a traffic.
                        let h = strip.heading_at(s);
                        let yaw = if side == 0 {
                            h + std::f64::consts::PI
                        } else {
                            h
                        };
                        net.parking.push(ParkingSpot {
                            pos: strip.point_at(s),
                            yaw: ppt_geometry::wrap_angle(yaw),
                        });
                    }
                }
            }
        }
        for c in &corners {
            // Around the corner: the nearest corner waypoint of another road at the same node.
            let here = net.sidewalk[c.waypoint].pos;
            let nearest = corners
                .iter()
                .filter(|o| o.node == c.node && o.edge != c.edge)
                .min_by(|x, y| {
                    let dx = (net.sidewalk[x.waypoint].pos - here).norm();
                    let dy = (net.sidewalk[y.waypoint].pos - here).norm();
                    dx.total_cmp(&dy)
                });
            if let Some(o) = nearest {
                link_both(&mut net.sidewalk, c.waypoint, o.waypoint, None);
            }
            // Across the road at signalised junctions, while that road's traffic has red.
            if degree.get(c.node).copied().unwrap_or(0) >= 3 && c.side == 0 {
                if let Some(o) = corners
                    .iter()
                    .find(|o| o.node == c.node && o.edge == c.edge && o.side == 1)
                {
                    let e = &self.edges[c.edge];
                    let dir = usize::from(e.b != c.node);
                    let signal = road_lanes
                        .get(c.edge)
                        .and_then(|d| d[dir].first())
                        .and_then(|&l| net.lanes[l].signal);
                    link_both(&mut net.sidewalk, c.waypoint, o.waypoint, signal);
                }
            }
        }
    }
}

fn link_both(nodes: &mut [SidewalkNode], a: usize, b: usize, crossing: Option<Signal>) {
    if a == b {
        return;
    }
    for (from, to) in [(a, b), (b, a)] {
        if let Some(n) = nodes.get_mut(from) {
            if !n.links.iter().any(|l| l.to == to) {
                n.links.push(SidewalkLink { to, crossing });
            }
        }
    }
}

fn link_neighbours(lanes: &mut [Lane], ids: &[usize]) {
    for w in ids.windows(2) {
        lanes[w[0]].right = Some(w[1]);
        lanes[w[1]].left = Some(w[0]);
    }
}

fn reversed(p: &Path) -> Option<Path> {
    let n = (p.length() / 2.0).ceil().max(1.0) as usize;
    Path::new(
        (0..=n)
            .map(|k| p.point_at(p.length() * (1.0 - k as f64 / n as f64)))
            .collect(),
    )
}

/// A two-carriageway stadium-shaped motorway loop with `lanes` lanes per direction, straights of
/// `straight` metres and bends of radius `radius`. Lanes loop onto themselves.
pub fn highway_loop(straight: f64, radius: f64, lanes: usize, speed_limit: f64) -> RoadNetwork {
    let mut pts = Vec::new();
    let half = straight / 2.0;
    let n_straight = (straight / 10.0).ceil() as usize;
    let n_bend = (radius * std::f64::consts::PI / 5.0).ceil() as usize;
    for k in 0..n_straight {
        pts.push(Vector2::new(
            -half + straight * k as f64 / n_straight as f64,
            -radius,
        ));
    }
    for k in 0..n_bend {
        let a = -std::f64::consts::FRAC_PI_2 + std::f64::consts::PI * k as f64 / n_bend as f64;
        pts.push(Vector2::new(half + radius * a.cos(), radius * a.sin()));
    }
    for k in 0..n_straight {
        pts.push(Vector2::new(
            half - straight * k as f64 / n_straight as f64,
            radius,
        ));
    }
    for k in 0..=n_bend {
        let a = std::f64::consts::FRAC_PI_2 + std::f64::consts::PI * k as f64 / n_bend as f64;
        pts.push(Vector2::new(-half + radius * a.cos(), radius * a.sin()));
    }
    let mut net = RoadNetwork::default();
    let Some(ccw) = Path::new(pts) else {
        return net;
    };
    for base in [Some(ccw.clone()), reversed(&ccw)].into_iter().flatten() {
        let mut ids = Vec::new();
        for k in 0..lanes {
            // A 2 m median separates the carriageways.
            let off = -(1.0 + (k as f64 + 0.5) * LANE_WIDTH);
            if let Some(mut path) = base.offset(off, 2.0) {
                // Close the loop exactly so that the end continues at the start.
                let (start, _) = path.endpoints();
                let mut closed: Vec<Vector2<f64>> = (0..=((path.length() / 2.0) as usize))
                    .map(|i| path.point_at(2.0 * i as f64))
                    .collect();
                closed.push(start);
                if let Some(p) = Path::new(closed) {
                    path = p;
                }
                let id = net.lanes.len();
                ids.push(id);
                net.lanes.push(Lane {
                    path,
                    successors: vec![id],
                    left: None,
                    right: None,
                    speed_limit,
                    connector: false,
                    signal: None,
                });
            }
        }
        link_neighbours(&mut net.lanes, &ids);
    }
    net
}
