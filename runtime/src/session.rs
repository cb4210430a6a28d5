//! `Session`: every buffer the inference passes use, sized once from a model's config, and the
//! three calls (`generate`, `caption`, `encode`) that run without allocating.
//!
//! A session does not borrow its model: each call takes `&Model` and refuses any model whose
//! fingerprint differs from the one the session was sized for.

use alloc::vec;
use alloc::vec::Vec;

use crate::config::{Modality, ModelConfig};
use crate::forward::image::{self, ImageBuffers};
use crate::forward::transformer::{decoder_queries, TransformerBuffers};
use crate::forward::{language, trajectory};
use crate::kernels::positional::positional_encoding;
use crate::kernels::Isa;
use crate::mixing::{self, MAX_COMPONENTS, MAX_EXPERTS};
use crate::model::Model;
use crate::rng::Rng;
use crate::Error;

/// Options of [`Session::generate`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct GenerateOptions {
    /// `None` (default): decode the joint's point estimate (its most probable component mean;
    /// the posterior mean for mvae). `Some(seed)`: decode one seeded sample.
    pub sample_seed: Option<u64>,
    /// `Some`: decode the candidate latent under which the given instruction is most probable
    /// (see [`ScoredDraws`]); takes precedence over `sample_seed`. Needs an instruction.
    pub scored_draws: Option<ScoredDraws>,
}

/// Candidates for [`GenerateOptions::scored_draws`]: the mean of every component of the joint
/// that holds the image's expert (every component when no image is given), then `count` seeded
/// draws from those components, each scored by `log p(instruction | z)` under the language
/// decoder. This approximates decoding from `q(z | image) p(instruction | z)`: the image's
/// expert proposes where the objects are, the instruction chooses among its proposals. A
/// mixture's image expert (mmvae) knows no task; the point estimate then ignores the instruction.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ScoredDraws {
    /// At most [`ScoredDraws::MAX_COUNT`].
    pub count: u32,
    pub seed: u64,
}

impl ScoredDraws {
    /// `count` draws with `seed`, or none for a count of 0 (the C ABI's and the CLI's "off").
    pub fn of(count: u32, seed: u64) -> Option<Self> {
        (count > 0).then_some(ScoredDraws { count, seed })
    }

    /// The most draws a call takes (about 0.5 s of the paper's config on one core): a larger
    /// count is refused rather than left to run for hours.
    pub const MAX_COUNT: u32 = 1 << 16;
}

/// The modalities given to [`Session::encode`]; `None` = not given.
#[derive(Debug, Clone, Copy, Default)]
pub struct Inputs<'a> {
    /// `(size, size, channels)` u8 HWC.
    pub image: Option<&'a [u8]>,
    /// `(steps, dim)` values and the step count `steps` (1..=max_len).
    pub trajectory: Option<(&'a [f32], usize)>,
    /// Token ids: 1..=max_len words, optionally followed by `<pad>` (0) only.
    pub tokens: Option<&'a [u32]>,
}

/// Every buffer of the inference passes.
#[derive(Debug, Clone)]
pub struct Session {
    fingerprint: u64,
    latent: usize,
    seq: TransformerBuffers, // shared by the four transformer stacks
    image: Option<ImageBuffers>,
    pe_traj: Vec<f32>,                    // (T, d): trajectory positions
    pe_lang: Vec<f32>,                    // (L, dl): language positions
    queries_traj: Vec<f32>,               // (T, d): decoder_queries of pe_traj
    queries_lang: Vec<f32>,               // (L, dl): decoder_queries of pe_lang
    traj_norm: Vec<f32>,                  // (T, n): the normalised input trajectory
    logits: Vec<f32>,                     // (L, V)
    expert_mu: Vec<f32>,                  // (3, Z): one slot per modality, in their fixed order
    expert_logvar: Vec<f32>,              // (3, Z)
    comp_mu: Vec<f32>,                    // (7, Z): the joint's components
    comp_var: Vec<f32>,                   // (7, Z)
    comp_subset: [usize; MAX_COMPONENTS], // the experts of each component
    image_reads_trajectory: bool,         // film_trajectory (mixing::point_component)
    candidate: Vec<f32>,                  // (Z,): a scored draw
    z: Vec<f32>,                          // (Z,): the latent decoded
    z_var: Vec<f32>,                      // (Z,): the variance of the component decoded
}

/// Inputs checked against the model: lengths, ranges, finiteness.
struct Checked<'a> {
    image: Option<&'a [u8]>,
    trajectory: Option<(&'a [f32], usize)>,
    tokens: Option<(&'a [u32], usize)>, // (ids, words)
}

fn absent(modality: Modality) -> Error {
    Error::ModalityAbsent { modality }
}

fn check_image<'a>(cfg: &ModelConfig, image: &'a [u8]) -> Result<&'a [u8], Error> {
    let c = cfg.image.as_ref().ok_or(absent(Modality::Image))?;
    if image.len() != c.size * c.size * c.channels {
        return Err(Error::InvalidInput {
            arg: "image",
            reason: "needs size * size * channels bytes (HWC)",
        });
    }
    Ok(image)
}

fn check_trajectory<'a>(
    cfg: &ModelConfig,
    traj: &'a [f32],
    steps: usize,
) -> Result<(&'a [f32], usize), Error> {
    let c = cfg
        .trajectory
        .as_ref()
        .ok_or(absent(Modality::Trajectory))?;
    if steps == 0 || steps > c.max_len {
        return Err(Error::InvalidInput {
            arg: "steps",
            reason: "must be 1..=trajectory max_len",
        });
    }
    let values = traj.get(..steps * c.dim).ok_or(Error::BufferTooSmall {
        arg: "trajectory",
        needed: steps * c.dim,
        got: traj.len(),
    })?;
    if let Some(index) = values.iter().position(|v| !v.is_finite()) {
        return Err(Error::NonFiniteInput {
            arg: "trajectory",
            index,
        });
    }
    Ok((values, steps))
}

/// The number of words: ids before the first `<pad>`, all in the vocabulary.
fn check_tokens(cfg: &ModelConfig, tokens: &[u32]) -> Result<usize, Error> {
    let c = cfg.language.as_ref().ok_or(absent(Modality::Language))?;
    let bad = |reason| Error::InvalidInput {
        arg: "tokens",
        reason,
    };
    if tokens.len() > c.max_len {
        return Err(bad("more tokens than the language max_len"));
    }
    let words = tokens.iter().position(|&t| t == 0).unwrap_or(tokens.len());
    if words == 0 {
        return Err(bad("no word before the first <pad>"));
    }
    if tokens[..words].iter().any(|&t| t as usize >= c.vocab.len()) {
        return Err(bad("a token id is outside the vocabulary"));
    }
    if tokens[words..].iter().any(|&t| t != 0) {
        return Err(bad("a word follows <pad>"));
    }
    Ok(words)
}

fn check<'a>(cfg: &ModelConfig, inputs: &Inputs<'a>) -> Result<Checked<'a>, Error> {
    if inputs.image.is_none() && inputs.trajectory.is_none() && inputs.tokens.is_none() {
        return Err(Error::MissingInput { arg: "inputs" });
    }
    Ok(Checked {
        image: inputs.image.map(|i| check_image(cfg, i)).transpose()?,
        trajectory: inputs
            .trajectory
            .map(|(t, s)| check_trajectory(cfg, t, s))
            .transpose()?,
        tokens: inputs
            .tokens
            .map(|t| check_tokens(cfg, t).map(|w| (t, w)))
            .transpose()?,
    })
}

/// A slice for a modality: given when the model has it or when the caller passed one (an error).
fn given<T>(has: bool, s: &[T]) -> Option<&[T]> {
    (has || !s.is_empty()).then_some(s)
}

fn need_room(arg: &'static str, needed: usize, got: usize) -> Result<(), Error> {
    if got < needed {
        return Err(Error::BufferTooSmall { arg, needed, got });
    }
    Ok(())
}

impl Session {
    /// Size every buffer for `model`, on the widest instruction set this CPU has
    /// ([`Isa::detect`]). No later call allocates, on any thread.
    pub fn new(model: &Model) -> Result<Session, Error> {
        Session::with_isa(model, Isa::detect())
    }

    /// [`Session::new`] on the instruction set `isa` (every one gives the same bits; a test or
    /// a benchmark forces each: [`Isa::available`]).
    pub fn with_isa(model: &Model, isa: Isa) -> Result<Session, Error> {
        let cfg = model.config();
        let z = cfg.latent_dim;
        let (t, l) = (cfg.trajectory.as_ref(), cfg.language.as_ref());
        let rows = t.map_or(0, |c| c.max_len).max(l.map_or(0, |c| c.max_len));
        let d = t
            .map_or(0, |c| c.size.d_model)
            .max(l.map_or(0, |c| c.size.d_model));
        let ff = t.map_or(0, |c| c.size.ff).max(l.map_or(0, |c| c.size.ff));
        let memory = t
            .map_or(0, |c| c.size.memory_tokens)
            .max(l.map_or(0, |c| c.size.memory_tokens));
        let pe = |rows, d| {
            let mut p = vec![0.0; rows * d];
            positional_encoding(&mut p, rows, d);
            p
        };
        let mut s = Session {
            fingerprint: model.fingerprint(),
            latent: z,
            seq: TransformerBuffers::new(rows, d, ff, memory, isa),
            image: match (&cfg.image, &model.image) {
                (Some(c), Some(w)) => Some(ImageBuffers::new(c, w, isa)),
                _ => None,
            },
            pe_traj: t.map_or(Vec::new(), |c| pe(c.max_len, c.size.d_model)),
            pe_lang: l.map_or(Vec::new(), |c| pe(c.max_len, c.size.d_model)),
            queries_traj: t.map_or(Vec::new(), |c| vec![0.0; c.max_len * c.size.d_model]),
            queries_lang: l.map_or(Vec::new(), |c| vec![0.0; c.max_len * c.size.d_model]),
            traj_norm: vec![0.0; t.map_or(0, |c| c.max_len * c.dim)],
            logits: vec![0.0; l.map_or(0, |c| c.max_len * c.vocab.len())],
            expert_mu: vec![0.0; MAX_EXPERTS * z],
            expert_logvar: vec![0.0; MAX_EXPERTS * z],
            comp_mu: vec![0.0; MAX_COMPONENTS * z],
            comp_var: vec![0.0; MAX_COMPONENTS * z],
            comp_subset: [0; MAX_COMPONENTS],
            image_reads_trajectory: cfg.image.as_ref().is_some_and(|c| c.film_trajectory),
            candidate: vec![0.0; z],
            z: vec![0.0; z],
            z_var: vec![0.0; z],
        };
        if let (Some(c), Some(w)) = (t, &model.trajectory) {
            let rows = c.max_len;
            decoder_queries(
                &mut s.seq,
                &w.decoder,
                &s.pe_traj,
                rows,
                &mut s.queries_traj,
            );
        }
        if let (Some(c), Some(w)) = (l, &model.language) {
            let rows = c.max_len;
            decoder_queries(
                &mut s.seq,
                &w.decoder,
                &s.pe_lang,
                rows,
                &mut s.queries_lang,
            );
        }
        s.warm_up(model)?;
        Ok(s)
    }

    /// Run every pass once on neutral inputs (black image, resting trajectory, word 1).
    fn warm_up(&mut self, model: &Model) -> Result<(), Error> {
        let cfg = model.config();
        let image = cfg
            .image
            .as_ref()
            .map(|c| vec![0u8; c.size * c.size * c.channels]);
        let traj = cfg
            .trajectory
            .as_ref()
            .map(|c| (c.mean.repeat(c.max_len), c.max_len));
        let tokens = [1u32];
        let inputs = Inputs {
            image: image.as_deref(),
            trajectory: traj.as_ref().map(|(v, s)| (v.as_slice(), *s)),
            tokens: cfg.language.as_ref().map(|_| &tokens[..]),
        };
        let (mut mu, mut var) = (vec![0.0; self.latent], vec![0.0; self.latent]);
        self.encode(model, &inputs, &mut mu, &mut var)?;
        self.decode_all(model);
        Ok(())
    }

    fn decode_all(&mut self, model: &Model) {
        let cfg = model.config();
        if let (Some(c), Some(w)) = (&cfg.trajectory, &model.trajectory) {
            let mut out = vec![0.0; c.max_len * c.dim];
            trajectory::decode(&mut self.seq, w, c, &self.queries_traj, &self.z, &mut out);
        }
        if let (Some(c), Some(w)) = (&cfg.language, &model.language) {
            language::logits(
                &mut self.seq,
                w,
                c,
                &self.queries_lang,
                &self.z,
                &mut self.logits,
            );
        }
    }

    /// Bytes of every buffer this session holds.
    pub fn workspace_bytes(&self) -> usize {
        let floats = self.pe_traj.len()
            + self.pe_lang.len()
            + self.queries_traj.len()
            + self.queries_lang.len()
            + self.traj_norm.len()
            + self.logits.len()
            + self.expert_mu.len()
            + self.expert_logvar.len()
            + self.comp_mu.len()
            + self.comp_var.len()
            + self.candidate.len()
            + self.z.len()
            + self.z_var.len();
        4 * floats
            + core::mem::size_of_val(&self.comp_subset)
            + self.seq.bytes()
            + self.image.as_ref().map_or(0, ImageBuffers::bytes)
    }

    fn check_model(&self, model: &Model) -> Result<(), Error> {
        if model.fingerprint() != self.fingerprint {
            return Err(Error::ModelMismatch);
        }
        Ok(())
    }

    /// Encode every given modality into its expert slot; returns the joint's component count.
    fn posterior(&mut self, model: &Model, inputs: &Checked<'_>) -> usize {
        let cfg = model.config();
        let z = self.latent;
        let mut given = 0;
        let (mus, lvs) = (
            self.expert_mu.chunks_exact_mut(z),
            self.expert_logvar.chunks_exact_mut(z),
        );
        let mut slots = mus.zip(lvs);
        // slots 0, 1, 2 = image, trajectory, language
        let (img, traj, lang) = match (slots.next(), slots.next(), slots.next()) {
            (Some(a), Some(b), Some(c)) => (a, b, c),
            _ => return 0,
        };
        if let (Some((t, steps)), Some(c), Some(w)) =
            (inputs.trajectory, &cfg.trajectory, &model.trajectory)
        {
            let (pe, norm) = (&self.pe_traj, &mut self.traj_norm);
            trajectory::encode(&mut self.seq, w, c, pe, t, steps, norm, traj.0, traj.1);
            given |= 2;
        }
        if let (Some((ids, words)), Some(c), Some(w)) =
            (inputs.tokens, &cfg.language, &model.language)
        {
            language::encode(
                &mut self.seq,
                w,
                c,
                &self.pe_lang,
                ids,
                words,
                lang.0,
                lang.1,
            );
            given |= 4;
        }
        // after the words and the trajectory: a FiLM image encoder reads the language expert's
        // mean, or, without the words, the trajectory expert's (`film_trajectory`)
        if let (Some(px), Some(c), Some(w), Some(b)) =
            (inputs.image, &cfg.image, &model.image, &mut self.image)
        {
            let film = match (&w.film, &w.film_trajectory) {
                (Some(f), _) if given & 4 != 0 => Some((f, &*lang.0)),
                (_, Some(f)) if given & 6 == 2 => Some((f, &*traj.0)),
                _ => None,
            };
            image::encode(b, w, c, px, film, img.0, img.1);
            given |= 1;
        }
        mixing::components(
            &mut self.comp_mu,
            &mut self.comp_var,
            &mut self.comp_subset,
            &self.expert_mu,
            &self.expert_logvar,
            cfg.mixing,
            given,
            z,
        )
    }

    /// `self.z`, `self.z_var` = the point estimate's component (mean, variance,
    /// [`mixing::point_component`]), or a seeded draw from the joint in `self.z`.
    fn latent(&mut self, k: usize, seed: Option<u64>) {
        let z = self.latent;
        match seed {
            None => {
                let c = mixing::point_component(
                    &self.comp_mu,
                    &self.comp_var,
                    &self.comp_subset,
                    k,
                    self.image_reads_trajectory,
                    z,
                );
                self.z.copy_from_slice(&self.comp_mu[c * z..][..z]);
                self.z_var.copy_from_slice(&self.comp_var[c * z..][..z]);
            }
            Some(s) => mixing::sample(
                &mut self.z,
                &self.comp_mu,
                &self.comp_var,
                k,
                &mut Rng::new(s),
                z,
            ),
        }
    }

    /// `self.z`, `self.z_var` = the candidate under which instruction `ids` (its first `words`)
    /// is most probable (see [`ScoredDraws`]); the first candidate on a tie or when no score is
    /// a number.
    fn scored_latent(
        &mut self,
        model: &Model,
        k: usize,
        (ids, words): (&[u32], usize),
        image_given: bool,
        draws: &ScoredDraws,
    ) {
        let (Some(c), Some(w)) = (&model.config().language, &model.language) else {
            return;
        };
        let z = self.latent;
        let mut holders = [0usize; MAX_COMPONENTS];
        let mut n = 0;
        for (i, &subset) in self.comp_subset[..k].iter().enumerate() {
            // bit 0: the image's expert (slot 0 of `posterior`)
            if !image_given || subset & 1 != 0 {
                holders[n] = i;
                n += 1;
            }
        }
        let mut rng = Rng::new(draws.seed);
        let mut best = f32::NEG_INFINITY;
        for draw in 0..n + draws.count as usize {
            let comp = if draw < n {
                holders[draw]
            } else {
                holders[rng.below(n)]
            };
            let (mu, var) = (
                &self.comp_mu[comp * z..][..z],
                &self.comp_var[comp * z..][..z],
            );
            for ((x, &m), &v) in self.candidate.iter_mut().zip(mu).zip(var) {
                *x = if draw < n {
                    m
                } else {
                    m + libm::sqrtf(v) * rng.normal()
                };
            }
            let (queries, z_c) = (&self.queries_lang, &self.candidate);
            language::logits(&mut self.seq, w, c, queries, z_c, &mut self.logits);
            let score = language::log_likelihood(c, &self.logits, ids, words);
            // The first candidate is taken whatever its score, so a NaN score never leaves the
            // previous call's latent in place.
            if draw == 0 || score > best {
                best = score;
                self.z.copy_from_slice(&self.candidate);
                self.z_var.copy_from_slice(var);
            }
        }
    }

    /// Image (+ instruction tokens) -> trajectory `out (max_len, dim)` in world units.
    ///
    /// `image`: `(size, size, channels)` u8 HWC; `tokens`: the instruction (see [`Inputs`]).
    /// A modality the model lacks must be passed empty. Returns the steps written (max_len:
    /// the decoder always produces every step, its tail holding the last pose).
    pub fn generate(
        &mut self,
        model: &Model,
        image: &[u8],
        tokens: &[u32],
        out: &mut [f32],
        opts: &GenerateOptions,
    ) -> Result<usize, Error> {
        self.check_model(model)?;
        let cfg = model.config();
        let (Some(c), Some(w)) = (&cfg.trajectory, &model.trajectory) else {
            return Err(absent(Modality::Trajectory));
        };
        need_room("out", c.max_len * c.dim, out.len())?;
        let inputs = check(
            cfg,
            &Inputs {
                image: given(cfg.image.is_some(), image),
                trajectory: None,
                tokens: given(cfg.language.is_some(), tokens),
            },
        )?;
        let scored = match (&opts.scored_draws, inputs.tokens) {
            (Some(d), _) if d.count > ScoredDraws::MAX_COUNT => {
                return Err(Error::InvalidInput {
                    arg: "opts",
                    reason: "more scored draws than ScoredDraws::MAX_COUNT (65536)",
                })
            }
            (Some(_), None) => {
                return Err(Error::InvalidInput {
                    arg: "opts",
                    reason: "scored draws need an instruction",
                })
            }
            (Some(d), Some(tokens)) => Some((d, tokens)),
            (None, _) => None,
        };
        let k = self.posterior(model, &inputs);
        match scored {
            Some((draws, tokens)) => {
                self.scored_latent(model, k, tokens, inputs.image.is_some(), draws)
            }
            None => self.latent(k, opts.sample_seed),
        }
        trajectory::decode(&mut self.seq, w, c, &self.queries_traj, &self.z, out);
        Ok(c.max_len)
    }

    /// Trajectory (+ image) -> instruction: writes the word ids into `out_tokens[..n]` (the
    /// argmax per position up to the first `<pad>`), zeroes the rest, returns `n`.
    ///
    /// `out_tokens` must hold the language max_len ids; `image` is empty when the model has none.
    pub fn caption(
        &mut self,
        model: &Model,
        trajectory: &[f32],
        steps: usize,
        image: &[u8],
        out_tokens: &mut [u32],
    ) -> Result<usize, Error> {
        self.check_model(model)?;
        let cfg = model.config();
        let (Some(c), Some(w)) = (&cfg.language, &model.language) else {
            return Err(absent(Modality::Language));
        };
        need_room("out_tokens", c.max_len, out_tokens.len())?;
        let inputs = check(
            cfg,
            &Inputs {
                image: given(cfg.image.is_some(), image),
                trajectory: Some((trajectory, steps)),
                tokens: None,
            },
        )?;
        let k = self.posterior(model, &inputs);
        self.latent(k, None);
        out_tokens.fill(0);
        language::logits(
            &mut self.seq,
            w,
            c,
            &self.queries_lang,
            &self.z,
            &mut self.logits,
        );
        Ok(language::caption(c, &self.logits, out_tokens))
    }

    /// Any non-empty subset of modalities -> the joint's point estimate and its component's
    /// variance `(Z,)` (for mvae: the posterior mean and variance).
    pub fn encode(
        &mut self,
        model: &Model,
        inputs: &Inputs<'_>,
        mu: &mut [f32],
        var: &mut [f32],
    ) -> Result<(), Error> {
        self.check_model(model)?;
        let z = self.latent;
        need_room("mu", z, mu.len())?;
        need_room("var", z, var.len())?;
        let inputs = check(model.config(), inputs)?;
        let k = self.posterior(model, &inputs);
        self.latent(k, None);
        mu[..z].copy_from_slice(&self.z);
        var[..z].copy_from_slice(&self.z_var);
        Ok(())
    }
}
