//! Can a model config learn the test-time path at all? Trains the whole model deterministically
//! on image (+ instruction) -> joint posterior mean -> trajectory decoder, MSE on the normalised
//! trajectory (no sampling, no KL, no other subset; the config's log-variance ceiling penalty
//! kept, without which the image expert switches itself off), Adam, batches of 16, and prints the
//! validation trajectory error (cm, the trainer's metric) every 100 steps. A diagnostic for
//! docs/results.md: with distractors it separates "the architecture cannot bind the
//! instruction's object to its place in the image" from "the VAE objective does not teach it".
//!
//! `cargo run -p mmvae-trainer --example path_probe -- CONFIG DATA_DIR STEPS [LR]`

use anyhow::Context;
use candle_core::Device;
use mmvae_sim::dataset::Dataset;
use mmvae_trainer::config::RunConfig;
use mmvae_trainer::mixing::Gaussian;
use mmvae_trainer::model::Inputs;
use mmvae_trainer::noise::Noise;
use mmvae_trainer::objective::logvar_excess;
use mmvae_trainer::train::start;

const BATCH: usize = 16;
const VAL_ROWS: usize = 100;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [config, data_dir, steps, rest @ ..] = args.as_slice() else {
        anyhow::bail!("usage: path_probe CONFIG DATA_DIR STEPS [LR]");
    };
    let mut run = RunConfig::from_file(config.as_ref())?;
    if let Some(lr) = rest.first() {
        run.train.lr = lr.parse().context("LR")?;
    }
    let steps: usize = steps.parse().context("STEPS")?;
    let ds = Dataset::open(data_dir.as_ref())?;
    let samples = ds.load_all()?;
    let (mut t, data, train_idx, val_idx) = start(&run, &ds.meta, &samples, &Device::Cpu)?;
    let val: Vec<usize> = val_idx.into_iter().take(VAL_ROWS).collect();
    let val_cm = |t: &mmvae_trainer::train::Trainer| -> anyhow::Result<f64> {
        let e = t.trajectory_error(&data, &val)?;
        Ok(100.0 * e.context("the config has no image or no trajectory")?)
    };
    println!("step 0: validation error {:.2} cm", val_cm(&t)?);
    let mut noise = Noise::new(run.train.seed, 7);
    for step in 1..=steps {
        let idx: Vec<usize> = (0..BATCH)
            .map(|_| train_idx[noise.below(train_idx.len())])
            .collect();
        let b = data.batch(&idx)?;
        let experts = t.model.experts(&Inputs {
            traj: None,
            ..b.inputs()
        })?;
        let gaussians: Vec<Gaussian> = experts.iter().map(|(_, g)| g.clone()).collect();
        let (mean, _) = t.model.joint(&gaussians)?;
        let pred = t.model.decode_trajectory(&mean)?;
        let truth = b.traj.as_ref().context("the dataset has no trajectories")?;
        let mut loss = (pred - truth)?.sqr()?.mean_all()?;
        if let Some(ceiling) = run.train.logvar_ceiling {
            loss = (loss + logvar_excess(&experts, ceiling)?)?;
        }
        t.opt.step(&loss.backward()?)?;
        if step % 100 == 0 {
            println!("step {step}: validation error {:.2} cm", val_cm(&t)?);
        }
    }
    Ok(())
}
