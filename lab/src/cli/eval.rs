//! `mmvae eval`: closed-loop accuracy of a model file on unseen scenes of a preset.

use std::path::PathBuf;

use mmvae_lab::eval::Plan;
use mmvae_lab::pipeline;
use mmvae_sim::presets::Preset;
use mmvae_sim::settings::{ArmDrive, SimSettings};
use mmvae_sim::success::DEFAULT_STEPS;
use mmvae_trainer::progress;

#[derive(clap::Args)]
pub struct EvalArgs {
    /// Model file (docs/model-format.md).
    pub model: PathBuf,
    /// One of the 36 preset names, e.g. `reach-random`.
    #[arg(long)]
    pub preset: Preset,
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
    /// Decode each trajectory from the best of N latents drawn from the image's components,
    /// scored by the instruction's likelihood (docs/model-format.md); 0: the point estimate.
    /// For mmvae models, whose image expert knows no task.
    #[arg(long, default_value_t = 0, value_name = "N")]
    pub scored_draws: u32,
    /// Also draw test scenes 0..K into OUT/episodes: scene-NNN.png (the camera image with the
    /// generated and the executed path, the named object, the instruction and the verdict) and
    /// scene-NNN.gif (the episode seen from the camera).
    #[arg(long, default_value_t = 0, value_name = "K")]
    pub render: usize,
    /// Folder for eval.json, eval.md and reach_curve.png (default: beside the model).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

pub fn run(a: &EvalArgs) -> anyhow::Result<()> {
    let plan = Plan {
        trials: a.trials,
        seed: a.seed,
        steps: a.steps,
        arm: a.arm,
        scored_draws: a.scored_draws,
    };
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| a.model.with_extension("eval"));
    let report = pipeline::evaluate_model(&a.model, &a.preset, &plan, a.render, &out)?;
    progress::suspend(|| print!("{}", report.markdown()));
    progress::say(&format!("wrote {}", out.display()));
    Ok(())
}
