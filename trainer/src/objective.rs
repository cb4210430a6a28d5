//! The training objectives of the three mixing methods, from one batch to gradients:
//! MVAE subset ELBOs over PoE posteriors, MMVAE IWAE / DReG over K samples per expert, and the
//! MoPoE ELBO with real mixture sampling. Reconstruction losses come from `loss`.

use anyhow::Context;
use candle_core::backprop::GradStore;
use candle_core::{Tensor, Var};
use mmvae_runtime::{Mixing, Modality};
use serde::{Deserialize, Serialize};

use crate::data::Batch;
use crate::fused::gaussian_nll::gaussian_nll;
use crate::image::to_chw_unit;
use crate::loss::{token_ce, Recon};
use crate::mixing::{log_standard_normal, nonempty_subsets, product_of_experts, Gaussian};
use crate::model::{FilmRows, Inputs, MultimodalVae};
use crate::noise::Noise;

/// Which subset ELBOs MVAE trains.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MvaeSubsets {
    /// Wu & Goodman 2018: the joint ELBO plus one ELBO per single modality.
    Original,
    /// Every non-empty subset (the authors' code).
    All,
}

/// MMVAE's importance-weighted objective.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MmvaeObjective {
    Iwae,
    /// Doubly reparameterised gradients (Tucker et al. 2019).
    Dreg,
}

/// The options of the objectives.
#[derive(Debug, Clone, Copy)]
pub struct ObjectiveConfig {
    pub recon: Recon,
    /// Weight of the KL term (MVAE, MoPoE); in MMVAE's log-weights, of `log p(z) - log q(z)`.
    pub beta: f64,
    pub mvae_subsets: MvaeSubsets,
    /// MVAE: every subset reconstructs every modality, so the image-only posterior is trained
    /// to generate the trajectory, the path the robot uses.
    pub mvae_cross: bool,
    /// Scale the image's log-likelihood by (trajectory values / image values) per sample.
    pub rescale_image: bool,
    /// Squared penalty on encoder log-variances above this value.
    pub logvar_ceiling: Option<f64>,
    /// Weight of `test_path_nll` in the loss (0: not computed).
    pub test_path_weight: f64,
    /// Weight of `caption_path_nll` in the loss (0: not computed).
    pub caption_path_weight: f64,
    /// Weight of `target_position_nll`, the grounding head's squared error (0: not computed).
    pub target_position_weight: f64,
    /// Weight of `object_positions_nll`, the objects head's masked squared error (0: none).
    pub object_positions_weight: f64,
    /// Weight of `grasp_error`, the test-time path's squared distance in cm² at the grasp steps
    /// (0: none).
    pub grasp_weight: f64,
    /// Weight of `end_error`, the test-time path's squared distance in cm² at the last step
    /// (0: none).
    pub end_weight: f64,
    /// Share of rows whose FiLM image expert does not see the words (`film_rows`).
    pub film_dropout: f64,
    pub mmvae_objective: MmvaeObjective,
    /// Importance samples per expert (MMVAE).
    pub k: usize,
}

/// One evaluated objective: the scalar to minimise and the named parts (batch means).
pub struct Evaluated {
    pub loss: Tensor,
    pub parts: Vec<(&'static str, Tensor)>,
    /// DReG's second pass: the decoder input leaf, the detached weights per row and the
    /// reparameterised samples that carry the encoder gradient.
    dreg: Option<(Var, Tensor, Tensor)>,
}

impl Evaluated {
    /// Gradients of the objective with respect to every variable it depends on.
    pub fn gradients(&self) -> anyhow::Result<GradStore> {
        let mut grads = self.loss.backward()?;
        if let Some((leaf, weights, z)) = &self.dreg {
            // g = dL/dz already holds one factor w~; the encoder path needs (1 - beta) w~ + beta
            // w~^2 (DReG, `dreg_surrogate`).
            let g = grads
                .get(leaf.as_tensor())
                .context("DReG: the decoders did not reach the latent sample")?
                .detach();
            let surrogate = (g.broadcast_mul(weights)? * z)?.sum_all()?;
            grads.extend(surrogate.backward()?)?;
        }
        Ok(grads)
    }
}

/// Per-row reconstruction loss of modality `m` from latents `z` (reps * b, Z), scored against
/// the batch's targets (b rows, never repeated); with the sigma-VAE loss the rows form `groups`
/// consecutive blocks, each its own batch with its own sigma.
pub fn recon_nll(
    model: &MultimodalVae,
    m: Modality,
    z: &Tensor,
    batch: &Batch,
    groups: usize,
    kind: Recon,
) -> anyhow::Result<Tensor> {
    let shard = batch.shard.as_ref();
    Ok(match m {
        Modality::Image => {
            let target = to_chw_unit(batch.images.as_ref().context("batch has no images")?)?;
            gaussian_nll(&target, &model.decode_image(z)?, kind, groups, shard)?
        }
        Modality::Trajectory => {
            let target = batch.traj.as_ref().context("batch has no trajectories")?;
            gaussian_nll(target, &model.decode_trajectory(z)?, kind, groups, shard)?
        }
        Modality::Language => {
            let tokens = batch.tokens.as_ref().context("batch has no tokens")?;
            let reps = z.dim(0)? / batch.len().max(1);
            let lengths: Vec<usize> = batch.tok_len.repeat(reps);
            let rep = tokens.unsqueeze(0)?.repeat((reps, 1, 1))?.flatten_to(1)?;
            token_ce(&model.decode_language(z)?, &rep, &lengths)?
        }
    })
}

/// The weight of modality `m`'s log-likelihood in the objective. With `rescale_image` the image
/// counts as much as a trajectory (MMVAE's code rescales its image likelihood to the sentence's
/// size the same way): under the sigma-VAE loss its 12,288 values otherwise outweigh the 32-200
/// trajectory values so far that the latent serves the pixels, not the robot.
pub fn recon_weight(model: &MultimodalVae, m: Modality, cfg: &ObjectiveConfig) -> f64 {
    match (&model.cfg.image, &model.cfg.trajectory) {
        (Some(i), Some(t)) if cfg.rescale_image && m == Modality::Image => {
            (t.max_len * t.dim) as f64 / (i.channels * i.size * i.size) as f64
        }
        _ => 1.0,
    }
}

fn part_name(m: Modality) -> &'static str {
    match m {
        Modality::Image => "image",
        Modality::Trajectory => "trajectory",
        Modality::Language => "language",
    }
}

/// Evaluate the configured objective of `model.cfg.mixing` on a batch.
pub fn evaluate(
    model: &MultimodalVae,
    batch: &Batch,
    cfg: &ObjectiveConfig,
    noise: &mut Noise,
) -> anyhow::Result<Evaluated> {
    let rows = film_rows(model, batch, cfg, noise)?;
    let (experts, captioning) = model.experts_and_captioning(&Inputs {
        film_rows: rows.as_ref(),
        ..batch.inputs()
    })?;
    let mut e = match model.cfg.mixing {
        Mixing::Mvae => mvae(model, batch, cfg, &experts, noise),
        Mixing::Mopoe => mopoe(model, batch, cfg, &experts, noise),
        Mixing::Mmvae => mmvae(model, batch, cfg, &experts, noise),
    }?;
    if let Some(ceiling) = cfg.logvar_ceiling {
        let excess = logvar_excess(&experts, ceiling)?;
        e.loss = (&e.loss + &excess)?;
        e.parts.push(("logvar_excess", excess));
    }
    let test_path = (cfg.test_path_weight > 0.0 || cfg.grasp_weight > 0.0 || cfg.end_weight > 0.0)
        .then(|| test_path_trajectory(model, &experts))
        .transpose()?;
    if cfg.test_path_weight > 0.0 {
        let pred = test_path.as_ref().context("decoded above")?;
        let rows = test_path_nll(pred, batch, cfg.recon)?;
        let mean = rows.mean_all()?;
        e.loss = (&e.loss + (&mean * cfg.test_path_weight)?)?;
        e.parts.push(("test_path", mean));
    }
    if cfg.caption_path_weight > 0.0 {
        let rows = caption_path_nll(model, batch, &experts, captioning.as_ref())?;
        let mean = rows.mean_all()?;
        e.loss = (&e.loss + (&mean * cfg.caption_path_weight)?)?;
        e.parts.push(("caption_path", mean));
    }
    if cfg.target_position_weight > 0.0 {
        let err = target_position_nll(model, batch, &experts)?;
        e.loss = (&e.loss + (&err * cfg.target_position_weight)?)?;
        e.parts.push(("target_position", err));
    }
    if cfg.object_positions_weight > 0.0 {
        let err = object_positions_nll(model, batch, &experts)?;
        e.loss = (&e.loss + (&err * cfg.object_positions_weight)?)?;
        e.parts.push(("object_positions", err));
    }
    if cfg.grasp_weight > 0.0 {
        let err = grasp_error(model, test_path.as_ref().context("decoded above")?, batch)?;
        e.loss = (&e.loss + (&err * cfg.grasp_weight)?)?;
        e.parts.push(("grasp", err));
    }
    if cfg.end_weight > 0.0 {
        let err = end_error(model, test_path.as_ref().context("decoded above")?, batch)?;
        e.loss = (&e.loss + (&err * cfg.end_weight)?)?;
        e.parts.push(("end", err));
    }
    Ok(e)
}

/// For a FiLM image encoder: a seeded `film_dropout` share of rows whose image expert does not
/// read the words (one draw per row), and with `film_trajectory` and the trajectory given, the
/// captioning expert asked for. None without either, so no draw is taken and other models'
/// noise streams are as before.
fn film_rows(
    model: &MultimodalVae,
    batch: &Batch,
    cfg: &ObjectiveConfig,
    noise: &mut Noise,
) -> anyhow::Result<Option<FilmRows>> {
    let Some((images, c)) = batch.images.as_ref().zip(model.cfg.image.as_ref()) else {
        return Ok(None);
    };
    let (words, captioning) = (
        c.film && batch.tokens.is_some(),
        c.film_trajectory && batch.traj.is_some(),
    );
    if !(words || captioning) {
        return Ok(None);
    }
    let b = images.dim(0)?;
    let words = words
        .then(|| {
            let d = cfg.film_dropout as f32;
            let v: Vec<f32> = (0..b)
                .map(|_| f32::from(u8::from(noise.uniform(0.0, 1.0) >= d)))
                .collect();
            Tensor::from_vec(v, (b, 1), model.device())
        })
        .transpose()?;
    Ok(Some(FilmRows { words, captioning }))
}

/// Batch mean of the masked squared error (normalised units) between every present object's
/// x, y by kind and what the objects head (`grounding::ObjectsHead`) reads linearly from the
/// image expert's mean: the image encoder is asked directly to localise the objects and bind
/// each to its kind, which the VAE's terms ask only through decoders that start by ignoring it.
pub fn object_positions_nll(
    model: &MultimodalVae,
    batch: &Batch,
    experts: &[(Modality, Gaussian)],
) -> anyhow::Result<Tensor> {
    let head = model
        .objects_head
        .as_ref()
        .context("object_positions_weight needs the objects head (train::Trainer builds it)")?;
    let (target, mask) = batch
        .objects_xy
        .as_ref()
        .context("batch has no object positions")?;
    let (_, image) = experts
        .iter()
        .find(|(m, _)| *m == Modality::Image)
        .context("object_positions_weight needs the image modality")?;
    let pred = head.forward(&image.mu)?;
    Ok(crate::grounding::masked_position_loss(&pred, target, mask)?)
}

/// The point estimate of every expert but `left_out`'s (`MultimodalVae::joint`): what
/// generation decodes without the trajectory, and captioning without the words.
fn point_estimate(
    model: &MultimodalVae,
    experts: &[(Modality, Gaussian)],
    left_out: Modality,
) -> anyhow::Result<Tensor> {
    let given: Vec<Gaussian> = experts
        .iter()
        .filter(|(m, _)| *m != left_out)
        .map(|(_, q)| q.clone())
        .collect();
    anyhow::ensure!(
        !given.is_empty(),
        "the {} path needs a modality besides the {}",
        if left_out == Modality::Language {
            "captioning"
        } else {
            "test-time"
        },
        part_name(left_out)
    );
    Ok(model.joint(&given)?.0)
}

/// The point estimate that generation decodes: every expert but the trajectory's.
fn test_time_latent(
    model: &MultimodalVae,
    experts: &[(Modality, Gaussian)],
) -> anyhow::Result<Tensor> {
    point_estimate(model, experts, Modality::Trajectory)
}

/// Per-row cross-entropy (b,) of the instruction decoded from the point estimate that
/// captioning decodes (image + trajectory, no draw): the captioning path's own term, as
/// `test_path_nll` is generation's. Every subset ELBO decodes the words from draws, where the
/// few image dimensions that tell the named object from a distractor drown in the noise.
/// With `captioning`, the expert that has read the trajectory (`film_trajectory`), the point
/// estimate is `MultimodalVae::captioning_point`'s, as captioning decodes it.
pub fn caption_path_nll(
    model: &MultimodalVae,
    batch: &Batch,
    experts: &[(Modality, Gaussian)],
    captioning: Option<&Gaussian>,
) -> anyhow::Result<Tensor> {
    let mean = match captioning {
        Some(image) => {
            let (_, traj) = experts
                .iter()
                .find(|(m, _)| *m == Modality::Trajectory)
                .context("the captioning expert needs the trajectory")?;
            model.captioning_point(image, traj)?.0
        }
        None => point_estimate(model, experts, Modality::Language)?,
    };
    let tokens = batch.tokens.as_ref().context("batch has no tokens")?;
    Ok(token_ce(
        &model.decode_language(&mean)?,
        tokens,
        &batch.tok_len,
    )?)
}

/// Batch mean of the squared distance (normalised units) between the named object's x, y and
/// what the grounding head (`grounding::TargetHead`) reads from the test-time latent of image
/// (+ instruction): a supervised signal that this latent must say where the named object is.
pub fn target_position_nll(
    model: &MultimodalVae,
    batch: &Batch,
    experts: &[(Modality, Gaussian)],
) -> anyhow::Result<Tensor> {
    let head = model
        .target_head
        .as_ref()
        .context("target_position_weight needs the grounding head (train::Trainer builds it)")?;
    let target = batch
        .target_xy
        .as_ref()
        .context("batch has no target positions")?;
    let pred = head.forward(&test_time_latent(model, experts)?)?;
    Ok(crate::grounding::target_position_loss(&pred, target)?)
}

/// The trajectory (b, T, dim) decoded from the point estimate that generation decodes
/// (`MultimodalVae::joint` of every expert but the trajectory's), not a draw.
pub fn test_path_trajectory(
    model: &MultimodalVae,
    experts: &[(Modality, Gaussian)],
) -> anyhow::Result<Tensor> {
    model.decode_trajectory(&test_time_latent(model, experts)?)
}

/// Per-row trajectory reconstruction loss (b,) of the test-time path's trajectory `pred`
/// (`test_path_trajectory`): every subset ELBO decodes draws, and with distractors a draw's
/// noise hides the image's few useful dimensions for longer than the budget lasts, while the
/// mean path learns them (docs/training.md, `test_path_weight`).
pub fn test_path_nll(pred: &Tensor, batch: &Batch, kind: Recon) -> anyhow::Result<Tensor> {
    let target = batch.traj.as_ref().context("batch has no trajectories")?;
    Ok(gaussian_nll(target, pred, kind, 1, batch.shard.as_ref())?)
}

/// Per row and step (b, t), the squared distance in cm² between the test-time path's position
/// (`pred`, normalised) and the demonstration's. In centimetres, not in the normalised units of
/// the trajectory terms: those weigh an axis by one over its spread, so the axis with the
/// largest spread on the table weighs least, though a few millimetres count as much there.
fn squared_offset_cm(
    model: &MultimodalVae,
    pred: &Tensor,
    batch: &Batch,
) -> anyhow::Result<Tensor> {
    let target = batch
        .traj_raw
        .as_ref()
        .context("batch has no trajectories")?;
    let off_m = (model.denormalise(pred)? - target)?.narrow(2, 0, 3)?;
    Ok((off_m * 100.0)?.sqr()?.sum(2)?)
}

/// Batch mean over rows of `squared_offset_cm` summed over the grasp steps (`Batch::grasp`):
/// across the finger pads, a few millimetres off a round object's centre can slip the grasp
/// (docs/sim.md; docs/training.md, `grasp_weight`).
pub fn grasp_error(model: &MultimodalVae, pred: &Tensor, batch: &Batch) -> anyhow::Result<Tensor> {
    let mask = batch.grasp.as_ref().context("batch has no grasp steps")?;
    Ok((squared_offset_cm(model, pred, batch)? * mask)?
        .sum(1)?
        .mean_all()?)
}

/// Batch mean over rows of `squared_offset_cm` at the last step: the decoder always produces
/// `max_len` steps and a demonstration is padded with its own last one, so this is where the
/// executed trajectory ends and a moved object is left; the authors' code asks a move to end
/// more than 20 cm to the side of an expert's 22 (docs/training.md, `end_weight`).
pub fn end_error(model: &MultimodalVae, pred: &Tensor, batch: &Batch) -> anyhow::Result<Tensor> {
    let per_step = squared_offset_cm(model, pred, batch)?;
    let last = per_step
        .dim(1)?
        .checked_sub(1)
        .context("a trajectory of no steps")?;
    Ok(per_step.narrow(1, last, 1)?.mean_all()?)
}

/// Batch mean over rows of sum over experts and latent dimensions of relu(logvar - ceiling)^2.
pub fn logvar_excess(
    experts: &[(Modality, Gaussian)],
    ceiling: f64,
) -> candle_core::Result<Tensor> {
    let per_expert = experts
        .iter()
        .map(|(_, q)| {
            (q.logvar.clone() - ceiling)?
                .relu()?
                .sqr()?
                .sum(1)?
                .mean_all()
        })
        .collect::<candle_core::Result<Vec<_>>>()?;
    Tensor::stack(&per_expert, 0)?.sum_all()
}

/// Sum over the configured subsets S of ELBO(S) = recon of S's modalities (every modality with
/// `mvae_cross`) under z ~ PoE(S, prior) + beta * KL. Each modality's decoder runs once on the
/// latents of every subset it is reconstructed from.
fn mvae(
    model: &MultimodalVae,
    batch: &Batch,
    cfg: &ObjectiveConfig,
    experts: &[(Modality, Gaussian)],
    noise: &mut Noise,
) -> anyhow::Result<Evaluated> {
    let n = experts.len();
    let subsets: Vec<Vec<usize>> = match cfg.mvae_subsets {
        MvaeSubsets::All => nonempty_subsets(n),
        MvaeSubsets::Original => std::iter::once((0..n).collect())
            .chain((0..n).map(|i| vec![i]))
            .collect(),
    };
    let (b, zdim) = experts[0].1.mu.dims2()?;
    let dev = model.device();
    let mut zs = Vec::with_capacity(subsets.len());
    let mut kl = Tensor::zeros(b, candle_core::DType::F32, dev)?;
    for s in &subsets {
        let q = product_of_experts(&s.iter().map(|&i| &experts[i].1).collect::<Vec<_>>(), true)?;
        zs.push(q.sample(&noise.normal((b, zdim), dev)?)?);
        kl = (kl + q.kl_to_standard()?)?;
    }
    let mut total = (&kl * cfg.beta)?;
    let mut parts = Vec::with_capacity(n + 1);
    for (i, (m, _)) in experts.iter().enumerate() {
        let holding: Vec<usize> = (0..subsets.len())
            .filter(|&k| cfg.mvae_cross || subsets[k].contains(&i))
            .collect();
        let z = Tensor::cat(&holding.iter().map(|&k| &zs[k]).collect::<Vec<_>>(), 0)?;
        // One decoder pass over every subset's latents; each subset its own sigma batch.
        let decoded_rows = recon_nll(model, *m, &z, batch, holding.len(), cfg.recon)?
            .reshape((holding.len(), b))?
            .sum(0)?;
        parts.push((part_name(*m), decoded_rows.mean_all()?));
        total = (total + (decoded_rows * recon_weight(model, *m, cfg))?)?;
    }
    parts.push(("kl", kl.mean_all()?));
    Ok(Evaluated {
        loss: total.mean_all()?,
        parts,
        dreg: None,
    })
}

/// ELBO under the uniform mixture of the PoEs of every non-empty subset: each row draws its
/// component, then z from it; KL is the mean of the components' KLs (Jensen's upper bound).
fn mopoe(
    model: &MultimodalVae,
    batch: &Batch,
    cfg: &ObjectiveConfig,
    experts: &[(Modality, Gaussian)],
    noise: &mut Noise,
) -> anyhow::Result<Evaluated> {
    let subsets = nonempty_subsets(experts.len());
    let (b, zdim) = experts[0].1.mu.dims2()?;
    let dev = model.device();
    let comps = subsets
        .iter()
        .map(|s| product_of_experts(&s.iter().map(|&i| &experts[i].1).collect::<Vec<_>>(), false))
        .collect::<candle_core::Result<Vec<_>>>()?;
    let mut onehot = vec![0f32; subsets.len() * b];
    for row in 0..b {
        onehot[noise.below(subsets.len()) * b + row] = 1.0;
    }
    let onehot = Tensor::from_vec(onehot, (subsets.len(), b, 1), dev)?;
    let pick = |f: &dyn Fn(&Gaussian) -> Tensor| -> candle_core::Result<Tensor> {
        let all = Tensor::stack(&comps.iter().map(f).collect::<Vec<_>>(), 0)?;
        all.broadcast_mul(&onehot)?.sum(0)
    };
    let chosen = Gaussian {
        mu: pick(&|g| g.mu.clone())?,
        logvar: pick(&|g| g.logvar.clone())?,
    };
    let z = chosen.sample(&noise.normal((b, zdim), dev)?)?;
    let kls = comps
        .iter()
        .map(|c| c.kl_to_standard())
        .collect::<candle_core::Result<Vec<_>>>()?;
    let kl = Tensor::stack(&kls, 0)?.mean(0)?;
    let mut total = (&kl * cfg.beta)?;
    let mut parts = Vec::with_capacity(experts.len() + 1);
    for (m, _) in experts {
        let rows = recon_nll(model, *m, &z, batch, 1, cfg.recon)?;
        parts.push((part_name(*m), rows.mean_all()?));
        total = (total + (rows * recon_weight(model, *m, cfg))?)?;
    }
    parts.push(("kl", kl.mean_all()?));
    Ok(Evaluated {
        loss: total.mean_all()?,
        parts,
        dreg: None,
    })
}

/// Stratified IWAE over the mixture of experts: for each expert m, K samples z ~ q_m and
/// log w = log p(x|z) + log p(z) - log (1/M sum_m' q_m'(z)); loss = -mean_m logmeanexp_k log w.
/// DReG stops the gradient of the posterior parameters in log q, weights the decoder gradient
/// by the detached normalised weights w~ and the encoder (reparameterisation) path by w~^2.
fn mmvae(
    model: &MultimodalVae,
    batch: &Batch,
    cfg: &ObjectiveConfig,
    experts: &[(Modality, Gaussian)],
    noise: &mut Noise,
) -> anyhow::Result<Evaluated> {
    let (b, zdim) = experts[0].1.mu.dims2()?;
    let (nm, k) = (experts.len(), cfg.k);
    let dev = model.device();
    let dreg = cfg.mmvae_objective == MmvaeObjective::Dreg;
    let samples = experts
        .iter()
        .map(|(_, q)| q.sample(&noise.normal((k, b, zdim), dev)?))
        .collect::<candle_core::Result<Vec<_>>>()?;
    let z = Tensor::stack(&samples, 0)?; // (M, K, b, Z)
    let leaf = dreg.then(|| Var::from_tensor(&z.detach())).transpose()?;
    let z_in = leaf.as_ref().map_or(z.clone(), |v| v.as_tensor().clone());
    let rows = z_in.reshape((nm * k * b, zdim))?;
    let mut log_px = Tensor::zeros((nm * k * b,), candle_core::DType::F32, dev)?;
    let mut parts = Vec::with_capacity(nm + 1);
    for (m, _) in experts {
        let nll = recon_nll(model, *m, &rows, batch, 1, cfg.recon)?;
        parts.push((part_name(*m), nll.mean_all()?));
        log_px = (log_px - (nll * recon_weight(model, *m, cfg))?)?;
    }
    let log_px = log_px.reshape((nm, k, b))?;
    let log_q = Tensor::stack(
        &experts
            .iter()
            .map(|(_, q)| if dreg { q.detach() } else { q.clone() }.log_density(&z_in))
            .collect::<candle_core::Result<Vec<_>>>()?,
        0,
    )?
    .log_sum_exp(0)?;
    let log_q = (log_q - (nm as f64).ln())?;
    // (M, K, b); beta = 1 is the IWAE bound, beta < 1 tempers the prior and posterior terms as
    // beta does the KL of MVAE.
    let log_w = (log_px + ((log_standard_normal(&z_in)? - log_q)? * cfg.beta)?)?;
    let bound = ((log_w.log_sum_exp(1)? - (k as f64).ln())?.mean_all()?).neg()?;
    parts.push(("iwae", bound.clone()));
    if !dreg {
        return Ok(Evaluated {
            loss: bound,
            parts,
            dreg: None,
        });
    }
    dreg_surrogate(&log_w, cfg.beta, leaf.context("DReG leaf")?, z, parts)
}

/// DReG from log w (M, K, b) computed on the detached `leaf` copy of the samples `z`
/// (M, K, b, Z): the first pass minimises `-mean_{m,b} sum_k w~ log w` (decoder gradient
/// `w~ d log w`), the second pushes the leaf's gradient, times `(1 - beta) + beta w~`, into
/// the encoders. With `log w = f(z) - beta log q(z)`, the score term `-beta sum_k w~ d log q /
/// d phi` has the same expectation as `-beta sum_k w~ (1 - w~) d log w / dz dz / d phi`
/// (reparameterisation identity, `d w~_k / d z_k = w~ (1 - w~) d log w_k / d z_k`), so the
/// encoders' weight is `(1 - beta) w~ + beta w~^2`: Tucker et al.'s `w~^2` at beta = 1.
fn dreg_surrogate(
    log_w: &Tensor,
    beta: f64,
    leaf: Var,
    z: Tensor,
    parts: Vec<(&'static str, Tensor)>,
) -> anyhow::Result<Evaluated> {
    let (nm, _, b) = log_w.dims3()?;
    let w = importance_weights(log_w)?;
    let loss = ((&w * log_w)?.sum_all()? * (-1.0 / (nm * b) as f64))?;
    let encoder = ((&w * beta)? + (1.0 - beta))?.unsqueeze(3)?; // (M, K, b, 1), broadcast over Z
    Ok(Evaluated {
        loss,
        parts,
        dreg: Some((leaf, encoder, z)),
    })
}

/// DReG's normalised importance weights: softmax of log w (M, K, b) over the K samples,
/// detached from the graph.
pub fn importance_weights(log_w: &Tensor) -> candle_core::Result<Tensor> {
    let w = crate::fused::softmax::softmax_last(&log_w.transpose(1, 2)?.contiguous()?)?;
    Ok(w.transpose(1, 2)?.contiguous()?.detach())
}

/// The named parts as plain numbers, for logging.
pub fn part_values(e: &Evaluated) -> anyhow::Result<Vec<(&'static str, f32)>> {
    e.parts
        .iter()
        .map(|(n, t)| Ok((*n, t.to_dtype(candle_core::DType::F32)?.to_scalar::<f32>()?)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    /// One expert, K = 3, one row, one latent: z_k = mu + eps_k, log w_k = -(z_k - a)^2.
    /// DReG: dL/da = -sum w~ d(log w)/da = -2 sum w~ (z - a); dL/dmu = -sum c_k d(log w)/dz
    /// = 2 sum c_k (z - a), c = (1 - beta) w~ + beta w~^2 (w~^2 at beta = 1).
    #[test]
    fn dreg_gradients_weigh_decoder_by_w_and_encoder_by_tempered_w_squared() {
        let dev = Device::Cpu;
        let (mu0, a0, eps) = (0.3f64, 1.0f64, [-1.0f64, 0.5, 2.0]);
        for beta in [1.0, 0.3] {
            let mu = Var::new(&[mu0 as f32], &dev).unwrap();
            let a = Var::new(&[a0 as f32], &dev).unwrap();
            let eps_t = Tensor::new(&[-1.0f32, 0.5, 2.0], &dev).unwrap();
            let z = eps_t
                .broadcast_add(mu.as_tensor())
                .unwrap()
                .reshape((1, 3, 1, 1))
                .unwrap();
            let leaf = Var::from_tensor(&z.detach()).unwrap();
            let d = leaf.as_tensor().broadcast_sub(a.as_tensor()).unwrap();
            let log_w = d.sqr().unwrap().neg().unwrap().squeeze(3).unwrap(); // (1, 3, 1)
            let e = dreg_surrogate(&log_w, beta, leaf, z, Vec::new()).unwrap();
            let grads = e.gradients().unwrap();
            let zs: Vec<f64> = eps.iter().map(|e| mu0 + e).collect();
            let lw: Vec<f64> = zs.iter().map(|z| -(z - a0).powi(2)).collect();
            let norm: f64 = lw.iter().map(|v| v.exp()).sum();
            let w: Vec<f64> = lw.iter().map(|v| v.exp() / norm).collect();
            let c: Vec<f64> = w.iter().map(|w| (1.0 - beta) * w + beta * w * w).collect();
            let want_a: f64 = -2.0 * (0..3).map(|k| w[k] * (zs[k] - a0)).sum::<f64>();
            let want_mu: f64 = 2.0 * (0..3).map(|k| c[k] * (zs[k] - a0)).sum::<f64>();
            let got =
                |v: &Var| grads.get(v.as_tensor()).unwrap().to_vec1::<f32>().unwrap()[0] as f64;
            assert!((got(&a) - want_a).abs() < 1e-5, "{} vs {want_a}", got(&a));
            assert!(
                (got(&mu) - want_mu).abs() < 1e-5,
                "beta {beta}: {} vs {want_mu}",
                got(&mu)
            );
            // The IWAE gradient of mu would be sum w~ (..): DReG's differs.
            let iwae_mu: f64 = 2.0 * (0..3).map(|k| w[k] * (zs[k] - a0)).sum::<f64>();
            assert!((want_mu - iwae_mu).abs() > 1e-3);
        }
    }

    /// The tempered estimator is unbiased: over 20,000 rows of K = 3 draws z = mu + eps from
    /// q = N(mu, 1), log w = -(z - a)^2 - beta log q(z), DReG's mean gradient of mu equals the
    /// IWAE bound's reparameterised one (about -0.57 at beta 0.3); the untempered w~^2 weights
    /// give about -0.28.
    #[test]
    fn tempered_dreg_has_the_expected_gradient_of_the_iwae_bound() {
        let dev = Device::Cpu;
        let (beta, a, rows) = (0.3, 1.0, 20_000);
        let eps = crate::noise::Noise::new(5, 0)
            .normal((1, 3, rows, 1), &dev)
            .unwrap();
        let mu_grad = |dreg_beta: Option<f64>| -> f64 {
            let mu = Var::new(&[0.3f32], &dev).unwrap();
            let z = eps.broadcast_add(mu.as_tensor()).unwrap();
            let log_w = |z: &Tensor, mu: &Tensor| {
                let log_q = (z.broadcast_sub(mu)?.sqr()? * -0.5)?;
                ((z - a)?.sqr()?.neg()? - (log_q * beta)?)?.squeeze(3)
            };
            let grads = match dreg_beta {
                Some(b) => {
                    let leaf = Var::from_tensor(&z.detach()).unwrap();
                    let lw = log_w(leaf.as_tensor(), &mu.as_tensor().detach()).unwrap();
                    let e = dreg_surrogate(&lw, b, leaf, z, Vec::new()).unwrap();
                    e.gradients().unwrap()
                }
                None => {
                    let lw = log_w(&z, mu.as_tensor()).unwrap();
                    let bound = (lw.log_sum_exp(1).unwrap() - 3f64.ln()).unwrap();
                    bound.mean_all().unwrap().neg().unwrap().backward().unwrap()
                }
            };
            grads.get(mu.as_tensor()).unwrap().to_vec1::<f32>().unwrap()[0] as f64
        };
        let (iwae, dreg, untempered) = (mu_grad(None), mu_grad(Some(beta)), mu_grad(Some(1.0)));
        assert!((dreg - iwae).abs() < 0.03, "DReG {dreg} vs IWAE {iwae}");
        assert!(
            (untempered - iwae).abs() > 0.2,
            "w~^2 {untempered} vs IWAE {iwae}"
        );
    }

    /// Two experts, two rows, two latents, ceiling 2: row 0 exceeds by 1 (expert a) and by
    /// 0.5 (expert b), row 1 by 2 (a): (1 + 0.25 + 4) / 2 rows = 2.625; the gradient is
    /// 2 * excess / rows on each exceeding entry and zero below the ceiling.
    #[test]
    fn logvar_excess_is_the_mean_squared_overshoot_and_spares_values_below() {
        let dev = Device::Cpu;
        let lv_a = Var::new(&[[3.0f32, 1.0], [-5.0, 4.0]], &dev).unwrap();
        let lv_b = Var::new(&[[2.5f32, 2.0], [0.0, 1.9]], &dev).unwrap();
        let mu = Tensor::zeros((2, 2), candle_core::DType::F32, &dev).unwrap();
        let g = |lv: &Var| Gaussian {
            mu: mu.clone(),
            logvar: lv.as_tensor().clone(),
        };
        let experts = [
            (Modality::Image, g(&lv_a)),
            (Modality::Trajectory, g(&lv_b)),
        ];
        let pen = logvar_excess(&experts, 2.0).unwrap();
        assert!((pen.to_scalar::<f32>().unwrap() - 2.625).abs() < 1e-6);
        let grads = pen.backward().unwrap();
        let ga = grads
            .get(lv_a.as_tensor())
            .unwrap()
            .to_vec2::<f32>()
            .unwrap();
        let gb = grads
            .get(lv_b.as_tensor())
            .unwrap()
            .to_vec2::<f32>()
            .unwrap();
        assert_eq!(ga, vec![vec![1.0, 0.0], vec![0.0, 2.0]]);
        assert_eq!(gb, vec![vec![0.5, 0.0], vec![0.0, 0.0]]);
    }
}
