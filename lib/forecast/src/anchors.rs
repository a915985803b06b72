//! Mode anchors: for each class, K typical futures, each a residual over the constant-velocity
//! extrapolation in the agent's own frame, found by k-means over the training targets (MTR's
//! intention points, as whole paths). Mode k of an agent is its class's anchor k plus a learned
//! correction. Each target's residual is first projected on the curves the correction is made of
//! (least-squares Bezier, [`Smoother`]), so the anchors are as smooth as the modes: averaged
//! 10 Hz positions keep their noise, whose second differences are tens of m/s^2; and futures
//! whose smoothed path is beyond its class's speed or acceleration bounds are left out, so every
//! anchor, a mean of plausible residuals, is itself within the acceleration bound. Winner-takes-all training then starts from modes that already cover distinct
//! futures, each winning the targets of its region, instead of from six near-identical paths of
//! which the first to improve wins every target while the others, never trained, drift into
//! paths no agent drives (the collapse this replaces). Training on the anchor nearest to the
//! truth instead of the nearest prediction (MTR's rule, with 64 anchors) was measured worse with
//! 6: KITTI minADE6 0.925 against 0.755 m (docs/forecaster.md).

use ppt_geometry::ObjectClass;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::batch::{constant_velocity, NUM_CLASSES};
use crate::model::{bernstein_basis, curve_degree};
use crate::plausible::{is_plausible, limits};
use crate::scene::{SampleConfig, Scene};

/// Most residuals k-means sees per class (drawn reproducibly when there are more).
const MAX_SAMPLES: usize = 20_000;
/// Lloyd iterations.
const ITERATIONS: usize = 30;
/// A class needs this many targets per mode for anchors of its own; others use the pooled ones.
const MIN_SAMPLES_PER_MODE: usize = 4;

/// The residual of a true future over a constant-velocity extrapolation, flattened `[F * 2]`.
fn residual(gt: &[[f64; 2]], cv: &[[f64; 2]]) -> Vec<f32> {
    gt.iter()
        .zip(cv)
        .flat_map(|(g, c)| [(g[0] - c[0]) as f32, (g[1] - c[1]) as f32])
        .collect()
}

/// A model's anchors and the classes it is given as themselves.
#[derive(Debug, Clone, PartialEq)]
pub struct Anchors {
    /// `[NUM_CLASSES, modes, F, 2]` flattened, metres.
    pub values: Vec<f32>,
    /// Per class label, whether the network is given the class as itself: it had targets
    /// enough for anchors of its own, or is [`ObjectClass::Unknown`]. Every other class is given
    /// as unknown (its embedding and anchors), so a class the training data lacked gets the
    /// class-agnostic forecast that class dropout ([`crate::train::TrainConfig::class_dropout`])
    /// trains, not an embedding that was never trained.
    pub own_class: [bool; NUM_CLASSES],
}

impl Anchors {
    /// The classes forecast as unknown.
    pub fn as_unknown(&self) -> Vec<ObjectClass> {
        ObjectClass::ALL
            .iter()
            .zip(self.own_class)
            .filter(|(_, own)| !own)
            .map(|(c, _)| *c)
            .collect()
    }
}

/// Anchors `[NUM_CLASSES, modes, F, 2]` (flattened, metres) fitted on the smoothed residuals of
/// the targets of `scenes` and their mirror images (left and right turns are equally likely a
/// priori). Futures whose smoothed path leaves their class's bounds
/// ([`crate::plausible::is_plausible`]: a track that jumped to another object) are left out,
/// since k-means would give them a mode of their own. A class with too few targets gets the
/// anchors of all classes pooled (and is forecast as unknown, [`Anchors::own_class`]); with no
/// target at all every anchor is zero.
pub fn fit_anchors(scenes: &[Scene], sample: &SampleConfig, modes: usize, seed: u64) -> Anchors {
    let mut samples = AnchorSamples::new(sample, seed);
    for s in scenes {
        samples.add(s);
    }
    samples.fit(modes, seed)
}

/// The residuals [`fit_anchors`] fits on, gathered scene by scene so that a reader streaming
/// its data need not hold every scene: up to [`MAX_SAMPLES`] per class are kept, a uniform
/// reservoir sample (reproducible from the seed) once a class has more, which is as many as
/// k-means looks at.
pub struct AnchorSamples {
    sample: SampleConfig,
    smoother: Smoother,
    by_class: Vec<Vec<Vec<f32>>>,
    /// Residuals offered per class so far (the reservoir's denominator).
    seen: Vec<usize>,
    rng: ChaCha8Rng,
}

impl AnchorSamples {
    /// No residual yet.
    pub fn new(sample: &SampleConfig, seed: u64) -> Self {
        Self {
            sample: *sample,
            smoother: Smoother::new(sample.future_steps),
            by_class: vec![Vec::new(); NUM_CLASSES],
            seen: vec![0; NUM_CLASSES],
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0xa2c4),
        }
    }

    /// Takes the residuals of `scene`'s targets (and their mirror images).
    pub fn add(&mut self, scene: &Scene) {
        let sample = &self.sample;
        for agent in &scene.agents {
            let Some(gt) = &agent.future else {
                continue;
            };
            let cv = constant_velocity(agent, sample);
            let r = residual(gt, &cv);
            if r.iter().any(|v| !v.is_finite()) {
                continue;
            }
            let r = self.smoother.smooth(&r);
            let path: Vec<[f64; 2]> = cv
                .iter()
                .zip(r.chunks(2))
                .map(|(c, d)| {
                    let at = |i: usize| f64::from(d.get(i).copied().unwrap_or(0.0));
                    [c[0] + at(0), c[1] + at(1)]
                })
                .collect();
            if !is_plausible(&path, sample.dt(), limits(agent.class)) {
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
            let c = agent.class.label() as usize;
            for item in [r, mirrored] {
                let (Some(list), Some(seen)) = (self.by_class.get_mut(c), self.seen.get_mut(c))
                else {
                    continue;
                };
                *seen += 1;
                if list.len() < MAX_SAMPLES {
                    list.push(item);
                } else {
                    let j = self.rng.random_range(0..*seen);
                    if let Some(slot) = list.get_mut(j) {
                        *slot = item;
                    }
                }
            }
        }
    }

    /// The anchors of the residuals taken, as [`fit_anchors`] returns them.
    pub fn fit(&self, modes: usize, seed: u64) -> Anchors {
        let dim = self.sample.future_steps * 2;
        let pooled: Vec<&Vec<f32>> = self.by_class.iter().flatten().collect();
        let pooled_anchors = kmeans(&pooled, modes, dim, seed);
        let mut values = Vec::with_capacity(NUM_CLASSES * modes * dim);
        let mut own_class = [false; NUM_CLASSES];
        for ((c, list), own) in self.by_class.iter().enumerate().zip(&mut own_class) {
            if list.len() >= MIN_SAMPLES_PER_MODE * modes {
                values.extend(kmeans(list, modes, dim, seed.wrapping_add(c as u64 + 1)));
                *own = true;
            } else {
                values.extend_from_slice(&pooled_anchors);
                *own = c == ObjectClass::Unknown.label() as usize;
            }
        }
        Anchors { values, own_class }
    }
}

/// Least-squares projection of a path `[F, 2]` (flattened) on the Bezier curves of the model's
/// learned correction ([`crate::model`]): the nearest path of that shape.
pub struct Smoother {
    /// `[F, F]` hat matrix `Bᵀ (B Bᵀ)⁻¹ B`.
    hat: Vec<f64>,
    steps: usize,
}

impl Smoother {
    /// The projection for `future_steps` steps.
    pub fn new(future_steps: usize) -> Self {
        let n = curve_degree(future_steps);
        let f = future_steps;
        let b: Vec<f64> = bernstein_basis(n, f)
            .iter()
            .map(|v| f64::from(*v))
            .collect();
        let at = |j: usize, k: usize| b.get(j * f + k).copied().unwrap_or(0.0);
        // Gram matrix G = B Bᵀ (n x n), inverted by Gauss-Jordan (n <= 5, well conditioned).
        let mut g: Vec<Vec<f64>> = (0..n)
            .map(|i| {
                let mut row: Vec<f64> = (0..n)
                    .map(|j| (0..f).map(|k| at(i, k) * at(j, k)).sum())
                    .collect();
                row.extend((0..n).map(|j| if i == j { 1.0 } else { 0.0 }));
                row
            })
            .collect();
        for c in 0..n {
            let pivot = (c..n)
                .max_by(|&x, &y| g[x][c].abs().total_cmp(&g[y][c].abs()))
                .unwrap_or(c);
            g.swap(c, pivot);
            let p = g[c][c];
            if p.abs() < 1e-12 {
                continue;
            }
            g[c].iter_mut().for_each(|v| *v /= p);
            let row = g[c].clone();
            for (r, other) in g.iter_mut().enumerate() {
                if r != c {
                    let factor = other[c];
                    other
                        .iter_mut()
                        .zip(&row)
                        .for_each(|(v, w)| *v -= factor * w);
                }
            }
        }
        let inv = |i: usize, j: usize| g.get(i).and_then(|r| r.get(n + j)).copied().unwrap_or(0.0);
        let mut hat = vec![0.0; f * f];
        for (idx, h) in hat.iter_mut().enumerate() {
            let (k, l) = (idx / f, idx % f);
            *h = (0..n)
                .flat_map(|i| (0..n).map(move |j| (i, j)))
                .map(|(i, j)| at(i, k) * inv(i, j) * at(j, l))
                .sum();
        }
        Self { hat, steps: f }
    }

    /// The projected path, flattened `[F, 2]`.
    pub fn smooth(&self, path: &[f32]) -> Vec<f32> {
        let f = self.steps;
        let mut out = vec![0f32; f * 2];
        for k in 0..f {
            for d in 0..2 {
                let v: f64 = (0..f)
                    .map(|l| {
                        self.hat.get(k * f + l).copied().unwrap_or(0.0)
                            * f64::from(path.get(l * 2 + d).copied().unwrap_or(0.0))
                    })
                    .sum();
                if let Some(o) = out.get_mut(k * 2 + d) {
                    *o = v as f32;
                }
            }
        }
        out
    }
}

fn dist2(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

/// `k` centres (flattened `[k, dim]`) of `points` by k-means++ seeding and Lloyd iterations,
/// largest cluster first; zeros where there are fewer distinct points than centres.
pub fn kmeans<P: AsRef<[f32]>>(points: &[P], k: usize, dim: usize, seed: u64) -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let sample: Vec<&[f32]> = if points.len() > MAX_SAMPLES {
        (0..MAX_SAMPLES)
            .filter_map(|_| points.get(rng.random_range(0..points.len())))
            .map(AsRef::as_ref)
            .collect()
    } else {
        points.iter().map(AsRef::as_ref).collect()
    };
    let mut centres: Vec<Vec<f32>> = Vec::with_capacity(k);
    if let Some(first) = sample.get(rng.random_range(0..sample.len().max(1))) {
        centres.push(first.to_vec());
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
            centres.push(p.to_vec());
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
        assert_eq!(kmeans::<Vec<f32>>(&[], 2, 2, 0), vec![0.0; 4]);
    }

    #[test]
    fn smoothing_keeps_curves_and_removes_zigzags() {
        let f = 30;
        let sm = Smoother::new(f);
        // A quadratic from the origin is a Bezier curve of degree 5: kept as it is.
        let curve: Vec<f32> = (1..=f)
            .flat_map(|k| {
                let s = k as f32 / f as f32;
                [3.0 * s * s, -s]
            })
            .collect();
        let kept = sm.smooth(&curve);
        assert!(kept.iter().zip(&curve).all(|(a, b)| (a - b).abs() < 1e-4));
        // Alternating 0.1 m noise around it mostly goes.
        let noisy: Vec<f32> = curve
            .iter()
            .enumerate()
            .map(|(i, v)| v + if (i / 2) % 2 == 0 { 0.1 } else { -0.1 })
            .collect();
        let err: f32 = sm
            .smooth(&noisy)
            .iter()
            .zip(&curve)
            .map(|(a, b)| (a - b).abs())
            .sum::<f32>()
            / (2 * f) as f32;
        assert!(err < 0.03, "mean residual noise {err}");
    }
}
