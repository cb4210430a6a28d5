//! `mmvae train`: train a model on a dataset folder into a run folder (`--resume` continues).

use std::path::PathBuf;

use anyhow::Context;
use candle_core::Device;
use mmvae_sim::dataset::Dataset;
use mmvae_trainer::config::RunConfig;
use mmvae_trainer::data::{split, Tensors};
use mmvae_trainer::train::{fit, start, Trainer, CHECKPOINT};

#[derive(clap::Args)]
pub struct TrainArgs {
    /// TOML run config (`[model]` and `[train]`), e.g. trainer/configs/cpu-small.toml.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Dataset folder (dataset.json + shards).
    #[arg(long)]
    pub data: PathBuf,
    /// Run folder: checkpoint, metrics.csv, loss.png.
    #[arg(long)]
    pub out: PathBuf,
    /// Continue from the run folder's checkpoint (its own config; `--config` may raise epochs).
    #[arg(long)]
    pub resume: bool,
}

/// The GPU when built with `cuda` and one is present, else the CPU.
pub fn device() -> anyhow::Result<Device> {
    if cfg!(feature = "cuda") {
        Ok(Device::cuda_if_available(0)?)
    } else {
        Ok(Device::Cpu)
    }
}

pub fn run(args: &TrainArgs) -> anyhow::Result<()> {
    let device = device()?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let dataset = Dataset::open(&args.data)?;
    let samples = dataset.load_all()?;
    let config = args
        .config
        .as_deref()
        .map(RunConfig::from_file)
        .transpose()?;
    let (mut trainer, data, train_idx, val_idx) = if args.resume {
        let mut t = Trainer::load_checkpoint(&args.out.join(CHECKPOINT), &device)?;
        if let Some(c) = &config {
            t.train.epochs = c.train.epochs;
        }
        let (train_idx, val_idx) = split(samples.len(), t.train.val_fraction, t.train.seed);
        let data = Tensors::new(&samples, &t.model, &device)?;
        (t, data, train_idx, val_idx)
    } else {
        let c = config.context("--config is needed unless --resume")?;
        start(&c, &dataset.meta, &samples, &device)?
    };
    mmvae_trainer::progress::say(&format!(
        "{} training / {} validation samples, {:?}, {} epochs on {:?}",
        train_idx.len(),
        val_idx.len(),
        trainer.model.cfg.mixing,
        trainer.train.epochs,
        device
    ));
    fit(&mut trainer, &data, &train_idx, &val_idx, &args.out)
}
