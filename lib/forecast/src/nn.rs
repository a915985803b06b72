//! Differentiable building blocks. candle's fused `softmax_last_dim`, `layer_norm` and the
//! `LayerNorm` module carry no gradient on CPU, so softmax and normalisation here are composed
//! from elementary ops that do.

use candle_core::{Tensor, D};

use crate::params::ParamStore;
use crate::ForecastError;

type Result<T> = std::result::Result<T, ForecastError>;

/// Affine map on the last dimension, weight stored `[in, out]` so no transpose is needed.
pub struct Linear {
    w: Tensor,
    b: Tensor,
    out: usize,
}

impl Linear {
    /// PyTorch-style uniform init in `±1/sqrt(in)`.
    pub fn new(p: &mut ParamStore, name: &str, inp: usize, out: usize) -> Result<Self> {
        let bound = 1.0 / (inp as f32).sqrt();
        Ok(Self {
            w: p.uniform(&format!("{name}.weight"), &[inp, out], bound)?,
            b: p.uniform(&format!("{name}.bias"), &[out], bound)?,
            out,
        })
    }

    /// Applies the map to `[..., in]`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let dims = x.dims().to_vec();
        let inp = dims.last().copied().unwrap_or(1);
        let rows = x.elem_count() / inp.max(1);
        let y = x
            .reshape((rows, inp))?
            .matmul(&self.w)?
            .broadcast_add(&self.b)?;
        let mut out_dims = dims;
        if let Some(last) = out_dims.last_mut() {
            *last = self.out;
        }
        Ok(y.reshape(out_dims)?)
    }
}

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

    /// Normalises `[..., d]`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let mean = x.mean_keepdim(D::Minus1)?;
        let xc = x.broadcast_sub(&mean)?;
        let var = xc.sqr()?.mean_keepdim(D::Minus1)?;
        let xn = xc.broadcast_div(&(var + 1e-5)?.sqrt()?)?;
        Ok(xn.broadcast_mul(&self.g)?.broadcast_add(&self.b)?)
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
        self.b.forward(&self.a.forward(x)?.relu()?)
    }
}

/// Softmax over the last dimension that keeps its gradient.
pub fn softmax(x: &Tensor) -> Result<Tensor> {
    Ok(candle_nn::ops::softmax(x, D::Minus1)?)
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
        let q = split_heads(&self.q.forward(xq)?, self.heads)?;
        let k = split_heads(&self.k.forward(xkv)?, self.heads)?;
        let v = split_heads(&self.v.forward(xkv)?, self.heads)?;
        let scores = (q.matmul(&k.transpose(2, 3)?.contiguous()?)? / (dh as f64).sqrt())?;
        let scores = scores.broadcast_add(&bias.unsqueeze(1)?)?;
        let att = softmax(&scores)?;
        let out = att.matmul(&v)?.transpose(1, 2)?.reshape((n, lq, d))?;
        self.o.forward(&out)
    }
}

/// Attention across the agents of a scene where keys and values also depend on the pose of
/// agent j in agent i's frame: `k_ij = W_k h_j + e^k_ij`, `v_ij = W_v h_j + e^v_ij`. Each agent's
/// history embedding is computed once; only the cheap pair term is per pair.
pub struct PairAttention {
    q: Linear,
    k: Linear,
    v: Linear,
    o: Linear,
    heads: usize,
}

impl PairAttention {
    /// Projections of width `d`, `heads` heads.
    pub fn new(p: &mut ParamStore, name: &str, d: usize, heads: usize) -> Result<Self> {
        Ok(Self {
            q: Linear::new(p, &format!("{name}.q"), d, d)?,
            k: Linear::new(p, &format!("{name}.k"), d, d)?,
            v: Linear::new(p, &format!("{name}.v"), d, d)?,
            o: Linear::new(p, &format!("{name}.o"), d, d)?,
            heads,
        })
    }

    /// `h: [B, A, d]`, `ek`, `ev: [B, A, A, d]` pair terms, `bias: [B, A, 1, A]`.
    /// The pair terms go through batched matrix products (one per agent and head) rather than
    /// broadcast element-wise products, which are slow on strided CPU tensors.
    pub fn forward(&self, h: &Tensor, ek: &Tensor, ev: &Tensor, bias: &Tensor) -> Result<Tensor> {
        let (b, a, d) = h.dims3()?;
        let hh = self.heads;
        let dh = d / hh;
        let q = self.q.forward(h)?; // [B, A, d]
        let k = self.k.forward(h)?;
        let v = self.v.forward(h)?;
        let qh = split_heads(&q, hh)?; // [B, H, A, dh]
        let content = qh.matmul(&split_heads(&k, hh)?.transpose(2, 3)?.contiguous()?)?; // [B,H,A,A]
                                                                                        // Per (agent i, head): e^k_i [A_j, dh] @ q_i [dh, 1].
        let ek_t = split_heads(&ek.reshape((b * a, a, d))?, hh)?; // [B*A, H, A_j, dh]
        let ev_t = split_heads(&ev.reshape((b * a, a, d))?, hh)?;
        let q_col = q.reshape((b * a, hh, dh, 1))?;
        let pair = ek_t
            .matmul(&q_col)? // [B*A, H, A_j, 1]
            .reshape((b, a, hh, a))?
            .transpose(1, 2)?; // [B, H, A_i, A_j]
        let scores = ((content + pair)? / (dh as f64).sqrt())?;
        let scores = scores.broadcast_add(&bias.reshape((b, 1, a, a))?)?;
        let att = softmax(&scores)?; // [B, H, A_i, A_j]
        let out_content = att.matmul(&split_heads(&v, hh)?)?.transpose(1, 2)?; // [B, A, H, dh]
        let att_rows = att
            .transpose(1, 2)?
            .contiguous()?
            .reshape((b * a, hh, 1, a))?;
        let out_pair = att_rows.matmul(&ev_t)?.reshape((b, a, hh, dh))?; // [B, A, H, dh]
        let out = (out_content + out_pair)?.reshape((b, a, d))?;
        self.o.forward(&out)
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
}
