//! `mmvae data gen` and `mmvae data show`: write a dataset of one of the 36 presets, and
//! describe one (statistics and a contact sheet of samples with their trajectories).

use std::path::PathBuf;

use mmvae_sim::presets::Preset;
use mmvae_sim::settings::{ArmDrive, SimSettings};

#[derive(clap::Args)]
pub struct DataArgs {
    #[command(subcommand)]
    pub command: DataCommand,
}

#[derive(clap::Subcommand)]
pub enum DataCommand {
    /// Generate (or resume) a dataset of demonstrations on all cores.
    Gen(GenArgs),
    /// Print a dataset's statistics and write a contact sheet PNG.
    Show(ShowArgs),
}

#[derive(clap::Args)]
pub struct GenArgs {
    /// One of the 36 presets, e.g. `lift-2distractors` or `reach-lift-var3`.
    #[arg(long)]
    pub preset: Preset,
    /// Demonstrations to keep.
    #[arg(long)]
    pub n: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// How the arm is driven: `motors` (the multibody on joint motors) or `kinematic` (an
    /// ideal joint servo, the drive of datasets made before motors). Recorded in dataset.json.
    #[arg(long, default_value_t = SimSettings::default().arm)]
    pub arm: ArmDrive,
    /// Dataset folder; finished shards already there are kept.
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(clap::Args)]
pub struct ShowArgs {
    pub dir: PathBuf,
    /// Contact sheet to write (default DIR/contact-sheet.png).
    #[arg(long)]
    pub sheet: Option<PathBuf>,
    /// Samples on the sheet.
    #[arg(long, default_value_t = 16)]
    pub samples: usize,
}

pub fn run(args: &DataArgs) -> anyhow::Result<()> {
    match &args.command {
        DataCommand::Gen(a) => gen(a),
        DataCommand::Show(a) => show(a),
    }
}

fn gen(a: &GenArgs) -> anyhow::Result<()> {
    mmvae_lab::pipeline::generate_data(&a.preset, a.n, a.seed, a.arm, &a.out)?;
    Ok(())
}

fn show(a: &ShowArgs) -> anyhow::Result<()> {
    let sheet = a
        .sheet
        .clone()
        .unwrap_or_else(|| a.dir.join("contact-sheet.png"));
    println!(
        "{}",
        mmvae_lab::inspect::describe_dataset(&a.dir, &sheet, a.samples)?
    );
    Ok(())
}
