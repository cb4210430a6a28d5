//! The model configuration: every size the forward passes need, stored as JSON in the model file.
//!
//! Field names here are the JSON keys (see `docs/model-format.md`). `validate` checks once, at
//! load, everything the forward passes later rely on, so they can index without checks failing.

use alloc::format;
use alloc::string::String;
use alloc::vec::Vec;
use serde::{Deserialize, Serialize};

use crate::Error;

/// Format version this runtime writes and reads: "MAJOR.MINOR". A file whose major differs is refused.
pub const FORMAT_VERSION: &str = "1.3";

/// How the unimodal posteriors are combined into the joint one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mixing {
    /// Product of experts with a N(0, I) prior expert.
    Mvae,
    /// Uniform mixture of the unimodal experts.
    Mmvae,
    /// Uniform mixture of the products of experts of every non-empty subset (no prior expert).
    Mopoe,
}

/// The three modalities, in their fixed order (also the order of subsets and experts).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Modality {
    Image,
    Trajectory,
    Language,
}

/// One convolution (or transposed convolution): output channels, square kernel, stride, padding.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ConvSpec {
    pub out: usize,
    pub kernel: usize,
    pub stride: usize,
    pub padding: usize,
}

/// What follows the image encoder's convolutions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ImageHead {
    /// Flatten the last feature map (C * H * W values).
    Flatten,
    /// Spatial softmax: the expected (x, y) of each channel's softmax map (2 * C values).
    SpatialSoftmax,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImageConfig {
    /// Height = width of the square RGB input, in pixels.
    pub size: usize,
    /// Colour channels of the input (3).
    pub channels: usize,
    /// Append two coordinate channels (x, y in [-1, 1]) before the first convolution.
    pub coord_conv: bool,
    /// Encoder convolutions, each followed by ReLU.
    pub enc_convs: Vec<ConvSpec>,
    pub enc_head: ImageHead,
    /// Width of the hidden linear layer (ReLU) between the head and the mu / logvar layers.
    pub enc_hidden: usize,
    /// FiLM by the instruction: when the words are given, the language expert's mean scales and
    /// shifts the hidden layer before its ReLU, so the image expert is `q(z | image, words)`.
    #[serde(default, skip_serializing_if = "is_false")]
    pub film: bool,
    /// FiLM by the trajectory: when the trajectory is given and the words are not (captioning),
    /// the trajectory expert's mean scales and shifts the hidden layer through a layer of its
    /// own, so the image expert is `q(z | image, trajectory)`.
    #[serde(default, skip_serializing_if = "is_false")]
    pub film_trajectory: bool,
    /// Decoder linear widths from the latent (each followed by ReLU); the last one is reshaped
    /// to `[dec_convs[0] input channels = dec_channels, dec_size, dec_size]`.
    pub dec_hidden: Vec<usize>,
    /// Channels of the reshaped map that the transposed convolutions start from.
    pub dec_channels: usize,
    /// Side of that map.
    pub dec_size: usize,
    /// Transposed convolutions (ReLU between, sigmoid after the last), ending at `channels`.
    pub dec_convs: Vec<ConvSpec>,
}

/// The transformer encoder and decoder of a sequence modality (trajectory and language alike).
/// Its keys sit in the modality's own JSON object, beside `max_len`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct TransformerSize {
    pub d_model: usize,
    pub heads: usize,
    pub ff: usize,
    pub enc_layers: usize,
    pub dec_layers: usize,
    /// Tokens of the decoder's memory, `latent_proj(z)` split in `d_model` slices (the paper: 1).
    #[serde(default = "one_token")]
    pub memory_tokens: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrajectoryConfig {
    /// Steps the decoder generates (and the encoder accepts at most).
    pub max_len: usize,
    /// Values per step: x, y, z, gripper.
    pub dim: usize,
    #[serde(flatten)]
    pub size: TransformerSize,
    /// Per-value normalisation: the model sees (x - mean) / std.
    pub mean: Vec<f32>,
    pub std: Vec<f32>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LanguageConfig {
    /// Token id = index. Index 0 is the padding / end token `<pad>`.
    pub vocab: Vec<String>,
    /// Tokens per sentence, the end token included where the sentence is shorter.
    pub max_len: usize,
    #[serde(flatten)]
    pub size: TransformerSize,
}

/// Keeps `film` and `film_trajectory` out of the JSON of the models without them.
fn is_false(v: &bool) -> bool {
    !*v
}

/// The decoders' memory in files written before `memory_tokens` existed.
fn one_token() -> usize {
    1
}

/// The whole model configuration, as stored in the file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelConfig {
    pub format_version: String,
    pub mixing: Mixing,
    pub latent_dim: usize,
    /// Absent modality = `null` / missing key.
    #[serde(default)]
    pub image: Option<ImageConfig>,
    #[serde(default)]
    pub trajectory: Option<TrajectoryConfig>,
    #[serde(default)]
    pub language: Option<LanguageConfig>,
}

/// Largest size of any one dimension we accept: keeps every product of sizes far from overflow.
const MAX_DIM: usize = 1 << 16;

fn invalid(field: &'static str, reason: impl Into<String>) -> Error {
    Error::ConfigInvalid {
        field,
        reason: reason.into(),
    }
}

fn check_dim(field: &'static str, v: usize) -> Result<(), Error> {
    if v == 0 || v > MAX_DIM {
        return Err(invalid(field, format!("{v} is outside 1..={MAX_DIM}")));
    }
    Ok(())
}

/// Output side of a convolution, or None when the kernel does not fit.
pub fn conv_out_size(input: usize, c: &ConvSpec) -> Option<usize> {
    // Checked: `padding` is not bounded by `check_dim`, and any JSON number must be refused
    // rather than overflow.
    let padded = input.checked_add(c.padding.checked_mul(2)?)?;
    if c.stride == 0 || padded < c.kernel {
        return None;
    }
    Some((padded - c.kernel) / c.stride + 1)
}

/// Output side of a transposed convolution, or None when it would be empty.
pub fn deconv_out_size(input: usize, c: &ConvSpec) -> Option<usize> {
    input
        .checked_sub(1)?
        .checked_mul(c.stride)?
        .checked_add(c.kernel)?
        .checked_sub(c.padding.checked_mul(2)?)
        .filter(|&s| s > 0)
}

impl ImageConfig {
    /// Channels entering the first convolution.
    pub fn in_channels(&self) -> usize {
        self.channels + if self.coord_conv { 2 } else { 0 }
    }

    /// (channels, side) of the last encoder feature map.
    pub fn enc_feature_map(&self) -> (usize, usize) {
        let mut side = self.size;
        for c in &self.enc_convs {
            side = conv_out_size(side, c).unwrap_or(0);
        }
        (
            self.enc_convs.last().map_or(self.in_channels(), |c| c.out),
            side,
        )
    }

    /// Values the head hands to the hidden linear layer.
    pub fn head_features(&self) -> usize {
        let (c, side) = self.enc_feature_map();
        match self.enc_head {
            ImageHead::Flatten => c * side * side,
            ImageHead::SpatialSoftmax => 2 * c,
        }
    }

    fn validate(&self) -> Result<(), Error> {
        check_dim("image.size", self.size)?;
        check_dim("image.channels", self.channels)?;
        check_dim("image.enc_hidden", self.enc_hidden)?;
        check_dim("image.dec_channels", self.dec_channels)?;
        check_dim("image.dec_size", self.dec_size)?;
        if self.enc_convs.is_empty() {
            return Err(invalid(
                "image.enc_convs",
                "at least one convolution is needed",
            ));
        }
        let mut side = self.size;
        for c in &self.enc_convs {
            check_dim("image.enc_convs.out", c.out)?;
            check_dim("image.enc_convs.kernel", c.kernel)?;
            check_dim("image.enc_convs.stride", c.stride)?;
            side = conv_out_size(side, c).ok_or_else(|| {
                invalid(
                    "image.enc_convs",
                    format!("kernel does not fit a {side}-pixel map"),
                )
            })?;
        }
        check_dim("image.head_features", self.head_features())?;
        match self.dec_hidden.last() {
            None => return Err(invalid("image.dec_hidden", "at least one layer is needed")),
            Some(&last) if last != self.dec_channels * self.dec_size * self.dec_size => {
                return Err(invalid(
                    "image.dec_hidden",
                    "the last width must equal dec_channels * dec_size^2",
                ))
            }
            Some(_) => {}
        }
        for &h in &self.dec_hidden {
            check_dim("image.dec_hidden", h)?;
        }
        let mut side = self.dec_size;
        for c in &self.dec_convs {
            check_dim("image.dec_convs.out", c.out)?;
            check_dim("image.dec_convs.kernel", c.kernel)?;
            check_dim("image.dec_convs.stride", c.stride)?;
            side = deconv_out_size(side, c).ok_or_else(|| {
                invalid("image.dec_convs", "a transposed convolution has no output")
            })?;
        }
        let last_out = self.dec_convs.last().map_or(self.dec_channels, |c| c.out);
        if side != self.size || last_out != self.channels {
            return Err(invalid(
                "image.dec_convs",
                format!(
                    "the decoder ends at {last_out}x{side}x{side}, not the input's {}x{}x{}",
                    self.channels, self.size, self.size
                ),
            ));
        }
        Ok(())
    }
}

/// Decoder memories longer than this are not a design anyone needs, and stay cheap to bound.
const MAX_MEMORY_TOKENS: usize = 64;

impl TransformerSize {
    /// `fields`: the JSON paths of d_model, heads, ff, enc_layers, dec_layers, memory_tokens.
    fn validate(&self, fields: &'static [&'static str; 6]) -> Result<(), Error> {
        check_dim(fields[0], self.d_model)?;
        check_dim(fields[1], self.heads)?;
        check_dim(fields[2], self.ff)?;
        check_dim(fields[3], self.enc_layers)?;
        check_dim(fields[4], self.dec_layers)?;
        let (d_model, heads, memory_tokens) = (self.d_model, self.heads, self.memory_tokens);
        if memory_tokens == 0 || memory_tokens > MAX_MEMORY_TOKENS {
            return Err(invalid(
                fields[5],
                format!("{memory_tokens} is outside 1..={MAX_MEMORY_TOKENS}"),
            ));
        }
        if !d_model.is_multiple_of(heads) {
            return Err(invalid(
                fields[1],
                format!("{heads} heads do not divide d_model {d_model}"),
            ));
        }
        Ok(())
    }
}

impl TrajectoryConfig {
    fn validate(&self) -> Result<(), Error> {
        check_dim("trajectory.max_len", self.max_len)?;
        check_dim("trajectory.dim", self.dim)?;
        self.size.validate(&[
            "trajectory.d_model",
            "trajectory.heads",
            "trajectory.ff",
            "trajectory.enc_layers",
            "trajectory.dec_layers",
            "trajectory.memory_tokens",
        ])?;
        if self.mean.len() != self.dim || !self.mean.iter().all(|v| v.is_finite()) {
            return Err(invalid("trajectory.mean", "needs `dim` finite values"));
        }
        if self.std.len() != self.dim || !self.std.iter().all(|v| v.is_finite() && *v > 0.0) {
            return Err(invalid(
                "trajectory.std",
                "needs `dim` finite positive values",
            ));
        }
        Ok(())
    }
}

impl LanguageConfig {
    fn validate(&self) -> Result<(), Error> {
        check_dim("language.max_len", self.max_len)?;
        self.size.validate(&[
            "language.d_model",
            "language.heads",
            "language.ff",
            "language.enc_layers",
            "language.dec_layers",
            "language.memory_tokens",
        ])?;
        if self.vocab.len() < 2 || self.vocab.len() > MAX_DIM {
            return Err(invalid(
                "language.vocab",
                "needs `<pad>` and at least one word",
            ));
        }
        if self.vocab[0] != "<pad>" {
            return Err(invalid("language.vocab", "token 0 must be `<pad>`"));
        }
        for (i, w) in self.vocab.iter().enumerate() {
            if w.is_empty() || self.vocab[..i].contains(w) {
                return Err(invalid(
                    "language.vocab",
                    format!("word {i} ({w:?}) is empty or repeated"),
                ));
            }
        }
        Ok(())
    }
}

impl ModelConfig {
    /// Parse the JSON stored in a model file and validate it.
    pub fn from_json(json: &str) -> Result<Self, Error> {
        let cfg: ModelConfig = serde_json::from_str(json).map_err(|e| Error::ConfigParse {
            detail: format!("{e}"),
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// The JSON that `from_json` reads back to an equal config.
    pub fn to_json(&self) -> String {
        // Serialising plain structs of numbers, strings and vectors cannot fail.
        serde_json::to_string(self).unwrap_or_default()
    }

    /// The modalities this model has, in their fixed order.
    pub fn modalities(&self) -> Vec<Modality> {
        let mut m = Vec::new();
        if self.image.is_some() {
            m.push(Modality::Image);
        }
        if self.trajectory.is_some() {
            m.push(Modality::Trajectory);
        }
        if self.language.is_some() {
            m.push(Modality::Language);
        }
        m
    }

    /// Check everything the forward passes rely on.
    pub fn validate(&self) -> Result<(), Error> {
        let major = |v: &str| v.split('.').next().map(String::from).unwrap_or_default();
        if major(&self.format_version) != major(FORMAT_VERSION) {
            return Err(Error::UnsupportedVersion {
                found: self.format_version.clone(),
                supported: "1",
            });
        }
        check_dim("latent_dim", self.latent_dim)?;
        if self.modalities().len() < 2 {
            return Err(invalid(
                "modalities",
                "a multimodal VAE needs at least two modalities",
            ));
        }
        if let Some(i) = &self.image {
            i.validate()?;
            if i.film && self.language.is_none() {
                return Err(invalid(
                    "image.film",
                    "FiLM by the instruction needs the language modality",
                ));
            }
            if i.film_trajectory && self.trajectory.is_none() {
                return Err(invalid(
                    "image.film_trajectory",
                    "FiLM by the trajectory needs the trajectory modality",
                ));
            }
        }
        if let Some(t) = &self.trajectory {
            t.validate()?;
        }
        if let Some(l) = &self.language {
            l.validate()?;
        }
        Ok(())
    }
}
