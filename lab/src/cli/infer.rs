//! `mmvae infer`: the candle model on dataset samples: image + instruction -> trajectory (mean
//! x, y, z error against the demonstration) and trajectory + image -> instruction.

use std::path::PathBuf;

#[derive(clap::Args)]
pub struct InferArgs {
    /// Exported model file.
    #[arg(long)]
    pub model: PathBuf,
    /// Dataset folder.
    #[arg(long)]
    pub data: PathBuf,
    /// First sample.
    #[arg(long, default_value_t = 0)]
    pub from: usize,
    /// Samples to run.
    #[arg(long, default_value_t = 16)]
    pub count: usize,
}

pub fn run(args: &InferArgs) -> anyhow::Result<()> {
    match mmvae_lab::inspect::infer(&args.model, &args.data, args.from, args.count)? {
        Some(inference) => println!("{inference}"),
        None => println!("the model has no image or no trajectory modality: nothing to infer"),
    }
    Ok(())
}
