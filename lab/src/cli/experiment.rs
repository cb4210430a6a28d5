//! `mmvae experiment GRID.toml`: generate each preset's dataset, then train, export and
//! evaluate every cell of the grid, one folder per cell, and write the paper-layout tables.
//! Re-running resumes: finished shards, checkpoints and evaluations are kept. Several processes
//! may share the output folder: a cell is locked while one runs it, a dataset while one
//! generates it, and the tables are gathered from every finished cell on disk. `--cell N`,
//! `--slurm` and `--tables` run a grid as a Slurm array job (docs/cluster.md).

use std::path::PathBuf;

use mmvae_lab::experiment::{mixing_name, recon_name, Grid, SlurmJob};
use mmvae_lab::runner;
use mmvae_trainer::progress::say;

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

pub fn run(a: &ExperimentArgs) -> anyhow::Result<()> {
    let grid = Grid::from_file(&a.grid)?;
    if a.list {
        for (i, (c, state)) in runner::cell_states(&grid)?.iter().enumerate() {
            let (m, r) = (mixing_name(c.mixing), recon_name(c.recon));
            println!("{i} {} {m} {r} {}", c.preset, state.name());
        }
    } else if let (true, Some(output)) = (a.slurm, &a.output) {
        let job = SlurmJob {
            partition: a.partition.clone(),
            gpus_per_task: a.gpus_per_task,
            cpus_per_task: a.cpus_per_task,
            time: a.time.clone(),
            concurrency: a.concurrency,
        };
        let tasks = runner::write_sbatch(&a.grid, &job, output)?;
        say(&format!(
            "wrote {} ({tasks} tasks); submit it with sbatch, then run `mmvae experiment {} \
             --tables`",
            output.display(),
            a.grid.display()
        ));
    } else if a.tables {
        let table = runner::gather_tables(&grid)?;
        say(&format!("wrote {}", table.display()));
    } else if let Some(n) = a.cell {
        runner::run_one_cell(&a.grid, &grid, n)?;
    } else {
        let (_, busy) = runner::run_grid(&a.grid, &grid)?;
        if busy > 0 {
            say(&format!(
                "{busy} cells still running in other processes; `--tables` gathers them"
            ));
        }
    }
    Ok(())
}
