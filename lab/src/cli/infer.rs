//! `mmvae infer`: the candle model on dataset samples: image + instruction -> trajectory (mean
//! x, y, z error against the demonstration) and trajectory + image -> instruction.

use std::path::PathBuf;

use anyhow::bail;
use candle_core::Device;
use mmvae_sim::dataset::Dataset;
use mmvae_trainer::data::{trajectory_error, Tensors};
use mmvae_trainer::model::MultimodalVae;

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
    let model = MultimodalVae::load(&args.model)?;
    let dataset = Dataset::open(&args.data)?;
    let all = dataset.load_all()?;
    let end = (args.from + args.count).min(all.len());
    if args.from >= end {
        bail!(
            "samples {}..{} are outside the dataset's {}",
            args.from,
            end,
            all.len()
        );
    }
    let data = Tensors::new(&all[args.from..end], &model, &Device::Cpu)?;
    let b = data.batch(&(0..end - args.from).collect::<Vec<_>>())?;
    if let (Some(images), Some(truth)) = (&b.images, &b.traj_raw) {
        let pred = model.generate(images, b.tokens.as_ref(), &b.tok_len)?;
        let err = trajectory_error(&pred, truth, &b.traj_len)?;
        println!(
            "image+instruction -> trajectory: mean x,y,z error {:.2} cm over {} samples",
            err * 100.0,
            b.len()
        );
        if let (Some(tokens), Some(lang)) = (&b.tokens, &model.cfg.language) {
            let words = |row: &[u32]| {
                row.iter()
                    .take_while(|&&t| t != 0)
                    .map(|&t| lang.vocab[t as usize].as_str())
                    .collect::<Vec<_>>()
                    .join(" ")
            };
            let got = model
                .caption(truth, &b.traj_len, images)?
                .to_vec2::<u32>()?;
            let want = tokens.to_vec2::<u32>()?;
            let right = got
                .iter()
                .zip(&want)
                .filter(|(g, w)| words(g) == words(w))
                .count();
            println!("trajectory+image -> instruction: {right}/{} exact", b.len());
            for (g, w) in got.iter().zip(&want).take(8) {
                println!("  want `{}` got `{}`", words(w), words(g));
            }
        }
    }
    Ok(())
}
