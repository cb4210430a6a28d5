//! `mmvae export`: a run folder's checkpoint -> a model file of docs/model-format.md.

use std::path::PathBuf;

#[derive(clap::Args)]
pub struct ExportArgs {
    /// Run folder written by `mmvae train`.
    pub run_dir: PathBuf,
    /// Model file to write.
    #[arg(short, long)]
    pub output: PathBuf,
}

pub fn run(args: &ExportArgs) -> anyhow::Result<()> {
    let epochs = mmvae_lab::pipeline::export_last(&args.run_dir, &args.output)?;
    eprintln!("wrote {} (epoch {epochs})", args.output.display());
    Ok(())
}
