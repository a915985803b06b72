//! Reproducible data selection: the labeled-fraction subset and the validation split by log.

use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use ppt_dataset::TrajectoryTable;

/// Keeps a `fraction` share (rounded up, at least one) of the tracks, drawn reproducibly from
/// `seed` independently of the file order.
pub fn select_tracks(table: &TrajectoryTable, fraction: f64, seed: u64) -> TrajectoryTable {
    if fraction >= 1.0 {
        return table.clone();
    }
    let keys = kept_track_keys(
        table
            .tracks
            .iter()
            .map(|t| (t.source.clone(), t.log.clone(), t.track_id))
            .collect(),
        fraction,
        seed,
    );
    TrajectoryTable {
        tracks: table
            .tracks
            .iter()
            .filter(|t| {
                keys.binary_search(&(t.source.clone(), t.log.clone(), t.track_id))
                    .is_ok()
            })
            .cloned()
            .collect(),
    }
}

/// A (source, log, track id) key.
pub type TrackKey = (String, String, i64);

/// The keys [`select_tracks`] keeps of the tracks `keys` (in any order, repeats allowed), sorted.
pub fn kept_track_keys(mut keys: Vec<TrackKey>, fraction: f64, seed: u64) -> Vec<TrackKey> {
    keys.sort();
    keys.dedup();
    if fraction >= 1.0 {
        return keys;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x1abe1ed);
    keys.shuffle(&mut rng);
    let keep =
        ((fraction.max(0.0) * keys.len() as f64).ceil() as usize).clamp(1, keys.len().max(1));
    keys.truncate(keep);
    keys.sort();
    keys
}

/// Splits a table into (train, validation) by log name.
pub fn split_by_logs(
    table: &TrajectoryTable,
    val_logs: &[String],
) -> (TrajectoryTable, TrajectoryTable) {
    let (val, train): (Vec<_>, Vec<_>) = table
        .tracks
        .iter()
        .cloned()
        .partition(|t| val_logs.contains(&t.log));
    (
        TrajectoryTable { tracks: train },
        TrajectoryTable { tracks: val },
    )
}

/// Picks about `fraction` of the logs (at least one, never all when there are two or more) for
/// validation, reproducibly from `seed`.
pub fn pick_val_logs(table: &TrajectoryTable, fraction: f64, seed: u64) -> Vec<String> {
    pick_val_log_names(table.logs(), fraction, seed)
}

/// [`pick_val_logs`] on the sorted, unique log names of a dataset.
pub fn pick_val_log_names(mut logs: Vec<String>, fraction: f64, seed: u64) -> Vec<String> {
    if logs.len() < 2 {
        return Vec::new();
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7a1);
    logs.shuffle(&mut rng);
    let n = ((fraction * logs.len() as f64).round() as usize).clamp(1, logs.len() - 1);
    logs.truncate(n);
    logs.sort();
    logs
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::tests::straight_track;

    fn table() -> TrajectoryTable {
        let mut tracks = Vec::new();
        for log in ["a", "b", "c", "d"] {
            for id in 0..5 {
                let mut t = straight_track(id, 3, 0.0, 0.0, 1.0, 0.0);
                t.log = log.into();
                tracks.push(t);
            }
        }
        TrajectoryTable { tracks }
    }

    #[test]
    fn fraction_is_reproducible_and_order_independent() {
        let t = table();
        let a = select_tracks(&t, 0.25, 3);
        assert_eq!(a.tracks.len(), 5);
        assert_eq!(a, select_tracks(&t, 0.25, 3));
        let mut reversed = t.clone();
        reversed.tracks.reverse();
        let mut b: Vec<_> = select_tracks(&reversed, 0.25, 3)
            .tracks
            .iter()
            .map(|t| (t.log.clone(), t.track_id))
            .collect();
        b.sort();
        let mut a_keys: Vec<_> = a
            .tracks
            .iter()
            .map(|t| (t.log.clone(), t.track_id))
            .collect();
        a_keys.sort();
        assert_eq!(a_keys, b);
        assert_ne!(a, select_tracks(&t, 0.25, 4));
    }

    #[test]
    fn split_by_log_is_disjoint() {
        let t = table();
        let val = pick_val_logs(&t, 0.25, 0);
        assert_eq!(val.len(), 1);
        let (tr, va) = split_by_logs(&t, &val);
        assert_eq!(tr.tracks.len() + va.tracks.len(), t.tracks.len());
        assert!(va.tracks.iter().all(|x| val.contains(&x.log)));
        assert!(tr.tracks.iter().all(|x| !val.contains(&x.log)));
    }
}
