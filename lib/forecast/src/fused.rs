//! Fused forward-only kernels for inference through a frozen model.
//!
//! The differentiable modules of [`crate::nn`] are compositions of elementary candle ops, which
//! is what training needs but costs a pass over memory (and an allocation) per op, and splits
//! attention into thousands of tiny batched matrix products. When nothing needs a gradient
//! (every input and weight is a plain tensor, see [`crate::ParamStore::frozen`]) the modules call
//! these kernels instead: the same functions in one pass each. They have no backward pass, so
//! candle refuses to differentiate through them rather than silently dropping a gradient.

use candle_core::{CpuStorage, CustomOp3, Layout, Shape, Tensor};

use crate::ForecastError;

type Result<T> = std::result::Result<T, ForecastError>;

/// True when no tensor needs a gradient, so the fused kernels may be used.
pub(crate) fn no_grad(tensors: &[&Tensor]) -> bool {
    tensors.iter().all(|t| !t.track_op())
}

/// The f32 slice a contiguous CPU tensor occupies.
fn contiguous_f32<'a>(s: &'a CpuStorage, l: &Layout) -> candle_core::Result<&'a [f32]> {
    let CpuStorage::F32(v) = s else {
        candle_core::bail!("fused kernels take f32 tensors")
    };
    let Some((start, end)) = l.contiguous_offsets() else {
        candle_core::bail!("fused kernels take contiguous tensors")
    };
    v.get(start..end)
        .ok_or_else(|| candle_core::Error::Msg("layout outside its storage".into()))
}

/// Layer normalisation over the last dimension (two-pass mean and variance, as the composed
/// [`crate::nn::LayerNorm`] computes it), with gain and bias.
struct LayerNormOp {
    eps: f32,
}

impl CustomOp3 for LayerNormOp {
    fn name(&self) -> &'static str {
        "ppt-layer-norm"
    }

    fn cpu_fwd(
        &self,
        sx: &CpuStorage,
        lx: &Layout,
        sg: &CpuStorage,
        lg: &Layout,
        sb: &CpuStorage,
        lb: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let x = contiguous_f32(sx, lx)?;
        let g = contiguous_f32(sg, lg)?;
        let b = contiguous_f32(sb, lb)?;
        let d = g.len();
        if d == 0 || b.len() != d || x.len() % d != 0 {
            candle_core::bail!("layer norm: input {:?}, gain {d}", lx.shape());
        }
        let mut out = vec![0f32; x.len()];
        let mut centred = vec![0f32; d];
        for (row, o) in x.chunks_exact(d).zip(out.chunks_exact_mut(d)) {
            let mean = sum(row) / d as f32;
            for (c, v) in centred.iter_mut().zip(row) {
                *c = v - mean;
            }
            let var = dot(&centred, &centred) / d as f32;
            let inv = 1.0 / (var + self.eps).sqrt();
            for (((o, c), g), b) in o.iter_mut().zip(&centred).zip(g).zip(b) {
                *o = c * inv * g + b;
            }
        }
        Ok((CpuStorage::F32(out), lx.shape().clone()))
    }
}

/// `layer_norm(x) * g + b` over the last dimension of `x`.
pub(crate) fn layer_norm(x: &Tensor, g: &Tensor, b: &Tensor, eps: f32) -> Result<Tensor> {
    Ok(x.contiguous()?
        .apply_op3_no_bwd(g, b, &LayerNormOp { eps })?)
}

/// `x @ w + b` over the last dimension of `x` (`w` stored `[in, out]`), optionally followed by a
/// ReLU: one matrix product into an output that starts as the bias rows, where the composed
/// version zero-fills the product, then adds the bias and applies the ReLU in two more passes.
struct LinearOp {
    relu: bool,
}

impl CustomOp3 for LinearOp {
    fn name(&self) -> &'static str {
        "ppt-linear"
    }

    fn cpu_fwd(
        &self,
        sx: &CpuStorage,
        lx: &Layout,
        sw: &CpuStorage,
        lw: &Layout,
        sb: &CpuStorage,
        lb: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let x = contiguous_f32(sx, lx)?;
        let w = contiguous_f32(sw, lw)?;
        let b = contiguous_f32(sb, lb)?;
        let (inp, out_dim) = lw.shape().dims2()?;
        let in_dims = lx.shape().dims();
        if in_dims.last() != Some(&inp) || b.len() != out_dim || w.len() != inp * out_dim {
            candle_core::bail!(
                "linear: input {:?}, weight {:?}, bias {}",
                lx.shape(),
                lw.shape(),
                b.len()
            );
        }
        let rows = x.len() / inp.max(1);
        let mut out = Vec::with_capacity(rows * out_dim);
        for _ in 0..rows {
            out.extend_from_slice(b);
        }
        if rows > 0 && inp > 0 && out_dim > 0 {
            // SAFETY: `out` is `rows x out_dim`, `x` is `rows x inp` and `w` is `inp x out_dim`,
            // all row-major and contiguous, as the strides passed say; the three do not overlap.
            unsafe {
                gemm::gemm(
                    rows,
                    out_dim,
                    inp,
                    out.as_mut_ptr(),
                    1,
                    out_dim as isize,
                    true,
                    x.as_ptr(),
                    1,
                    inp as isize,
                    w.as_ptr(),
                    1,
                    out_dim as isize,
                    1.0,
                    1.0,
                    false,
                    false,
                    false,
                    gemm::Parallelism::None,
                );
            }
        }
        if self.relu {
            for v in &mut out {
                *v = v.max(0.0);
            }
        }
        let mut dims = in_dims.to_vec();
        if let Some(last) = dims.last_mut() {
            *last = out_dim;
        }
        Ok((CpuStorage::F32(out), Shape::from(dims)))
    }
}

/// `x @ w + b` on the last dimension of `x` (then a ReLU when `relu`), `w` stored `[in, out]`.
pub(crate) fn linear(x: &Tensor, w: &Tensor, b: &Tensor, relu: bool) -> Result<Tensor> {
    Ok(x.contiguous()?
        .apply_op3_no_bwd(&w.contiguous()?, b, &LinearOp { relu })?)
}

/// Sizes of one attention call.
#[derive(Clone, Copy)]
struct AttentionDims {
    len_q: usize,
    len_k: usize,
    d: usize,
    heads: usize,
    bias_rows: usize,
}

/// Head widths [`attention`] has loops for.
const HEAD_WIDTHS: [usize; 4] = [8, 16, 32, 64];

/// True when [`attention`] can run heads of width `dh`.
pub(crate) fn has_attention_kernel(dh: usize) -> bool {
    HEAD_WIDTHS.contains(&dh)
}

/// The attention loops for the head widths they are compiled for ([`HEAD_WIDTHS`]), on the
/// fastest instruction set this CPU has; `None` for other widths.
fn attention_rows(
    q: &[f32],
    k: &[f32],
    v: &[f32],
    bias: &[f32],
    dims: AttentionDims,
) -> Option<Vec<f32>> {
    #[cfg(target_arch = "x86_64")]
    if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
        // SAFETY: the CPU has just been seen to support the features the copy is compiled for.
        return unsafe { attention_rows_avx2(q, k, v, bias, dims) };
    }
    attention_rows_any_width(q, k, v, bias, dims)
}

/// [`attention_rows_any_width`] compiled for AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn attention_rows_avx2(
    q: &[f32],
    k: &[f32],
    v: &[f32],
    bias: &[f32],
    dims: AttentionDims,
) -> Option<Vec<f32>> {
    attention_rows_any_width(q, k, v, bias, dims)
}

/// Dispatches on the head width, so each copy of the loops keeps a head in registers.
#[inline(always)]
fn attention_rows_any_width(
    q: &[f32],
    k: &[f32],
    v: &[f32],
    bias: &[f32],
    dims: AttentionDims,
) -> Option<Vec<f32>> {
    match dims.d / dims.heads.max(1) {
        8 => Some(attention_rows_fixed::<8>(q, k, v, bias, dims)),
        16 => Some(attention_rows_fixed::<16>(q, k, v, bias, dims)),
        32 => Some(attention_rows_fixed::<32>(q, k, v, bias, dims)),
        64 => Some(attention_rows_fixed::<64>(q, k, v, bias, dims)),
        _ => None,
    }
}

/// Attention of `q: [N, Lq, d]` over `k, v: [N, Lk, d]` with `bias: [N, bias_rows, Lk]`, for
/// heads of width `DH` (`d = heads * DH`, checked by the caller).
#[inline(always)]
fn attention_rows_fixed<const DH: usize>(
    q: &[f32],
    k: &[f32],
    v: &[f32],
    bias: &[f32],
    dims: AttentionDims,
) -> Vec<f32> {
    let AttentionDims {
        len_q,
        len_k,
        d,
        bias_rows,
        ..
    } = dims;
    let scale = 1.0 / (DH as f32).sqrt();
    let heads = d / DH;
    let mut out = vec![0f32; q.len()];
    // Keys of one (batch, head) transposed into blocks of BLOCK keys: `keys_t[c * blocks + jb]`
    // holds channel c of keys jb*BLOCK.., so a query's scores for a block are DH multiply-adds
    // into one register-sized accumulator. Padding keys stay zero and get a -inf bias.
    let blocks = len_k.div_ceil(BLOCK);
    let mut keys_t = vec![[0f32; BLOCK]; DH * blocks];
    let mut scores = vec![f32::NEG_INFINITY; blocks * BLOCK];
    let rows_q = q
        .chunks_exact(len_q * d)
        .zip(out.chunks_exact_mut(len_q * d));
    let rows_kv = k.chunks_exact(len_k * d).zip(v.chunks_exact(len_k * d));
    for (((qb, ob), (kb, vb)), bias_b) in rows_q
        .zip(rows_kv)
        .zip(bias.chunks_exact(bias_rows * len_k))
    {
        let values: Vec<&[[f32; DH]]> = vb.chunks_exact(d).map(|r| r.as_chunks::<DH>().0).collect();
        for h in 0..heads {
            for (j, kj) in kb.chunks_exact(d).enumerate() {
                let Some(kh) = kj.as_chunks::<DH>().0.get(h) else {
                    continue;
                };
                for (c, x) in kh.iter().enumerate() {
                    if let Some(slot) = keys_t
                        .get_mut(c * blocks + j / BLOCK)
                        .and_then(|b| b.get_mut(j % BLOCK))
                    {
                        *slot = *x;
                    }
                }
            }
            for (i, (qi, oi)) in qb.chunks_exact(d).zip(ob.chunks_exact_mut(d)).enumerate() {
                let (Some(qh), Some(oh)) = (
                    qi.as_chunks::<DH>().0.get(h),
                    oi.as_chunks_mut::<DH>().0.get_mut(h),
                ) else {
                    continue;
                };
                let row = if bias_rows == 1 { 0 } else { i };
                let bias_i = &bias_b[row * len_k..(row + 1) * len_k];
                for (jb, block) in scores.as_chunks_mut::<BLOCK>().0.iter_mut().enumerate() {
                    let mut acc = [0f32; BLOCK];
                    for (qc, kc) in qh.iter().zip(keys_t.iter().skip(jb).step_by(blocks)) {
                        for (a, k) in acc.iter_mut().zip(kc) {
                            *a += qc * k;
                        }
                    }
                    *block = acc;
                }
                for (s, b) in scores.iter_mut().zip(bias_i) {
                    *s = *s * scale + b;
                }
                for s in scores.iter_mut().skip(len_k) {
                    *s = f32::NEG_INFINITY;
                }
                let top = max(&scores);
                exp_shifted(&mut scores, top);
                let inv_total = 1.0 / sum(&scores);
                let mut acc = [0f32; DH];
                for (p, vj) in scores.iter().zip(&values) {
                    let Some(vh) = vj.get(h) else { continue };
                    for c in 0..DH {
                        acc[c] += p * vh[c];
                    }
                }
                for (o, a) in oh.iter_mut().zip(acc) {
                    *o = a * inv_total;
                }
            }
        }
    }
    out
}

/// Keys per score block of the attention loops: one AVX register of f32.
const BLOCK: usize = 8;

/// Multi-head scaled dot-product attention with an additive bias, heads merged in the output.
struct AttentionOp {
    heads: usize,
    /// Additive bias `[N, bias_rows, Lk]`, `bias_rows` 1 (shared by all queries) or `Lq`.
    bias: Vec<f32>,
    bias_rows: usize,
}

/// Independent accumulators of the reductions below: a float sum in one chain is bound by the
/// add latency and cannot vectorise, eight chains do both.
const LANES: usize = 8;

/// Sum of `a`, in [`LANES`] independent chains.
#[inline(always)]
fn sum(a: &[f32]) -> f32 {
    let mut lanes = [0f32; LANES];
    let chunks = a.chunks_exact(LANES);
    let tail: f32 = chunks.remainder().iter().sum();
    for x in chunks {
        for (l, x) in lanes.iter_mut().zip(x) {
            *l += x;
        }
    }
    lanes.iter().sum::<f32>() + tail
}

/// Largest element of `a` (NEG_INFINITY when empty), in [`LANES`] independent chains: `f32::max`
/// in one chain handles NaN in every step and is bound by its latency.
#[inline(always)]
fn max(a: &[f32]) -> f32 {
    let mut lanes = [f32::NEG_INFINITY; LANES];
    let chunks = a.chunks_exact(LANES);
    let mut best = f32::NEG_INFINITY;
    for &x in chunks.remainder() {
        best = if x > best { x } else { best };
    }
    for x in chunks {
        for (l, &x) in lanes.iter_mut().zip(x) {
            *l = if x > *l { x } else { *l };
        }
    }
    lanes
        .into_iter()
        .fold(best, |m, x| if x > m { x } else { m })
}

/// Dot product of `a` and `b`, in [`LANES`] independent chains.
#[inline(always)]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut lanes = [0f32; LANES];
    let (ca, cb) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
    let tail: f32 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| x * y)
        .sum();
    for (x, y) in ca.zip(cb) {
        for ((l, x), y) in lanes.iter_mut().zip(x).zip(y) {
            *l += x * y;
        }
    }
    lanes.iter().sum::<f32>() + tail
}

/// `x <- exp(x - max)` for softmax, with a polynomial exponential that vectorises (the libm
/// call per element was half the attention kernel's time). Relative error below 1e-6 for the
/// arguments softmax produces (at most 0); arguments below -87 give 0 as `exp` underflows.
#[inline(always)]
fn exp_shifted(x: &mut [f32], max: f32) {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    // ln 2 split in a part exact in f32 and the rest, so `n * ln2` loses nothing.
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    // Adding then subtracting 1.5 * 2^23 rounds to the nearest integer without a libm call.
    const ROUND: f32 = 12_582_912.0;
    for v in x.iter_mut() {
        let a = (*v - max).max(-87.0);
        let shifted = a * LOG2E + ROUND;
        let n = shifted - ROUND;
        let r = (a - n * LN2_HI) - n * LN2_LO;
        // exp(r) for |r| <= ln2 / 2: Taylor to r^6, relative error below 2e-7.
        let p = 1.0
            + r * (1.0
                + r * (0.5
                    + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
        // 2^n from the integer n that the rounding left in the low mantissa bits of `shifted`
        // (|n| <= 126 here): integer arithmetic that vectorises, where `n as i32` (a
        // saturating conversion) kept the loop scalar.
        let n_int = shifted.to_bits().wrapping_sub(ROUND.to_bits());
        let scale = f32::from_bits(n_int.wrapping_add(127) << 23);
        *v = if a <= -87.0 { 0.0 } else { p * scale };
    }
}

impl CustomOp3 for AttentionOp {
    fn name(&self) -> &'static str {
        "ppt-attention"
    }

    fn cpu_fwd(
        &self,
        sq: &CpuStorage,
        lq: &Layout,
        sk: &CpuStorage,
        lk: &Layout,
        sv: &CpuStorage,
        lv: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let (q, k, v) = (
            contiguous_f32(sq, lq)?,
            contiguous_f32(sk, lk)?,
            contiguous_f32(sv, lv)?,
        );
        let (n, len_q, d) = lq.shape().dims3()?;
        let (nk, len_k, dk) = lk.shape().dims3()?;
        if nk != n || dk != d || lv.shape() != lk.shape() || self.heads == 0 || d % self.heads != 0
        {
            candle_core::bail!(
                "attention: q {:?}, k {:?}, v {:?}, {} heads",
                lq.shape(),
                lk.shape(),
                lv.shape(),
                self.heads
            );
        }
        if self.bias.len() != n * self.bias_rows * len_k
            || (self.bias_rows != 1 && self.bias_rows != len_q)
        {
            candle_core::bail!("attention: bias of {} values", self.bias.len());
        }
        let dims = AttentionDims {
            len_q,
            len_k,
            d,
            heads: self.heads,
            bias_rows: self.bias_rows,
        };
        let Some(out) = attention_rows(q, k, v, &self.bias, dims) else {
            candle_core::bail!("attention: no kernel for heads of width {}", d / self.heads)
        };
        Ok((CpuStorage::F32(out), lq.shape().clone()))
    }
}

/// Attention of projected queries `q: [N, Lq, d]` over projected keys and values `k, v:
/// [N, Lk, d]` in `heads` heads, with the additive `bias: [N, 1 or Lq, Lk]`; returns
/// `[N, Lq, d]` with the heads merged, ready for the output projection.
pub(crate) fn attention(
    q: &Tensor,
    k: &Tensor,
    v: &Tensor,
    bias: &Tensor,
    heads: usize,
) -> Result<Tensor> {
    let (n, _, lk) = bias.dims3()?;
    let bias_rows = bias.dim(1)?;
    let op = AttentionOp {
        heads,
        bias: bias.flatten_all()?.to_vec1::<f32>()?,
        bias_rows,
    };
    if n != q.dim(0)? || lk != k.dim(1)? {
        return Err(ForecastError::Data(format!(
            "attention bias {:?} does not fit q {:?} and k {:?}",
            bias.dims(),
            q.dims(),
            k.dims()
        )));
    }
    Ok(q.contiguous()?
        .apply_op3_no_bwd(&k.contiguous()?, &v.contiguous()?, &op)?)
}

/// Softmax over the last dimension (candle's fused kernel, which has no backward pass).
pub(crate) fn softmax(x: &Tensor) -> Result<Tensor> {
    Ok(candle_nn::ops::softmax_last_dim(&x.contiguous()?)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn polynomial_exp_matches_libm() {
        let mut worst = 0f32;
        let args: Vec<f32> = (0..=200_000)
            .map(|i| -86.9 * i as f32 / 200_000.0)
            .collect();
        let mut got = args.clone();
        exp_shifted(&mut got, 0.0);
        for (a, g) in args.iter().zip(&got) {
            let want = a.exp();
            worst = worst.max((g - want).abs() / want);
        }
        assert!(worst < 1e-6, "worst relative error {worst}");
        let mut masked = [3.0f32, -1e9, 3.0];
        exp_shifted(&mut masked, 3.0);
        assert_eq!(masked, [1.0, 0.0, 1.0]);
    }
}
