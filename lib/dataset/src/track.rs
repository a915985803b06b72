use ppt_geometry::{Box3, ObjectClass, StampNs};

/// One observed state of a track: a box and its velocity in the `map` frame at one timestamp.
///
/// Flat `f64` fields, not a `Box3`, because this is the row layout of the Parquet table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct State {
    /// Time of the observation, nanoseconds.
    pub stamp_ns: StampNs,
    /// Geometric centre x, metres, `map` frame.
    pub x: f64,
    /// Geometric centre y, metres, `map` frame.
    pub y: f64,
    /// Geometric centre z, metres, `map` frame.
    pub z: f64,
    /// Heading about +z, radians, wrapped to (-pi, pi].
    pub yaw: f64,
    /// Box length (along the heading), metres.
    pub l: f64,
    /// Box width, metres.
    pub w: f64,
    /// Box height, metres.
    pub h: f64,
    /// Velocity along `map` x, m/s.
    pub vx: f64,
    /// Velocity along `map` y, m/s.
    pub vy: f64,
    /// Confidence of the state (1 for ground truth).
    pub score: f64,
}

impl State {
    /// The row of a box at `stamp_ns` with planar velocity `(vx, vy)` and a score: the one
    /// conversion every producer of rows (tracker output, KITTI files, live tracks) shares.
    pub fn from_box(stamp_ns: StampNs, b: &Box3, (vx, vy): (f64, f64), score: f64) -> Self {
        Self {
            stamp_ns,
            x: b.center.x,
            y: b.center.y,
            z: b.center.z,
            yaw: b.yaw,
            l: b.size.x,
            w: b.size.y,
            h: b.size.z,
            vx,
            vy,
            score,
        }
    }

    /// True when every numeric field is finite, the condition for a state to be kept.
    pub fn is_finite(&self) -> bool {
        [
            self.x, self.y, self.z, self.yaw, self.l, self.w, self.h, self.vx, self.vy, self.score,
        ]
        .iter()
        .all(|v| v.is_finite())
    }
}

/// A track: the time-ordered states of one object in one log of one source.
#[derive(Debug, Clone, PartialEq)]
pub struct Track {
    /// Who produced the track, e.g. `kitti-gt`, `pc3t`, `ppt-tracker`.
    pub source: String,
    /// The log (sequence, scene, bag) the track belongs to; neighbours are searched within a log.
    pub log: String,
    /// Track identifier, unique within (source, log).
    pub track_id: i64,
    /// Semantic class of the object.
    pub class: ObjectClass,
    /// States ordered by `stamp_ns`.
    pub states: Vec<State>,
}

/// All tracks of a dataset, the in-memory twin of the Parquet table.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TrajectoryTable {
    /// Tracks in file order.
    pub tracks: Vec<Track>,
}

impl TrajectoryTable {
    /// Number of rows (states) the table has, as written to Parquet.
    pub fn num_rows(&self) -> usize {
        self.tracks.iter().map(|t| t.states.len()).sum()
    }

    /// Names of the logs present, sorted and unique.
    pub fn logs(&self) -> Vec<String> {
        let mut logs: Vec<String> = self.tracks.iter().map(|t| t.log.clone()).collect();
        logs.sort();
        logs.dedup();
        logs
    }

    /// Appends the tracks of another table (e.g. several sources for pretraining).
    pub fn extend(&mut self, other: TrajectoryTable) {
        self.tracks.extend(other.tracks);
    }

    /// Joins the pieces of a track split over several tables (a log recorded into several
    /// shards): tracks with the same (source, log, track id) become one, at the place of the
    /// first, with the states in time order and a repeated stamp kept once (the first piece's).
    /// Returns how many pieces were joined; a table without split tracks is left as it was.
    pub fn merge_split_tracks(&mut self) -> usize {
        let mut first: std::collections::HashMap<(String, String, i64), usize> =
            std::collections::HashMap::new();
        let mut kept: Vec<Track> = Vec::with_capacity(self.tracks.len());
        let mut joined = 0;
        for t in std::mem::take(&mut self.tracks) {
            match first.entry((t.source.clone(), t.log.clone(), t.track_id)) {
                std::collections::hash_map::Entry::Occupied(e) => {
                    if let Some(into) = kept.get_mut(*e.get()) {
                        into.states.extend(t.states);
                        joined += 1;
                    }
                }
                std::collections::hash_map::Entry::Vacant(e) => {
                    e.insert(kept.len());
                    kept.push(t);
                }
            }
        }
        if joined > 0 {
            for t in &mut kept {
                if t.states.windows(2).any(|w| w[1].stamp_ns <= w[0].stamp_ns) {
                    t.states.sort_by_key(|s| s.stamp_ns);
                    t.states.dedup_by_key(|s| s.stamp_ns);
                }
            }
        }
        self.tracks = kept;
        joined
    }
}

/// Sets `vx`, `vy` of every state from neighbouring positions (central differences, one-sided at
/// the ends), for sources that give positions only. A single-state track gets zero velocity.
pub fn fill_velocities(track: &mut Track) {
    let n = track.states.len();
    let pos: Vec<(StampNs, f64, f64)> = track
        .states
        .iter()
        .map(|s| (s.stamp_ns, s.x, s.y))
        .collect();
    for (i, state) in track.states.iter_mut().enumerate() {
        let a = pos.get(i.saturating_sub(1)).copied();
        let b = pos.get((i + 1).min(n.saturating_sub(1))).copied();
        let (vx, vy) = match (a, b) {
            (Some((ta, xa, ya)), Some((tb, xb, yb))) if tb > ta => {
                let dt = (tb - ta) as f64 * 1e-9;
                ((xb - xa) / dt, (yb - ya) / dt)
            }
            _ => (0.0, 0.0),
        };
        state.vx = vx;
        state.vy = vy;
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    #[test]
    fn split_tracks_are_joined_in_time_order_and_others_kept_in_place() {
        let piece = |id: i64, log: &str, ts: &[f64]| Track {
            source: "s".into(),
            log: log.into(),
            track_id: id,
            class: ppt_geometry::ObjectClass::Car,
            states: ts.iter().map(|&t| state(t, t, 0.0)).collect(),
        };
        let mut table = TrajectoryTable {
            tracks: vec![
                piece(1, "a", &[0.2, 0.3]),
                piece(2, "a", &[0.0]),
                piece(1, "b", &[0.0]),
                piece(1, "a", &[0.0, 0.1, 0.2]),
            ],
        };
        assert_eq!(table.merge_split_tracks(), 1);
        let stamps: Vec<Vec<i64>> = table
            .tracks
            .iter()
            .map(|t| t.states.iter().map(|s| s.stamp_ns).collect())
            .collect();
        assert_eq!(
            stamps,
            [
                vec![0, 100_000_000, 200_000_000, 300_000_000],
                vec![0],
                vec![0]
            ]
        );
        // The repeated stamp keeps the first piece's state.
        assert_eq!(table.tracks[0].states[2].x, 0.2);
        let before = table.clone();
        assert_eq!(table.merge_split_tracks(), 0);
        assert_eq!(table, before);
    }

    /// A state at `t` seconds at (x, y), unit box, zero velocity.
    pub(crate) fn state(t: f64, x: f64, y: f64) -> State {
        State {
            stamp_ns: (t * 1e9).round() as i64,
            x,
            y,
            z: 0.0,
            yaw: 0.0,
            l: 4.0,
            w: 2.0,
            h: 1.5,
            vx: 0.0,
            vy: 0.0,
            score: 1.0,
        }
    }

    #[test]
    fn velocities_from_central_differences() {
        let mut t = Track {
            source: "s".into(),
            log: "l".into(),
            track_id: 1,
            class: ObjectClass::Car,
            states: vec![
                state(0.0, 0.0, 0.0),
                state(0.1, 1.0, 0.0),
                state(0.2, 3.0, 0.5),
            ],
        };
        fill_velocities(&mut t);
        let v: Vec<(f64, f64)> = t.states.iter().map(|s| (s.vx, s.vy)).collect();
        assert!((v[0].0 - 10.0).abs() < 1e-9 && v[0].1.abs() < 1e-9);
        assert!((v[1].0 - 15.0).abs() < 1e-9 && (v[1].1 - 2.5).abs() < 1e-9);
        assert!((v[2].0 - 20.0).abs() < 1e-9 && (v[2].1 - 5.0).abs() < 1e-9);
    }
}
