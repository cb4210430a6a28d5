//! `mmvae data gen` and `mmvae data show`: write a dataset of one of the 36 presets, and
//! describe one (statistics and a contact sheet of samples with their trajectories).

use std::path::PathBuf;

use anyhow::Context;
use mmvae_sim::dataset::Dataset;
use mmvae_sim::language::words;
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
    pub preset: String,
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
    let preset = Preset::from_name(&a.preset)?;
    mmvae_lab::pipeline::generate_data(&preset, a.n, a.seed, a.arm, &a.out)?;
    Ok(())
}

/// Minimum, mean and maximum of some values.
fn spread(v: impl Iterator<Item = f32>) -> (f32, f32, f32) {
    let (mut lo, mut hi, mut sum, mut n) = (f32::INFINITY, f32::NEG_INFINITY, 0.0, 0);
    for x in v {
        (lo, hi, sum, n) = (lo.min(x), hi.max(x), sum + x, n + 1);
    }
    (lo, sum / n.max(1) as f32, hi)
}

fn show(a: &ShowArgs) -> anyhow::Result<()> {
    let ds = Dataset::open(&a.dir)?;
    let m = &ds.meta;
    let samples = ds.load_all()?;
    println!(
        "{}: preset {}, seed {}, {} demonstrations ({} discarded), {} shards",
        a.dir.display(),
        m.preset,
        m.seed,
        m.count,
        m.discarded,
        m.shards.len()
    );
    let (lo, mean, hi) = spread(samples.iter().map(|s| s.trajectory.len() as f32));
    println!(
        "trajectory steps: min {lo}, mean {mean:.1}, max {hi} (stored as {})",
        m.max_traj_len
    );
    for (axis, k) in [("x", 0), ("y", 1)] {
        let (lo, mean, hi) = spread(
            samples
                .iter()
                .map(|s| s.scene.objects[s.scene.target].pose[k]),
        );
        println!("target object {axis}: min {lo:.3}, mean {mean:.3}, max {hi:.3} m");
    }
    let mut tasks = std::collections::BTreeMap::new();
    for s in &samples {
        *tasks.entry(format!("{:?}", s.scene.task)).or_insert(0) += 1;
    }
    println!("tasks: {tasks:?}");
    for s in samples.iter().take(3) {
        println!(
            "instruction: {:?}",
            words(&s.tokens).map_err(anyhow::Error::msg)?.join(" ")
        );
    }
    let sheet = a
        .sheet
        .clone()
        .unwrap_or_else(|| a.dir.join("contact-sheet.png"));
    let n = a.samples.min(samples.len());
    mmvae_sim::sheet::contact_sheet(&samples[..n], m.image_size, 4, 3)
        .save(&sheet)
        .with_context(|| format!("writing {}", sheet.display()))?;
    println!("contact sheet: {}", sheet.display());
    Ok(())
}
