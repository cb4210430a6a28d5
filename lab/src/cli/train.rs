//! `mmvae train`: train a model on dataset folders into a run folder (`--resume` continues).

use std::path::PathBuf;

use mmvae_lab::pipeline::{self, Start};
use mmvae_trainer::config::RunConfig;

#[derive(clap::Args)]
pub struct TrainArgs {
    /// TOML run config (`[model]` and `[train]`), e.g. trainer/configs/cpu-small.toml.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Dataset folder (dataset.json + shards); repeat it to train one model on several
    /// presets' data (the same folders, in the same order, when resuming).
    #[arg(long, required = true)]
    pub data: Vec<PathBuf>,
    /// Run folder: checkpoint, metrics.csv, loss.png.
    #[arg(long)]
    pub out: PathBuf,
    /// Continue from the run folder's checkpoint (its own config; `--config` may raise epochs).
    #[arg(long)]
    pub resume: bool,
}

pub fn run(args: &TrainArgs) -> anyhow::Result<()> {
    let config = args
        .config
        .as_deref()
        .map(RunConfig::from_file)
        .transpose()?;
    let start = match (&config, args.resume) {
        (_, true) => Start::Resume {
            epochs: config.as_ref().map(|c| c.train.epochs),
        },
        (Some(c), false) => Start::Fresh(c),
        (None, false) => anyhow::bail!("--config is needed unless --resume"),
    };
    pipeline::train(start, &args.data, &args.out)
}
