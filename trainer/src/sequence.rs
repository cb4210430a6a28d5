//! Transformer encoders and decoders for the sequence modalities (trajectory, language):
//! masked encoder + mean pool into a Gaussian, and the ACTOR-style decoder whose queries are
//! positional encodings and whose memory is `latent_proj(z)`, cut into `memory_tokens` tokens
//! (the paper: one).

use candle_core::{Result, Tensor};
use candle_nn::{embedding, Embedding, Module, VarBuilder};
use mmvae_runtime::TransformerSize;

use crate::mixing::Gaussian;
use crate::nn::{linear, masked_mean, positional_encoding, DecoderLayer, EncoderLayer, Linear};

/// How a sequence encoder turns its input into (b, t, d) vectors.
pub enum SeqInput {
    /// Trajectory steps (b, t, dim) f32, already normalised.
    Linear(Linear),
    /// Token ids (b, t) u32.
    Embed(Embedding),
}

pub struct SeqEncoder {
    input: SeqInput,
    layers: Vec<EncoderLayer>,
    mu: Linear,
    logvar: Linear,
    pe: Tensor, // (max_len, d)
}

impl SeqEncoder {
    /// `vocab = None` for a trajectory of `dim` values per step, `Some(v)` for tokens.
    /// `max_len`: the most steps or words the encoder takes.
    pub fn load(
        (max_len, dims): (usize, TransformerSize),
        step_dim: usize,
        vocab: Option<usize>,
        latent: usize,
        vb: VarBuilder,
    ) -> Result<Self> {
        let d = dims.d_model;
        let input = match vocab {
            None => SeqInput::Linear(linear(step_dim, d, vb.pp("input"))?),
            Some(v) => SeqInput::Embed(embedding(v, d, vb.pp("embed"))?),
        };
        let layers = (0..dims.enc_layers)
            .map(|i| EncoderLayer::load(d, dims.heads, dims.ff, vb.pp(format!("layers.{i}"))))
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            input,
            layers,
            mu: linear(d, latent, vb.pp("mu"))?,
            logvar: linear(d, latent, vb.pp("logvar"))?,
            pe: positional_encoding(max_len, d, vb.device())?,
        })
    }

    /// `x` (b, t, ..) with true lengths -> the posterior (b, latent).
    pub fn forward(&self, x: &Tensor, lengths: &[usize]) -> Result<Gaussian> {
        let t = x.dim(1)?;
        let h = match &self.input {
            SeqInput::Linear(l) => l.forward(x)?,
            SeqInput::Embed(e) => e.forward(x)?,
        };
        let mut h = h.broadcast_add(&self.pe.narrow(0, 0, t)?)?;
        for layer in &self.layers {
            h = layer.forward(&h, lengths)?;
        }
        let pooled = masked_mean(&h, lengths)?;
        Ok(Gaussian {
            mu: self.mu.forward(&pooled)?,
            logvar: self.logvar.forward(&pooled)?,
        })
    }
}

pub struct SeqDecoder {
    latent_proj: Linear,
    memory_tokens: usize,
    layers: Vec<DecoderLayer>,
    output: Linear,
    queries: Tensor, // (1, max_len, d): the positional encodings
}

impl SeqDecoder {
    pub fn load(
        (max_len, dims): (usize, TransformerSize),
        out_dim: usize,
        latent: usize,
        vb: VarBuilder,
    ) -> Result<Self> {
        let d = dims.d_model;
        let layers = (0..dims.dec_layers)
            .map(|i| DecoderLayer::load(d, dims.heads, dims.ff, vb.pp(format!("layers.{i}"))))
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            latent_proj: linear(latent, d * dims.memory_tokens, vb.pp("latent_proj"))?,
            memory_tokens: dims.memory_tokens,
            layers,
            output: linear(d, out_dim, vb.pp("output"))?,
            queries: positional_encoding(max_len, d, vb.device())?.unsqueeze(0)?,
        })
    }

    /// z (b, latent) -> (b, max_len, out_dim): normalised steps or logits. The config has at
    /// least one layer, whose cross-attention gives the queries their batch axis.
    pub fn forward(&self, z: &Tensor) -> Result<Tensor> {
        let (b, _) = z.dims2()?;
        let mem = self
            .latent_proj
            .forward(z)?
            .reshape((b, self.memory_tokens, ()))?;
        let mut x = self.queries.clone();
        for layer in &self.layers {
            x = layer.forward(&x, &mem)?;
        }
        self.output.forward(&x)
    }
}
