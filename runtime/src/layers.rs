//! The weights of each layer kind, loaded by name: the struct tree mirrors the tensor names.
//!
//! Every builder takes its tensors out of a [`Tensors`] map whose shapes and values the loader
//! has already checked against `tensor_specs`, so the forward passes can index without checks.

use alloc::collections::BTreeMap;
use alloc::format;
use alloc::string::String;
use alloc::vec::Vec;

use crate::config::{ImageConfig, ImageHead};
use crate::kernels::conv::{conv2d_taps, conv2d_weights, ConvDims};
use crate::Error;

/// Checked tensors by name, handed out once each.
pub(crate) struct Tensors(pub(crate) BTreeMap<String, Vec<f32>>);

impl Tensors {
    pub(crate) fn take(&mut self, name: &str) -> Result<Vec<f32>, Error> {
        self.0.remove(name).ok_or_else(|| Error::MissingTensor {
            name: String::from(name),
        })
    }
}

/// `y = x Wᵀ + b`, W kept transposed: the file's `(out, inp)` is `(inp, out)` here, so that
/// the product runs along contiguous output columns.
#[derive(Debug, Clone)]
pub struct Linear {
    pub weight_t: Vec<f32>, // (inp, out)
    pub bias: Vec<f32>,     // (out,)
    pub inp: usize,
    pub out: usize,
}

impl Linear {
    pub(crate) fn load(
        t: &mut Tensors,
        prefix: &str,
        inp: usize,
        out: usize,
    ) -> Result<Self, Error> {
        let weight = t.take(&format!("{prefix}.weight"))?;
        let mut weight_t = alloc::vec![0.0; weight.len()];
        for (o, row) in weight.chunks_exact(inp.max(1)).enumerate().take(out) {
            for (i, &w) in row.iter().enumerate() {
                weight_t[i * out + o] = w;
            }
        }
        Ok(Linear {
            weight_t,
            bias: t.take(&format!("{prefix}.bias"))?,
            inp,
            out,
        })
    }
}

#[derive(Debug, Clone)]
pub struct LayerNorm {
    pub weight: Vec<f32>, // (d,)
    pub bias: Vec<f32>,   // (d,)
}

impl LayerNorm {
    fn load(t: &mut Tensors, prefix: &str) -> Result<Self, Error> {
        Ok(LayerNorm {
            weight: t.take(&format!("{prefix}.weight"))?,
            bias: t.take(&format!("{prefix}.bias"))?,
        })
    }
}

/// Multi-head attention projections (each `[d, d]`).
#[derive(Debug, Clone)]
pub struct Attention {
    pub q: Linear,
    pub k: Linear,
    pub v: Linear,
    pub o: Linear,
}

impl Attention {
    fn load(t: &mut Tensors, prefix: &str, d: usize) -> Result<Self, Error> {
        let mut proj = |p: &str| Linear::load(t, &format!("{prefix}.{p}_proj"), d, d);
        Ok(Attention {
            q: proj("q")?,
            k: proj("k")?,
            v: proj("v")?,
            o: proj("o")?,
        })
    }
}

/// Sizes shared by every layer of one transformer stack.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Width {
    pub d: usize,
    pub heads: usize,
    pub ff: usize,
}

/// Post-LN encoder layer: `x = norm1(x + SA(x)); x = norm2(x + FF(x))`.
#[derive(Debug, Clone)]
pub struct EncoderLayer {
    pub self_attn: Attention,
    pub linear1: Linear,
    pub linear2: Linear,
    pub norm1: LayerNorm,
    pub norm2: LayerNorm,
}

/// Post-LN decoder layer: self-attention, cross-attention on the memory, feed-forward.
#[derive(Debug, Clone)]
pub struct DecoderLayer {
    pub self_attn: Attention,
    pub cross_attn: Attention,
    pub linear1: Linear,
    pub linear2: Linear,
    pub norm1: LayerNorm,
    pub norm2: LayerNorm,
    pub norm3: LayerNorm,
}

impl EncoderLayer {
    fn load(t: &mut Tensors, prefix: &str, w: Width) -> Result<Self, Error> {
        Ok(EncoderLayer {
            self_attn: Attention::load(t, &format!("{prefix}.self_attn"), w.d)?,
            linear1: Linear::load(t, &format!("{prefix}.linear1"), w.d, w.ff)?,
            linear2: Linear::load(t, &format!("{prefix}.linear2"), w.ff, w.d)?,
            norm1: LayerNorm::load(t, &format!("{prefix}.norm1"))?,
            norm2: LayerNorm::load(t, &format!("{prefix}.norm2"))?,
        })
    }
}

impl DecoderLayer {
    fn load(t: &mut Tensors, prefix: &str, w: Width) -> Result<Self, Error> {
        Ok(DecoderLayer {
            self_attn: Attention::load(t, &format!("{prefix}.self_attn"), w.d)?,
            cross_attn: Attention::load(t, &format!("{prefix}.cross_attn"), w.d)?,
            linear1: Linear::load(t, &format!("{prefix}.linear1"), w.d, w.ff)?,
            linear2: Linear::load(t, &format!("{prefix}.linear2"), w.ff, w.d)?,
            norm1: LayerNorm::load(t, &format!("{prefix}.norm1"))?,
            norm2: LayerNorm::load(t, &format!("{prefix}.norm2"))?,
            norm3: LayerNorm::load(t, &format!("{prefix}.norm3"))?,
        })
    }
}

/// A transformer encoder stack with its posterior heads (`{prefix}.layers.{i}`, `.mu`, `.logvar`).
#[derive(Debug, Clone)]
pub struct Encoder {
    pub width: Width,
    pub layers: Vec<EncoderLayer>,
    pub mu: Linear,
    pub logvar: Linear,
}

impl Encoder {
    pub(crate) fn load(
        t: &mut Tensors,
        prefix: &str,
        w: Width,
        n_layers: usize,
        latent: usize,
    ) -> Result<Self, Error> {
        let layers = (0..n_layers)
            .map(|i| EncoderLayer::load(t, &format!("{prefix}.layers.{i}"), w))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Encoder {
            width: w,
            layers,
            mu: Linear::load(t, &format!("{prefix}.mu"), w.d, latent)?,
            logvar: Linear::load(t, &format!("{prefix}.logvar"), w.d, latent)?,
        })
    }
}

/// A transformer decoder: memory `latent_proj(z)` as `memory_tokens` rows of width `d`,
/// queries = positions, `output` per position.
#[derive(Debug, Clone)]
pub struct Decoder {
    pub width: Width,
    pub memory_tokens: usize,
    pub latent_proj: Linear,
    pub layers: Vec<DecoderLayer>,
    pub output: Linear,
}

impl Decoder {
    pub(crate) fn load(
        t: &mut Tensors,
        prefix: &str,
        w: Width,
        (n_layers, memory_tokens): (usize, usize),
        latent: usize,
        out: usize,
    ) -> Result<Self, Error> {
        let layers = (0..n_layers)
            .map(|i| DecoderLayer::load(t, &format!("{prefix}.layers.{i}"), w))
            .collect::<Result<Vec<_>, _>>()?;
        let memory = memory_tokens * w.d;
        Ok(Decoder {
            width: w,
            memory_tokens,
            latent_proj: Linear::load(t, &format!("{prefix}.latent_proj"), latent, memory)?,
            layers,
            output: Linear::load(t, &format!("{prefix}.output"), w.d, out)?,
        })
    }
}

/// One encoder convolution (+ ReLU).
#[derive(Debug, Clone)]
pub struct Conv {
    pub weight: Vec<f32>, // (out, in, k, k) as conv2d_weights packs it
    pub bias: Vec<f32>,   // (out,)
    pub dims: ConvDims,
    pub taps: Vec<u32>, // conv2d_taps(dims)
}

/// The CNN image encoder: convolutions, head, `fc` + ReLU, posterior heads.
#[derive(Debug, Clone)]
pub struct ImageEncoder {
    pub convs: Vec<Conv>,
    pub head: ImageHead,
    pub fc: Linear,
    /// `img_enc.film`, (2 H, Z): the instruction's scale (first H rows) and shift, when `film`.
    pub film: Option<Linear>,
    /// `img_enc.film_trajectory`, (2 H, Z): the trajectory's, when `film_trajectory`.
    pub film_trajectory: Option<Linear>,
    pub mu: Linear,
    pub logvar: Linear,
}

impl ImageEncoder {
    pub(crate) fn load(t: &mut Tensors, c: &ImageConfig, latent: usize) -> Result<Self, Error> {
        let (mut channels, mut side) = (c.in_channels(), c.size);
        let mut convs = Vec::with_capacity(c.enc_convs.len());
        for (i, spec) in c.enc_convs.iter().enumerate() {
            let dims = ConvDims {
                channels,
                side,
                out: spec.out,
                kernel: spec.kernel,
                stride: spec.stride,
                padding: spec.padding,
            };
            convs.push(Conv {
                weight: conv2d_weights(&t.take(&format!("img_enc.convs.{i}.weight"))?, &dims),
                bias: t.take(&format!("img_enc.convs.{i}.bias"))?,
                dims,
                taps: conv2d_taps(&dims),
            });
            (channels, side) = (spec.out, dims.out_side());
        }
        Ok(ImageEncoder {
            convs,
            head: c.enc_head,
            fc: Linear::load(t, "img_enc.fc", c.head_features(), c.enc_hidden)?,
            film: c
                .film
                .then(|| Linear::load(t, "img_enc.film", latent, 2 * c.enc_hidden))
                .transpose()?,
            film_trajectory: c
                .film_trajectory
                .then(|| Linear::load(t, "img_enc.film_trajectory", latent, 2 * c.enc_hidden))
                .transpose()?,
            mu: Linear::load(t, "img_enc.mu", c.enc_hidden, latent)?,
            logvar: Linear::load(t, "img_enc.logvar", c.enc_hidden, latent)?,
        })
    }
}
