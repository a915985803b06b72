//! The forecasting grid: a track's states assigned to grid steps, keeping for every step only
//! the state nearest to it (within a quarter step). A 10 Hz track read at 2 Hz thus uses the
//! state at the step, not one 0.1 s before it. Scenes, quality scores and the end-to-end tables
//! all go through here, so they agree on which state stands for a step.

use std::collections::BTreeMap;

use ppt_dataset::{State, Track, TrajectoryTable};

/// The grid step of `stamp` and its distance to it, if within a quarter step.
pub fn grid_step(stamp: i64, step_ns: i64) -> Option<(i64, i64)> {
    let step_ns = step_ns.max(1);
    let idx = (stamp as f64 / step_ns as f64).round() as i64;
    let off = (stamp - idx * step_ns).abs();
    (off <= step_ns / 4).then_some((idx, off))
}

/// For every grid step that has one, the state nearest to it (the earlier one on a tie).
pub fn nearest_states(states: &[State], step_ns: i64) -> BTreeMap<i64, &State> {
    nearest_states_shifted(states, step_ns, 0)
}

/// [`nearest_states`] on the grid shifted by `offset_ns`: step `k` stands for the time
/// `k * step_ns + offset_ns`.
pub fn nearest_states_shifted(
    states: &[State],
    step_ns: i64,
    offset_ns: i64,
) -> BTreeMap<i64, &State> {
    let mut best: BTreeMap<i64, (i64, &State)> = BTreeMap::new();
    for s in states {
        if let Some((idx, off)) = grid_step(s.stamp_ns.saturating_sub(offset_ns), step_ns) {
            match best.get(&idx) {
                Some((o, _)) if *o <= off => {}
                _ => {
                    best.insert(idx, (off, s));
                }
            }
        }
    }
    best.into_iter().map(|(k, (_, s))| (k, s)).collect()
}

/// The track's states nearest to each grid step, in time order.
pub fn resample_track(track: &Track, step_ns: i64) -> Track {
    Track {
        states: nearest_states(&track.states, step_ns)
            .into_values()
            .copied()
            .collect(),
        ..track.clone()
    }
}

/// Every track of a table resampled.
pub fn resample(table: &TrajectoryTable, step_ns: i64) -> TrajectoryTable {
    TrajectoryTable {
        tracks: table
            .tracks
            .iter()
            .map(|t| resample_track(t, step_ns))
            .filter(|t| !t.states.is_empty())
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ppt_geometry::ObjectClass;

    #[test]
    fn keeps_the_nearest_state_per_step() {
        let state = |ms: i64| State {
            stamp_ns: ms * 1_000_000,
            x: ms as f64,
            y: 0.0,
            z: 0.0,
            yaw: 0.0,
            l: 1.0,
            w: 1.0,
            h: 1.0,
            vx: 0.0,
            vy: 0.0,
            score: 1.0,
        };
        let t = Track {
            source: "s".into(),
            log: "l".into(),
            track_id: 1,
            class: ObjectClass::Car,
            states: [0, 100, 400, 500, 600, 900, 1300].map(state).to_vec(),
        };
        let r = resample_track(&t, 500_000_000);
        let kept: Vec<f64> = r.states.iter().map(|s| s.x).collect();
        // 0 -> step 0; 400, 500, 600 -> step 1 (500 nearest); 900 -> step 2 (off 100 ms);
        // 100 and 1300 are more than 125 ms from any step.
        assert_eq!(kept, vec![0.0, 500.0, 900.0]);
    }
}
