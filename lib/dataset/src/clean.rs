//! Cleaning: tracks with non-finite states, duplicate timestamps or physically impossible jumps
//! are cut at the bad point, and pieces too short to learn from are dropped, with counts.

use std::collections::HashMap;

use serde::{Deserialize, Serialize};

use crate::{State, Track, TrajectoryTable};

/// Limits a state sequence must respect to be kept in one piece.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CleanBounds {
    /// Highest plausible speed of vehicles (cars, trucks, bicycles ...), m/s.
    pub max_speed_vehicle: f64,
    /// Highest plausible speed of pedestrians and unknown objects, m/s.
    pub max_speed_other: f64,
    /// Pieces with fewer states than this are dropped.
    pub min_states: usize,
    /// Longest time between consecutive states of one piece, s: a track unseen for longer is
    /// cut there (no tracker coasts that long, and a velocity across the gap means nothing).
    pub max_gap_s: f64,
}

/// The default [`CleanBounds::max_gap_s`].
pub const MAX_GAP_S: f64 = 5.0;

impl Default for CleanBounds {
    fn default() -> Self {
        Self {
            max_speed_vehicle: 60.0,
            max_speed_other: 12.0,
            min_states: 2,
            max_gap_s: MAX_GAP_S,
        }
    }
}

/// What cleaning did, stored in the manifest.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct CleanReport {
    /// Tracks before cleaning.
    pub tracks_in: usize,
    /// Tracks after cleaning (pieces of a cut track count separately).
    pub tracks_out: usize,
    /// States before cleaning.
    pub states_in: usize,
    /// States after cleaning.
    pub states_out: usize,
    /// States dropped because a field was NaN or infinite.
    pub non_finite_states: usize,
    /// States dropped because their timestamp repeated an earlier one of the same track.
    pub duplicate_stamps: usize,
    /// Places where a track was cut because consecutive states implied an impossible speed.
    pub jumps: usize,
    /// Places where a track was cut because consecutive states were more than `max_gap_s`
    /// apart.
    #[serde(default)]
    pub gaps: usize,
    /// Tracks that were split into more than one piece.
    pub tracks_cut: usize,
    /// Pieces dropped for having fewer than `min_states` states.
    pub short_pieces_dropped: usize,
}

/// Splits a track's states into clean pieces, counting what was removed.
fn pieces(track: &Track, bounds: &CleanBounds, report: &mut CleanReport) -> Vec<Vec<State>> {
    let mut states = track.states.clone();
    states.sort_by_key(|s| s.stamp_ns);
    let max_speed = if track.class.is_vehicle() {
        bounds.max_speed_vehicle
    } else {
        bounds.max_speed_other
    };
    let mut out: Vec<Vec<State>> = Vec::new();
    let mut current: Vec<State> = Vec::new();
    for s in states {
        if !s.is_finite() {
            report.non_finite_states += 1;
            if !current.is_empty() {
                out.push(std::mem::take(&mut current));
            }
            continue;
        }
        if let Some(prev) = current.last() {
            if prev.stamp_ns == s.stamp_ns {
                report.duplicate_stamps += 1;
                continue;
            }
            let dt = (s.stamp_ns - prev.stamp_ns) as f64 * 1e-9;
            let speed = (s.x - prev.x).hypot(s.y - prev.y) / dt;
            if dt > bounds.max_gap_s {
                report.gaps += 1;
                out.push(std::mem::take(&mut current));
            } else if speed > max_speed {
                report.jumps += 1;
                out.push(std::mem::take(&mut current));
            }
        } else if out.last().and_then(|p| p.last()).map(|p| p.stamp_ns) == Some(s.stamp_ns) {
            report.duplicate_stamps += 1;
            continue;
        }
        current.push(s);
    }
    if !current.is_empty() {
        out.push(current);
    }
    out
}

/// Cleans every track of a table. The first kept piece of a track keeps its id; further pieces
/// get fresh ids above the largest id of their (source, log), so ids stay unique.
pub fn clean_table(
    table: &TrajectoryTable,
    bounds: &CleanBounds,
) -> (TrajectoryTable, CleanReport) {
    let mut report = CleanReport {
        tracks_in: table.tracks.len(),
        states_in: table.num_rows(),
        ..Default::default()
    };
    let mut next_id: HashMap<(String, String), i64> = HashMap::new();
    for t in &table.tracks {
        let e = next_id
            .entry((t.source.clone(), t.log.clone()))
            .or_insert(0);
        *e = (*e).max(t.track_id.saturating_add(1));
    }
    let mut out = TrajectoryTable::default();
    for track in &table.tracks {
        let all = pieces(track, bounds, &mut report);
        if all.len() > 1 {
            report.tracks_cut += 1;
        }
        let mut first = true;
        for states in all {
            if states.len() < bounds.min_states {
                report.short_pieces_dropped += 1;
                continue;
            }
            let id = if first {
                track.track_id
            } else {
                let e = next_id
                    .entry((track.source.clone(), track.log.clone()))
                    .or_insert(0);
                let id = *e;
                *e += 1;
                id
            };
            first = false;
            out.tracks.push(Track {
                track_id: id,
                states,
                ..track.clone()
            });
        }
    }
    report.tracks_out = out.tracks.len();
    report.states_out = out.num_rows();
    (out, report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::track::tests::state;
    use ppt_geometry::ObjectClass;

    fn track(id: i64, states: Vec<State>) -> Track {
        Track {
            source: "s".into(),
            log: "l".into(),
            track_id: id,
            class: ObjectClass::Car,
            states,
        }
    }

    #[test]
    fn cuts_at_nan_and_jumps_and_drops_duplicates() {
        let mut nan = state(0.3, 3.0, 0.0);
        nan.yaw = f64::NAN;
        let t = track(
            5,
            vec![
                state(0.0, 0.0, 0.0),
                state(0.1, 1.0, 0.0),
                state(0.1, 1.1, 0.0), // duplicate stamp
                state(0.2, 2.0, 0.0),
                nan,
                state(0.4, 4.0, 0.0),
                state(0.5, 5.0, 0.0),
                state(0.6, 50.0, 0.0), // 450 m/s jump
                state(0.7, 51.0, 0.0),
                state(0.8, 52.0, 0.0),
                state(1.5, 400.0, 0.0), // lone state after a jump: dropped as too short
            ],
        );
        let clean_track = track(9, vec![state(0.0, 0.0, 0.0), state(0.1, 1.0, 0.0)]);
        let table = TrajectoryTable {
            tracks: vec![t, clean_track],
        };
        let (out, r) = clean_table(&table, &CleanBounds::default());
        assert_eq!(r.duplicate_stamps, 1);
        assert_eq!(r.non_finite_states, 1);
        assert_eq!(r.jumps, 2);
        assert_eq!(r.tracks_cut, 1);
        assert_eq!(r.short_pieces_dropped, 1);
        let ids: Vec<(i64, usize)> = out
            .tracks
            .iter()
            .map(|t| (t.track_id, t.states.len()))
            .collect();
        assert_eq!(ids, vec![(5, 3), (10, 2), (11, 3), (9, 2)]);
        assert_eq!(r.states_in, 13);
        assert_eq!(r.states_out, 10);
        assert_eq!((r.tracks_in, r.tracks_out), (2, 4));
    }
}
