//! The steps of the main job as functions with typed arguments: generate a dataset, train (or
//! resume) a run, pick its best epoch as the model file, evaluate the model in closed loop.
//! Each `mmvae` command parses its arguments and calls one of them; `mmvae experiment`
//! composes them for every cell of a grid.

use std::path::{Path, PathBuf};

use anyhow::Context;
use candle_core::Device;
use mmvae_runtime::Model;
use mmvae_sim::dataset::{load_together, DatasetMeta};
use mmvae_sim::generate::{generate_with, GenerateOptions};
use mmvae_sim::presets::Preset;
use mmvae_sim::settings::{ArmDrive, SimSettings};
use mmvae_trainer::config::RunConfig;
use mmvae_trainer::data::{split, Tensors};
use mmvae_trainer::progress::{say, Progress};
use mmvae_trainer::train::{fit, start, Trainer, BEST, CHECKPOINT};

use crate::eval::{evaluate, Plan, Report};

/// Generate `n` demonstrations of `preset` into `out` (finished shards there are kept).
pub fn generate_data(
    preset: &Preset,
    n: usize,
    seed: u64,
    arm: ArmDrive,
    out: &Path,
) -> anyhow::Result<DatasetMeta> {
    let bar = Progress::new(format!("data gen {preset}"), n as u64, "demos");
    let opts = GenerateOptions {
        settings: SimSettings {
            arm,
            ..SimSettings::default()
        },
        ..GenerateOptions::default()
    };
    let meta = generate_with(preset, n, seed, out, &opts, |k| bar.set_position(k as u64))
        .with_context(|| format!("generating {preset} into {}", out.display()))?;
    bar.finish(&format!(
        "{}: {} demonstrations in {} shards, {} discarded by the expert's own check",
        out.display(),
        meta.count,
        meta.shards.len(),
        meta.discarded
    ));
    Ok(meta)
}

/// The GPU when built with `cuda` and one is present, else the CPU.
pub fn device() -> anyhow::Result<Device> {
    if cfg!(feature = "cuda") {
        Ok(Device::cuda_if_available(0)?)
    } else {
        Ok(Device::Cpu)
    }
}

/// What a training run starts from.
pub enum Start<'a> {
    /// A new run of this config.
    Fresh(&'a RunConfig),
    /// The run folder's checkpoint, with its own config; `epochs` (when given) replaces the
    /// number of epochs it trains to.
    Resume { epochs: Option<usize> },
}

/// The training curve inside a run folder, redrawn after every epoch.
pub const LOSS_PNG: &str = "loss.png";

/// Train on the dataset folders `data` (one, or several read as one) into the run folder
/// `out`: checkpoint every epoch, metrics.csv, loss.png, best.safetensors.
pub fn train(start_from: Start, data: &[PathBuf], out: &Path) -> anyhow::Result<()> {
    let device = device()?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let (meta, samples) = load_together(data)?;
    let (mut trainer, tensors, train_idx, val_idx) = match start_from {
        Start::Resume { epochs } => {
            let mut t = Trainer::load_checkpoint(&out.join(CHECKPOINT), &device)?;
            if let Some(e) = epochs {
                t.train.epochs = e;
            }
            let (train_idx, val_idx) = split(samples.len(), t.train.val_fraction, t.train.seed);
            let tensors = Tensors::new(&samples, &t.model, &device)?;
            (t, tensors, train_idx, val_idx)
        }
        Start::Fresh(config) => start(config, &meta, &samples, &device)?,
    };
    say(&format!(
        "{} training / {} validation samples, {:?}, {} epochs on {:?}",
        train_idx.len(),
        val_idx.len(),
        trainer.model.cfg.mixing,
        trainer.train.epochs,
        device
    ));
    fit(
        &mut trainer,
        &tensors,
        &train_idx,
        &val_idx,
        out,
        |history| crate::plot::training_curve(&out.join(LOSS_PNG), history),
    )
}

/// Export the run folder's last checkpoint as a model file; returns the epochs it trained.
pub fn export_last(run_dir: &Path, output: &Path) -> anyhow::Result<usize> {
    let t = Trainer::load_checkpoint(&run_dir.join(CHECKPOINT), &Device::Cpu)?;
    mmvae_trainer::export::export(&t.varmap, &t.model.cfg, output)?;
    Ok(t.history.len())
}

/// The run's model file: its epoch with the lowest validation trajectory error
/// (`best.safetensors`), else its last epoch.
pub fn pick_best(run_dir: &Path, output: &Path) -> anyhow::Result<()> {
    match std::fs::read(run_dir.join(BEST)) {
        Ok(bytes) => Ok(mmvae_sim::atomic::write_atomic(output, &bytes)?),
        Err(_) => export_last(run_dir, output).map(|_| ()),
    }
}

/// Evaluate the model file `model` on `plan.trials` unseen scenes of `preset`, and write
/// eval.json, eval.md and reach_curve.png into `out`; with `render` > 0, also the episode
/// pictures of scenes 0..render into `out/episodes`.
pub fn evaluate_model(
    model: &Path,
    preset: &Preset,
    plan: &Plan,
    render: usize,
    out: &Path,
) -> anyhow::Result<Report> {
    anyhow::ensure!(
        render <= plan.trials,
        "--render {render} asks for more scenes than --trials {}",
        plan.trials
    );
    let name = model.file_stem().unwrap_or_default().to_string_lossy();
    let model = Model::from_path(model).map_err(|e| anyhow::anyhow!("{}: {e}", model.display()))?;
    let bar = Progress::new(format!("eval {preset}"), plan.trials as u64, "scenes");
    let report = evaluate(&model, preset, plan, || bar.inc(1))?;
    bar.finish(&format!(
        "{:.1} % under the paper's text, {:.1} % under the authors' code",
        100.0 * report.accuracy_paper,
        100.0 * report.accuracy_code
    ));
    std::fs::create_dir_all(out)?;
    let write = |file: &str, bytes: &[u8]| mmvae_sim::atomic::write_atomic(&out.join(file), bytes);
    write(
        "eval.json",
        serde_json::to_string_pretty(&report)?.as_bytes(),
    )?;
    write("eval.md", report.markdown().as_bytes())?;
    crate::charts::reach_curves(
        &out.join("reach_curve.png"),
        &format!("Reach accuracy against distance, {preset}"),
        &[(name.into_owned(), report.reach_curve.clone())],
    )?;
    if render > 0 {
        let dir = out.join("episodes");
        let bar = Progress::new("render", render as u64, "scenes");
        let rendered =
            crate::pictures::render_episodes(&model, preset, plan, render, &dir, || bar.inc(1))?;
        bar.finish(&format!("wrote {}", dir.display()));
        for r in &rendered {
            say(&format!("{}: {}", r.png.display(), r.caption.join("; ")));
        }
    }
    Ok(report)
}
