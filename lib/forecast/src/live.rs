//! Scenes for live forecasting: every agent present now is forecast, none needs a future.

use ppt_dataset::Track;
use ppt_geometry::StampNs;

use crate::scene::{past_window, to_grid, Pose2, SampleConfig, Scene, SceneAgent};

/// The scenes at `t0_ns` of `tracks` (one log): each track with a state at `t0_ns` and at least
/// `min_past_observed` observed past steps becomes an agent with `future: None`. Unlike
/// [`crate::build_scenes`], which cuts training windows, this uses only the past, so it can run
/// on a stream. Every such agent is forecast: when there are more than `max_agents`, space is
/// split recursively at the median of its wider axis until each part fits, so each scene holds
/// agents that are near each other (the model's neighbours are within `neighbour_radius_m`
/// anyway) and the cost grows with the number of agents, not its square. Within a scene agents
/// are ordered nearest to the first one first.
pub fn live_scenes(log: &str, tracks: &[&Track], t0_ns: StampNs, cfg: &SampleConfig) -> Vec<Scene> {
    let step = cfg.step_ns().max(1);
    let past = cfg.past_steps.max(1) as i64;
    let t0 = (t0_ns as f64 / step as f64).round() as i64;
    let mut agents = Vec::new();
    for track in tracks {
        let grid = to_grid(&track.states, step);
        let Some(now) = grid.get(&t0) else { continue };
        let origin = Pose2 {
            x: now.x,
            y: now.y,
            yaw: now.yaw,
        };
        let (rows, mask) = past_window(&grid, &origin, t0, past);
        if mask.iter().filter(|m| **m).count() < cfg.min_past_observed {
            continue;
        }
        agents.push(SceneAgent {
            track_id: track.track_id,
            class: track.class,
            origin,
            past: rows,
            past_mask: mask,
            future: None,
        });
    }
    if agents.is_empty() {
        return Vec::new();
    }
    let mut groups = Vec::new();
    split_by_space(agents, cfg.max_agents.max(1), &mut groups);
    groups
        .into_iter()
        .map(|mut agents| {
            if let Some(anchor) = agents.first().map(|a| a.origin) {
                agents.sort_by(|a, b| {
                    let da = (a.origin.x - anchor.x).hypot(a.origin.y - anchor.y);
                    let db = (b.origin.x - anchor.x).hypot(b.origin.y - anchor.y);
                    da.total_cmp(&db).then(a.track_id.cmp(&b.track_id))
                });
            }
            Scene {
                log: log.to_string(),
                t0_ns: t0 * step,
                agents,
            }
        })
        .collect()
}

/// Splits `agents` at the median of their wider axis until every part has at most `max`.
fn split_by_space(mut agents: Vec<SceneAgent>, max: usize, out: &mut Vec<Vec<SceneAgent>>) {
    if agents.len() <= max {
        out.push(agents);
        return;
    }
    let spread = |f: fn(&SceneAgent) -> f64| {
        let (lo, hi) = agents
            .iter()
            .map(f)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                (lo.min(v), hi.max(v))
            });
        hi - lo
    };
    let key: fn(&SceneAgent) -> f64 = if spread(|a| a.origin.x) >= spread(|a| a.origin.y) {
        |a| a.origin.x
    } else {
        |a| a.origin.y
    };
    agents.sort_by(|a, b| key(a).total_cmp(&key(b)).then(a.track_id.cmp(&b.track_id)));
    let upper = agents.split_off(agents.len() / 2);
    split_by_space(agents, max, out);
    split_by_space(upper, max, out);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::tests::straight_track;

    #[test]
    fn every_agent_is_forecast_in_scenes_of_nearby_agents() {
        // 150 agents on a 15 x 10 grid, 10 m apart, all observed for the whole past.
        let tracks: Vec<Track> = (0..150)
            .map(|i| {
                let (x, y) = ((i % 15) as f64 * 10.0, (i / 15) as f64 * 10.0);
                straight_track(i, 25, x, y, 1.0, 0.0)
            })
            .collect();
        let refs: Vec<&Track> = tracks.iter().collect();
        let cfg = SampleConfig {
            max_agents: 64,
            ..Default::default()
        };
        let scenes = live_scenes("l", &refs, 2_000_000_000, &cfg);
        let mut ids: Vec<i64> = scenes
            .iter()
            .flat_map(|s| s.agents.iter().map(|a| a.track_id))
            .collect();
        ids.sort_unstable();
        assert_eq!(ids, (0..150).collect::<Vec<_>>());
        assert_eq!(scenes.len(), 4, "150 -> 75 + 75 -> four parts of 37-38");
        for s in &scenes {
            assert!(s.agents.len() <= 64 && s.t0_ns == 2_000_000_000);
            // Median splits of a grid give compact parts: no part spans the whole grid in x.
            let xs: Vec<f64> = s.agents.iter().map(|a| a.origin.x).collect();
            let span = xs.iter().cloned().fold(f64::MIN, f64::max)
                - xs.iter().cloned().fold(f64::MAX, f64::min);
            assert!(span < 100.0, "span {span}");
        }
        // Few agents: one scene, nearest to the first agent first.
        let few = live_scenes("l", &refs[..5], 2_000_000_000, &cfg);
        assert_eq!(few.len(), 1);
        assert_eq!(few[0].agents.len(), 5);
    }
}
