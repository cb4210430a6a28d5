//! `mmvae eval`: closed-loop accuracy of a model file on unseen scenes of a preset.

use std::path::PathBuf;

use mmvae_runtime::Model;
use mmvae_sim::presets::Preset;
use mmvae_sim::settings::{ArmDrive, SimSettings};
use mmvae_trainer::eval::{evaluate, Plan, DEFAULT_STEPS};
use mmvae_trainer::pictures;
use mmvae_trainer::progress::{self, Progress};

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
    let model =
        Model::from_path(&a.model).map_err(|e| anyhow::anyhow!("{}: {e}", a.model.display()))?;
    let preset = Preset::from_name(&a.preset).map_err(|e| anyhow::anyhow!("{e}"))?;
    anyhow::ensure!(
        a.render <= a.trials,
        "--render {} asks for more scenes than --trials {}",
        a.render,
        a.trials
    );
    let bar = Progress::new(format!("eval {}", a.preset), a.trials as u64, "scenes");
    let plan = Plan {
        trials: a.trials,
        seed: a.seed,
        steps: a.steps,
        arm: a.arm,
    };
    let report = evaluate(&model, &preset, &plan, || bar.inc(1))?;
    bar.finish(&format!(
        "{:.1} % under the paper's text, {:.1} % under the authors' code",
        100.0 * report.accuracy_paper,
        100.0 * report.accuracy_code
    ));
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
    let name = a.model.file_stem().unwrap_or_default().to_string_lossy();
    mmvae_trainer::plot::reach_curves(
        &out.join("reach_curve.png"),
        &format!("Reach accuracy against distance, {}", a.preset),
        &[(name.into_owned(), report.reach_curve.clone())],
    )?;
    if a.render > 0 {
        let dir = out.join("episodes");
        let bar = Progress::new("render", a.render as u64, "scenes");
        pictures::render_episodes(&model, &preset, &plan, a.render, &dir, || bar.inc(1))?;
        bar.finish(&format!("wrote {}", dir.display()));
    }
    progress::suspend(|| print!("{}", report.markdown()));
    progress::say(&format!("wrote {}", out.display()));
    Ok(())
}
