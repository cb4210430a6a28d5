//! The `mmvae` command line: generate data, train, export, evaluate, run experiment grids, and
//! hand scenes to C/C++ programs and replay what they generated.
//!
//! Each command group lives in its own module under `cli/`; this file only dispatches.
#![forbid(unsafe_code)]

mod cli;

// candle allocates a fresh buffer for every tensor op; glibc's malloc hands large ones back to
// the kernel, so every training step would fault them in again; `mmvae_lab::alloc` keeps
// mimalloc from doing the same.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "mmvae",
    version,
    about = "Multimodal VAEs for vision-language-action robot manipulation"
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand)]
enum Command {
    /// Print the model file format version this build reads and writes.
    FormatVersion,
    /// Generate a dataset of demonstrations, or describe one.
    Data(cli::data::DataArgs),
    /// Train a model on a dataset into a run folder.
    Train(cli::train::TrainArgs),
    /// Export a run folder's checkpoint as a model file.
    Export(cli::export::ExportArgs),
    /// Closed-loop accuracy of a model file on unseen scenes, through the runtime and the simulator.
    Eval(cli::eval::EvalArgs),
    /// Train and evaluate a grid of presets x mixings x losses; write the paper-layout tables.
    Experiment(cli::experiment::ExperimentArgs),
    /// Build the results page from a folder of cell summaries (`mmvae experiment` writes them).
    Report(cli::report::ReportArgs),
    /// Run the candle model on dataset samples.
    Infer(cli::infer::InferArgs),
    /// Evaluate a shipped model on the presets it serves and list it in models/models.json.
    Catalog(cli::catalog::CatalogArgs),
    /// Write one unseen test scene as files for a C/C++ program: image, instruction, description.
    Scene(cli::scene::SceneArgs),
    /// Execute a trajectory CSV in a scene written by `mmvae scene`; print both verdicts.
    Replay(cli::replay::ReplayArgs),
}

fn main() -> anyhow::Result<()> {
    mmvae_lab::alloc::keep_freed_pages();
    match Cli::parse().command {
        Some(Command::FormatVersion) => println!("{}", mmvae_runtime::FORMAT_VERSION),
        Some(Command::Data(a)) => cli::data::run(&a)?,
        Some(Command::Train(a)) => cli::train::run(&a)?,
        Some(Command::Export(a)) => cli::export::run(&a)?,
        Some(Command::Eval(a)) => cli::eval::run(&a)?,
        Some(Command::Experiment(a)) => cli::experiment::run(&a)?,
        Some(Command::Report(a)) => cli::report::run(&a)?,
        Some(Command::Infer(a)) => cli::infer::run(&a)?,
        Some(Command::Catalog(a)) => cli::catalog::run(&a)?,
        Some(Command::Scene(a)) => cli::scene::run(&a)?,
        Some(Command::Replay(a)) => cli::replay::run(&a)?,
        None => println!(
            "mmvae {}: run `mmvae --help` for the commands",
            env!("CARGO_PKG_VERSION")
        ),
    }
    Ok(())
}
