//! `Model`: a model file parsed and validated once; weights in the layer tree of [`crate::layers`].
//!
//! Loading checks, in order: the safetensors container, the config (`mmvae.config`, its format
//! version and sizes), then every tensor of `tensor_specs` (present, F32, shape, finite values),
//! then that no other tensor is present. Each failure is its own [`Error`] variant.

use alloc::collections::BTreeMap;
use alloc::format;
use alloc::string::{String, ToString};
use alloc::vec::Vec;

use safetensors::tensor::{Dtype, Metadata};
use safetensors::SafeTensors;

use crate::config::{LanguageConfig, Modality, ModelConfig};
use crate::error::WordBuf;
use crate::layers::{Decoder, Encoder, ImageEncoder, Linear, Tensors, Width};
use crate::{tensor_specs, Error, CONFIG_KEY};

/// Trajectory modality weights.
#[derive(Debug, Clone)]
pub struct TrajectoryWeights {
    pub input: Linear,
    pub encoder: Encoder,
    pub decoder: Decoder,
}

/// Language modality weights.
#[derive(Debug, Clone)]
pub struct LanguageWeights {
    pub embed: Vec<f32>, // (V, dl)
    pub encoder: Encoder,
    pub decoder: Decoder,
}

/// A validated model: its config and the weights the inference passes use.
///
/// The image decoder's weights are validated at load but not kept: inference never decodes images.
#[derive(Debug, Clone)]
pub struct Model {
    config: ModelConfig,
    fingerprint: u64,
    pub(crate) image: Option<ImageEncoder>,
    pub(crate) trajectory: Option<TrajectoryWeights>,
    pub(crate) language: Option<LanguageWeights>,
}

fn container(detail: impl ToString) -> Error {
    Error::Container {
        detail: detail.to_string(),
    }
}

/// FNV-1a over the file's bytes: identifies the model a session was sized for.
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// Id of a word (ASCII case ignored); id 0 is `<pad>`, never a word of a text.
fn word_id(lang: &LanguageConfig, word: &str) -> Option<u32> {
    let i = lang.vocab[1..]
        .iter()
        .position(|v| v.eq_ignore_ascii_case(word))?;
    Some(i as u32 + 1)
}

/// The config stored in the header's metadata.
fn read_config(meta: &Metadata) -> Result<ModelConfig, Error> {
    let json = meta
        .metadata()
        .as_ref()
        .and_then(|m| m.get(CONFIG_KEY))
        .ok_or(Error::MissingConfig)?;
    ModelConfig::from_json(json)
}

/// Every tensor the config needs, checked (dtype, shape, finite) and decoded from little-endian.
fn read_tensors(meta: &Metadata, data: &[u8], cfg: &ModelConfig) -> Result<Tensors, Error> {
    let mut out = BTreeMap::new();
    for spec in tensor_specs(cfg) {
        let info = meta.info(&spec.name).ok_or_else(|| Error::MissingTensor {
            name: spec.name.clone(),
        })?;
        if info.dtype != Dtype::F32 {
            return Err(Error::DtypeMismatch {
                name: spec.name,
                got: format!("{}", info.dtype),
            });
        }
        if info.shape != spec.shape {
            return Err(Error::ShapeMismatch {
                name: spec.name,
                expected: spec.shape,
                got: info.shape.clone(),
            });
        }
        let (start, end) = info.data_offsets;
        let bytes = data
            .get(start..end)
            .ok_or_else(|| container(format!("tensor `{}` lies outside the file", spec.name)))?;
        let values: Vec<f32> = bytes
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        if let Some(index) = values.iter().position(|v| !v.is_finite()) {
            return Err(Error::NonFinite {
                name: spec.name,
                index,
            });
        }
        out.insert(spec.name, values);
    }
    if let Some(extra) = meta
        .offset_keys()
        .into_iter()
        .find(|n| !out.contains_key(n))
    {
        return Err(Error::UnexpectedTensor { name: extra });
    }
    Ok(Tensors(out))
}

impl Model {
    /// Parse and validate a whole model file (see `docs/model-format.md`).
    pub fn from_safetensors(bytes: &[u8]) -> Result<Model, Error> {
        let (header_len, meta) = SafeTensors::read_metadata(bytes).map_err(container)?;
        // read_metadata checked that the header and the data exactly cover the buffer.
        let data = bytes
            .get(8 + header_len..)
            .ok_or_else(|| container("the header runs past the end of the file"))?;
        let config = read_config(&meta)?;
        let mut t = read_tensors(&meta, data, &config)?;
        let z = config.latent_dim;
        let image = match &config.image {
            Some(c) => Some(ImageEncoder::load(&mut t, c, z)?),
            None => None,
        };
        let trajectory = match &config.trajectory {
            Some(c) => {
                let w = Width {
                    d: c.size.d_model,
                    heads: c.size.heads,
                    ff: c.size.ff,
                };
                Some(TrajectoryWeights {
                    input: Linear::load(&mut t, "traj_enc.input", c.dim, c.size.d_model)?,
                    encoder: Encoder::load(&mut t, "traj_enc", w, c.size.enc_layers, z)?,
                    decoder: Decoder::load(
                        &mut t,
                        "traj_dec",
                        w,
                        (c.size.dec_layers, c.size.memory_tokens),
                        z,
                        c.dim,
                    )?,
                })
            }
            None => None,
        };
        let language = match &config.language {
            Some(c) => Some(Self::load_language(&mut t, c, z)?),
            None => None,
        };
        Ok(Model {
            config,
            fingerprint: fnv1a(bytes),
            image,
            trajectory,
            language,
        })
    }

    fn load_language(
        t: &mut Tensors,
        c: &LanguageConfig,
        z: usize,
    ) -> Result<LanguageWeights, Error> {
        let w = Width {
            d: c.size.d_model,
            heads: c.size.heads,
            ff: c.size.ff,
        };
        Ok(LanguageWeights {
            embed: t.take("lang_enc.embed.weight")?,
            encoder: Encoder::load(t, "lang_enc", w, c.size.enc_layers, z)?,
            decoder: Decoder::load(
                t,
                "lang_dec",
                w,
                (c.size.dec_layers, c.size.memory_tokens),
                z,
                c.vocab.len(),
            )?,
        })
    }

    /// Read and validate a model file from disk.
    #[cfg(feature = "std")]
    pub fn from_path(path: impl AsRef<std::path::Path>) -> Result<Model, Error> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|e| Error::Container {
            detail: format!("cannot read {}: {e}", path.display()),
        })?;
        Self::from_safetensors(&bytes)
    }

    pub fn config(&self) -> &ModelConfig {
        &self.config
    }

    /// A hash of the file this model was loaded from: equal files give equal fingerprints.
    pub fn fingerprint(&self) -> u64 {
        self.fingerprint
    }

    fn language_config(&self) -> Result<&LanguageConfig, Error> {
        self.config.language.as_ref().ok_or(Error::ModalityAbsent {
            modality: Modality::Language,
        })
    }

    /// Token ids of a whitespace-separated sentence (ASCII case ignored), `<pad>` after the words.
    ///
    /// Writes `out[..n]` = the words and zeroes the rest of `out`; returns `n`. Allocates nothing.
    pub fn tokenize(&self, text: &str, out: &mut [u32]) -> Result<usize, Error> {
        let lang = self.language_config()?;
        let n = text.split_ascii_whitespace().count();
        if n > lang.max_len {
            return Err(Error::InvalidInput {
                arg: "text",
                reason: "more words than the model's language max_len",
            });
        }
        if n > out.len() {
            return Err(Error::BufferTooSmall {
                arg: "out",
                needed: n,
                got: out.len(),
            });
        }
        // Check every word before writing: outputs change only on success.
        for (position, word) in text.split_ascii_whitespace().enumerate() {
            if word_id(lang, word).is_none() {
                return Err(Error::UnknownWord {
                    position,
                    word: WordBuf::new(word),
                });
            }
        }
        out.fill(0);
        for (o, word) in out.iter_mut().zip(text.split_ascii_whitespace()) {
            *o = word_id(lang, word).unwrap_or(0);
        }
        Ok(n)
    }

    /// The word of a token id (`<pad>` for 0), or None outside the vocabulary.
    pub fn word(&self, id: u32) -> Option<&str> {
        let lang = self.config.language.as_ref()?;
        lang.vocab.get(id as usize).map(String::as_str)
    }
}
