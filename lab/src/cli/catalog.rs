//! `mmvae catalog`: evaluate a model file on the presets it serves and enter it, with its
//! figures and the commands that measure them, in `models/models.json`.

use std::path::PathBuf;

use mmvae_lab::catalog::record;
use mmvae_lab::eval::Plan;
use mmvae_sim::presets::Preset;
use mmvae_sim::settings::ArmDrive;
use mmvae_sim::success::DEFAULT_STEPS;
use mmvae_trainer::progress::say;

#[derive(clap::Args)]
pub struct CatalogArgs {
    /// The model file, in the catalog's folder.
    pub model: PathBuf,
    /// Its run config (the `--config` it was trained from), in the same folder.
    #[arg(long)]
    pub recipe: PathBuf,
    /// The presets it serves, comma-separated.
    #[arg(long, value_delimiter = ',', required = true)]
    pub presets: Vec<Preset>,
    #[arg(long, default_value_t = 500)]
    pub trials: usize,
    /// Seed of the test scene stream.
    #[arg(long, default_value_t = 2026)]
    pub seed: u64,
    #[arg(long, default_value_t = ArmDrive::Kinematic)]
    pub arm: ArmDrive,
    /// The catalog file (created if absent; the model's entry is replaced).
    #[arg(long, default_value = "models/models.json")]
    pub catalog: PathBuf,
}

pub fn run(a: &CatalogArgs) -> anyhow::Result<()> {
    let plan = Plan {
        trials: a.trials,
        seed: a.seed,
        steps: DEFAULT_STEPS,
        arm: a.arm,
        scored_draws: 0,
    };
    record(&a.catalog, &a.model, &a.recipe, &a.presets, &plan, |f| {
        let caption = f
            .caption_accuracy
            .map_or("-".into(), |c| format!("{:.1} %", 100.0 * c));
        say(&format!(
            "{}: {:.1} % (paper's text), {:.1} % (authors' code), captioning {caption}",
            f.preset,
            100.0 * f.accuracy_paper,
            100.0 * f.accuracy_code
        ));
    })?;
    say(&format!("wrote {}", a.catalog.display()));
    Ok(())
}
