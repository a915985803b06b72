//! HOTA (Luiten et al., IJCV 2020) as TrackEval computes it, with 3D IoU as the similarity:
//! global alignment scores, per-frame Hungarian on alignment-weighted similarity, DetA and AssA
//! for alpha = 0.05 ... 0.95, sequences combined by summing TP/FN/FP and TP-weighting AssA/LocA.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::EvalSequence;
use crate::assignment::{hungarian, CostMatrix};
use crate::iou::iou_3d;

/// Number of localisation thresholds alpha.
const NUM_ALPHAS: usize = 19;

fn alpha(a: usize) -> f64 {
    0.05 * (a + 1) as f64
}

/// HOTA and its components, averaged over alpha.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct HotaMetrics {
    /// Higher-order tracking accuracy: mean over alpha of sqrt(DetA * AssA).
    pub hota: f64,
    /// Detection accuracy TP / (TP + FN + FP), averaged over alpha.
    pub deta: f64,
    /// Association accuracy, averaged over alpha.
    pub assa: f64,
    /// Localisation accuracy (mean similarity of matches), averaged over alpha.
    pub loca: f64,
}

/// HOTA over the kept (not ignored) objects of each frame.
pub(crate) fn hota(seqs: &[EvalSequence], kept: &[Vec<(Vec<usize>, Vec<usize>)>]) -> HotaMetrics {
    let mut tp = [0.0f64; NUM_ALPHAS];
    let mut fn_ = [0.0f64; NUM_ALPHAS];
    let mut fp = [0.0f64; NUM_ALPHAS];
    let mut ass_num = [0.0f64; NUM_ALPHAS];
    let mut loc_num = [0.0f64; NUM_ALPHAS];
    for (seq, kept_seq) in seqs.iter().zip(kept) {
        // Dense ids per sequence.
        let mut gt_ids: BTreeMap<i64, usize> = BTreeMap::new();
        let mut tr_ids: BTreeMap<i64, usize> = BTreeMap::new();
        for (frame, (kg, kt)) in seq.iter().zip(kept_seq) {
            for g in kg.iter().filter_map(|&i| frame.gt.get(i)) {
                let n = gt_ids.len();
                gt_ids.entry(g.id).or_insert(n);
            }
            for t in kt.iter().filter_map(|&i| frame.tracks.get(i)) {
                let n = tr_ids.len();
                tr_ids.entry(t.id).or_insert(n);
            }
        }
        let (ng, nt) = (gt_ids.len(), tr_ids.len());
        // Per frame: dense gt ids, dense tracker ids, similarity.
        let mut frames = Vec::with_capacity(seq.len());
        for (frame, (kg, kt)) in seq.iter().zip(kept_seq) {
            let g: Vec<_> = kg.iter().filter_map(|&i| frame.gt.get(i)).collect();
            let t: Vec<_> = kt.iter().filter_map(|&i| frame.tracks.get(i)).collect();
            let gi: Vec<usize> = g
                .iter()
                .filter_map(|x| gt_ids.get(&x.id).copied())
                .collect();
            let ti: Vec<usize> = t
                .iter()
                .filter_map(|x| tr_ids.get(&x.id).copied())
                .collect();
            let sim = CostMatrix::from_fn(g.len(), t.len(), |r, c| match (g.get(r), t.get(c)) {
                (Some(a), Some(b)) => iou_3d(&a.bbox, &b.bbox),
                _ => 0.0,
            });
            frames.push((gi, ti, sim));
        }
        let mut potential = vec![0.0f64; ng * nt];
        let mut gt_count = vec![0.0f64; ng];
        let mut tr_count = vec![0.0f64; nt];
        for (gi, ti, sim) in &frames {
            let row_sum: Vec<f64> = (0..gi.len())
                .map(|r| (0..ti.len()).filter_map(|c| sim.get(r, c)).sum())
                .collect();
            let col_sum: Vec<f64> = (0..ti.len())
                .map(|c| (0..gi.len()).filter_map(|r| sim.get(r, c)).sum())
                .collect();
            for (r, &g) in gi.iter().enumerate() {
                for (c, &t) in ti.iter().enumerate() {
                    let s = sim.get(r, c).unwrap_or(0.0);
                    let denom = row_sum.get(r).unwrap_or(&0.0) + col_sum.get(c).unwrap_or(&0.0) - s;
                    if denom > f64::EPSILON {
                        if let Some(p) = potential.get_mut(g * nt + t) {
                            *p += s / denom;
                        }
                    }
                }
            }
            gi.iter().for_each(|&g| gt_count[g] += 1.0);
            ti.iter().for_each(|&t| tr_count[t] += 1.0);
        }
        let global = |g: usize, t: usize| {
            let p = potential.get(g * nt + t).copied().unwrap_or(0.0);
            let d = gt_count.get(g).unwrap_or(&0.0) + tr_count.get(t).unwrap_or(&0.0) - p;
            if d > 0.0 {
                p / d
            } else {
                0.0
            }
        };
        let mut matches = vec![vec![0.0f64; ng * nt]; NUM_ALPHAS];
        for (gi, ti, sim) in &frames {
            if gi.is_empty() || ti.is_empty() {
                for a in 0..NUM_ALPHAS {
                    fn_[a] += gi.len() as f64;
                    fp[a] += ti.len() as f64;
                }
                continue;
            }
            let cost = CostMatrix::from_fn(gi.len(), ti.len(), |r, c| {
                -global(gi[r], ti[c]) * sim.get(r, c).unwrap_or(0.0)
            });
            let pairs = hungarian(&cost);
            for a in 0..NUM_ALPHAS {
                let mut n = 0usize;
                for &(r, c) in &pairs {
                    let s = sim.get(r, c).unwrap_or(0.0);
                    if s >= alpha(a) - f64::EPSILON {
                        n += 1;
                        loc_num[a] += s;
                        if let Some(m) = matches[a].get_mut(gi[r] * nt + ti[c]) {
                            *m += 1.0;
                        }
                    }
                }
                tp[a] += n as f64;
                fn_[a] += (gi.len() - n) as f64;
                fp[a] += (ti.len() - n) as f64;
            }
        }
        for a in 0..NUM_ALPHAS {
            let mut s = 0.0;
            for g in 0..ng {
                for t in 0..nt {
                    let m = matches[a][g * nt + t];
                    if m > 0.0 {
                        s += m * m / (gt_count[g] + tr_count[t] - m).max(1.0);
                    }
                }
            }
            ass_num[a] += s;
        }
    }
    let mut out = HotaMetrics::default();
    for a in 0..NUM_ALPHAS {
        let deta = tp[a] / (tp[a] + fn_[a] + fp[a]).max(1.0);
        let assa = ass_num[a] / tp[a].max(1.0);
        let loca = loc_num[a].max(1e-10) / tp[a].max(1e-10);
        out.hota += (deta * assa).sqrt();
        out.deta += deta;
        out.assa += assa;
        out.loca += loca;
    }
    let n = NUM_ALPHAS as f64;
    out.hota /= n;
    out.deta /= n;
    out.assa /= n;
    out.loca /= n;
    out
}
