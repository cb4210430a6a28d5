//! `[model]`: the sizes a recipe chooses. What the dataset decides (the sequence lengths, the
//! vocabulary, the trajectory statistics, the image size) is not written there: `complete`
//! adds it and gives the model file's config, `mmvae_runtime::ModelConfig`, the one
//! definition of the model format.

use anyhow::anyhow;
use mmvae_runtime::{
    ConvSpec, ImageConfig, ImageHead, LanguageConfig, Mixing, ModelConfig, TrajectoryConfig,
    TransformerSize, FORMAT_VERSION,
};
use mmvae_sim::dataset::{DatasetMeta, STEP_DIM};
use serde::{Deserialize, Serialize};

/// `[model]`: a modality left out is not in the model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelSpec {
    pub mixing: Mixing,
    pub latent_dim: usize,
    #[serde(default)]
    pub image: Option<ImageSpec>,
    #[serde(default)]
    pub trajectory: Option<SequenceSpec>,
    /// Dropped when the dataset has no language.
    #[serde(default)]
    pub language: Option<SequenceSpec>,
}

/// `[model.image]`: `mmvae_runtime::ImageConfig` but its size, the dataset's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImageSpec {
    pub channels: usize,
    pub coord_conv: bool,
    pub enc_convs: Vec<Conv>,
    pub enc_head: ImageHead,
    pub enc_hidden: usize,
    #[serde(default)]
    pub film: bool,
    #[serde(default)]
    pub film_trajectory: bool,
    pub dec_hidden: Vec<usize>,
    pub dec_channels: usize,
    pub dec_size: usize,
    pub dec_convs: Vec<Conv>,
}

/// One (transposed) convolution, `mmvae_runtime::ConvSpec` with its keys checked: the model
/// file's own type takes keys it does not know, a recipe's must not.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Conv {
    pub out: usize,
    pub kernel: usize,
    pub stride: usize,
    pub padding: usize,
}

/// `[model.trajectory]` and `[model.language]`: the transformer of a sequence modality,
/// `mmvae_runtime::TransformerSize` with its keys checked (the model file flattens it into the
/// modality's object, where serde cannot refuse a stray key); the lengths are the dataset's.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SequenceSpec {
    pub d_model: usize,
    pub heads: usize,
    pub ff: usize,
    pub enc_layers: usize,
    pub dec_layers: usize,
    #[serde(default = "one_token")]
    pub memory_tokens: usize,
}

/// The paper's decoder memory.
fn one_token() -> usize {
    1
}

/// What a dataset decides of a model config.
#[derive(Debug, Clone, Copy)]
pub struct DatasetFacts<'a> {
    /// Steps the decoder generates (and the encoder accepts at most).
    pub steps: usize,
    /// The trajectory values' normalisation.
    pub mean: &'a [f32],
    pub std: &'a [f32],
    /// Empty for a dataset without language.
    pub vocab: &'a [String],
    pub max_sentence_len: usize,
    pub image_size: usize,
}

impl<'a> DatasetFacts<'a> {
    /// `meta`'s facts with the training rows' trajectory statistics. `steps` is the longest
    /// demonstration: the decoder generates that many steps, not the dataset's storage cap
    /// `meta.max_traj_len` (reach demonstrations take 8 of its 100).
    pub fn of(meta: &'a DatasetMeta, steps: usize, mean: &'a [f32], std: &'a [f32]) -> Self {
        Self {
            steps: steps.min(meta.max_traj_len),
            mean,
            std,
            vocab: &meta.vocab,
            max_sentence_len: meta.max_sentence_len,
            image_size: meta.image_size,
        }
    }
}

impl ModelSpec {
    /// The model file's config: this spec completed with `facts`, validated (whether the sizes
    /// fit the dataset is known only now).
    pub fn complete(&self, facts: &DatasetFacts) -> anyhow::Result<ModelConfig> {
        let cfg = ModelConfig {
            format_version: FORMAT_VERSION.into(),
            mixing: self.mixing,
            latent_dim: self.latent_dim,
            image: self.image.as_ref().map(|i| ImageConfig {
                size: facts.image_size,
                channels: i.channels,
                coord_conv: i.coord_conv,
                enc_convs: i.enc_convs.iter().map(|&c| c.into()).collect(),
                enc_head: i.enc_head,
                enc_hidden: i.enc_hidden,
                film: i.film,
                film_trajectory: i.film_trajectory,
                dec_hidden: i.dec_hidden.clone(),
                dec_channels: i.dec_channels,
                dec_size: i.dec_size,
                dec_convs: i.dec_convs.iter().map(|&c| c.into()).collect(),
            }),
            trajectory: self.trajectory.map(|t| TrajectoryConfig {
                max_len: facts.steps,
                dim: STEP_DIM,
                size: t.into(),
                mean: facts.mean.to_vec(),
                std: facts.std.to_vec(),
            }),
            language: self
                .language
                .filter(|_| !facts.vocab.is_empty())
                .map(|l| LanguageConfig {
                    vocab: facts.vocab.to_vec(),
                    max_len: facts.max_sentence_len,
                    size: l.into(),
                }),
        };
        cfg.validate().map_err(|e| anyhow!("[model]: {e}"))?;
        Ok(cfg)
    }
}

impl From<Conv> for ConvSpec {
    fn from(c: Conv) -> Self {
        ConvSpec {
            out: c.out,
            kernel: c.kernel,
            stride: c.stride,
            padding: c.padding,
        }
    }
}

impl From<SequenceSpec> for TransformerSize {
    fn from(s: SequenceSpec) -> Self {
        TransformerSize {
            d_model: s.d_model,
            heads: s.heads,
            ff: s.ff,
            enc_layers: s.enc_layers,
            dec_layers: s.dec_layers,
            memory_tokens: s.memory_tokens,
        }
    }
}
