//! Can a model config learn the test-time path at all? Trains the whole model deterministically
//! on image (+ instruction) -> joint posterior mean (or, with `sample`, a draw from the joint
//! posterior, as the VAE's subsets decode) -> trajectory decoder, MSE on the normalised
//! trajectory (no sampling, no KL, no other subset; the config's log-variance ceiling penalty
//! kept, without which the image expert switches itself off), Adam, batches of 16, and prints the
//! validation trajectory error (cm, the trainer's metric) every 100 steps. A diagnostic: with
//! distractors it separates "the architecture cannot bind the
//! instruction's object to its place in the image" from "the VAE objective does not teach it".
//!
//! `cargo run -p mmvae-trainer --example path_probe -- CONFIG DATA_DIR STEPS [LR] [sample]`

#[path = "common/probe.rs"]
mod probe;

use std::cell::RefCell;

use anyhow::Context;
use candle_core::Tensor;
use mmvae_trainer::data::Tensors;
use mmvae_trainer::mixing::Gaussian;
use mmvae_trainer::model::Inputs;
use mmvae_trainer::noise::Noise;
use mmvae_trainer::objective::logvar_excess;
use mmvae_trainer::train::Trainer;
use probe::Probe;

fn main() -> anyhow::Result<()> {
    let usage = "path_probe CONFIG DATA_DIR STEPS [LR] [sample]";
    let (mut p, _) = Probe::from_args(usage)?;
    let sample = match p.extra.as_slice() {
        [] => false,
        [s] if s == "sample" => true,
        other => anyhow::bail!("unexpected {other:?}; usage: {usage}"),
    };
    // Its own stream, so that the batches are those of the run without `sample`.
    let noise = RefCell::new(Noise::new(p.run.train.seed, 8));
    let ceiling = p.run.train.logvar_ceiling;
    let loss = |t: &Trainer, data: &Tensors, idx: &[usize]| -> anyhow::Result<Tensor> {
        let b = data.batch(idx)?;
        let experts = t.model.experts(&Inputs {
            traj: None,
            ..b.inputs()
        })?;
        let gaussians: Vec<Gaussian> = experts.iter().map(|(_, g)| g.clone()).collect();
        let (mean, var) = t.model.joint(&gaussians)?;
        let z = if sample {
            let eps = noise.borrow_mut().normal(mean.shape(), mean.device())?;
            (&mean + (eps * var.sqrt()?)?)?
        } else {
            mean
        };
        let pred = t.model.decode_trajectory(&z)?;
        let truth = b.traj.as_ref().context("the dataset has no trajectories")?;
        let mut loss = (pred - truth)?.sqr()?.mean_all()?;
        if let Some(ceiling) = ceiling {
            loss = (loss + logvar_excess(&experts, ceiling)?)?;
        }
        Ok(loss)
    };
    let val_cm = |t: &Trainer, data: &Tensors, rows: &[usize]| -> anyhow::Result<f64> {
        let e = t.trajectory_error(data, rows)?;
        Ok(100.0 * e.context("the config has no image or no trajectory")?)
    };
    p.fit(loss, val_cm)
}
