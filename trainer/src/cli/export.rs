//! `mmvae export`: a run folder's checkpoint -> a model file of docs/model-format.md.

use std::path::PathBuf;

use candle_core::Device;
use mmvae_trainer::train::{Trainer, CHECKPOINT};

#[derive(clap::Args)]
pub struct ExportArgs {
    /// Run folder written by `mmvae train`.
    pub run_dir: PathBuf,
    /// Model file to write.
    #[arg(short, long)]
    pub output: PathBuf,
}

pub fn run(args: &ExportArgs) -> anyhow::Result<()> {
    let t = Trainer::load_checkpoint(&args.run_dir.join(CHECKPOINT), &Device::Cpu)?;
    mmvae_trainer::export::export(&t.varmap, &t.model.cfg, &args.output)?;
    eprintln!(
        "wrote {} (epoch {})",
        args.output.display(),
        t.history.len()
    );
    Ok(())
}
