//! Runs a grid's cells: each cell's dataset (shared by the cells of a preset), training, best
//! model and evaluation, under the locks that let several processes (or the tasks of a Slurm
//! array job) share one output folder; and gathers tables.md and the plots from every finished
//! cell on disk. `mmvae experiment` calls one of these per mode.

use std::path::{Path, PathBuf};

use anyhow::Context;
use mmvae_trainer::config::RunConfig;
use mmvae_trainer::progress::{say, Progress};
use mmvae_trainer::train::{checkpoint_epochs, CHECKPOINT};

use crate::charts;
use crate::eval::{Plan, Report};
use crate::experiment::{
    bar_chart, mixing_name, recon_name, sbatch_script, tables, Cell, Grid, Outcome, SlurmJob,
};
use crate::pipeline::{self, Start};
use crate::plot;
use crate::summary;
use mmvae_sim::success::DEFAULT_STEPS;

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
    run.model.mixing = c.mixing;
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
    pipeline::train(start, &[grid.data_dir(c.preset)], &run_dir)?;
    let model = dir.join("model.safetensors");
    pipeline::pick_best(&run_dir, &model)?;
    let plan = Plan {
        trials: grid.budget.trials,
        seed: grid.budget.eval_seed,
        steps: DEFAULT_STEPS,
        arm: grid.budget.arm,
        scored_draws: 0,
    };
    pipeline::evaluate_model(&model, &c.preset, &plan, 0, &dir.join("eval"))?;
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
    for &preset in &grid.presets {
        let curves: Vec<(String, Vec<(f32, f64)>)> = grid
            .cells()
            .iter()
            .filter(|c| c.preset == preset)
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
    let data = grid.data_dir(c.preset);
    std::fs::create_dir_all(data.parent().unwrap_or(Path::new(".")))?;
    {
        let _data = lock(&data.with_extension("lock"), true)?;
        let b = &grid.budget;
        pipeline::generate_data(&c.preset, b.demos, b.data_seed, b.arm, &data)?;
    }
    run_cell(grid, base, c)?;
    summary::of_cell(grid_file, grid, base, c)?
        .write(&grid.cell_dir(c).join(summary::SUMMARY_JSON))?;
    Ok(Some(()))
}

/// tables.md and the plots from every finished cell under the grid's folder, one writer at a
/// time, so the last one written holds every cell finished before it.
pub fn gather_tables(grid: &Grid) -> anyhow::Result<PathBuf> {
    std::fs::create_dir_all(&grid.out)?;
    let _held = lock(&grid.out.join("tables.lock"), true)?;
    let table = grid.out.join("tables.md");
    write_tables(&grid.with_cells_on_disk(Path::new(EVAL_JSON)), &table)?;
    Ok(table)
}

/// Where a cell stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CellState {
    Done,
    /// Another process holds its lock.
    Busy,
    ToDo,
}

impl CellState {
    pub fn name(self) -> &'static str {
        match self {
            CellState::Done => "done",
            CellState::Busy => "busy",
            CellState::ToDo => "to do",
        }
    }
}

/// Every cell of the grid, in `--list` order, with its state.
pub fn cell_states(grid: &Grid) -> anyhow::Result<Vec<(Cell, CellState)>> {
    grid.cells()
        .into_iter()
        .map(|c| {
            let lock_file = grid.cell_dir(&c).join(CELL_LOCK);
            let state = if is_done(grid, &c) {
                CellState::Done
            } else if lock_file.exists() && lock(&lock_file, false)?.is_none() {
                CellState::Busy
            } else {
                CellState::ToDo
            };
            Ok((c, state))
        })
        .collect()
}

/// Write the batch script that runs every cell of `grid_file` as one task of a Slurm array job,
/// with absolute paths (tasks start in any folder); returns the number of tasks.
pub fn write_sbatch(grid_file: &Path, job: &SlurmJob, output: &Path) -> anyhow::Result<usize> {
    let grid_file = std::fs::canonicalize(grid_file)
        .with_context(|| format!("grid {}", grid_file.display()))?;
    let grid = Grid::from_file(&grid_file)?;
    // Slurm opens the tasks' log files in a folder that must exist.
    std::fs::create_dir_all(grid.out.join("slurm"))?;
    let mmvae = std::env::current_exe().context("the path of this mmvae binary")?;
    let script = sbatch_script(&grid, &grid_file, &mmvae, job);
    mmvae_sim::atomic::write_atomic(output, script.as_bytes())?;
    Ok(grid.cells().len())
}

/// The grid's base config with its `[train]` keys.
fn base_config(grid_file: &Path, grid: &Grid) -> anyhow::Result<RunConfig> {
    RunConfig::from_file(&grid.base)?
        .with_train(&grid.train)
        .with_context(|| format!("grid {}", grid_file.display()))
}

/// Cell `n` alone (one task of an array job), then the tables of every finished cell.
pub fn run_one_cell(grid_file: &Path, grid: &Grid, n: usize) -> anyhow::Result<()> {
    let base = base_config(grid_file, grid)?;
    let cells = grid.cells();
    let c = cells.get(n).with_context(|| {
        format!(
            "grid {} has cells 0..{}, not {n}",
            grid_file.display(),
            cells.len()
        )
    })?;
    say(&format!("[cell {n}] {}", grid.cell_dir(c).display()));
    if run_locked_cell(grid_file, grid, &base, c)?.is_none() {
        say(&format!("[cell {n}] busy: another process runs it"));
    }
    gather_tables(grid)?;
    Ok(())
}

/// Every cell not done and not busy in another process, the tables after each; returns the
/// tables' path and the number of cells left to other processes.
pub fn run_grid(grid_file: &Path, grid: &Grid) -> anyhow::Result<(PathBuf, usize)> {
    let base = base_config(grid_file, grid)?;
    let cells = grid.cells();
    // One line per cell as it starts; the bar counts the finished ones.
    let bar =
        Progress::new("experiment", cells.len() as u64, "cells").lines_every(cells.len() as u64);
    let mut busy = 0;
    for (i, c) in cells.iter().enumerate() {
        let name = grid.cell_dir(c);
        let step = format!("[{}/{}] {}", i + 1, cells.len(), name.display());
        if is_done(grid, c) {
            say(&format!("{step}: done"));
        } else {
            say(&step);
            if run_locked_cell(grid_file, grid, &base, c)?.is_none() {
                say(&format!("{step}: busy, another process runs it"));
                busy += 1;
            }
            gather_tables(grid)?;
        }
        bar.inc(1);
    }
    let table = gather_tables(grid)?;
    bar.finish(&format!("wrote {}", table.display()));
    Ok((table, busy))
}
