//! Scenes for live forecasting: every agent present now is forecast, none needs a future.

use ppt_dataset::Track;
use ppt_geometry::StampNs;

use crate::scene::{past_window, to_grid, Pose2, SampleConfig, Scene, SceneAgent};

/// The scene at `t0_ns` of `tracks` (one log): each track with a state at `t0_ns` and at least
/// `min_past_observed` observed past steps becomes an agent with `future: None`, nearest to the
/// first such agent first, at most `max_agents`. Unlike [`crate::build_scenes`], which cuts
/// training windows, this uses only the past, so it can run on a stream.
pub fn live_scene(log: &str, tracks: &[&Track], t0_ns: StampNs, cfg: &SampleConfig) -> Scene {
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
    if let Some(anchor) = agents.first().map(|a| a.origin) {
        agents.sort_by(|a, b| {
            let da = (a.origin.x - anchor.x).hypot(a.origin.y - anchor.y);
            let db = (b.origin.x - anchor.x).hypot(b.origin.y - anchor.y);
            da.total_cmp(&db).then(a.track_id.cmp(&b.track_id))
        });
    }
    agents.truncate(cfg.max_agents.max(1));
    Scene {
        log: log.to_string(),
        t0_ns: t0 * step,
        agents,
    }
}
