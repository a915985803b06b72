//! A CLEAR MOT accumulator with the semantics of the Python `motmetrics` package
//! (`MOTAccumulator`): correspondences from the previous frame are kept while still valid, the
//! rest are assigned by Hungarian on the distance matrix, and a switch is a ground-truth object
//! matched to a different hypothesis than the last one it was matched to. Works on any distance
//! (for bags, forecasts, or anything without KITTI's ignore rules).

use std::collections::HashMap;

use serde::{Deserialize, Serialize};

use crate::assignment::{hungarian_gated, CostMatrix};

/// What happened to one object or hypothesis in one frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum MotEvent {
    /// Object matched to the hypothesis it had before (or to a first one).
    Match {
        /// Ground-truth object id.
        oid: i64,
        /// Hypothesis (track) id.
        hid: i64,
        /// Their distance, from the frame's distance matrix.
        distance: f64,
    },
    /// Object matched to a different hypothesis than last time.
    Switch {
        /// Ground-truth object id.
        oid: i64,
        /// Hypothesis (track) id.
        hid: i64,
        /// Their distance, from the frame's distance matrix.
        distance: f64,
    },
    /// Object without a hypothesis.
    Miss {
        /// Ground-truth object id.
        oid: i64,
    },
    /// Hypothesis without an object.
    FalsePositive {
        /// Hypothesis (track) id.
        hid: i64,
    },
}

/// Totals and ratios, named as motmetrics names them.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct MotSummary {
    /// Ground-truth objects over all frames.
    pub num_objects: u64,
    /// Matches that were not switches.
    pub num_matches: u64,
    /// Identity switches.
    pub num_switches: u64,
    /// False positives.
    pub num_false_positives: u64,
    /// Misses (false negatives).
    pub num_misses: u64,
    /// Sum of distances over matches and switches.
    pub distance_sum: f64,
}

impl MotSummary {
    /// 1 - (misses + switches + false positives) / objects.
    pub fn mota(&self) -> f64 {
        if self.num_objects == 0 {
            return 0.0;
        }
        let e = self.num_misses + self.num_switches + self.num_false_positives;
        1.0 - e as f64 / self.num_objects as f64
    }

    /// Mean distance of matched pairs (motmetrics' MOTP is a distance, lower is better).
    pub fn motp(&self) -> f64 {
        let n = self.num_matches + self.num_switches;
        if n == 0 {
            0.0
        } else {
            self.distance_sum / n as f64
        }
    }
}

/// Frame-by-frame accumulator.
#[derive(Debug, Clone, Default)]
pub struct MotAccumulator {
    last_match: HashMap<i64, i64>,
    summary: MotSummary,
}

impl MotAccumulator {
    /// An empty accumulator.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds one frame: object ids, hypothesis ids and their distances (`rows = oids`,
    /// `cols = hids`; NaN or infinite marks pairs that may not match). Returns the events.
    pub fn update(&mut self, oids: &[i64], hids: &[i64], dists: &CostMatrix) -> Vec<MotEvent> {
        let d = |i: usize, j: usize| dists.get(i, j).filter(|v| v.is_finite());
        let mut o_used = vec![false; oids.len()];
        let mut h_used = vec![false; hids.len()];
        let mut events = Vec::new();
        // 1. Keep last frame's correspondences that are still valid.
        for (i, oid) in oids.iter().enumerate() {
            let Some(&hprev) = self.last_match.get(oid) else {
                continue;
            };
            let Some(j) = (0..hids.len()).find(|&j| !h_used[j] && hids.get(j) == Some(&hprev))
            else {
                continue;
            };
            if let Some(distance) = d(i, j) {
                o_used[i] = true;
                h_used[j] = true;
                events.push(MotEvent::Match {
                    oid: *oid,
                    hid: hprev,
                    distance,
                });
            }
        }
        // 2. Hungarian on the rest.
        let pairs = hungarian_gated(dists, |i, j| {
            !o_used.get(i).copied().unwrap_or(true)
                && !h_used.get(j).copied().unwrap_or(true)
                && d(i, j).is_some()
        });
        for (i, j) in pairs {
            let (Some(&oid), Some(&hid), Some(distance)) = (oids.get(i), hids.get(j), d(i, j))
            else {
                continue;
            };
            let switch = self.last_match.get(&oid).is_some_and(|&h| h != hid);
            events.push(if switch {
                MotEvent::Switch { oid, hid, distance }
            } else {
                MotEvent::Match { oid, hid, distance }
            });
            self.last_match.insert(oid, hid);
            o_used[i] = true;
            h_used[j] = true;
        }
        for (i, &oid) in oids.iter().enumerate() {
            if !o_used[i] {
                events.push(MotEvent::Miss { oid });
            }
        }
        for (j, &hid) in hids.iter().enumerate() {
            if !h_used[j] {
                events.push(MotEvent::FalsePositive { hid });
            }
        }
        self.summary.num_objects += oids.len() as u64;
        for e in &events {
            match *e {
                MotEvent::Match { distance, .. } => {
                    self.summary.num_matches += 1;
                    self.summary.distance_sum += distance;
                }
                MotEvent::Switch { distance, .. } => {
                    self.summary.num_switches += 1;
                    self.summary.distance_sum += distance;
                }
                MotEvent::Miss { .. } => self.summary.num_misses += 1,
                MotEvent::FalsePositive { .. } => self.summary.num_false_positives += 1,
            }
        }
        events
    }

    /// Totals so far.
    pub fn summary(&self) -> MotSummary {
        self.summary
    }
}
