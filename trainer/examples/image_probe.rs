//! Can an image encoder config learn where the object is? Trains only the image encoder of a
//! run config, supervised, MSE, Adam, batches of 16, and prints the validation error (cm) every
//! 100 steps. Target `end` (the default): the first two latent means regress the demonstration's
//! final end-effector x, y; target `objects`: latent means 2k, 2k + 1 regress the x, y of the
//! scene's object of kind k (apple, lemon, soap), where one is present, so that a scene with
//! distractors asks for every object, bound to its kind. Positions in decimetres. A diagnostic:
//! it separates "the encoder cannot localise (or bind) the objects" from
//! "the VAE objective does not ask it to".
//!
//! `cargo run -p mmvae-trainer --example image_probe -- CONFIG DATA_DIR STEPS [LR] [end|objects]`

#[path = "common/probe.rs"]
mod probe;

use anyhow::Context;
use candle_core::{Device, Tensor, D};
use mmvae_sim::dataset::Sample;
use mmvae_sim::scene::ObjectKind;
use mmvae_trainer::data::Tensors;
use mmvae_trainer::model::Inputs;
use mmvae_trainer::train::Trainer;
use probe::Probe;

/// What the probe regresses: per row, target values (dm) and a 0 / 1 mask of the same width.
struct Targets {
    values: Tensor,
    mask: Tensor,
}

/// (n, 2): final x, y of each demonstration, every value present.
fn endpoints(samples: &[Sample]) -> anyhow::Result<Targets> {
    let v: Vec<f32> = samples
        .iter()
        .flat_map(|s| {
            let last = s.trajectory.last().copied().unwrap_or_default();
            [last[0] * 10.0, last[1] * 10.0]
        })
        .collect();
    let values = Tensor::from_vec(v, (samples.len(), 2), &Device::Cpu)?;
    Ok(Targets {
        mask: values.ones_like()?,
        values,
    })
}

/// (n, 6): x, y of the apple, the lemon and the soap, masked where the kind is absent.
fn objects(samples: &[Sample]) -> anyhow::Result<Targets> {
    let width = 2 * ObjectKind::ALL.len();
    let (mut v, mut m) = (
        vec![0f32; samples.len() * width],
        vec![0f32; samples.len() * width],
    );
    for (row, s) in samples.iter().enumerate() {
        for o in &s.scene.objects {
            let k = ObjectKind::ALL
                .iter()
                .position(|&kind| kind == o.kind)
                .unwrap_or(0);
            for a in 0..2 {
                v[row * width + 2 * k + a] = o.pose[a] * 10.0;
                m[row * width + 2 * k + a] = 1.0;
            }
        }
    }
    let shape = (samples.len(), width);
    Ok(Targets {
        values: Tensor::from_vec(v, shape, &Device::Cpu)?,
        mask: Tensor::from_vec(m, shape, &Device::Cpu)?,
    })
}

/// Masked squared errors (dm²) of the image expert's first means on rows `idx`: (rows, width).
fn errors(t: &Trainer, data: &Tensors, targets: &Targets, idx: &[usize]) -> anyhow::Result<Tensor> {
    let b = data.batch(idx)?;
    let experts = t.model.experts(&Inputs {
        images: b.images.as_ref(),
        ..Inputs::default()
    })?;
    let (_, q) = experts
        .first()
        .context("the config has no image modality")?;
    let rows = Tensor::new(
        idx.iter().map(|&i| i as u32).collect::<Vec<_>>(),
        &Device::Cpu,
    )?;
    let width = targets.values.dim(1)?;
    let d = (q.mu.narrow(1, 0, width)? - targets.values.index_select(&rows, 0)?)?;
    Ok((d.sqr()? * targets.mask.index_select(&rows, 0)?)?)
}

/// Mean Euclidean error (cm) over the present (row, object) pairs of rows `idx`.
fn validation_cm(
    t: &Trainer,
    data: &Tensors,
    targets: &Targets,
    idx: &[usize],
) -> anyhow::Result<f32> {
    let e = errors(t, data, targets, idx)?;
    let (n, width) = e.dims2()?;
    let per_point = e.reshape((n, width / 2, 2))?.sum(D::Minus1)?.sqrt()?;
    let rows = Tensor::new(
        idx.iter().map(|&i| i as u32).collect::<Vec<_>>(),
        &Device::Cpu,
    )?;
    let present = targets
        .mask
        .index_select(&rows, 0)?
        .reshape((n, width / 2, 2))?
        .max(D::Minus1)?;
    let total = per_point.sum_all()?.to_scalar::<f32>()?;
    let count = present.sum_all()?.to_scalar::<f32>()?;
    Ok(10.0 * total / count.max(1.0))
}

fn main() -> anyhow::Result<()> {
    let (mut p, samples) =
        Probe::from_args("image_probe CONFIG DATA_DIR STEPS [LR] [end|objects]")?;
    let targets = match p.extra.first().map(String::as_str) {
        None | Some("end") => endpoints(&samples)?,
        Some("objects") => objects(&samples)?,
        Some(other) => anyhow::bail!("unknown target {other:?}: end or objects"),
    };
    p.fit(
        |t, data, idx| Ok(errors(t, data, &targets, idx)?.mean_all()?),
        |t, data, rows| Ok(validation_cm(t, data, &targets, rows)? as f64),
    )
}
