//! The multimodal VAE: one encoder and decoder per modality, built from a VarBuilder whose paths
//! are the names of `mmvae_runtime::tensor_specs`, and the inference API (encode, generate,
//! caption) with the joint posterior of docs/model-format.md.

use std::path::Path;

use anyhow::{bail, Context};
use candle_core::{DType, Device, Tensor, D};
use candle_nn::VarBuilder;
use mmvae_runtime::{Mixing, Modality, ModelConfig};

use crate::grounding::{ObjectsHead, TargetHead};
use crate::image::{Film, ImageDecoder, ImageEncoder};
use crate::mixing::{mixture_mode, nonempty_subsets, product_of_experts, Gaussian};
use crate::sequence::{SeqDecoder, SeqEncoder};

/// What a forward pass is given; a present field is a present modality.
#[derive(Default, Clone, Copy)]
pub struct Inputs<'a> {
    /// u8 RGB HWC (b, s, s, 3).
    pub images: Option<&'a Tensor>,
    /// Normalised steps (b, T, dim) and their true lengths.
    pub traj: Option<(&'a Tensor, &'a [usize])>,
    /// Token ids u32 (b, L) and the words per sentence.
    pub tokens: Option<(&'a Tensor, &'a [usize])>,
    /// A FiLM image encoder's rows in training (None: every row reads the words when they are
    /// given, else with `film_trajectory` the trajectory).
    pub film_rows: Option<&'a FilmRows>,
}

/// Training's FiLM choices: the rows (b, 1) of 1 or 0 whose image expert reads the words (the
/// others read nothing, as image-only calls and captioning without `film_trajectory` use it),
/// and whether to make the captioning expert beside it (`film_trajectory`, the trajectory
/// given: the image FiLMed by the trajectory on every row, `MultimodalVae::experts_and_captioning`).
pub struct FilmRows {
    pub words: Option<Tensor>,
    pub captioning: bool,
}

/// Unimodal posteriors, in the fixed modality order.
pub type Experts = Vec<(Modality, Gaussian)>;

pub struct MultimodalVae {
    pub cfg: ModelConfig,
    img: Option<(ImageEncoder, ImageDecoder)>,
    traj: Option<(SeqEncoder, SeqDecoder)>,
    lang: Option<(SeqEncoder, SeqDecoder)>,
    traj_mean: Option<Tensor>, // (1, 1, dim)
    traj_std: Option<Tensor>,  // (1, 1, dim)
    /// Training only: the grounding head (`grounding`), whose variables are not the model's
    /// (`train::Trainer` builds it from a VarMap of its own); None in a loaded model file.
    pub target_head: Option<TargetHead>,
    /// Training only: the objects head (`grounding`), as `target_head`.
    pub objects_head: Option<ObjectsHead>,
    device: Device,
}

impl MultimodalVae {
    /// Build (or, from a VarMap, create) every block; `cfg` must be valid. Variables that a
    /// VarMap creates get candle's unseeded initial values: `train::Trainer::new` overwrites them
    /// with `init::seeded_init`.
    pub fn new(cfg: &ModelConfig, vb: VarBuilder) -> candle_core::Result<Self> {
        let z = cfg.latent_dim;
        let img = cfg
            .image
            .as_ref()
            .map(|c| {
                Ok::<_, candle_core::Error>((
                    ImageEncoder::load(c, z, vb.pp("img_enc"))?,
                    ImageDecoder::load(c, z, vb.pp("img_dec"))?,
                ))
            })
            .transpose()?;
        let traj = cfg
            .trajectory
            .as_ref()
            .map(|c| {
                Ok::<_, candle_core::Error>((
                    SeqEncoder::load((c.max_len, c.size), c.dim, None, z, vb.pp("traj_enc"))?,
                    SeqDecoder::load((c.max_len, c.size), c.dim, z, vb.pp("traj_dec"))?,
                ))
            })
            .transpose()?;
        let lang = cfg
            .language
            .as_ref()
            .map(|c| {
                let v = c.vocab.len();
                Ok::<_, candle_core::Error>((
                    SeqEncoder::load((c.max_len, c.size), 0, Some(v), z, vb.pp("lang_enc"))?,
                    SeqDecoder::load((c.max_len, c.size), v, z, vb.pp("lang_dec"))?,
                ))
            })
            .transpose()?;
        let dev = vb.device().clone();
        let stat = |v: &[f32]| Tensor::from_slice(v, (1, 1, v.len()), &dev);
        Ok(Self {
            traj_mean: cfg.trajectory.as_ref().map(|c| stat(&c.mean)).transpose()?,
            traj_std: cfg.trajectory.as_ref().map(|c| stat(&c.std)).transpose()?,
            cfg: cfg.clone(),
            img,
            traj,
            lang,
            target_head: None,
            objects_head: None,
            device: dev,
        })
    }

    /// Load an exported model file (docs/model-format.md) onto the CPU.
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        Self::load_on(path, &Device::Cpu)
    }

    pub fn load_on(path: &Path, device: &Device) -> anyhow::Result<Self> {
        let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
        let cfg = crate::export::check_model_file(&bytes)
            .with_context(|| format!("model file {}", path.display()))?;
        let vb = VarBuilder::from_buffered_safetensors(bytes, DType::F32, device)?;
        Ok(Self::new(&cfg, vb)?)
    }

    pub fn device(&self) -> &Device {
        &self.device
    }

    /// Raw trajectories in metres (b, T, dim) -> what the model sees.
    pub fn normalise(&self, traj: &Tensor) -> anyhow::Result<Tensor> {
        let (Some(m), Some(s)) = (&self.traj_mean, &self.traj_std) else {
            bail!("this model has no trajectory modality");
        };
        Ok(traj.broadcast_sub(m)?.broadcast_div(s)?)
    }

    /// What the trajectory decoder gives (b, T, dim) -> metres.
    pub fn denormalise(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        match (&self.traj_mean, &self.traj_std) {
            (Some(m), Some(s)) => x.broadcast_mul(s)?.broadcast_add(m),
            _ => Ok(x.clone()),
        }
    }

    /// The unimodal posteriors of the given modalities, in the fixed modality order.
    pub fn experts(&self, x: &Inputs) -> anyhow::Result<Experts> {
        Ok(self.experts_and_captioning(x)?.0)
    }

    /// `experts`, and where `x.film_rows` asks for it the captioning expert `q(z | image,
    /// trajectory)` from the same convolutions.
    pub fn experts_and_captioning(
        &self,
        x: &Inputs,
    ) -> anyhow::Result<(Experts, Option<Gaussian>)> {
        let mut out = Vec::with_capacity(3);
        let mut captioning = None;
        // the sequences first: a FiLM image encoder reads their experts' means
        let sequence = |stack: &Option<(SeqEncoder, SeqDecoder)>,
                        given: Option<(&Tensor, &[usize])>,
                        name: &str| {
            given
                .map(|(t, len)| {
                    let (enc, _) = stack
                        .as_ref()
                        .with_context(|| format!("this model has no {name}"))?;
                    anyhow::Ok(enc.forward(t, len)?)
                })
                .transpose()
        };
        let lang = sequence(&self.lang, x.tokens, "language")?;
        let traj = sequence(&self.traj, x.traj, "trajectory")?;
        if let Some(images) = x.images {
            let (enc, _) = self
                .img
                .as_ref()
                .context("this model has no image modality")?;
            let (words, traj) = (lang.as_ref().map(|q| &q.mu), traj.as_ref().map(|q| &q.mu));
            let film = match x.film_rows {
                Some(rows) => Film {
                    words: words.zip(rows.words.as_ref().map(Some)),
                    trajectory: None,
                },
                // as the runtime: the words when given, else the trajectory
                None => Film {
                    words: words.map(|m| (m, None)),
                    trajectory: traj.filter(|_| words.is_none()),
                },
            };
            let by = traj.filter(|_| x.film_rows.is_some_and(|r| r.captioning));
            let image = match by {
                Some(t) => {
                    let (q, c) = enc.forward_with_captioning(images, &film, t)?;
                    captioning = Some(c);
                    q
                }
                None => enc.forward(images, &film)?,
            };
            out.push((Modality::Image, image));
        }
        if let Some(q) = traj {
            out.push((Modality::Trajectory, q));
        }
        if let Some(q) = lang {
            out.push((Modality::Language, q));
        }
        if out.is_empty() {
            bail!("no modality given to encode");
        }
        Ok((out, captioning))
    }

    /// The joint posterior's point estimate and its variance: the PoE's, or the mixture's most
    /// probable component's.
    pub fn joint(&self, experts: &[Gaussian]) -> candle_core::Result<(Tensor, Tensor)> {
        match self.cfg.mixing {
            Mixing::Mvae => {
                let refs: Vec<&Gaussian> = experts.iter().collect();
                let q = product_of_experts(&refs, true)?;
                Ok((q.mu.clone(), q.var()?))
            }
            Mixing::Mmvae => mixture_mode(experts),
            Mixing::Mopoe => {
                let comps = nonempty_subsets(experts.len())
                    .iter()
                    .map(|s| {
                        product_of_experts(
                            &s.iter().map(|&i| &experts[i]).collect::<Vec<_>>(),
                            false,
                        )
                    })
                    .collect::<candle_core::Result<Vec<_>>>()?;
                mixture_mode(&comps)
            }
        }
    }

    /// (mean, var) of the joint posterior of any subset of modalities; trajectories in metres.
    pub fn encode(
        &self,
        images: Option<&Tensor>,
        traj: Option<(&Tensor, &[usize])>,
        tokens: Option<(&Tensor, &[usize])>,
    ) -> anyhow::Result<(Tensor, Tensor)> {
        let norm = traj.map(|(t, _)| self.normalise(t)).transpose()?;
        let inputs = Inputs {
            images,
            traj: norm.as_ref().zip(traj.map(|(_, l)| l)),
            tokens,
            film_rows: None,
        };
        let experts = self.experts(&inputs)?;
        let reads_traj = self.cfg.image.as_ref().is_some_and(|c| c.film_trajectory);
        if let (true, [(Modality::Image, image), (Modality::Trajectory, traj)]) =
            (reads_traj, experts.as_slice())
        {
            return Ok(self.captioning_point(image, traj)?);
        }
        let experts: Vec<Gaussian> = experts.into_iter().map(|(_, g)| g).collect();
        Ok(self.joint(&experts)?)
    }

    /// The point estimate and its variance of image + trajectory, `image` the expert that has
    /// read the trajectory (`film_trajectory`): the PoE's, and for a mixture that expert alone,
    /// as the runtime's `mixing::point_component`.
    pub fn captioning_point(
        &self,
        image: &Gaussian,
        traj: &Gaussian,
    ) -> candle_core::Result<(Tensor, Tensor)> {
        match self.cfg.mixing {
            Mixing::Mvae => self.joint(&[image.clone(), traj.clone()]),
            Mixing::Mmvae | Mixing::Mopoe => {
                let q = product_of_experts(&[image], false)?;
                Ok((q.mu.clone(), q.var()?))
            }
        }
    }

    /// Normalised trajectory (b, T, dim) from z.
    pub fn decode_trajectory(&self, z: &Tensor) -> anyhow::Result<Tensor> {
        let (_, dec) = self.traj.as_ref().context("this model has no trajectory")?;
        Ok(dec.forward(z)?)
    }

    /// Image means in [0, 1], CHW (b, 3, s, s), from z.
    pub fn decode_image(&self, z: &Tensor) -> anyhow::Result<Tensor> {
        let (_, dec) = self
            .img
            .as_ref()
            .context("this model has no image modality")?;
        Ok(dec.forward(z)?)
    }

    /// Token logits (b, L, V) from z.
    pub fn decode_language(&self, z: &Tensor) -> anyhow::Result<Tensor> {
        let (_, dec) = self.lang.as_ref().context("this model has no language")?;
        Ok(dec.forward(z)?)
    }

    /// Image (+ instruction) -> trajectory in metres (b, T, dim), from the posterior mean.
    /// `tokens` is None for a model without language.
    pub fn generate(
        &self,
        images: &Tensor,
        tokens: Option<&Tensor>,
        token_lengths: &[usize],
    ) -> anyhow::Result<Tensor> {
        let (mean, _) = self.encode(Some(images), None, tokens.map(|t| (t, token_lengths)))?;
        Ok(self.denormalise(&self.decode_trajectory(&mean)?)?)
    }

    /// Trajectory (metres) + image -> instruction tokens (b, L) u32: the argmax per position,
    /// every position after the first `<pad>` set to `<pad>`.
    pub fn caption(
        &self,
        traj: &Tensor,
        traj_lengths: &[usize],
        images: &Tensor,
    ) -> anyhow::Result<Tensor> {
        let (mean, _) = self.encode(Some(images), Some((traj, traj_lengths)), None)?;
        let ids = self.decode_language(&mean)?.argmax(D::Minus1)?;
        let mut rows = ids.to_dtype(DType::U32)?.to_vec2::<u32>()?;
        for row in &mut rows {
            if let Some(end) = row.iter().position(|&t| t == 0) {
                row[end..].fill(0);
            }
        }
        let (b, l) = ids.dims2()?;
        Ok(Tensor::from_vec(rows.concat(), (b, l), &self.device)?)
    }
}
