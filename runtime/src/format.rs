//! The model file contract: which tensors a config implies, with their shapes.
//!
//! `docs/model-format.md` tables the same names and shapes symbolically; the test
//! `model_format_doc_matches_tensor_specs` expands that table and compares it with this module,
//! and the trainer's export is tested against [`tensor_specs`] too, so the three cannot drift.

use alloc::format;
use alloc::string::String;
use alloc::vec;
use alloc::vec::Vec;

use crate::config::{ImageConfig, LanguageConfig, ModelConfig, TrajectoryConfig, TransformerSize};

/// Key of the JSON config inside the safetensors `__metadata__` map.
pub const CONFIG_KEY: &str = "mmvae.config";

/// One tensor of a model file: its name and shape (dtype is always F32, little-endian).
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub struct TensorSpec {
    pub name: String,
    pub shape: Vec<usize>,
}

struct Specs(Vec<TensorSpec>);

impl Specs {
    fn push(&mut self, name: String, shape: Vec<usize>) {
        self.0.push(TensorSpec { name, shape });
    }

    /// `weight [out, inp]` and `bias [out]`, as candle-nn's `linear` and torch's `nn.Linear`.
    fn linear(&mut self, prefix: &str, inp: usize, out: usize) {
        self.push(format!("{prefix}.weight"), vec![out, inp]);
        self.push(format!("{prefix}.bias"), vec![out]);
    }

    fn layer_norm(&mut self, prefix: &str, d: usize) {
        self.push(format!("{prefix}.weight"), vec![d]);
        self.push(format!("{prefix}.bias"), vec![d]);
    }

    fn attention(&mut self, prefix: &str, d: usize) {
        for p in ["q_proj", "k_proj", "v_proj", "o_proj"] {
            self.linear(&format!("{prefix}.{p}"), d, d);
        }
    }

    /// Post-LayerNorm transformer layer; a decoder layer adds cross-attention and `norm3`.
    fn transformer_layer(&mut self, prefix: &str, d: usize, ff: usize, decoder: bool) {
        self.attention(&format!("{prefix}.self_attn"), d);
        if decoder {
            self.attention(&format!("{prefix}.cross_attn"), d);
        }
        self.linear(&format!("{prefix}.linear1"), d, ff);
        self.linear(&format!("{prefix}.linear2"), ff, d);
        let norms = if decoder { 3 } else { 2 };
        for n in 1..=norms {
            self.layer_norm(&format!("{prefix}.norm{n}"), d);
        }
    }

    fn posterior_heads(&mut self, prefix: &str, inp: usize, latent: usize) {
        self.linear(&format!("{prefix}.mu"), inp, latent);
        self.linear(&format!("{prefix}.logvar"), inp, latent);
    }

    fn image(&mut self, c: &ImageConfig, latent: usize) {
        let mut inp = c.in_channels();
        for (i, conv) in c.enc_convs.iter().enumerate() {
            self.push(
                format!("img_enc.convs.{i}.weight"),
                vec![conv.out, inp, conv.kernel, conv.kernel],
            );
            self.push(format!("img_enc.convs.{i}.bias"), vec![conv.out]);
            inp = conv.out;
        }
        self.linear("img_enc.fc", c.head_features(), c.enc_hidden);
        if c.film {
            self.linear("img_enc.film", latent, 2 * c.enc_hidden);
        }
        if c.film_trajectory {
            self.linear("img_enc.film_trajectory", latent, 2 * c.enc_hidden);
        }
        self.posterior_heads("img_enc", c.enc_hidden, latent);
        let mut inp = latent;
        for (i, &h) in c.dec_hidden.iter().enumerate() {
            self.linear(&format!("img_dec.fcs.{i}"), inp, h);
            inp = h;
        }
        let mut inp = c.dec_channels;
        for (i, conv) in c.dec_convs.iter().enumerate() {
            // Transposed-convolution weights are [in, out, k, k] in torch and candle alike.
            self.push(
                format!("img_dec.deconvs.{i}.weight"),
                vec![inp, conv.out, conv.kernel, conv.kernel],
            );
            self.push(format!("img_dec.deconvs.{i}.bias"), vec![conv.out]);
            inp = conv.out;
        }
    }

    fn trajectory(&mut self, c: &TrajectoryConfig, latent: usize) {
        self.linear("traj_enc.input", c.dim, c.size.d_model);
        self.encoder_decoder(("traj_enc", "traj_dec"), &c.size, latent);
        self.linear("traj_dec.output", c.size.d_model, c.dim);
    }

    fn language(&mut self, c: &LanguageConfig, latent: usize) {
        let vocab = c.vocab.len();
        self.push("lang_enc.embed.weight".into(), vec![vocab, c.size.d_model]);
        self.encoder_decoder(("lang_enc", "lang_dec"), &c.size, latent);
        self.linear("lang_dec.output", c.size.d_model, vocab);
    }

    /// A sequence modality's encoder layers and posterior heads, then its decoder's latent
    /// projection and layers (the input and output layers are the modality's own).
    fn encoder_decoder(&mut self, (enc, dec): (&str, &str), size: &TransformerSize, latent: usize) {
        let (d, ff) = (size.d_model, size.ff);
        for i in 0..size.enc_layers {
            self.transformer_layer(&format!("{enc}.layers.{i}"), d, ff, false);
        }
        self.posterior_heads(enc, d, latent);
        self.linear(
            &format!("{dec}.latent_proj"),
            latent,
            size.memory_tokens * d,
        );
        for i in 0..size.dec_layers {
            self.transformer_layer(&format!("{dec}.layers.{i}"), d, ff, true);
        }
    }
}

/// Every tensor a model file with this config holds, sorted by name.
pub fn tensor_specs(cfg: &ModelConfig) -> Vec<TensorSpec> {
    let mut s = Specs(Vec::new());
    if let Some(c) = &cfg.image {
        s.image(c, cfg.latent_dim);
    }
    if let Some(c) = &cfg.trajectory {
        s.trajectory(c, cfg.latent_dim);
    }
    if let Some(c) = &cfg.language {
        s.language(c, cfg.latent_dim);
    }
    s.0.sort();
    s.0
}
