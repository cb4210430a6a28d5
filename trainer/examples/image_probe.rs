//! Can an image encoder config learn where the object is? Trains only the image encoder of a
//! run config, supervised: the first two latent means regress the demonstration's final
//! end-effector x, y (in decimetres) from the image, MSE, Adam, batches of 16. Prints the
//! validation error (cm) every 100 steps. A diagnostic for docs/results.md: it separates
//! "the encoder cannot localise the object" from "the VAE objective does not ask it to".
//!
//! `cargo run -p mmvae-trainer --example image_probe -- CONFIG DATA_DIR STEPS [LR]`

use anyhow::Context;
use candle_core::{Device, Tensor, D};
use mmvae_sim::dataset::{Dataset, Sample};
use mmvae_trainer::config::RunConfig;
use mmvae_trainer::data::Tensors;
use mmvae_trainer::model::Inputs;
use mmvae_trainer::noise::Noise;
use mmvae_trainer::train::{start, Trainer};

const BATCH: usize = 16;
const VAL_ROWS: usize = 100;

/// (n, 2): final x, y of each demonstration, in decimetres (values of order 1).
fn endpoints(samples: &[Sample]) -> anyhow::Result<Tensor> {
    let v: Vec<f32> = samples
        .iter()
        .flat_map(|s| {
            let last = s.trajectory.last().copied().unwrap_or_default();
            [last[0] * 10.0, last[1] * 10.0]
        })
        .collect();
    Ok(Tensor::from_vec(v, (samples.len(), 2), &Device::Cpu)?)
}

/// Per-row Euclidean error (dm) of the image expert's first two means on rows `idx`.
fn errors(t: &Trainer, data: &Tensors, ends: &Tensor, idx: &[usize]) -> anyhow::Result<Tensor> {
    let b = data.batch(idx)?;
    let experts = t.model.experts(&Inputs {
        images: b.images.as_ref(),
        traj: None,
        tokens: None,
    })?;
    let (_, q) = experts
        .first()
        .context("the config has no image modality")?;
    let rows = Tensor::new(
        idx.iter().map(|&i| i as u32).collect::<Vec<_>>(),
        &Device::Cpu,
    )?;
    let d = (q.mu.narrow(1, 0, 2)? - ends.index_select(&rows, 0)?)?;
    Ok(d.sqr()?.sum(D::Minus1)?)
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [config, data_dir, steps, rest @ ..] = args.as_slice() else {
        anyhow::bail!("usage: image_probe CONFIG DATA_DIR STEPS [LR]");
    };
    let mut run = RunConfig::from_file(config.as_ref())?;
    if let Some(lr) = rest.first() {
        run.train.lr = lr.parse().context("LR")?;
    }
    let steps: usize = steps.parse().context("STEPS")?;
    let ds = Dataset::open(data_dir.as_ref())?;
    let samples = ds.load_all()?;
    let (mut t, data, train_idx, val_idx) = start(&run, &ds.meta, &samples, &Device::Cpu)?;
    let ends = endpoints(&samples)?;
    let val: Vec<usize> = val_idx.into_iter().take(VAL_ROWS).collect();
    let val_cm = |t: &Trainer| -> anyhow::Result<f32> {
        let e = errors(t, &data, &ends, &val)?.sqrt()?.mean_all()?;
        Ok(e.to_scalar::<f32>()? * 10.0)
    };
    println!("step 0: validation error {:.2} cm", val_cm(&t)?);
    let mut noise = Noise::new(run.train.seed, 7);
    for step in 1..=steps {
        let idx: Vec<usize> = (0..BATCH)
            .map(|_| train_idx[noise.below(train_idx.len())])
            .collect();
        let loss = errors(&t, &data, &ends, &idx)?.mean_all()?;
        t.opt.step(&loss.backward()?)?;
        if step % 100 == 0 {
            println!("step {step}: validation error {:.2} cm", val_cm(&t)?);
        }
    }
    Ok(())
}
