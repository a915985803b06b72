//! Differentiable building blocks. candle's fused `softmax_last_dim`, `layer_norm` and the
//! `LayerNorm` module carry no gradient on CPU, so [`softmax`], [`Linear`] and [`LayerNorm`]
//! here are kernels of [`crate::fused`] with a backward pass of their own, and the rest is
//! composed from elementary ops. When nothing needs a gradient (a frozen model, see
//! [`ParamStore::frozen`]), attention runs as one fused kernel too.

use candle_core::{Tensor, D};

use crate::fused;
use crate::params::ParamStore;
use crate::ForecastError;

type Result<T> = std::result::Result<T, ForecastError>;

/// Affine map on the last dimension, weight stored `[in, out]` so no transpose is needed.
pub struct Linear {
    w: Tensor,
    b: Tensor,
}

impl Linear {
    /// PyTorch-style uniform init in `±1/sqrt(in)`.
    pub fn new(p: &mut ParamStore, name: &str, inp: usize, out: usize) -> Result<Self> {
        let bound = 1.0 / (inp as f32).sqrt();
        Ok(Self {
            w: p.uniform(&format!("{name}.weight"), &[inp, out], bound)?,
            b: p.uniform(&format!("{name}.bias"), &[out], bound)?,
        })
    }

    /// Applies the map to `[..., in]`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.forward_then(x, false)
    }

    /// The map followed by a ReLU when `relu`, in one fused pass (with its backward pass).
    fn forward_then(&self, x: &Tensor, relu: bool) -> Result<Tensor> {
        fused::linear(x, &self.w, &self.b, relu)
    }
}

/// Added to the variance before the square root in layer normalisation.
const LAYER_NORM_EPS: f32 = 1e-5;

/// Layer normalisation over the last dimension, with learned gain and bias.
pub struct LayerNorm {
    g: Tensor,
    b: Tensor,
}

impl LayerNorm {
    /// Gain 1, bias 0.
    pub fn new(p: &mut ParamStore, name: &str, d: usize) -> Result<Self> {
        Ok(Self {
            g: p.constant(&format!("{name}.gain"), &[d], 1.0)?,
            b: p.constant(&format!("{name}.bias"), &[d], 0.0)?,
        })
    }

    /// Normalises `[..., d]` (one fused pass, with its backward pass).
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        fused::layer_norm(x, &self.g, &self.b, LAYER_NORM_EPS)
    }
}

/// Two-layer perceptron with a ReLU in between.
pub struct Mlp {
    a: Linear,
    b: Linear,
}

impl Mlp {
    /// `inp -> hidden -> out`.
    pub fn new(
        p: &mut ParamStore,
        name: &str,
        inp: usize,
        hidden: usize,
        out: usize,
    ) -> Result<Self> {
        Ok(Self {
            a: Linear::new(p, &format!("{name}.0"), inp, hidden)?,
            b: Linear::new(p, &format!("{name}.1"), hidden, out)?,
        })
    }

    /// Applies the perceptron to `[..., inp]`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.b.forward(&self.hidden(x)?)
    }

    /// The hidden activations `[..., hidden]`, for callers that fold the output layer into a
    /// later product ([`PairTerms`]).
    pub fn hidden(&self, x: &Tensor) -> Result<Tensor> {
        self.a.forward_then(x, true)
    }

    /// Weight `[hidden, width]` and bias `[width]` of output columns `start..start + width`.
    pub fn output_columns(&self, start: usize, width: usize) -> Result<(Tensor, Tensor)> {
        Ok((
            self.b.w.narrow(1, start, width)?.contiguous()?,
            self.b.b.narrow(0, start, width)?,
        ))
    }
}

/// Softmax over the last dimension (a fused kernel with its backward pass).
pub fn softmax(x: &Tensor) -> Result<Tensor> {
    fused::softmax(x)
}

/// Log-softmax over the last dimension, composed from differentiable ops.
pub fn log_softmax(x: &Tensor) -> Result<Tensor> {
    let max = x.max_keepdim(D::Minus1)?.detach();
    let shifted = x.broadcast_sub(&max)?;
    let lse = shifted.exp()?.sum_keepdim(D::Minus1)?.log()?;
    Ok(shifted.broadcast_sub(&lse)?)
}

/// Splits `[N, L, d]` into heads `[N, H, L, d/H]`.
fn split_heads(x: &Tensor, heads: usize) -> Result<Tensor> {
    let (n, l, d) = x.dims3()?;
    Ok(x.reshape((n, l, heads, d / heads))?
        .transpose(1, 2)?
        .contiguous()?)
}

/// Multi-head attention of queries `[N, Lq, d]` over keys/values `[N, Lk, d]`.
pub struct Attention {
    q: Linear,
    k: Linear,
    v: Linear,
    o: Linear,
    heads: usize,
}

impl Attention {
    /// Projections of width `d`, `heads` heads (d must divide by heads).
    pub fn new(p: &mut ParamStore, name: &str, d: usize, heads: usize) -> Result<Self> {
        Ok(Self {
            q: Linear::new(p, &format!("{name}.q"), d, d)?,
            k: Linear::new(p, &format!("{name}.k"), d, d)?,
            v: Linear::new(p, &format!("{name}.v"), d, d)?,
            o: Linear::new(p, &format!("{name}.o"), d, d)?,
            heads,
        })
    }

    /// `bias` is additive, `[N, 1 or Lq, Lk]` (0 to attend, -1e9 to mask).
    pub fn forward(&self, xq: &Tensor, xkv: &Tensor, bias: &Tensor) -> Result<Tensor> {
        let (n, lq, d) = xq.dims3()?;
        let dh = d / self.heads;
        let (q, k, v) = (
            self.q.forward(xq)?,
            self.k.forward(xkv)?,
            self.v.forward(xkv)?,
        );
        if fused::no_grad(&[&q, &k, &v, bias]) && fused::has_attention_kernel(dh) {
            return self
                .o
                .forward(&fused::attention(&q, &k, &v, bias, self.heads)?);
        }
        let q = split_heads(&q, self.heads)?;
        let k = split_heads(&k, self.heads)?;
        let v = split_heads(&v, self.heads)?;
        let scores = (q.matmul(&k.transpose(2, 3)?.contiguous()?)? / (dh as f64).sqrt())?;
        let scores = scores.broadcast_add(&bias.unsqueeze(1)?)?;
        let att = softmax(&scores)?;
        let out = att.matmul(&v)?.transpose(1, 2)?.reshape((n, lq, d))?;
        self.o.forward(&out)
    }
}

/// The pair-pose terms of one social layer, kept factored: the pair MLP's hidden features
/// `z_ij` (`[B, A, A, dz]`) and the output-layer weights that would turn them into the key and
/// value terms `e^k_ij = W_k z_ij + b_k`, `e^v_ij = W_v z_ij + b_v`. Materialising `e^k` and `e^v`
/// costs `A^2 * 2d` outputs per layer; [`PairAttention`] folds the weights into the per-agent side
/// instead, so the per-pair work is one dot product per head.
pub struct PairTerms<'a> {
    /// `[B, A, A, dz]` hidden pair features (agent j seen from agent i).
    pub z: &'a Tensor,
    /// `[dz, d]` key weights.
    pub wk: Tensor,
    /// `[dz, d]` value weights.
    pub wv: Tensor,
    /// `[d]` value bias. (The key bias adds the same amount to every neighbour of a query, which
    /// the softmax over neighbours cancels, so it has no effect and is not needed.)
    pub bv: Tensor,
}

/// Attention across the agents of a scene where keys and values also depend on the pose of
/// agent j in agent i's frame: `k_ij = W_k h_j + e^k_ij`, `v_ij = W_v h_j + e^v_ij`. Each agent's
/// history embedding is computed once; the pair terms stay factored ([`PairTerms`]), so the cost
/// per pair is `dz * heads` multiply-adds instead of `dz * 2d`.
pub struct PairAttention {
    /// The query/key/value/output projections, as in plain attention.
    proj: Attention,
}

impl PairAttention {
    /// Projections of width `d`, `heads` heads (the same parameters as [`Attention`]).
    pub fn new(p: &mut ParamStore, name: &str, d: usize, heads: usize) -> Result<Self> {
        Ok(Self {
            proj: Attention::new(p, name, d, heads)?,
        })
    }

    /// `h: [B, A, d]`, pair terms over `[B, A, A, dz]`, `bias: [B, A, 1, A]`.
    ///
    /// With `q_ih` the query of agent i in head h and `W_h` the head's columns of a weight:
    /// `q_ih . e^k_ijh = z_ij . (W^k_h q_ih)` and
    /// `sum_j att_hij e^v_ijh = (W^v_h)^T (sum_j att_hij z_ij) + b^v_h` (the weights sum to 1).
    pub fn forward(&self, h: &Tensor, pair: &PairTerms<'_>, bias: &Tensor) -> Result<Tensor> {
        let (b, a, d) = h.dims3()?;
        let hh = self.proj.heads;
        let dh = d / hh;
        let dz = pair.z.dim(3)?;
        let q = self.proj.q.forward(h)?; // [B, A, d]
        let k = self.proj.k.forward(h)?;
        let v = self.proj.v.forward(h)?;
        let qh = split_heads(&q, hh)?; // [B, H, A, dh]
        let content = qh.matmul(&split_heads(&k, hh)?.transpose(2, 3)?.contiguous()?)?; // [B,H,A,A]
                                                                                        // Per-head weights as [H, dz, dh].
        let per_head = |w: &Tensor| -> Result<Tensor> {
            Ok(w.reshape((dz, hh, dh))?.transpose(0, 1)?.contiguous()?)
        };
        let wk = per_head(&pair.wk)?;
        let wv = per_head(&pair.wv)?;
        // u_ih = W^k_h q_ih: [H, B*A, dh] @ [H, dh, dz] -> [H, B*A, dz] -> [B*A, dz, H].
        let q_heads = q.reshape((b * a, hh, dh))?.transpose(0, 1)?.contiguous()?;
        let u = q_heads
            .matmul(&wk.transpose(1, 2)?.contiguous()?)?
            .permute((1, 2, 0))?
            .contiguous()?;
        let z = pair.z.reshape((b * a, a, dz))?;
        let pair_scores = z
            .matmul(&u)? // [B*A, A_j, H]
            .reshape((b, a, a, hh))?
            .permute((0, 3, 1, 2))?; // [B, H, A_i, A_j]
        let scores = ((content + pair_scores)? / (dh as f64).sqrt())?;
        let scores = scores.broadcast_add(&bias.reshape((b, 1, a, a))?)?;
        let att = softmax(&scores)?; // [B, H, A_i, A_j]
        let out_content = att.matmul(&split_heads(&v, hh)?)?.transpose(1, 2)?; // [B, A, H, dh]
                                                                               // s_ih = sum_j att_hij z_ij: [B*A, H, A_j] @ [B*A, A_j, dz] -> [B*A, H, dz].
        let att_rows = att
            .permute((0, 2, 1, 3))?
            .contiguous()?
            .reshape((b * a, hh, a))?;
        let s = att_rows.matmul(&z)?;
        let out_pair = s
            .transpose(0, 1)?
            .contiguous()?
            .matmul(&wv)? // [H, B*A, dh]
            .transpose(0, 1)? // [B*A, H, dh]
            .broadcast_add(&pair.bv.reshape((hh, dh))?)?
            .reshape((b, a, hh, dh))?;
        let out = (out_content + out_pair)?.reshape((b, a, d))?;
        self.proj.o.forward(&out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn layer_norm_and_softmax_match_hand_values_and_keep_gradients() {
        let dev = Device::Cpu;
        let mut p = ParamStore::new(0, &dev);
        let ln = LayerNorm::new(&mut p, "ln", 4).unwrap();
        let x = candle_core::Var::new(&[[1f32, 2.0, 3.0, 4.0]], &dev).unwrap();
        let y = ln.forward(x.as_tensor()).unwrap();
        let got = y.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let std = (1.25f32 + 1e-5).sqrt();
        for (g, w) in got.iter().zip([-1.5f32, -0.5, 0.5, 1.5]) {
            assert!((g - w / std).abs() < 1e-5, "{got:?}");
        }
        let s = softmax(&y).unwrap();
        let ls = log_softmax(&y).unwrap();
        let sv = s.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let lv = ls.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        for (a, b) in sv.iter().zip(&lv) {
            assert!((a.ln() - b).abs() < 1e-5);
        }
        // A weighted sum so the gradient is not trivially zero after normalisation.
        let w = Tensor::new(&[[1f32, -2.0, 0.5, 3.0]], &dev).unwrap();
        let loss = (s.mul(&w).unwrap().sum_all().unwrap() + ls.mul(&w).unwrap().sum_all().unwrap())
            .unwrap();
        let grads = loss.backward().unwrap();
        let gx = grads.get(x.as_tensor()).expect("input has a gradient");
        assert!(
            gx.abs()
                .unwrap()
                .sum_all()
                .unwrap()
                .to_scalar::<f32>()
                .unwrap()
                > 1e-4
        );
        for (name, var) in p.named() {
            let g = grads
                .get(var.as_tensor())
                .unwrap_or_else(|| panic!("{name} has no gradient"));
            assert!(
                g.abs()
                    .unwrap()
                    .sum_all()
                    .unwrap()
                    .to_scalar::<f32>()
                    .unwrap()
                    > 1e-6,
                "{name}"
            );
        }
    }

    /// The factored pair attention equals the direct definition with materialised pair terms
    /// `e_ij = W z_ij + b`, computed here on the host with plain loops.
    #[test]
    fn factored_pair_attention_matches_the_direct_definition() {
        let dev = Device::Cpu;
        let (b, a, d, hh, dz) = (2usize, 5usize, 8usize, 2usize, 6usize);
        let dh = d / hh;
        let mut p = ParamStore::new(3, &dev);
        let att = PairAttention::new(&mut p, "att", d, hh).unwrap();
        let mlp = Mlp::new(&mut p, "pair", 3, dz, 2 * d).unwrap();
        let h = p.uniform("h", &[b, a, d], 1.0).unwrap();
        let pairs = p.uniform("pairs", &[b, a, a, 3], 1.0).unwrap();
        // Mask one neighbour of every agent except itself.
        let bias_host: Vec<f32> = (0..b * a * a)
            .map(|n| if n % a == (n / a + 1) % a { -1e9 } else { 0.0 })
            .collect();
        let bias = Tensor::from_slice(&bias_host, (b, a, 1, a), &dev).unwrap();
        let z = mlp.hidden(&pairs).unwrap();
        let (wk, _) = mlp.output_columns(0, d).unwrap();
        let (wv, bv) = mlp.output_columns(d, d).unwrap();
        let got = att
            .forward(&h, &PairTerms { z: &z, wk, wv, bv }, &bias)
            .unwrap();

        let host = |t: &Tensor| t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let e = host(&mlp.forward(&pairs).unwrap()); // [B, A, A, 2d]: keys then values
        let q = host(&att.proj.q.forward(&h).unwrap());
        let k = host(&att.proj.k.forward(&h).unwrap());
        let v = host(&att.proj.v.forward(&h).unwrap());
        let mut pre_o = vec![0f32; b * a * d];
        for bi in 0..b {
            for i in 0..a {
                for head in 0..hh {
                    let scores: Vec<f32> = (0..a)
                        .map(|j| {
                            let eij = ((bi * a + i) * a + j) * 2 * d;
                            let dot: f32 = (0..dh)
                                .map(|c| {
                                    let ch = head * dh + c;
                                    q[(bi * a + i) * d + ch]
                                        * (k[(bi * a + j) * d + ch] + e[eij + ch])
                                })
                                .sum();
                            dot / (dh as f32).sqrt() + bias_host[(bi * a + i) * a + j]
                        })
                        .collect();
                    let max = scores.iter().copied().fold(f32::MIN, f32::max);
                    let w: Vec<f32> = scores.iter().map(|s| (s - max).exp()).collect();
                    let total: f32 = w.iter().sum();
                    for c in 0..dh {
                        let ch = head * dh + c;
                        pre_o[(bi * a + i) * d + ch] = (0..a)
                            .map(|j| {
                                let eij = ((bi * a + i) * a + j) * 2 * d;
                                w[j] / total * (v[(bi * a + j) * d + ch] + e[eij + d + ch])
                            })
                            .sum();
                    }
                }
            }
        }
        let pre_o = Tensor::from_slice(&pre_o, (b, a, d), &dev).unwrap();
        let want = host(&att.proj.o.forward(&pre_o).unwrap());
        let got = host(&got);
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).abs() < 1e-4, "{g} vs {w}");
        }
    }
}
