//! `mmvae eval`: closed-loop accuracy of a model file on unseen scenes of a preset.

use std::path::PathBuf;

use indicatif::{ProgressBar, ProgressStyle};
use mmvae_runtime::Model;
use mmvae_sim::presets::Preset;
use mmvae_sim::settings::{ArmDrive, SimSettings};
use mmvae_trainer::eval::{evaluate, Plan, DEFAULT_STEPS};

#[derive(clap::Args)]
pub struct EvalArgs {
    /// Model file (docs/model-format.md).
    pub model: PathBuf,
    /// One of the 36 preset names, e.g. `reach-random`.
    #[arg(long)]
    pub preset: String,
    #[arg(long, default_value_t = 500)]
    pub trials: usize,
    /// Seed of the test scene stream (separate from every training stream).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Steps of each generated trajectory executed.
    #[arg(long, default_value_t = DEFAULT_STEPS)]
    pub steps: usize,
    /// How the simulated arm executes the trajectories: `motors` (the multibody on joint
    /// motors) or `kinematic` (an ideal joint servo).
    #[arg(long, default_value_t = SimSettings::default().arm)]
    pub arm: ArmDrive,
    /// Folder for eval.json, eval.md and reach_curve.png (default: beside the model).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

pub fn run(a: &EvalArgs) -> anyhow::Result<()> {
    let model =
        Model::from_path(&a.model).map_err(|e| anyhow::anyhow!("{}: {e}", a.model.display()))?;
    let preset = Preset::from_name(&a.preset).map_err(|e| anyhow::anyhow!("{e}"))?;
    let bar = ProgressBar::new(a.trials as u64).with_style(ProgressStyle::with_template(
        "eval {bar:40} {pos}/{len} scenes, {eta} left",
    )?);
    let plan = Plan {
        trials: a.trials,
        seed: a.seed,
        steps: a.steps,
        arm: a.arm,
    };
    let report = evaluate(&model, &preset, &plan, || bar.inc(1))?;
    bar.finish_and_clear();
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| a.model.with_extension("eval"));
    std::fs::create_dir_all(&out)?;
    let write = |name: &str, bytes: &[u8]| mmvae_sim::atomic::write_atomic(&out.join(name), bytes);
    write(
        "eval.json",
        serde_json::to_string_pretty(&report)?.as_bytes(),
    )?;
    write("eval.md", report.markdown().as_bytes())?;
    let (x, y): (Vec<f64>, Vec<f64>) = report
        .reach_curve
        .iter()
        .map(|&(t, f)| (t as f64, f))
        .unzip();
    mmvae_trainer::plot::curve(&out.join("reach_curve.png"), &x, &y)?;
    print!("{}", report.markdown());
    eprintln!("wrote {}", out.display());
    Ok(())
}
