//! Fused kernels: the forward passes of inference through a frozen model, and two with a
//! backward pass of their own, which training uses too.
//!
//! The differentiable modules of [`crate::nn`] are mostly compositions of elementary candle
//! ops, which is what training needs but costs a pass over memory (and an allocation) per op,
//! and splits attention into thousands of tiny batched matrix products. When nothing needs a
//! gradient (every input and weight is a plain tensor, see [`crate::ParamStore::frozen`]) the
//! modules call these kernels instead: the same functions in one pass each. Those without a
//! backward pass make candle refuse to differentiate through them rather than silently drop a
//! gradient.
//!
//! [`linear`], [`layer_norm`] and [`softmax`] carry their own backward pass and are the only
//! implementation of `Linear`, `LayerNorm` and softmax, trained or frozen. Composed from candle ops, the gradient of
//! every bias, gain and normalisation runs through candle-core 0.11's sum over a leading
//! dimension, which computes an index per element (a fifth of a training step's time,
//! docs/performance.md): here those gradients are row sums over contiguous memory.

use candle_core::{CpuStorage, CustomOp3, Layout, Shape, Tensor};

/// The f32 values of a tensor, row-major (a copy only when it is not contiguous on the CPU).
fn host_f32(t: &Tensor) -> candle_core::Result<Vec<f32>> {
    t.flatten_all()?.to_vec1::<f32>()
}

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
        if d == 0 || b.len() != d || lx.shape().dims().last() != Some(&d) {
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

    /// With `n = (x - mean) / s` per row (`s` the standard deviation with `eps`) and `h` the
    /// output's gradient times the gain: `dx = (h - mean(h) - n * mean(h * n)) / s`, the gain's
    /// gradient the sum over rows of `grad * n`, the bias's the sum of `grad`.
    fn bwd(
        &self,
        x: &Tensor,
        g: &Tensor,
        _b: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (xs, gs, dy) = (host_f32(x)?, host_f32(g)?, host_f32(grad)?);
        let d = gs.len();
        if d == 0 || xs.len() != dy.len() || xs.len() % d != 0 {
            candle_core::bail!("layer norm backward: input {:?}, gain {d}", x.shape());
        }
        let mut dx = vec![0f32; xs.len()];
        let (mut dg, mut db) = (vec![0f32; d], vec![0f32; d]);
        let (mut n, mut h) = (vec![0f32; d], vec![0f32; d]);
        for ((row, dyr), dxr) in xs
            .chunks_exact(d)
            .zip(dy.chunks_exact(d))
            .zip(dx.chunks_exact_mut(d))
        {
            let mean = sum(row) / d as f32;
            for (c, v) in n.iter_mut().zip(row) {
                *c = v - mean;
            }
            let var = dot(&n, &n) / d as f32;
            let inv = 1.0 / (var + self.eps).sqrt();
            for c in n.iter_mut() {
                *c *= inv;
            }
            for (((hk, dyk), gk), (dgk, (dbk, nk))) in h
                .iter_mut()
                .zip(dyr)
                .zip(&gs)
                .zip(dg.iter_mut().zip(db.iter_mut().zip(&n)))
            {
                *hk = dyk * gk;
                *dgk += dyk * nk;
                *dbk += dyk;
            }
            let mean_h = sum(&h) / d as f32;
            let mean_hn = dot(&h, &n) / d as f32;
            for ((o, hk), nk) in dxr.iter_mut().zip(&h).zip(&n) {
                *o = (hk - mean_h - nk * mean_hn) * inv;
            }
        }
        let dev = x.device();
        Ok((
            Some(Tensor::from_vec(dx, x.shape(), dev)?),
            Some(Tensor::from_vec(dg, g.shape(), dev)?),
            Some(Tensor::from_vec(db, g.shape(), dev)?),
        ))
    }
}

/// `layer_norm(x) * g + b` over the last dimension of `x`, differentiable in all three.
pub(crate) fn layer_norm(x: &Tensor, g: &Tensor, b: &Tensor, eps: f32) -> Result<Tensor> {
    Ok(x.contiguous()?
        .apply_op3(&g.contiguous()?, &b.contiguous()?, LayerNormOp { eps })?)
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

    /// `dx = g @ wᵀ`, `dw = xᵀ @ g` (candle's matrix products) and `db` the sum of `g`'s rows,
    /// with `g` the output's gradient, zero where the ReLU cut.
    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        b: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (inp, out) = w.dims2()?;
        let rows = x.elem_count() / inp.max(1);
        let g = if self.relu {
            grad.mul(&res.gt(0f32)?.to_dtype(candle_core::DType::F32)?)?
        } else {
            grad.clone()
        };
        let g = g.reshape((rows, out))?;
        let dx = g.matmul(&w.t()?)?.reshape(x.shape())?;
        let dw = x.reshape((rows, inp))?.t()?.matmul(&g)?;
        let mut db = vec![0f32; out];
        if out > 0 {
            for row in host_f32(&g)?.chunks_exact(out) {
                for (a, v) in db.iter_mut().zip(row) {
                    *a += v;
                }
            }
        }
        Ok((
            Some(dx),
            Some(dw),
            Some(Tensor::from_vec(db, b.shape(), b.device())?),
        ))
    }
}

/// `x @ w + b` on the last dimension of `x` (then a ReLU when `relu`), `w` stored `[in, out]`,
/// differentiable in all three.
pub(crate) fn linear(x: &Tensor, w: &Tensor, b: &Tensor, relu: bool) -> Result<Tensor> {
    Ok(x.contiguous()?
        .apply_op3(&w.contiguous()?, &b.contiguous()?, LinearOp { relu })?)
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

/// Softmax over the last dimension: per row `exp(x - max) / sum` (as candle's fused
/// `softmax_last_dim`, which has no backward pass), with the attention kernel's polynomial
/// exponential (libm's `expf` took half the time, most of it on masked entries, whose `-1e9`
/// takes its underflow path) and sum, and a backward pass.
struct SoftmaxOp;

impl candle_core::CustomOp1 for SoftmaxOp {
    fn name(&self) -> &'static str {
        "ppt-softmax"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let x = contiguous_f32(s, l)?;
        let d = l.shape().dims().last().copied().unwrap_or(1);
        let mut out = vec![0f32; x.len()];
        if d > 0 {
            for (row, o) in x.chunks_exact(d).zip(out.chunks_exact_mut(d)) {
                let top = max(row);
                o.copy_from_slice(row);
                exp_shifted(o, top);
                let inv = 1.0 / sum(o);
                for o in o.iter_mut() {
                    *o *= inv;
                }
            }
        }
        Ok((CpuStorage::F32(out), l.shape().clone()))
    }

    /// `dx = y * (g - sum(g * y))` per row, `y` the softmax.
    fn bwd(&self, _x: &Tensor, res: &Tensor, grad: &Tensor) -> candle_core::Result<Option<Tensor>> {
        let (y, g) = (host_f32(res)?, host_f32(grad)?);
        let d = res.dims().last().copied().unwrap_or(1);
        let mut dx = vec![0f32; y.len()];
        if d > 0 {
            for ((yr, gr), o) in y
                .chunks_exact(d)
                .zip(g.chunks_exact(d))
                .zip(dx.chunks_exact_mut(d))
            {
                let dotp = dot(yr, gr);
                for ((o, yk), gk) in o.iter_mut().zip(yr).zip(gr) {
                    *o = yk * (gk - dotp);
                }
            }
        }
        Ok(Some(Tensor::from_vec(dx, res.shape(), res.device())?))
    }
}

/// Softmax over the last dimension, differentiable.
pub(crate) fn softmax(x: &Tensor) -> Result<Tensor> {
    Ok(x.contiguous()?.apply_op1(SoftmaxOp)?)
}

/// The trajectory terms of the training loss over `traj` `[B, A, K, F, 2]` in one pass, with
/// a backward pass: `sum over (agent, mode) of winner * mean over steps of Smooth-L1(traj -
/// future)` summed over x and y, plus `weight` times the plausibility penalty (per agent and
/// mode, the mean over steps of `relu(|v| / v_max - 1)^2` for the speed `v` and, with two
/// steps or more, the same for the acceleration; velocities by differences from the origin
/// over `dt`, norms `sqrt(|.|^2 + 1e-6)`). Composed from candle ops (the test's reference)
/// these are some thirty tensors of the trajectories' size per step, each with its own pass,
/// allocation and gradient.
pub(crate) struct TrajectoryLoss {
    /// Ground-truth future `[B, A, F, 2]` (anything where `winner` is 0).
    pub future: Vec<f32>,
    /// `[B, A, K]`: 1 for a target's winning mode, 0 elsewhere.
    pub winner: Vec<f32>,
    /// `[B, A]`: 1 / the class's speed bound for targets, 0 for agents not scored.
    pub inv_speed: Vec<f32>,
    /// `[B, A]`: 1 / the class's acceleration bound for targets, 0 otherwise.
    pub inv_acc: Vec<f32>,
    /// Time step, s.
    pub dt: f32,
    /// Weight of the plausibility penalty.
    pub weight: f32,
    /// Modes.
    pub modes: usize,
    /// Future steps.
    pub steps: usize,
}

/// Epsilon under the square root of the penalty's norms.
const NORM_EPS: f32 = 1e-6;

impl TrajectoryLoss {
    /// Checks the sizes against a trajectory tensor of `n` values.
    fn check(&self, n: usize) -> candle_core::Result<usize> {
        let per_agent = self.modes * self.steps * 2;
        let agents = self.inv_speed.len();
        if per_agent == 0
            || n != agents * per_agent
            || self.future.len() != agents * self.steps * 2
            || self.winner.len() != agents * self.modes
            || self.inv_acc.len() != agents
        {
            candle_core::bail!("trajectory loss: sizes do not match the trajectories");
        }
        Ok(agents)
    }

    /// Velocities of one path `[F, 2]` into `vel`.
    fn velocities(&self, path: &[f32], vel: &mut [[f32; 2]]) {
        let mut prev = [0f32; 2];
        for (v, p) in vel.iter_mut().zip(path.chunks_exact(2)) {
            *v = [(p[0] - prev[0]) / self.dt, (p[1] - prev[1]) / self.dt];
            prev = [p[0], p[1]];
        }
    }

    /// One path's loss (winner weight `w`, bounds `inv_s`, `inv_a`) and, when `grad` is given,
    /// its gradient times `scale` into it; `vel` and `gv` are `F`-long scratch.
    #[allow(clippy::too_many_arguments)]
    fn path(
        &self,
        path: &[f32],
        future: &[f32],
        (w, inv_s, inv_a): (f32, f32, f32),
        vel: &mut [[f32; 2]],
        gv: &mut [[f32; 2]],
        grad: Option<(&mut [f32], f32)>,
    ) -> f32 {
        let f = self.steps;
        let mut reg = 0f32;
        if w != 0.0 {
            for (p, t) in path.iter().zip(future) {
                let e = (p - t).abs();
                reg += if e < 1.0 { 0.5 * e * e } else { e - 0.5 };
            }
            reg *= w / f as f32;
        }
        let mut penalty = 0f32;
        let with_grad = grad.is_some();
        if inv_s != 0.0 || inv_a != 0.0 {
            self.velocities(path, vel);
            gv.iter_mut().for_each(|g| *g = [0.0; 2]);
            let norm = |v: [f32; 2]| (v[0] * v[0] + v[1] * v[1] + NORM_EPS).sqrt();
            let mut speed = 0f32;
            for (v, g) in vel.iter().zip(gv.iter_mut()) {
                let n = norm(*v);
                let h = (n * inv_s - 1.0).max(0.0);
                speed += h * h;
                if with_grad && h > 0.0 {
                    let c = 2.0 * h * inv_s / (n * f as f32);
                    *g = [c * v[0], c * v[1]];
                }
            }
            penalty += speed / f as f32;
            if f >= 2 {
                let mut acc = 0f32;
                for t in 0..f - 1 {
                    let a = [
                        (vel[t + 1][0] - vel[t][0]) / self.dt,
                        (vel[t + 1][1] - vel[t][1]) / self.dt,
                    ];
                    let n = norm(a);
                    let h = (n * inv_a - 1.0).max(0.0);
                    acc += h * h;
                    if with_grad && h > 0.0 {
                        let c = 2.0 * h * inv_a / (n * (f - 1) as f32 * self.dt);
                        for d in 0..2 {
                            gv[t + 1][d] += c * a[d];
                            gv[t][d] -= c * a[d];
                        }
                    }
                }
                penalty += acc / (f - 1) as f32;
            }
        }
        if let Some((grad, scale)) = grad {
            let rs = scale * w / f as f32;
            for (g, (p, t)) in grad.iter_mut().zip(path.iter().zip(future)) {
                let e = p - t;
                *g = if w == 0.0 {
                    0.0
                } else if e.abs() < 1.0 {
                    rs * e
                } else {
                    rs * e.signum()
                };
            }
            if inv_s != 0.0 || inv_a != 0.0 {
                // v_t = (x_t - x_{t-1}) / dt: x_t gets gv_t / dt, x_{t-1} gets -gv_t / dt.
                let ps = scale * self.weight / self.dt;
                for t in 0..f {
                    for d in 0..2 {
                        let next = if t + 1 < f { gv[t + 1][d] } else { 0.0 };
                        grad[2 * t + d] += ps * (gv[t][d] - next);
                    }
                }
            }
        }
        reg + self.weight * penalty
    }

    /// Runs over every path: the loss, and the gradient times `scale` when `grad` is given.
    fn run(&self, traj: &[f32], mut grad: Option<(&mut [f32], f32)>) -> candle_core::Result<f32> {
        let agents = self.check(traj.len())?;
        let (k, f) = (self.modes, self.steps);
        let mut vel = vec![[0f32; 2]; f];
        let mut gv = vec![[0f32; 2]; f];
        let mut total = 0f64;
        for ag in 0..agents {
            let future = &self.future[ag * f * 2..(ag + 1) * f * 2];
            for m in 0..k {
                let at = (ag * k + m) * f * 2;
                let path = &traj[at..at + f * 2];
                let consts = (
                    self.winner[ag * k + m],
                    self.inv_speed[ag],
                    self.inv_acc[ag],
                );
                let g = grad
                    .as_mut()
                    .map(|(g, scale)| (&mut g[at..at + f * 2], *scale));
                total += f64::from(self.path(path, future, consts, &mut vel, &mut gv, g));
            }
        }
        Ok(total as f32)
    }
}

impl candle_core::CustomOp1 for TrajectoryLoss {
    fn name(&self) -> &'static str {
        "ppt-trajectory-loss"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let loss = self.run(contiguous_f32(s, l)?, None)?;
        Ok((CpuStorage::F32(vec![loss]), Shape::from(())))
    }

    fn bwd(&self, x: &Tensor, _res: &Tensor, grad: &Tensor) -> candle_core::Result<Option<Tensor>> {
        let traj = host_f32(x)?;
        let scale = grad.to_scalar::<f32>()?;
        let mut dx = vec![0f32; traj.len()];
        self.run(&traj, Some((&mut dx, scale)))?;
        Ok(Some(Tensor::from_vec(dx, x.shape(), x.device())?))
    }
}

/// [`TrajectoryLoss`] of `traj`, a scalar, differentiable.
pub(crate) fn trajectory_loss(traj: &Tensor, terms: TrajectoryLoss) -> Result<Tensor> {
    Ok(traj.contiguous()?.apply_op1(terms)?)
}

#[cfg(test)]
mod tests {
    //! Every kernel against references composed the slow way, as candle tests its fused ops
    //! against `*_slow` twins: plain f64 loops (`*_reference`, which also return the size of the
    //! terms behind each output, so an error is measured against the rounding an f32 kernel
    //! cannot avoid) and the composed candle ops that the differentiable modules of [`crate::nn`]
    //! run (`*_slow`). Attention runs on every path this CPU has: the portable loops called
    //! directly, the AVX2 copy, the dispatcher and the tensor entry point.

    use candle_core::{Device, D};

    use super::*;

    /// The epsilon the model's layer norms use.
    const EPS: f32 = 1e-5;
    /// The additive bias of a masked key, as the batches build it.
    const MASK: f32 = -1e9;

    /// Bounds on the worst error of each kernel, relative to the size of the terms behind an
    /// output (see each reference), set a few times above the worst measured on x86_64 with AVX2
    /// (in brackets; each test prints its own with `--nocapture`).
    const REDUCTION_TOL: f64 = 3e-7; // sum 5.4e-8, dot 5.7e-8
    const EXP_TOL: f64 = 1e-6; // 2.5e-7
    const LAYER_NORM_TOL: f64 = 2e-6; // 6.6e-7 against f64, 1.9e-7 against the composed ops
    const LINEAR_TOL: f64 = 1e-6; // 1.9e-7 against f64, 6.5e-8 against the composed ops
    const SOFTMAX_TOL: f64 = 1e-6; // 2.2e-7 against f64, 2.3e-7 against the composed ops
    const ATTENTION_TOL: f64 = 2e-6; // 3.1e-7 against f64, 4.6e-7 against the composed ops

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
        eprintln!("exp_shifted: worst relative error {worst:.2e} against libm");
        assert!(f64::from(worst) < EXP_TOL, "worst relative error {worst}");
        let mut masked = [3.0f32, -1e9, 3.0];
        exp_shifted(&mut masked, 3.0);
        assert_eq!(masked, [1.0, 0.0, 1.0]);
    }

    /// Deterministic pseudo-random numbers (SplitMix64), so that a failure reproduces.
    struct Rng(u64);

    impl Rng {
        /// Uniform in `[0, 1)`.
        fn unit(&mut self) -> f32 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            (z >> 40) as f32 / (1u64 << 24) as f32
        }

        /// `n` values uniform in `[lo, hi)`.
        fn uniform(&mut self, n: usize, lo: f32, hi: f32) -> Vec<f32> {
            (0..n).map(|_| lo + (hi - lo) * self.unit()).collect()
        }
    }

    fn tensor(v: &[f32], dims: &[usize]) -> candle_core::Result<Tensor> {
        Tensor::from_slice(v, dims, &Device::Cpu)
    }

    fn host(t: &Tensor) -> candle_core::Result<Vec<f32>> {
        t.flatten_all()?.to_vec1::<f32>()
    }

    fn widen(v: &[f32]) -> Vec<f64> {
        v.iter().map(|&x| f64::from(x)).collect()
    }

    /// The same values as `t` (at least 2-d) in a layout that is not contiguous: its last two
    /// dimensions stored transposed.
    fn strided(t: &Tensor) -> candle_core::Result<Tensor> {
        t.t()?.contiguous()?.t()
    }

    /// The same values as `t`, contiguous but at an offset into a storage whose first row is NaN,
    /// so a kernel that ignored the offset would show it.
    fn offset(t: &Tensor) -> candle_core::Result<Tensor> {
        let mut dims = t.dims().to_vec();
        dims[0] = 1;
        let pad = Tensor::full(f32::NAN, dims, t.device())?;
        Tensor::cat(&[&pad, t], 0)?.narrow(0, 1, t.dim(0)?)
    }

    /// Largest `|got - want| / scale` over the elements; a non-finite output fails.
    fn worst(got: &[f32], want: &[f64], scale: &[f64]) -> f64 {
        assert_eq!(got.len(), want.len(), "output length");
        assert_eq!(got.len(), scale.len(), "scale length");
        got.iter()
            .zip(want)
            .zip(scale)
            .fold(0.0, |m, ((&g, &w), &s)| {
                assert!(g.is_finite(), "output {g} where {w} was expected");
                m.max((f64::from(g) - w).abs() / s)
            })
    }

    /// `got` and `want` hold the same values, exactly.
    fn assert_same(got: &[f32], want: &[f32], what: &str) {
        assert_eq!(got.len(), want.len(), "{what}: length");
        if let Some((i, (g, w))) = got.iter().zip(want).enumerate().find(|(_, (g, w))| g != w) {
            panic!("{what}: element {i} is {g}, expected {w}");
        }
    }

    /// Gradients of `sum(f(inputs) * weights)` with respect to each input (as `Var`s), the
    /// weights random so that every output element's gradient differs.
    fn gradients(
        inputs: &[(&[f32], &[usize])],
        weights: &[f32],
        f: &dyn Fn(&[Tensor]) -> candle_core::Result<Tensor>,
    ) -> candle_core::Result<Vec<Vec<f32>>> {
        let vars = inputs
            .iter()
            .map(|(v, d)| candle_core::Var::from_tensor(&tensor(v, d)?))
            .collect::<candle_core::Result<Vec<_>>>()?;
        let ts: Vec<Tensor> = vars.iter().map(|v| v.as_tensor().clone()).collect();
        let y = f(&ts)?;
        let w = tensor(weights, y.dims())?;
        let grads = (y * w)?.sum_all()?.backward()?;
        vars.iter()
            .map(|v| {
                grads
                    .get(v.as_tensor())
                    .ok_or_else(|| candle_core::Error::Msg("an input got no gradient".into()))
                    .and_then(host)
            })
            .collect()
    }

    /// Largest difference relative to the largest magnitude of `want` (at least 1).
    fn grad_err(got: &[f32], want: &[f32]) -> f64 {
        assert_eq!(got.len(), want.len());
        let scale = want.iter().fold(1f32, |m, v| m.max(v.abs()));
        got.iter().zip(want).fold(0.0, |m, (g, w)| {
            assert!(g.is_finite(), "gradient {g}");
            m.max(f64::from((g - w).abs() / scale))
        })
    }

    /// The backward passes of [`linear`] (with and without its ReLU), [`softmax`] and
    /// [`layer_norm`] give the gradients candle's composed ops give, for every input, on
    /// inputs of 2 to 4 dims.
    #[test]
    fn fused_gradients_match_the_composed_ops() -> Result<()> {
        let mut rng = Rng(11);
        let shapes: [(&[usize], usize); 6] = [
            (&[1, 1], 1),
            (&[3, 5], 7),
            (&[17, 9], 33),
            (&[2, 3, 12], 20),
            (&[2, 2, 5, 40], 9),
            (&[130, 24], 72),
        ];
        let mut worst_err = 0f64;
        for (dims, out) in shapes {
            let inp = dims[dims.len() - 1];
            let n: usize = dims.iter().product();
            let x = rng.uniform(n, -1.0, 1.0);
            let w = rng.uniform(inp * out, -1.0, 1.0);
            let b = rng.uniform(out, -1.0, 1.0);
            let weights = rng.uniform(n / inp * out, -1.0, 1.0);
            let inputs: [(&[f32], &[usize]); 3] = [(&x, dims), (&w, &[inp, out]), (&b, &[out])];
            for relu in [false, true] {
                let fast = gradients(&inputs, &weights, &|t| {
                    linear(&t[0], &t[1], &t[2], relu)
                        .map_err(|e| candle_core::Error::Msg(e.to_string()))
                })?;
                let slow = gradients(&inputs, &weights, &|t| {
                    linear_slow(&t[0], &t[1], &t[2], relu)
                })?;
                for (k, (f, s)) in fast.iter().zip(&slow).enumerate() {
                    let e = grad_err(f, s);
                    assert!(
                        e < 1e-5,
                        "linear {dims:?} x {out}, relu {relu}, input {k}: {e:.2e}"
                    );
                    worst_err = worst_err.max(e);
                }
            }
            let weights = rng.uniform(n, -1.0, 1.0);
            let fast = gradients(&[(&x, dims)], &weights, &|t| {
                softmax(&(&t[0] * 3.0)?).map_err(|e| candle_core::Error::Msg(e.to_string()))
            })?;
            let slow = gradients(&[(&x, dims)], &weights, &|t| {
                candle_nn::ops::softmax(&(&t[0] * 3.0)?, D::Minus1)
            })?;
            let e = grad_err(&fast[0], &slow[0]);
            assert!(e < 1e-5, "softmax {dims:?}: {e:.2e}");
            worst_err = worst_err.max(e);
            let g = rng.uniform(inp, 0.5, 1.5);
            let bias = rng.uniform(inp, -0.5, 0.5);
            let weights = rng.uniform(n, -1.0, 1.0);
            let inputs: [(&[f32], &[usize]); 3] = [(&x, dims), (&g, &[inp]), (&bias, &[inp])];
            let eps = 1e-5;
            let fast = gradients(&inputs, &weights, &|t| {
                layer_norm(&t[0], &t[1], &t[2], eps)
                    .map_err(|e| candle_core::Error::Msg(e.to_string()))
            })?;
            let slow = gradients(&inputs, &weights, &|t| {
                layer_norm_slow(&t[0], &t[1], &t[2], eps)
            })?;
            for (k, (f, s)) in fast.iter().zip(&slow).enumerate() {
                let e = grad_err(f, s);
                // d = 1: the normalised value is 0 whatever x, so x's gradient is 0 for both.
                assert!(e < 1e-5, "layer norm {dims:?}, input {k}: {e:.2e}");
                worst_err = worst_err.max(e);
            }
        }
        eprintln!("gradients: worst relative difference {worst_err:.2e} against the composed ops");
        Ok(())
    }

    /// [`TrajectoryLoss`] composed from candle ops, as the loss computed it before the kernel.
    fn trajectory_loss_slow(traj: &Tensor, t: &TrajectoryLoss) -> candle_core::Result<Tensor> {
        let (k, f) = (t.modes, t.steps);
        let n = t.inv_speed.len();
        let future = tensor(&t.future, &[n, 1, f, 2])?;
        let w = tensor(&t.winner, &[n, k])?;
        let traj = traj.reshape((n, k, f, 2))?;
        let diff = traj.broadcast_sub(&future)?.abs()?;
        let clipped = diff.clamp(0f32, 1f32)?;
        let smooth = ((clipped.sqr()? * 0.5)? + (diff - clipped)?)?;
        let reg = (smooth.sum(3)?.mean(2)? * &w)?.sum_all()?;
        let inv_speed = tensor(&t.inv_speed, &[n, 1, 1])?;
        let inv_acc = tensor(&t.inv_acc, &[n, 1, 1])?;
        let start = Tensor::zeros((n, k, 1, 2), candle_core::DType::F32, traj.device())?;
        let prev = Tensor::cat(&[&start, &traj.narrow(2, 0, f - 1)?], 2)?;
        let dt = f64::from(t.dt);
        let vel = ((&traj - prev)? / dt)?;
        let norm = |v: &Tensor| (v.sqr()?.sum(3)? + f64::from(NORM_EPS))?.sqrt();
        let excess = |x: Tensor, inv: &Tensor| {
            (x.broadcast_mul(inv)? - 1.0)?
                .relu()?
                .sqr()?
                .mean(2)?
                .sum_all()
        };
        let mut penalty = excess(norm(&vel)?, &inv_speed)?;
        if f >= 2 {
            let acc = ((vel.narrow(2, 1, f - 1)? - vel.narrow(2, 0, f - 1)?)? / dt)?;
            penalty = (penalty + excess(norm(&acc)?, &inv_acc)?)?;
        }
        reg + (penalty * f64::from(t.weight))?
    }

    /// The trajectory loss kernel gives the composed ops' value and gradient, over paths inside
    /// and beyond the Smooth-L1 knee and the speed and acceleration bounds, with agents that are
    /// not scored.
    #[test]
    fn trajectory_loss_matches_the_composed_ops() -> Result<()> {
        let mut rng = Rng(23);
        let mut worst = (0f64, 0f64);
        for (agents, k, f) in [(1, 1, 1), (3, 2, 2), (7, 6, 5), (16, 6, 30)] {
            let dt = 0.1f32;
            let n = agents * k * f * 2;
            // Paths of up to 40 m/s from the origin: some within the bounds, some beyond.
            let mut traj = rng.uniform(n, -4.0, 4.0);
            for (i, v) in traj.iter_mut().enumerate() {
                *v *= 1.0 + ((i / 2) % f) as f32;
            }
            let future: Vec<f32> = traj
                .iter()
                .map(|v| v + rng.uniform(1, -2.0, 2.0)[0])
                .collect();
            let future: Vec<f32> = future
                .chunks(k * f * 2)
                .flat_map(|c| c[..f * 2].to_vec())
                .collect();
            let mut winner = vec![0f32; agents * k];
            let (mut inv_speed, mut inv_acc) = (vec![0f32; agents], vec![0f32; agents]);
            for ag in 0..agents {
                if ag % 4 == 3 {
                    continue; // not a target
                }
                winner[ag * k + ag % k] = 1.0;
                inv_speed[ag] = 1.0 / [10.0, 20.0, 70.0][ag % 3];
                inv_acc[ag] = 1.0 / [8.0, 12.0, 60.0][ag % 3];
            }
            let terms = || TrajectoryLoss {
                future: future.clone(),
                winner: winner.clone(),
                inv_speed: inv_speed.clone(),
                inv_acc: inv_acc.clone(),
                dt,
                weight: 1.5,
                modes: k,
                steps: f,
            };
            let dims = [agents, k, f, 2];
            let value = |t: &Tensor| -> Result<f32> { Ok(t.to_scalar::<f32>()?) };
            let x = tensor(&traj, &dims)?;
            let (fast, slow) = (
                value(&trajectory_loss(&x, terms())?)?,
                value(&trajectory_loss_slow(&x, &terms())?)?,
            );
            let rel = f64::from((fast - slow).abs() / slow.abs().max(1.0));
            assert!(rel < 1e-5, "{dims:?}: {fast} against {slow}");
            assert!(slow > 0.0);
            let fast = gradients(&[(&traj, &dims)], &[1.0], &|t| {
                trajectory_loss(&t[0], terms()).map_err(|e| candle_core::Error::Msg(e.to_string()))
            })?;
            let slow = gradients(&[(&traj, &dims)], &[1.0], &|t| {
                trajectory_loss_slow(&t[0], &terms())
            })?;
            let e = grad_err(&fast[0], &slow[0]);
            assert!(e < 1e-5, "{dims:?}: gradient {e:.2e}");
            assert!(slow[0].iter().any(|g| *g != 0.0));
            worst = (worst.0.max(rel), worst.1.max(e));
        }
        eprintln!(
            "trajectory loss: worst relative difference {:.2e} (value), {:.2e} (gradient)",
            worst.0, worst.1
        );
        Ok(())
    }

    #[test]
    fn reductions_match_f64_sums() {
        let mut rng = Rng(5);
        let (mut err_sum, mut err_dot) = (0f64, 0f64);
        for len in 0..=70 {
            let a = rng.uniform(len, -1.0, 1.0);
            let b = rng.uniform(len, -1.0, 1.0);
            let (want, size) = a.iter().fold((0f64, 0f64), |(s, m), &x| {
                (s + f64::from(x), m + f64::from(x).abs())
            });
            err_sum = err_sum.max((f64::from(sum(&a)) - want).abs() / size.max(f64::MIN_POSITIVE));
            let (want, size) = a.iter().zip(&b).fold((0f64, 0f64), |(s, m), (&x, &y)| {
                let t = f64::from(x) * f64::from(y);
                (s + t, m + t.abs())
            });
            err_dot =
                err_dot.max((f64::from(dot(&a, &b)) - want).abs() / size.max(f64::MIN_POSITIVE));
            let top = a.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            assert_eq!(max(&a), top, "max of {len} values");
            let mut masked = a.clone();
            masked.push(f32::NEG_INFINITY);
            masked.insert(0, MASK);
            assert_eq!(max(&masked), top.max(MASK), "max of {len} values and masks");
        }
        eprintln!(
            "sum: worst error {err_sum:.2e}, dot: {err_dot:.2e} (relative to the sum of |terms|)"
        );
        assert!(err_sum < REDUCTION_TOL, "sum: worst error {err_sum:.2e}");
        assert!(err_dot < REDUCTION_TOL, "dot: worst error {err_dot:.2e}");
    }

    #[test]
    fn exp_shifted_matches_libm_under_any_shift() {
        let mut rng = Rng(6);
        let mut err = 0f64;
        for top in [-1e4f32, -3.0, 0.0, 7.5, 1e4] {
            let mut x: Vec<f32> = rng
                .uniform(4096, 0.0, 86.0)
                .iter()
                .map(|u| top - u)
                .collect();
            x.push(top);
            let want: Vec<f64> = x
                .iter()
                .map(|&v| (f64::from(v) - f64::from(top)).exp())
                .collect();
            exp_shifted(&mut x, top);
            err = err.max(worst(&x, &want, &want));
            assert_eq!(x.last(), Some(&1.0), "exp(0) under shift {top}");
            // Below the underflow, masks and padding all give exactly 0.
            let mut under = [top - 88.0, top - 1e3, MASK, f32::NEG_INFINITY];
            exp_shifted(&mut under, top);
            assert_eq!(under, [0.0; 4], "underflow under shift {top}");
        }
        eprintln!("exp_shifted: worst relative error {err:.2e} under shifts");
        assert!(err < EXP_TOL, "exp_shifted: worst relative error {err:.2e}");
    }

    /// Layer norm of each row of width `g.len()` in f64: two-pass mean and variance, then gain
    /// and bias. Two scales per output: `|g| (|x̂| + 1) + |b|`, what the two-pass kernel rounds,
    /// and that plus `|g| |mean| / sqrt(var + eps)`, the amplified rounding of the mean that an
    /// f32 implementation may add (the composed ops take the mean as the sum times `1/d`, so a
    /// constant row comes out some 1e-5 off its bias, where the kernel gives the bias exactly).
    fn layer_norm_reference(
        x: &[f32],
        g: &[f32],
        b: &[f32],
        eps: f32,
    ) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let d = g.len();
        let (mut want, mut scale, mut scale_mean) = (Vec::new(), Vec::new(), Vec::new());
        for row in x.chunks_exact(d) {
            let mean = row.iter().map(|&v| f64::from(v)).sum::<f64>() / d as f64;
            let var = row
                .iter()
                .map(|&v| (f64::from(v) - mean).powi(2))
                .sum::<f64>()
                / d as f64;
            let inv = 1.0 / (var + f64::from(eps)).sqrt();
            for ((&v, &g), &b) in row.iter().zip(g).zip(b) {
                let (g, b) = (f64::from(g), f64::from(b));
                let xn = (f64::from(v) - mean) * inv;
                want.push(xn * g + b);
                scale.push(g.abs() * (xn.abs() + 1.0) + b.abs());
                scale_mean.push(g.abs() * (xn.abs() + 1.0 + mean.abs() * inv) + b.abs());
            }
        }
        (want, scale, scale_mean)
    }

    /// Layer norm composed from candle ops, as [`crate::nn::LayerNorm`] runs it with gradients.
    fn layer_norm_slow(
        x: &Tensor,
        g: &Tensor,
        b: &Tensor,
        eps: f32,
    ) -> candle_core::Result<Tensor> {
        let mean = x.mean_keepdim(D::Minus1)?;
        let xc = x.broadcast_sub(&mean)?;
        let var = xc.sqr()?.mean_keepdim(D::Minus1)?;
        let xn = xc.broadcast_div(&(var + f64::from(eps))?.sqrt()?)?;
        xn.broadcast_mul(g)?.broadcast_add(b)
    }

    #[test]
    fn layer_norm_matches_its_references() -> Result<()> {
        let mut rng = Rng(1);
        let (mut err_ref, mut err_slow) = (0f64, 0f64);
        let rows = 6;
        for d in [
            1, 2, 3, 5, 7, 8, 9, 15, 16, 17, 24, 31, 32, 33, 63, 64, 65, 100, 128, 257,
        ] {
            let mut x = rng.uniform(rows * d, -1.0, 1.0);
            for (r, row) in x.chunks_exact_mut(d).enumerate() {
                for v in row.iter_mut() {
                    *v = match r {
                        1 => *v + 3.0,   // away from zero
                        2 => *v * 100.0, // wide
                        3 => 0.75,       // constant: normalises to the bias
                        4 => *v * 1e-3,  // variance below eps
                        _ => *v,
                    };
                }
            }
            let (g, b) = (rng.uniform(d, 0.5, 1.5), rng.uniform(d, -0.5, 0.5));
            let (want, scale, scale_mean) = layer_norm_reference(&x, &g, &b, EPS);
            let (gt, bt) = (tensor(&g, &[d])?, tensor(&b, &[d])?);
            let xt = tensor(&x, &[2, rows / 2, d])?;
            let got = host(&layer_norm(&xt, &gt, &bt, EPS)?)?;
            err_ref = err_ref.max(worst(&got, &want, &scale));
            let slow = widen(&host(&layer_norm_slow(&xt, &gt, &bt, EPS)?)?);
            err_slow = err_slow.max(worst(&got, &slow, &scale_mean));
            assert_same(
                &got[3 * d..4 * d],
                &b,
                &format!("constant row of width {d}"),
            );
            for view in [strided(&xt)?, offset(&xt)?] {
                let again = host(&layer_norm(&view, &gt, &bt, EPS)?)?;
                assert_same(&again, &got, &format!("width {d}, {:?}", view.layout()));
            }
        }
        eprintln!(
            "layer_norm: worst error {err_ref:.2e} against f64, {err_slow:.2e} against the composed ops"
        );
        assert!(err_ref < LAYER_NORM_TOL, "against f64: {err_ref:.2e}");
        assert!(
            err_slow < LAYER_NORM_TOL,
            "against the composed ops: {err_slow:.2e}"
        );
        Ok(())
    }

    /// `x @ w + b` (then a ReLU) in f64, `w` `[inp, out]`; the scale of an output is
    /// `|b| + Σ |x w|`.
    fn linear_reference(x: &[f32], w: &[f32], b: &[f32], relu: bool) -> (Vec<f64>, Vec<f64>) {
        let out = b.len();
        let inp = w.len() / out;
        let (mut want, mut scale) = (Vec::new(), Vec::new());
        for row in x.chunks_exact(inp) {
            for (j, &bj) in b.iter().enumerate() {
                let bj = f64::from(bj);
                let (s, size) = row.iter().zip(w.iter().skip(j).step_by(out)).fold(
                    (bj, bj.abs()),
                    |(s, size), (&x, &w)| {
                        let t = f64::from(x) * f64::from(w);
                        (s + t, size + t.abs())
                    },
                );
                want.push(if relu { s.max(0.0) } else { s });
                scale.push(size.max(f64::MIN_POSITIVE));
            }
        }
        (want, scale)
    }

    /// The affine map composed from candle ops, as [`crate::nn::Linear`] runs it with gradients.
    fn linear_slow(x: &Tensor, w: &Tensor, b: &Tensor, relu: bool) -> candle_core::Result<Tensor> {
        let (inp, out) = w.dims2()?;
        let mut dims = x.dims().to_vec();
        let rows = x.elem_count() / inp;
        let y = x.reshape((rows, inp))?.matmul(w)?.broadcast_add(b)?;
        if let Some(last) = dims.last_mut() {
            *last = out;
        }
        let y = y.reshape(dims)?;
        if relu {
            y.relu()
        } else {
            Ok(y)
        }
    }

    #[test]
    fn linear_matches_its_references() -> Result<()> {
        let mut rng = Rng(2);
        let (mut err_ref, mut err_slow) = (0f64, 0f64);
        let shapes: [(&[usize], usize); 13] = [
            (&[1, 1], 1),
            (&[1, 8], 8),
            (&[3, 5], 7),
            (&[4, 16], 48),
            (&[17, 9], 33),
            (&[7, 64], 64),
            (&[5, 65], 3),
            (&[33, 31], 17),
            (&[2, 3, 12], 20),
            (&[2, 2, 5, 40], 9),
            (&[130, 24], 72),
            (&[1, 300], 5),
            (&[9, 128], 257),
        ];
        for (dims, out) in shapes {
            let inp = dims.last().copied().unwrap_or(1);
            let rows: usize = dims.iter().product::<usize>() / inp;
            let x = rng.uniform(rows * inp, -1.0, 1.0);
            let w = rng.uniform(inp * out, -1.0, 1.0);
            let b = rng.uniform(out, -1.0, 1.0);
            let (xt, wt, bt) = (
                tensor(&x, dims)?,
                tensor(&w, &[inp, out])?,
                tensor(&b, &[out])?,
            );
            let mut plain = Vec::new();
            for relu in [false, true] {
                let what = format!("{dims:?} x [{inp}, {out}], relu {relu}");
                let (want, scale) = linear_reference(&x, &w, &b, relu);
                let y = linear(&xt, &wt, &bt, relu)?;
                assert_eq!(y.dims()[..dims.len() - 1], dims[..dims.len() - 1], "{what}");
                assert_eq!(y.dims().last(), Some(&out), "{what}");
                let got = host(&y)?;
                err_ref = err_ref.max(worst(&got, &want, &scale));
                let slow = widen(&host(&linear_slow(&xt, &wt, &bt, relu)?)?);
                err_slow = err_slow.max(worst(&got, &slow, &scale));
                let x2 = xt.reshape((rows, inp))?;
                for (xv, wv) in [
                    (strided(&x2)?, wt.clone()),
                    (offset(&x2)?, strided(&wt)?),
                    (x2.clone(), offset(&wt)?),
                ] {
                    let again = host(&linear(&xv, &wv, &bt, relu)?)?;
                    assert_same(
                        &again,
                        &got,
                        &format!("{what}, {:?} {:?}", xv.layout(), wv.layout()),
                    );
                }
                if relu {
                    let relu_after: Vec<f32> = plain.iter().map(|v: &f32| v.max(0.0)).collect();
                    assert_same(&got, &relu_after, &format!("{what}: fused relu"));
                } else {
                    plain = got;
                }
            }
        }
        eprintln!("linear: worst error {err_ref:.2e} against f64, {err_slow:.2e} against the composed ops");
        assert!(err_ref < LINEAR_TOL, "against f64: {err_ref:.2e}");
        assert!(
            err_slow < LINEAR_TOL,
            "against the composed ops: {err_slow:.2e}"
        );
        Ok(())
    }

    /// Softmax of each row of width `d` in f64. The scale of an output `p` is
    /// `p (1 + |x - max|)` (floored far below anything that matters): f32 rounds `x - max`
    /// relative to its size, and `exp` turns that into a relative error of `p`.
    fn softmax_reference(x: &[f32], d: usize) -> (Vec<f64>, Vec<f64>) {
        let (mut want, mut scale) = (Vec::new(), Vec::new());
        for row in x.chunks_exact(d) {
            let top = row
                .iter()
                .fold(f64::NEG_INFINITY, |m, &v| m.max(f64::from(v)));
            let e: Vec<f64> = row.iter().map(|&v| (f64::from(v) - top).exp()).collect();
            let total: f64 = e.iter().sum();
            for (p, &v) in e.iter().zip(row) {
                want.push(p / total);
                scale.push((p / total * (1.0 + (f64::from(v) - top).abs())).max(1e-30));
            }
        }
        (want, scale)
    }

    #[test]
    fn softmax_matches_its_references() -> Result<()> {
        let mut rng = Rng(4);
        let (mut err_ref, mut err_slow) = (0f64, 0f64);
        let rows = 8;
        for d in [1, 2, 3, 7, 8, 9, 16, 17, 31, 64, 100, 257] {
            let mut x = rng.uniform(rows * d, -1.0, 1.0);
            for (r, row) in x.chunks_exact_mut(d).enumerate() {
                for (j, v) in row.iter_mut().enumerate() {
                    *v = match r {
                        1 => *v * 1e4,                // far apart: one-hot
                        2 => *v * 5.0 - 1e4,          // large negative, close together
                        3 => *v * 5.0 + 1e4,          // large positive, close together
                        4 if j % 3 == 1 => MASK,      // some masked
                        5 => MASK,                    // all masked: uniform
                        6 => *v * 100.0,              // partly underflowing
                        7 if j != d / 2 => *v + MASK, // all but one masked
                        _ => *v,
                    };
                }
            }
            let (want, scale) = softmax_reference(&x, d);
            let xt = tensor(&x, &[2, rows / 2, d])?;
            let got = host(&softmax(&xt)?)?;
            err_ref = err_ref.max(worst(&got, &want, &scale));
            let slow = widen(&host(&candle_nn::ops::softmax(&xt, D::Minus1)?)?);
            err_slow = err_slow.max(worst(&got, &slow, &scale));
            assert_same(
                &got[7 * d..8 * d],
                &want[7 * d..8 * d]
                    .iter()
                    .map(|&p| p as f32)
                    .collect::<Vec<_>>(),
                &format!("one key left of {d}"),
            );
            for view in [strided(&xt)?, offset(&xt)?] {
                let again = host(&softmax(&view)?)?;
                assert_same(&again, &got, &format!("width {d}, {:?}", view.layout()));
            }
        }
        eprintln!("softmax: worst error {err_ref:.2e} against f64, {err_slow:.2e} against the composed ops");
        assert!(err_ref < SOFTMAX_TOL, "against f64: {err_ref:.2e}");
        assert!(
            err_slow < SOFTMAX_TOL,
            "against the composed ops: {err_slow:.2e}"
        );
        Ok(())
    }

    /// Multi-head attention in f64 with plain loops, for every batch, head and query: scores
    /// `q·k / sqrt(dh) + bias`, softmax over the keys, the weighted sum of the values. A query
    /// whose keys are all masked averages its values evenly: in f32 the -1e9 bias absorbs every
    /// score, in the kernels and the composed ops alike, where f64 would still tell them apart.
    /// The scale of an output is `Σ p |v|`.
    fn attention_reference(
        q: &[f32],
        k: &[f32],
        v: &[f32],
        bias: &[f32],
        dims: AttentionDims,
    ) -> (Vec<f64>, Vec<f64>) {
        let AttentionDims {
            len_q,
            len_k,
            d,
            heads,
            bias_rows,
        } = dims;
        let dh = d / heads;
        let n = q.len() / (len_q * d);
        let at = |x: &[f32], row: usize, h: usize, c: usize| f64::from(x[row * d + h * dh + c]);
        let (mut want, mut scale) = (vec![0f64; q.len()], vec![0f64; q.len()]);
        for b in 0..n {
            for i in 0..len_q {
                let row = b * bias_rows + if bias_rows == 1 { 0 } else { i };
                let bias_i = &bias[row * len_k..(row + 1) * len_k];
                let all_masked = bias_i.iter().all(|&x| x <= MASK);
                for h in 0..heads {
                    let scores: Vec<f64> = (0..len_k)
                        .map(|j| {
                            let qk: f64 = (0..dh)
                                .map(|c| at(q, b * len_q + i, h, c) * at(k, b * len_k + j, h, c))
                                .sum();
                            if all_masked {
                                0.0
                            } else {
                                qk / (dh as f64).sqrt() + f64::from(bias_i[j])
                            }
                        })
                        .collect();
                    let top = scores.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                    let p: Vec<f64> = scores.iter().map(|s| (s - top).exp()).collect();
                    let total: f64 = p.iter().sum();
                    for c in 0..dh {
                        let out = (b * len_q + i) * d + h * dh + c;
                        for (j, p) in p.iter().enumerate() {
                            let vj = at(v, b * len_k + j, h, c);
                            want[out] += p / total * vj;
                            scale[out] += p / total * vj.abs();
                        }
                        scale[out] = scale[out].max(1e-6);
                    }
                }
            }
        }
        (want, scale)
    }

    /// Attention composed from candle ops, as [`crate::nn::Attention`] runs it with gradients.
    fn attention_slow(
        q: &Tensor,
        k: &Tensor,
        v: &Tensor,
        bias: &Tensor,
        heads: usize,
    ) -> candle_core::Result<Tensor> {
        let (n, lq, d) = q.dims3()?;
        let dh = d / heads;
        let split = |x: &Tensor| -> candle_core::Result<Tensor> {
            let (n, l, _) = x.dims3()?;
            x.reshape((n, l, heads, dh))?.transpose(1, 2)?.contiguous()
        };
        let (q, k, v) = (split(q)?, split(k)?, split(v)?);
        let scores = (q.matmul(&k.transpose(2, 3)?.contiguous()?)? / (dh as f64).sqrt())?;
        let scores = scores.broadcast_add(&bias.unsqueeze(1)?)?;
        let att = candle_nn::ops::softmax(&scores, D::Minus1)?;
        att.matmul(&v)?.transpose(1, 2)?.reshape((n, lq, d))
    }

    /// True when this CPU runs the AVX2 copy of the attention loops.
    fn has_avx2() -> bool {
        #[cfg(target_arch = "x86_64")]
        {
            is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma")
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            false
        }
    }

    /// The attention loops on every path this CPU can run: the portable loops called directly,
    /// the AVX2 copy (when the CPU has AVX2 and FMA) and the dispatcher.
    fn attention_paths(
        q: &[f32],
        k: &[f32],
        v: &[f32],
        bias: &[f32],
        dims: AttentionDims,
    ) -> Vec<(&'static str, Option<Vec<f32>>)> {
        let mut paths = vec![("portable", attention_rows_any_width(q, k, v, bias, dims))];
        #[cfg(target_arch = "x86_64")]
        if has_avx2() {
            // SAFETY: the CPU has just been seen to support AVX2 and FMA.
            paths.push(("avx2", unsafe { attention_rows_avx2(q, k, v, bias, dims) }));
        }
        paths.push(("dispatched", attention_rows(q, k, v, bias, dims)));
        paths
    }

    /// A bias of `rows` rows of `len_k` keys: small relative terms and masks, cycling through
    /// four kinds of row: some keys masked, all but key `(5 row + 1) % len_k` masked, none
    /// masked, all masked.
    fn mask_bias(rng: &mut Rng, rows: usize, len_k: usize) -> Vec<f32> {
        let mut bias = rng.uniform(rows * len_k, -0.5, 0.5);
        for (t, row) in bias.chunks_exact_mut(len_k).enumerate() {
            let keep = (5 * t + 1) % len_k;
            for (j, x) in row.iter_mut().enumerate() {
                let masked = match t % 4 {
                    0 => j != keep && rng.unit() < 0.4,
                    1 => j != keep,
                    2 => false,
                    _ => true,
                };
                if masked {
                    *x = MASK;
                }
            }
        }
        bias
    }

    #[test]
    fn attention_matches_its_references_for_every_head_width_and_path() -> Result<()> {
        if !has_avx2() {
            eprintln!("attention: no AVX2 and FMA on this CPU, skipping the AVX2 path");
        }
        let mut rng = Rng(3);
        // (batch, queries, keys, one bias row per query): key counts on and off the 8-key blocks.
        let configs = [
            (1, 1, 1, false),
            (2, 5, 7, true),
            (4, 4, 13, false),
            (1, 9, 33, true),
            (2, 3, 8, true),
            (4, 2, 17, false),
            (1, 8, 64, true),
        ];
        let (mut err_ref, mut err_slow) = ([0f64; HEAD_WIDTHS.len()], [0f64; HEAD_WIDTHS.len()]);
        for (w, &dh) in HEAD_WIDTHS.iter().enumerate() {
            assert!(has_attention_kernel(dh));
            for heads in [1, 2, 3] {
                let d = heads * dh;
                for (n, len_q, len_k, per_query) in configs {
                    let bias_rows = if per_query { len_q } else { 1 };
                    let dims = AttentionDims {
                        len_q,
                        len_k,
                        d,
                        heads,
                        bias_rows,
                    };
                    let what = format!("dh {dh}, {heads} heads, n {n}, {len_q} x {len_k} keys, {bias_rows} bias rows");
                    let q = rng.uniform(n * len_q * d, -2.0, 2.0);
                    let k = rng.uniform(n * len_k * d, -1.0, 1.0);
                    let v = rng.uniform(n * len_k * d, -1.0, 1.0);
                    let bias = mask_bias(&mut rng, n * bias_rows, len_k);
                    let (want, scale) = attention_reference(&q, &k, &v, &bias, dims);
                    let paths = attention_paths(&q, &k, &v, &bias, dims);
                    let Some((_, Some(got))) = paths.first() else {
                        panic!("{what}: the portable path has no kernel");
                    };
                    for (name, other) in &paths {
                        let Some(other) = other else {
                            panic!("{what}: the {name} path has no kernel");
                        };
                        assert_same(other, got, &format!("{what}: {name} path against portable"));
                    }
                    err_ref[w] = err_ref[w].max(worst(got, &want, &scale));
                    // A query left one key attends to it alone: its output is that key's value.
                    for b in 0..n {
                        for i in 0..len_q {
                            let t = b * bias_rows + if bias_rows == 1 { 0 } else { i };
                            if t % 4 == 1 {
                                let keep = (b * len_k + (5 * t + 1) % len_k) * d;
                                let out = (b * len_q + i) * d;
                                assert_same(
                                    &got[out..out + d],
                                    &v[keep..keep + d],
                                    &format!("{what}: query {b}/{i} with one key"),
                                );
                            }
                        }
                    }
                    let (qt, kt, vt) = (
                        tensor(&q, &[n, len_q, d])?,
                        tensor(&k, &[n, len_k, d])?,
                        tensor(&v, &[n, len_k, d])?,
                    );
                    let bt = tensor(&bias, &[n, bias_rows, len_k])?;
                    let op = host(&attention(&qt, &kt, &vt, &bt, heads)?)?;
                    assert_same(&op, got, &format!("{what}: tensor entry point"));
                    let op = host(&attention(
                        &strided(&qt)?,
                        &offset(&kt)?,
                        &strided(&vt)?,
                        &bt,
                        heads,
                    )?)?;
                    assert_same(&op, got, &format!("{what}: strided and offset inputs"));
                    let slow = widen(&host(&attention_slow(&qt, &kt, &vt, &bt, heads)?)?);
                    err_slow[w] = err_slow[w].max(worst(got, &slow, &scale));
                }
            }
        }
        for (w, dh) in HEAD_WIDTHS.iter().enumerate() {
            eprintln!(
                "attention dh {dh}: worst error {:.2e} against f64, {:.2e} against the composed ops",
                err_ref[w], err_slow[w]
            );
        }
        for (w, dh) in HEAD_WIDTHS.iter().enumerate() {
            assert!(
                err_ref[w] < ATTENTION_TOL,
                "dh {dh} against f64: {:.2e}",
                err_ref[w]
            );
            assert!(
                err_slow[w] < ATTENTION_TOL,
                "dh {dh} against the composed ops: {:.2e}",
                err_slow[w]
            );
        }
        Ok(())
    }

    /// Head widths without loops get no kernel on any path, and the tensor entry point refuses
    /// them (and malformed shapes) rather than computing something else; [`crate::nn::Attention`]
    /// checks [`has_attention_kernel`] and runs the composed ops for them.
    #[test]
    fn attention_refuses_what_it_has_no_kernel_for() -> Result<()> {
        let mut rng = Rng(7);
        let (n, len_q, len_k) = (2, 3, 5);
        for (dh, heads) in [(1, 4), (4, 2), (12, 2), (24, 1), (48, 2), (128, 1)] {
            assert!(!has_attention_kernel(dh), "dh {dh}");
            let d = dh * heads;
            let dims = AttentionDims {
                len_q,
                len_k,
                d,
                heads,
                bias_rows: 1,
            };
            let q = rng.uniform(n * len_q * d, -1.0, 1.0);
            let kv = rng.uniform(n * len_k * d, -1.0, 1.0);
            let bias = vec![0f32; n * len_k];
            for (name, got) in attention_paths(&q, &kv, &kv, &bias, dims) {
                assert!(got.is_none(), "dh {dh}: the {name} path ran");
            }
            let (qt, kvt) = (tensor(&q, &[n, len_q, d])?, tensor(&kv, &[n, len_k, d])?);
            let bt = tensor(&bias, &[n, 1, len_k])?;
            assert!(attention(&qt, &kvt, &kvt, &bt, heads).is_err(), "dh {dh}");
        }
        let d = 16;
        let q = tensor(&rng.uniform(n * len_q * d, -1.0, 1.0), &[n, len_q, d])?;
        let kv = tensor(&rng.uniform(n * len_k * d, -1.0, 1.0), &[n, len_k, d])?;
        let bias = |rows: usize, keys: usize| {
            Tensor::zeros((n, rows, keys), candle_core::DType::F32, &Device::Cpu)
        };
        assert!(attention(&q, &kv, &kv, &bias(1, len_k)?, 2).is_ok());
        assert!(
            attention(&q, &kv, &kv, &bias(1, len_k)?, 3).is_err(),
            "heads not dividing d"
        );
        assert!(
            attention(&q, &kv, &kv, &bias(1, len_k)?, 0).is_err(),
            "no heads"
        );
        assert!(
            attention(&q, &kv, &kv, &bias(1, len_k + 1)?, 2).is_err(),
            "bias keys"
        );
        assert!(
            attention(&q, &kv, &kv, &bias(2, len_k)?, 2).is_err(),
            "bias rows"
        );
        Ok(())
    }

    #[test]
    fn layer_norm_refuses_a_gain_of_another_width() -> Result<()> {
        let dev = candle_core::Device::Cpu;
        let x = Tensor::zeros((2, 6), candle_core::DType::F32, &dev)?;
        let g = Tensor::ones(4, candle_core::DType::F32, &dev)?;
        let b = Tensor::zeros(4, candle_core::DType::F32, &dev)?;
        // 12 values divide into rows of 4, but the rows are 6 wide.
        assert!(layer_norm(&x, &g, &b, 1e-5).is_err());
        let g = Tensor::ones(6, candle_core::DType::F32, &dev)?;
        let b = Tensor::zeros(6, candle_core::DType::F32, &dev)?;
        assert!(layer_norm(&x, &g, &b, 1e-5).is_ok());
        Ok(())
    }
}
