//! `mmvae experiment GRID.toml`: generate each preset's dataset, then train, export and
//! evaluate every cell of the grid, one folder per cell, and write the paper-layout tables.
//! Re-running resumes: finished shards, checkpoints and evaluations are kept.

use std::path::{Path, PathBuf};

use anyhow::Context;
use mmvae_trainer::config::RunConfig;
use mmvae_trainer::eval::{Report, DEFAULT_STEPS};
use mmvae_trainer::experiment::{bar_chart, mixing_name, recon_name, tables, Cell, Grid, Outcome};
use mmvae_trainer::plot;
use mmvae_trainer::progress::{say, Progress};
use mmvae_trainer::summary;
use mmvae_trainer::train::{checkpoint_epochs, BEST, CHECKPOINT};

use super::{data, eval, export, train};

#[derive(clap::Args)]
pub struct ExperimentArgs {
    /// Grid file, e.g. trainer/configs/grid-cpu.toml.
    pub grid: PathBuf,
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

/// Train (or resume), export and evaluate one cell.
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
    let config = dir.join("config.toml");
    mmvae_sim::atomic::write_atomic(&config, toml::to_string(&run)?.as_bytes())?;
    let run_dir = dir.join("run");
    train::run(&train::TrainArgs {
        config: Some(config),
        data: grid.data_dir(&c.preset),
        resume: run_dir.join(CHECKPOINT).exists(),
        out: run_dir.clone(),
    })?;
    // The epoch with the lowest validation trajectory error, else the last one.
    let model = dir.join("model.safetensors");
    match std::fs::read(run_dir.join(BEST)) {
        Ok(bytes) => mmvae_sim::atomic::write_atomic(&model, &bytes)?,
        Err(_) => export::run(&export::ExportArgs {
            run_dir,
            output: model.clone(),
        })?,
    }
    eval::run(&eval::EvalArgs {
        model,
        preset: c.preset.clone(),
        trials: grid.budget.trials,
        seed: grid.budget.eval_seed,
        steps: DEFAULT_STEPS,
        arm: grid.budget.arm,
        render: 0,
        out: Some(dir.join("eval")),
    })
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
        plot::reach_curves(
            &dir.join(format!("reach_curve-{preset}.png")),
            &format!("Reach accuracy against distance, {preset}"),
            &curves,
        )?;
    }
    Ok(())
}

pub fn run(a: &ExperimentArgs) -> anyhow::Result<()> {
    let grid = Grid::from_file(&a.grid)?;
    let base = RunConfig::from_file(&grid.base)?
        .with_train(&grid.train)
        .with_context(|| format!("grid {}", a.grid.display()))?;
    let table = grid.out.join("tables.md");
    let cells = grid.cells();
    // One line per cell as it starts; the bar counts the finished ones.
    let bar =
        Progress::new("experiment", cells.len() as u64, "cells").lines_every(cells.len() as u64);
    for (i, c) in cells.iter().enumerate() {
        let name = grid.cell_dir(c);
        if is_done(&grid, c) {
            say(&format!(
                "[{}/{}] {}: done",
                i + 1,
                cells.len(),
                name.display()
            ));
            bar.inc(1);
            continue;
        }
        say(&format!("[{}/{}] {}", i + 1, cells.len(), name.display()));
        data::run(&data::DataArgs {
            command: data::DataCommand::Gen(data::GenArgs {
                preset: c.preset.clone(),
                n: grid.budget.demos,
                seed: grid.budget.data_seed,
                arm: grid.budget.arm,
                out: grid.data_dir(&c.preset),
            }),
        })?;
        run_cell(&grid, &base, c)?;
        summary::of_cell(&a.grid, &grid, &base, c)?
            .write(&grid.cell_dir(c).join(summary::SUMMARY_JSON))?;
        write_tables(&grid, &table)?;
        bar.inc(1);
    }
    write_tables(&grid, &table)?;
    bar.finish(&format!("wrote {}", table.display()));
    Ok(())
}
