//! Transformer building blocks (post-LayerNorm, exact GELU) as plain structs with `forward`.
//!
//! LayerNorm, the attention core and GELU are the `fused` ops (candle-nn's fused LayerNorm
//! and softmax have no backward pass).

use candle_core::{Device, Result, Tensor};
use candle_nn::VarBuilder;

use crate::fused::{attention::attention, gelu::gelu_erf, layer_norm::layer_norm, Activation};

/// A linear layer, weight (out, in) and bias (out) as candle-nn names them; one fused op with
/// its activation on the CPU (`fused::linear`).
pub struct Linear {
    weight: Tensor,
    bias: Tensor,
}

/// The linear layer from `inp` to `out` values at `vb`.
pub fn linear(inp: usize, out: usize, vb: VarBuilder) -> Result<Linear> {
    Ok(Linear {
        weight: vb.get((out, inp), "weight")?,
        bias: vb.get(out, "bias")?,
    })
}

impl Linear {
    /// `x W^T + b` over the last axis.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.forward_act(x, Activation::Identity)
    }

    /// `act(x W^T + b)` over the last axis.
    pub fn forward_act(&self, x: &Tensor, act: Activation) -> Result<Tensor> {
        crate::fused::linear::linear(x, &self.weight, &self.bias, act)
    }
}

/// LayerNorm eps of torch's default, as docs/model-format.md fixes it.
pub const LN_EPS: f64 = 1e-5;

/// LayerNorm over the last axis with weight and bias.
pub struct LayerNorm {
    weight: Tensor, // (d,)
    bias: Tensor,   // (d,)
}

impl LayerNorm {
    pub fn load(d: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            weight: vb.get(d, "weight")?,
            bias: vb.get(d, "bias")?,
        })
    }

    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        layer_norm(x, &self.weight, &self.bias, LN_EPS)
    }
}

/// Multi-head attention with q/k/v/o projections; heads are contiguous slices of `d`.
pub struct Attention {
    q_proj: Linear,
    k_proj: Linear,
    v_proj: Linear,
    o_proj: Linear,
    heads: usize,
}

impl Attention {
    pub fn load(d: usize, heads: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            q_proj: linear(d, d, vb.pp("q_proj"))?,
            k_proj: linear(d, d, vb.pp("k_proj"))?,
            v_proj: linear(d, d, vb.pp("v_proj"))?,
            o_proj: linear(d, d, vb.pp("o_proj"))?,
            heads,
        })
    }

    /// `q_in` (b, tq, d) attends to `kv_in` (b, tk, d); with `lengths`, sample i to its first
    /// `lengths[i]` keys only.
    pub fn forward(
        &self,
        q_in: &Tensor,
        kv_in: &Tensor,
        lengths: Option<&[usize]>,
    ) -> Result<Tensor> {
        let q = self.q_proj.forward(q_in)?;
        let k = self.k_proj.forward(kv_in)?;
        let v = self.v_proj.forward(kv_in)?;
        self.o_proj
            .forward(&attention(&q, &k, &v, self.heads, lengths)?)
    }

    /// Attention to a memory of one token: its softmax weight is exactly 1, so the result is
    /// `o_proj(v_proj(mem))` for every query (q_proj and k_proj cannot change it).
    pub fn forward_single_memory(&self, mem: &Tensor) -> Result<Tensor> {
        self.o_proj.forward(&self.v_proj.forward(mem)?)
    }
}

/// `linear2(gelu(linear1(x)))` with the exact (erf) GELU.
pub struct FeedForward {
    linear1: Linear,
    linear2: Linear,
}

impl FeedForward {
    pub fn load(d: usize, ff: usize, vb: &VarBuilder) -> Result<Self> {
        Ok(Self {
            linear1: linear(d, ff, vb.pp("linear1"))?,
            linear2: linear(ff, d, vb.pp("linear2"))?,
        })
    }

    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.linear2.forward(&gelu_erf(&self.linear1.forward(x)?)?)
    }
}

/// torch `nn.TransformerEncoderLayer(norm_first=False, activation="gelu")`.
pub struct EncoderLayer {
    self_attn: Attention,
    ff: FeedForward,
    norm1: LayerNorm,
    norm2: LayerNorm,
}

impl EncoderLayer {
    pub fn load(d: usize, heads: usize, ff: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            self_attn: Attention::load(d, heads, vb.pp("self_attn"))?,
            ff: FeedForward::load(d, ff, &vb)?,
            norm1: LayerNorm::load(d, vb.pp("norm1"))?,
            norm2: LayerNorm::load(d, vb.pp("norm2"))?,
        })
    }

    /// `x` (b, t, d), sample i of `lengths[i]` steps (its padding attends but is not attended).
    pub fn forward(&self, x: &Tensor, lengths: &[usize]) -> Result<Tensor> {
        let x = self
            .norm1
            .forward(&(x + self.self_attn.forward(x, x, Some(lengths))?)?)?;
        self.norm2.forward(&(&x + self.ff.forward(&x)?)?)
    }
}

/// torch `nn.TransformerDecoderLayer(norm_first=False, activation="gelu")`, no masks.
pub struct DecoderLayer {
    self_attn: Attention,
    cross_attn: Attention,
    ff: FeedForward,
    norm1: LayerNorm,
    norm2: LayerNorm,
    norm3: LayerNorm,
}

impl DecoderLayer {
    pub fn load(d: usize, heads: usize, ff: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            self_attn: Attention::load(d, heads, vb.pp("self_attn"))?,
            cross_attn: Attention::load(d, heads, vb.pp("cross_attn"))?,
            ff: FeedForward::load(d, ff, &vb)?,
            norm1: LayerNorm::load(d, vb.pp("norm1"))?,
            norm2: LayerNorm::load(d, vb.pp("norm2"))?,
            norm3: LayerNorm::load(d, vb.pp("norm3"))?,
        })
    }

    /// `x` (1 or b, t, d) queries; `mem` (b, m, d) the memory tokens. A batch of one (the
    /// positional encodings of the first layer) is computed once and broadcast.
    pub fn forward(&self, x: &Tensor, mem: &Tensor) -> Result<Tensor> {
        let x = self
            .norm1
            .forward(&(x + self.self_attn.forward(x, x, None)?)?)?;
        let (b, m, _) = mem.dims3()?;
        let x = if m == 1 {
            let ca = self.cross_attn.forward_single_memory(mem)?;
            self.norm2.forward(&x.broadcast_add(&ca)?)?
        } else {
            let (_, t, d) = x.dims3()?;
            let x = x.broadcast_as((b, t, d))?.contiguous()?;
            let ca = self.cross_attn.forward(&x, mem, None)?;
            self.norm2.forward(&(x + ca)?)?
        };
        self.norm3.forward(&(&x + self.ff.forward(&x)?)?)
    }
}

/// Sinusoidal positional encoding (t, d): `pe[t, 2k] = sin(t / 10000^(2k/d))`, `pe[t, 2k+1] = cos(..)`.
pub fn positional_encoding(t: usize, d: usize, device: &Device) -> Result<Tensor> {
    let mut pe = vec![0f32; t * d];
    for pos in 0..t {
        for i in 0..d {
            let k2 = (i - i % 2) as f64;
            let angle = pos as f64 / 10000f64.powf(k2 / d as f64);
            pe[pos * d + i] = if i % 2 == 0 { angle.sin() } else { angle.cos() } as f32;
        }
    }
    Tensor::from_vec(pe, (t, d), device)
}

/// Mean over the first `lengths[i]` steps of `x` (b, t, d) -> (b, d).
pub fn masked_mean(x: &Tensor, lengths: &[usize]) -> Result<Tensor> {
    let (b, t, _) = x.dims3()?;
    let mut w = vec![0f32; b * t];
    for (i, &n) in lengths.iter().enumerate() {
        let n = n.clamp(1, t);
        w[i * t..i * t + n].fill(1.0 / n as f32);
    }
    let w = Tensor::from_vec(w, (b, 1, t), x.device())?;
    w.matmul(x)?.squeeze(1)
}
