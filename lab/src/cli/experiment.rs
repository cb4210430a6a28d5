//! `mmvae experiment GRID.toml`: generate each preset's dataset, then train, export and
//! evaluate every cell of the grid, one folder per cell, and write the paper-layout tables.
//! Re-running resumes: finished shards, checkpoints and evaluations are kept. Several processes
//! may share the output folder: a cell is locked while one runs it, a dataset while one
//! generates it, and the tables are gathered from every finished cell on disk. `--cell N`,
//! `--slurm` and `--tables` run a grid as a Slurm array job (docs/cluster.md).

use std::path::{Path, PathBuf};

use anyhow::Context;
use mmvae_lab::charts;
use mmvae_lab::eval::{Plan, Report, DEFAULT_STEPS};
use mmvae_lab::experiment::{
    bar_chart, mixing_name, recon_name, sbatch_script, tables, Cell, Grid, Outcome, SlurmJob,
};
use mmvae_lab::pipeline::{self, Start};
use mmvae_lab::summary;
use mmvae_sim::presets::Preset;
use mmvae_trainer::config::RunConfig;
use mmvae_trainer::plot;
use mmvae_trainer::progress::{say, Progress};
use mmvae_trainer::train::{checkpoint_epochs, CHECKPOINT};

#[derive(clap::Args)]
pub struct ExperimentArgs {
    /// Grid file, e.g. lab/grids/grid-cpu.toml.
    pub grid: PathBuf,
    /// Print the grid's cells, numbered from 0, and whether each is done, busy or to do.
    #[arg(long, conflicts_with_all = ["cell", "slurm", "tables"])]
    pub list: bool,
    /// Run only cell N of `--list` (its data, training and evaluation): one task of an array job.
    #[arg(long, value_name = "N", conflicts_with_all = ["slurm", "tables"])]
    pub cell: Option<usize>,
    /// Write a Slurm batch script that runs every cell as one task of an array job
    /// (docs/cluster.md); then `sbatch FILE` and, when the job is done, `--tables`.
    #[arg(long, requires = "output", conflicts_with = "tables")]
    pub slurm: bool,
    /// The batch script `--slurm` writes.
    #[arg(short, long, value_name = "FILE")]
    pub output: Option<PathBuf>,
    /// Slurm partition of the tasks (the cluster's default when absent).
    #[arg(long)]
    pub partition: Option<String>,
    /// GPUs per task (0: none).
    #[arg(long, default_value_t = 0)]
    pub gpus_per_task: u32,
    /// CPU cores per task.
    #[arg(long, default_value_t = 2)]
    pub cpus_per_task: u32,
    /// Time limit of one task (Slurm's format, e.g. 04:00:00).
    #[arg(long, default_value = "04:00:00")]
    pub time: String,
    /// Tasks running at once.
    #[arg(long, default_value_t = 8)]
    pub concurrency: usize,
    /// Gather every finished cell under the grid's folder into tables.md and the plots; run
    /// nothing.
    #[arg(long)]
    pub tables: bool,
}

const EVAL_JSON: &str = "eval/eval.json";
/// Beside tables.md: every cell beside the paper's as bars.
const BARS_PNG: &str = "bars.png";

/// A finished cell's eval.json.
fn eval_json(grid: &Grid, c: &Cell) -> Option<String> {
    std::fs::read_to_string(grid.cell_dir(c).join(EVAL_JSON)).ok()
}

fn outcome(grid: &Grid, c: &Cell) -> Option<Outcome> {
    Outcome::from_eval_json(&eval_json(grid, c)?).ok()
}

/// A cell is done when it has been evaluated after training for the budget's epochs; one with
/// fewer (the budget was raised) continues its training and is evaluated again.
fn is_done(grid: &Grid, c: &Cell) -> bool {
    let checkpoint = grid.cell_dir(c).join("run").join(CHECKPOINT);
    outcome(grid, c).is_some()
        && checkpoint_epochs(&checkpoint).is_ok_and(|e| e >= grid.budget.epochs)
}

/// Train (or resume), pick the best epoch and evaluate one cell.
fn run_cell(grid: &Grid, base: &RunConfig, c: &Cell) -> anyhow::Result<()> {
    let dir = grid.cell_dir(c);
    std::fs::create_dir_all(&dir)?;
    let mut run = base.clone();
    run.model
        .insert("mixing".into(), mixing_name(c.mixing).into());
    run.train.recon = c.recon;
    run.train.epochs = grid.budget.epochs;
    if let Some(b) = grid.budget.batch_size {
        run.train.batch_size = b;
    }
    // The cell's config, for the record and for `mmvae train --config` by hand.
    mmvae_sim::atomic::write_atomic(&dir.join("config.toml"), toml::to_string(&run)?.as_bytes())?;
    let run_dir = dir.join("run");
    let start = if run_dir.join(CHECKPOINT).exists() {
        Start::Resume {
            epochs: Some(run.train.epochs),
        }
    } else {
        Start::Fresh(&run)
    };
    pipeline::train(start, &grid.data_dir(&c.preset), &run_dir)?;
    let model = dir.join("model.safetensors");
    pipeline::pick_best(&run_dir, &model)?;
    let preset = Preset::from_name(&c.preset)?;
    let plan = Plan {
        trials: grid.budget.trials,
        seed: grid.budget.eval_seed,
        steps: DEFAULT_STEPS,
        arm: grid.budget.arm,
    };
    pipeline::evaluate_model(&model, &preset, &plan, 0, &dir.join("eval"))?;
    Ok(())
}

fn write_tables(grid: &Grid, path: &Path) -> anyhow::Result<()> {
    let b = &grid.budget;
    let md = format!(
        "# Experiment grid\n\nBudget per cell: {} demonstrations (data seed {}), {} epochs in \
         batches of {}, {} unseen test scenes (seed {}), {} steps executed; each cell's model is \
         its epoch with the lowest validation trajectory error.\n{}",
        b.demos,
        b.data_seed,
        b.epochs,
        b.batch_size
            .map_or("the base config's size".to_string(), |n| n.to_string()),
        b.trials,
        b.eval_seed,
        DEFAULT_STEPS,
        tables(grid, &|c| outcome(grid, c))
    );
    mmvae_sim::atomic::write_atomic(path, md.as_bytes())?;
    let dir = path.parent().unwrap_or(Path::new("."));
    let bars = bar_chart(grid, &|c| outcome(grid, c)).render(1000)?;
    plot::write_png(&dir.join(BARS_PNG), &bars)?;
    // Each preset's cells on one reach-threshold plot.
    for preset in &grid.presets {
        let curves: Vec<(String, Vec<(f32, f64)>)> = grid
            .cells()
            .iter()
            .filter(|c| &c.preset == preset)
            .filter_map(|c| {
                let report: Report = serde_json::from_str(&eval_json(grid, c)?).ok()?;
                let name = format!("{} {}", mixing_name(c.mixing), recon_name(c.recon));
                Some((name, report.reach_curve))
            })
            .collect();
        charts::reach_curves(
            &dir.join(format!("reach_curve-{preset}.png")),
            &format!("Reach accuracy against distance, {preset}"),
            &curves,
        )?;
    }
    Ok(())
}

/// An exclusive lock on `path` (created if missing), held while the returned file lives:
/// `wait` blocks until it is free; otherwise None when another process holds it.
fn lock(path: &Path, wait: bool) -> anyhow::Result<Option<std::fs::File>> {
    let file = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(path)
        .with_context(|| format!("lock {}", path.display()))?;
    if wait {
        file.lock()
            .with_context(|| format!("lock {}", path.display()))?;
        return Ok(Some(file));
    }
    match file.try_lock() {
        Ok(()) => Ok(Some(file)),
        Err(std::fs::TryLockError::WouldBlock) => Ok(None),
        Err(std::fs::TryLockError::Error(e)) => {
            Err(e).with_context(|| format!("lock {}", path.display()))
        }
    }
}

const CELL_LOCK: &str = ".lock";

/// Generate the cell's dataset (once for all cells and processes that share it), then train,
/// export and evaluate the cell, and write its summary. None when another process holds it.
fn run_locked_cell(
    grid_file: &Path,
    grid: &Grid,
    base: &RunConfig,
    c: &Cell,
) -> anyhow::Result<Option<()>> {
    let dir = grid.cell_dir(c);
    std::fs::create_dir_all(&dir)?;
    let Some(_held) = lock(&dir.join(CELL_LOCK), false)? else {
        return Ok(None);
    };
    if is_done(grid, c) {
        return Ok(Some(()));
    }
    let data = grid.data_dir(&c.preset);
    std::fs::create_dir_all(data.parent().unwrap_or(Path::new(".")))?;
    {
        let _data = lock(&data.with_extension("lock"), true)?;
        let preset = Preset::from_name(&c.preset)?;
        let b = &grid.budget;
        pipeline::generate_data(&preset, b.demos, b.data_seed, b.arm, &data)?;
    }
    run_cell(grid, base, c)?;
    summary::of_cell(grid_file, grid, base, c)?
        .write(&grid.cell_dir(c).join(summary::SUMMARY_JSON))?;
    Ok(Some(()))
}

/// tables.md and the plots from every finished cell under the grid's folder, one writer at a
/// time, so the last one written holds every cell finished before it.
fn gather_tables(grid: &Grid) -> anyhow::Result<PathBuf> {
    std::fs::create_dir_all(&grid.out)?;
    let _held = lock(&grid.out.join("tables.lock"), true)?;
    let table = grid.out.join("tables.md");
    write_tables(&grid.with_cells_on_disk(Path::new(EVAL_JSON)), &table)?;
    Ok(table)
}

/// Each cell with its number and state, one line each.
fn list(grid: &Grid) -> anyhow::Result<()> {
    for (i, c) in grid.cells().iter().enumerate() {
        let state = if is_done(grid, c) {
            "done"
        } else if grid.cell_dir(c).join(CELL_LOCK).exists()
            && lock(&grid.cell_dir(c).join(CELL_LOCK), false)?.is_none()
        {
            "busy"
        } else {
            "to do"
        };
        println!(
            "{i} {} {} {} {state}",
            c.preset,
            mixing_name(c.mixing),
            recon_name(c.recon)
        );
    }
    Ok(())
}

/// The batch script of `--slurm`, with absolute paths (tasks start in any folder).
fn write_sbatch(a: &ExperimentArgs, output: &Path) -> anyhow::Result<()> {
    let grid_file =
        std::fs::canonicalize(&a.grid).with_context(|| format!("grid {}", a.grid.display()))?;
    let grid = Grid::from_file(&grid_file)?;
    // Slurm opens the tasks' log files in a folder that must exist.
    std::fs::create_dir_all(grid.out.join("slurm"))?;
    let job = SlurmJob {
        partition: a.partition.clone(),
        gpus_per_task: a.gpus_per_task,
        cpus_per_task: a.cpus_per_task,
        time: a.time.clone(),
        concurrency: a.concurrency,
    };
    let mmvae = std::env::current_exe().context("the path of this mmvae binary")?;
    let script = sbatch_script(&grid, &grid_file, &mmvae, &job);
    mmvae_sim::atomic::write_atomic(output, script.as_bytes())?;
    say(&format!(
        "wrote {} ({} tasks); submit it with sbatch, then run `mmvae experiment {} --tables`",
        output.display(),
        grid.cells().len(),
        grid_file.display()
    ));
    Ok(())
}

pub fn run(a: &ExperimentArgs) -> anyhow::Result<()> {
    let grid = Grid::from_file(&a.grid)?;
    if a.list {
        return list(&grid);
    }
    if let (true, Some(output)) = (a.slurm, &a.output) {
        return write_sbatch(a, output);
    }
    if a.tables {
        let table = gather_tables(&grid)?;
        say(&format!("wrote {}", table.display()));
        return Ok(());
    }
    let base = RunConfig::from_file(&grid.base)?
        .with_train(&grid.train)
        .with_context(|| format!("grid {}", a.grid.display()))?;
    let cells = grid.cells();
    if let Some(n) = a.cell {
        let c = cells.get(n).with_context(|| {
            format!(
                "grid {} has cells 0..{}, not {n}",
                a.grid.display(),
                cells.len()
            )
        })?;
        say(&format!("[cell {n}] {}", grid.cell_dir(c).display()));
        if run_locked_cell(&a.grid, &grid, &base, c)?.is_none() {
            say(&format!("[cell {n}] busy: another process runs it"));
        }
        gather_tables(&grid)?;
        return Ok(());
    }
    // One line per cell as it starts; the bar counts the finished ones.
    let bar =
        Progress::new("experiment", cells.len() as u64, "cells").lines_every(cells.len() as u64);
    let mut busy = 0;
    for (i, c) in cells.iter().enumerate() {
        let name = grid.cell_dir(c);
        let step = format!("[{}/{}] {}", i + 1, cells.len(), name.display());
        if is_done(&grid, c) {
            say(&format!("{step}: done"));
        } else {
            say(&step);
            if run_locked_cell(&a.grid, &grid, &base, c)?.is_none() {
                say(&format!("{step}: busy, another process runs it"));
                busy += 1;
            }
            gather_tables(&grid)?;
        }
        bar.inc(1);
    }
    let table = gather_tables(&grid)?;
    let busy = match busy {
        0 => String::new(),
        n => format!(" ({n} cells still running in other processes; `--tables` gathers them)"),
    };
    bar.finish(&format!("wrote {}{busy}", table.display()));
    Ok(())
}
