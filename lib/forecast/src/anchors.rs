//! Mode anchors: for each class, K typical futures, each a residual over the constant-velocity
//! extrapolation in the agent's own frame, found by k-means over the training targets (MTR's
//! intention points, as whole paths). Mode k of an agent is its class's anchor k plus a learned
//! correction. Winner-takes-all training then starts from modes that already cover distinct
//! futures, each winning the targets of its region, instead of from six near-identical paths of
//! which the first to improve wins every target while the others, never trained, drift into
//! paths no agent drives (the collapse this replaces). Training on the anchor nearest to the
//! truth instead of the nearest prediction (MTR's rule, with 64 anchors) was measured worse with
//! 6: KITTI minADE6 0.925 against 0.755 m (docs/forecaster.md).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::batch::{constant_velocity, NUM_CLASSES};
use crate::plausible::{limits, within_speed};
use crate::scene::{SampleConfig, Scene};

/// Most residuals k-means sees per class (drawn reproducibly when there are more).
const MAX_SAMPLES: usize = 20_000;
/// Lloyd iterations.
const ITERATIONS: usize = 30;
/// A class needs this many targets per mode for anchors of its own; others use the pooled ones.
const MIN_SAMPLES_PER_MODE: usize = 4;

/// The residual of a target's true future over its constant-velocity extrapolation, flattened
/// `[F * 2]`, metres; `None` for agents without a future.
pub fn residual(agent: &crate::SceneAgent, sample: &SampleConfig) -> Option<Vec<f32>> {
    let gt = agent.future.as_ref()?;
    let cv = constant_velocity(agent, sample);
    Some(
        gt.iter()
            .zip(&cv)
            .flat_map(|(g, c)| [(g[0] - c[0]) as f32, (g[1] - c[1]) as f32])
            .collect(),
    )
}

/// Anchors `[NUM_CLASSES, modes, F, 2]` (flattened, metres) fitted on the targets of `scenes` and
/// their mirror images (left and right turns are equally likely a priori). Futures faster than
/// their class can move ([`crate::plausible::within_speed`]: a track that jumped to another
/// object) are left out, since k-means would give them a mode of their own. A class with too few
/// targets gets the anchors of all classes pooled; with no target at all every anchor is zero.
pub fn fit_anchors(scenes: &[Scene], sample: &SampleConfig, modes: usize, seed: u64) -> Vec<f32> {
    let dim = sample.future_steps * 2;
    let mut by_class: Vec<Vec<Vec<f32>>> = vec![Vec::new(); NUM_CLASSES];
    for agent in scenes.iter().flat_map(|s| &s.agents) {
        let (Some(r), Some(gt)) = (residual(agent, sample), agent.future.as_ref()) else {
            continue;
        };
        if !within_speed(gt, sample.dt(), limits(agent.class)) {
            continue;
        }
        if r.iter().any(|v| !v.is_finite()) {
            continue;
        }
        let mirrored: Vec<f32> = r
            .chunks(2)
            .flat_map(|p| {
                [
                    p.first().copied().unwrap_or(0.0),
                    -p.get(1).copied().unwrap_or(0.0),
                ]
            })
            .collect();
        if let Some(list) = by_class.get_mut(agent.class.label() as usize) {
            list.push(r);
            list.push(mirrored);
        }
    }
    let pooled: Vec<Vec<f32>> = by_class.iter().flatten().cloned().collect();
    let pooled_anchors = kmeans(&pooled, modes, dim, seed);
    let mut out = Vec::with_capacity(NUM_CLASSES * modes * dim);
    for (c, list) in by_class.iter().enumerate() {
        if list.len() >= MIN_SAMPLES_PER_MODE * modes {
            out.extend(kmeans(list, modes, dim, seed.wrapping_add(c as u64 + 1)));
        } else {
            out.extend_from_slice(&pooled_anchors);
        }
    }
    out
}

fn dist2(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

/// `k` centres (flattened `[k, dim]`) of `points` by k-means++ seeding and Lloyd iterations,
/// largest cluster first; zeros where there are fewer distinct points than centres.
pub fn kmeans(points: &[Vec<f32>], k: usize, dim: usize, seed: u64) -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let sample: Vec<&Vec<f32>> = if points.len() > MAX_SAMPLES {
        (0..MAX_SAMPLES)
            .filter_map(|_| points.get(rng.random_range(0..points.len())))
            .collect()
    } else {
        points.iter().collect()
    };
    let mut centres: Vec<Vec<f32>> = Vec::with_capacity(k);
    if let Some(first) = sample.get(rng.random_range(0..sample.len().max(1))) {
        centres.push((*first).clone());
    }
    // k-means++: each next centre drawn with probability proportional to squared distance.
    while centres.len() < k && !sample.is_empty() {
        let d: Vec<f32> = sample
            .iter()
            .map(|p| {
                centres
                    .iter()
                    .map(|c| dist2(p, c))
                    .fold(f32::INFINITY, f32::min)
            })
            .collect();
        let total: f64 = d.iter().map(|v| f64::from(*v)).sum();
        if total <= 0.0 {
            break;
        }
        let mut r = rng.random_range(0.0..total);
        let mut pick = sample.len() - 1;
        for (i, v) in d.iter().enumerate() {
            r -= f64::from(*v);
            if r <= 0.0 {
                pick = i;
                break;
            }
        }
        if let Some(p) = sample.get(pick) {
            centres.push((*p).clone());
        }
    }
    let mut counts = vec![0usize; centres.len()];
    for _ in 0..ITERATIONS {
        let mut sums = vec![vec![0f64; dim]; centres.len()];
        counts.iter_mut().for_each(|c| *c = 0);
        for p in &sample {
            let best = nearest(&centres, p);
            if let (Some(s), Some(n)) = (sums.get_mut(best), counts.get_mut(best)) {
                s.iter_mut()
                    .zip(p.iter())
                    .for_each(|(a, v)| *a += f64::from(*v));
                *n += 1;
            }
        }
        for ((c, s), n) in centres.iter_mut().zip(&sums).zip(&counts) {
            if *n > 0 {
                c.iter_mut()
                    .zip(s)
                    .for_each(|(v, a)| *v = (*a / *n as f64) as f32);
            }
        }
    }
    let mut order: Vec<usize> = (0..centres.len()).collect();
    order.sort_by(|&a, &b| counts[b].cmp(&counts[a]).then(a.cmp(&b)));
    let mut out: Vec<f32> = order
        .iter()
        .filter_map(|&i| centres.get(i))
        .flatten()
        .copied()
        .collect();
    out.resize(k * dim, 0.0);
    out
}

/// Index of the centre nearest to `p`.
pub fn nearest(centres: &[Vec<f32>], p: &[f32]) -> usize {
    centres
        .iter()
        .enumerate()
        .map(|(i, c)| (i, dist2(c, p)))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map_or(0, |(i, _)| i)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kmeans_finds_separated_clusters() {
        // Three blobs in 2-D, 50 points each, the largest at (10, 0).
        let mut pts = Vec::new();
        for i in 0..80 {
            let e = (i % 7) as f32 * 0.01;
            pts.push(vec![10.0 + e, e]);
        }
        for i in 0..50 {
            let e = (i % 5) as f32 * 0.01;
            pts.push(vec![-5.0 + e, 5.0 - e]);
            pts.push(vec![0.0 - e, -8.0 + e]);
        }
        let c = kmeans(&pts, 3, 2, 7);
        assert_eq!(c.len(), 6);
        assert!((c[0] - 10.03).abs() < 0.05 && c[1].abs() < 0.05, "{c:?}");
        let rest: Vec<(f32, f32)> = vec![(c[2], c[3]), (c[4], c[5])];
        assert!(rest
            .iter()
            .any(|(x, y)| (x + 5.0).abs() < 0.1 && (y - 5.0).abs() < 0.1));
        assert!(rest
            .iter()
            .any(|(x, y)| x.abs() < 0.1 && (y + 8.0).abs() < 0.1));
        assert_eq!(c, kmeans(&pts, 3, 2, 7), "deterministic for a seed");
    }

    #[test]
    fn too_few_points_leave_zero_centres() {
        let pts = vec![vec![1.0, 1.0], vec![1.0, 1.0]];
        let c = kmeans(&pts, 3, 2, 0);
        assert_eq!(&c[..2], &[1.0, 1.0]);
        assert!(c[2..].iter().all(|v| *v == 0.0));
        assert_eq!(kmeans(&[], 2, 2, 0), vec![0.0; 4]);
    }
}
