//! The experiment grid (presets x mixings x reconstruction losses at one budget): its TOML
//! file, the folder of every run, and our accuracies laid out as the paper's Tables I and II
//! with the paper's numbers beside them. `mmvae experiment` (cli/experiment.rs) runs it.

use std::path::{Component, Path, PathBuf};

use anyhow::{bail, Context};
use mmvae_runtime::Mixing;
use mmvae_sim::presets::{Layout, Preset};
use mmvae_sim::scene::Task;
use mmvae_sim::settings::{ArmDrive, SimSettings};
use mmvae_trainer::config::{from_toml, TrainOverrides};
use mmvae_trainer::loss::Recon;
use serde::Deserialize;

use crate::charts::BarChart;
use crate::paper;

/// A grid file. Paths inside it are relative to the file itself.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Grid {
    /// The run config every cell starts from (e.g. `cpu-small.toml`).
    pub base: PathBuf,
    /// Where datasets, runs and tables go.
    pub out: PathBuf,
    pub presets: Vec<Preset>,
    pub mixings: Vec<Mixing>,
    pub recons: Vec<Recon>,
    pub budget: Budget,
    /// `[train]` keys that replace the base config's in every cell (none when absent).
    #[serde(default)]
    pub train: TrainOverrides,
}

/// What every cell gets: the same data, epochs and test scenes.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Budget {
    /// Demonstrations generated per preset (the paper: 10,000 per single task).
    pub demos: usize,
    /// Training epochs (the paper: 400).
    pub epochs: usize,
    /// Training batch size (the base config's when absent): small data needs more steps.
    #[serde(default)]
    pub batch_size: Option<usize>,
    /// Unseen test scenes per run (the paper: 500).
    pub trials: usize,
    pub data_seed: u64,
    pub eval_seed: u64,
    /// The arm drive that generates the demonstrations and executes the evaluations
    /// (the simulator's default, motors, when absent).
    #[serde(default = "default_arm")]
    pub arm: ArmDrive,
}

fn default_arm() -> ArmDrive {
    SimSettings::default().arm
}

/// One cell of the grid and its folders.
#[derive(Debug, Clone, PartialEq)]
pub struct Cell {
    pub preset: Preset,
    pub mixing: Mixing,
    pub recon: Recon,
}

/// `dir/rel` with each `name/..` pair dropped, so that the commands a grid's summaries hold read
/// `runs/grid-x/...`, not `lab/grids/../../runs/grid-x/...` (lexically: no link is resolved).
fn joined(dir: &Path, rel: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for c in dir.join(rel).components() {
        match c {
            Component::ParentDir
                if matches!(out.components().next_back(), Some(Component::Normal(_))) =>
            {
                out.pop();
            }
            c => out.push(c),
        }
    }
    if out.as_os_str().is_empty() {
        out.push(".");
    }
    out
}

impl Grid {
    /// Read and check a grid file; relative paths are resolved against its folder.
    pub fn from_file(path: &Path) -> anyhow::Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let mut g: Grid = from_toml(&text).with_context(|| format!("grid {}", path.display()))?;
        let dir = path.parent().unwrap_or(Path::new("."));
        g.base = joined(dir, &g.base);
        g.out = joined(dir, &g.out);
        g.check()
            .with_context(|| format!("grid {}", path.display()))?;
        // The base config and the grid's [train] values are checked now, not at the first cell.
        mmvae_trainer::config::RunConfig::from_file(&g.base)
            .and_then(|base| base.with_train(&g.train))
            .with_context(|| format!("grid {}", path.display()))?;
        Ok(g)
    }

    fn check(&self) -> anyhow::Result<()> {
        let b = &self.budget;
        let empty = [
            (self.presets.is_empty(), "presets"),
            (self.mixings.is_empty(), "mixings"),
            (self.recons.is_empty(), "recons"),
            (b.demos == 0, "budget.demos"),
            (b.epochs == 0, "budget.epochs"),
            (b.trials == 0, "budget.trials"),
        ];
        match empty.iter().find(|(bad, _)| *bad) {
            Some((_, what)) => bail!("{what} must not be empty or zero"),
            None => Ok(()),
        }
    }

    /// Every cell, preset-major (a preset's dataset serves all of its cells in a row).
    pub fn cells(&self) -> Vec<Cell> {
        let mut cells = Vec::new();
        for &preset in &self.presets {
            for &mixing in &self.mixings {
                for &recon in &self.recons {
                    cells.push(Cell {
                        preset,
                        mixing,
                        recon,
                    });
                }
            }
        }
        cells
    }

    pub fn data_dir(&self, preset: Preset) -> PathBuf {
        self.out.join("data").join(preset.name())
    }

    pub fn cell_dir(&self, c: &Cell) -> PathBuf {
        self.out.join(c.preset.name()).join(format!(
            "{}-{}",
            mixing_name(c.mixing),
            recon_name(c.recon)
        ))
    }
}

impl Grid {
    /// This grid widened by every evaluated cell found under `out` (cells of other grids that
    /// share the folder): the tables and plots then show every finished cell on disk.
    /// `evaluated` is a cell folder's evaluation file, relative to the folder.
    pub fn with_cells_on_disk(&self, evaluated: &Path) -> Grid {
        let mut g = self.clone();
        let Ok(presets) = std::fs::read_dir(&self.out) else {
            return g;
        };
        for preset in presets.flatten() {
            let Ok(found) = Preset::from_name(&preset.file_name().to_string_lossy()) else {
                continue; // data/, tables.md, ...
            };
            for cell in std::fs::read_dir(preset.path())
                .into_iter()
                .flatten()
                .flatten()
            {
                let folder = cell.file_name().to_string_lossy().into_owned();
                let Some((m, r)) = parse_cell_folder(&folder) else {
                    continue;
                };
                if !cell.path().join(evaluated).is_file() {
                    continue;
                }
                if !g.presets.contains(&found) {
                    g.presets.push(found);
                }
                if !g.mixings.contains(&m) {
                    g.mixings.push(m);
                }
                if !g.recons.contains(&r) {
                    g.recons.push(r);
                }
            }
        }
        g
    }
}

/// (mixing, recon) of a cell folder name such as `mopoe-sigma`.
fn parse_cell_folder(name: &str) -> Option<(Mixing, Recon)> {
    let (m, r) = name.split_once('-')?;
    let m = [Mixing::Mvae, Mixing::Mmvae, Mixing::Mopoe]
        .into_iter()
        .find(|&x| mixing_name(x) == m)?;
    let r = [Recon::Mse, Recon::Sigma]
        .into_iter()
        .find(|&x| recon_name(x) == r)?;
    Some((m, r))
}

/// The Slurm resources of an array job that runs a grid, one cell per task.
#[derive(Debug, Clone)]
pub struct SlurmJob {
    pub partition: Option<String>,
    /// GPUs per task (0: none asked for).
    pub gpus_per_task: u32,
    pub cpus_per_task: u32,
    /// Time limit of one task, in Slurm's format (`HH:MM:SS`, `D-HH:MM:SS`).
    pub time: String,
    /// Tasks running at once (the `%K` of `--array`).
    pub concurrency: usize,
}

/// A batch script running every cell of the grid file `grid_file` as one task of an array job
/// (`SLURM_ARRAY_TASK_ID` = the cell's number in `mmvae experiment --list`), logs under
/// `out/slurm/`. `mmvae` is the binary the tasks run.
pub fn sbatch_script(grid: &Grid, grid_file: &Path, mmvae: &Path, job: &SlurmJob) -> String {
    let cells = grid.cells().len();
    let name = grid_file
        .file_stem()
        .map_or("grid".into(), |s| s.to_string_lossy().into_owned());
    let mut s = format!(
        "#!/bin/bash\n# {cells} cells of {}, one per task: `mmvae experiment --cell N`.\n\
         # Submit: sbatch {{this file}}; afterwards: mmvae experiment {} --tables\n\
         #SBATCH --job-name=mmvae-{name}\n#SBATCH --array=0-{}%{}\n\
         #SBATCH --cpus-per-task={}\n#SBATCH --time={}\n#SBATCH --output={}/slurm/%A_%a.log\n",
        grid_file.display(),
        grid_file.display(),
        cells.saturating_sub(1),
        job.concurrency.max(1),
        job.cpus_per_task.max(1),
        job.time,
        grid.out.display(),
    );
    if let Some(p) = &job.partition {
        s += &format!("#SBATCH --partition={p}\n");
    }
    if job.gpus_per_task > 0 {
        s += &format!("#SBATCH --gpus-per-task={}\n", job.gpus_per_task);
    }
    s += &format!(
        "set -euo pipefail\nexec '{}' experiment '{}' --cell \"$SLURM_ARRAY_TASK_ID\"\n",
        mmvae.display(),
        grid_file.display()
    );
    s
}

pub fn mixing_name(m: Mixing) -> &'static str {
    match m {
        Mixing::Mvae => "mvae",
        Mixing::Mmvae => "mmvae",
        Mixing::Mopoe => "mopoe",
    }
}

pub fn recon_name(r: Recon) -> &'static str {
    match r {
        Recon::Mse => "mse",
        Recon::Sigma => "sigma",
    }
}

/// The two accuracies of a finished cell, from its eval.json.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outcome {
    pub paper: f64,
    pub code: f64,
    /// Written after our figure in the tables: the recipe's legend mark, empty for none.
    pub mark: &'static str,
}

impl Outcome {
    pub fn from_eval_json(text: &str) -> anyhow::Result<Self> {
        let v: serde_json::Value = serde_json::from_str(text)?;
        let field = |k: &str| {
            v.get(k)
                .and_then(|x| x.as_f64())
                .with_context(|| format!("eval.json has no number `{k}`"))
        };
        Ok(Self {
            paper: field("accuracy_paper")?,
            code: field("accuracy_code")?,
            mark: "",
        })
    }
}

/// "ours (code) / paper" for one cell: ours under the paper's text and, in brackets, under the
/// authors' code; "-" where a side has no number.
fn cell_text(ours: Option<Outcome>, paper: Option<u8>) -> String {
    let ours = ours.map_or("-".to_string(), |o| {
        format!(
            "**{:.0}**{} ({:.0})",
            o.paper * 100.0,
            o.mark,
            o.code * 100.0
        )
    });
    let paper = paper.map_or("-".to_string(), |p| p.to_string());
    format!("{ours} / {paper}")
}

/// One table row: heading, mixing, then a cell per preset; None when the grid has none of them.
fn row(
    grid: &Grid,
    (heading, m, r): (&str, Mixing, Recon),
    presets: &[Preset],
    outcome: &dyn Fn(&Cell) -> Option<Outcome>,
) -> Option<String> {
    let has = |p: &Preset| grid.presets.contains(p);
    if !presets.iter().any(has) {
        return None;
    }
    let mut md = format!("| {heading} | {} |", mixing_name(m));
    for preset in presets {
        let cell = Cell {
            preset: *preset,
            mixing: m,
            recon: r,
        };
        let ours = has(preset).then(|| outcome(&cell)).flatten();
        md += &format!(" {} |", cell_text(ours, paper::accuracy(preset, m, r)));
    }
    Some(md + "\n")
}

/// The presets of a table row, in column order.
fn presets_of(cells: impl Iterator<Item = (Vec<Task>, Layout)>) -> Vec<Preset> {
    cells
        .map(|(tasks, layout)| paper::preset(&tasks, layout).expect("a table cell is a preset"))
        .collect()
}

/// Markdown tables in the layout of the paper's Tables I and II for every (mixing, recon) of
/// the grid; `outcome` looks a finished cell up. Rows with no cell in the grid are left out,
/// and so is a table without rows.
pub fn tables(grid: &Grid, outcome: &dyn Fn(&Cell) -> Option<Outcome>) -> String {
    let mut md = String::new();
    for &r in &grid.recons {
        let mut rows = String::new();
        for (complexity, heading) in paper::TABLE1_ROWS {
            let presets = presets_of(
                paper::TABLE1_COLUMNS
                    .iter()
                    .map(|(tasks, _)| (tasks.to_vec(), Layout::Tabletop(complexity))),
            );
            for &m in &grid.mixings {
                rows += &row(grid, (heading, m, r), &presets, outcome).unwrap_or_default();
            }
        }
        if !rows.is_empty() {
            md += &format!(
                "\n### Table I layout: scene complexity, {} loss\n\nEach cell: ours under the \
                 paper's criterion (and the authors' code's) / the paper, accuracy %.\n\n| scene \
                 | model |",
                recon_name(r)
            );
            md += &paper::TABLE1_COLUMNS
                .map(|(_, h)| format!(" {h} |"))
                .concat();
            md += &format!(
                "\n|---|---|{}\n{rows}",
                "---|".repeat(paper::TABLE1_COLUMNS.len())
            );
        }
        let mut rows = String::new();
        for (task, heading) in paper::TABLE2_ROWS {
            let presets = presets_of(
                paper::TABLE2_COLUMNS
                    .iter()
                    .map(|(v, _)| (vec![task], Layout::Drawer(*v))),
            );
            for &m in &grid.mixings {
                rows += &row(grid, (heading, m, r), &presets, outcome).unwrap_or_default();
            }
        }
        if !rows.is_empty() {
            md += &format!(
                "\n### Table II layout: task length x variability, {} loss\n\n| task | model |{}\n|---|---|---|---|---|\n{rows}",
                recon_name(r),
                paper::TABLE2_COLUMNS.map(|(_, h)| format!(" {h} |")).concat()
            );
        }
    }
    md
}

/// Our cells beside the paper's as bars (%), one row per cell of the grid: ours under the
/// paper's criterion, under the authors' code, and the paper's number where it reports one.
pub fn bar_chart(grid: &Grid, outcome: &dyn Fn(&Cell) -> Option<Outcome>) -> BarChart {
    let rows = grid
        .cells()
        .iter()
        .map(|c| {
            let ours = outcome(c);
            let paper = paper::accuracy(&c.preset, c.mixing, c.recon);
            let label = format!(
                "{} {} {}",
                c.preset,
                mixing_name(c.mixing),
                recon_name(c.recon)
            );
            let values = vec![
                ours.map(|o| 100.0 * o.paper),
                ours.map(|o| 100.0 * o.code),
                paper.map(f64::from),
            ];
            (label, values)
        })
        .collect();
    BarChart {
        title: format!(
            "Ours beside the paper ({} test scenes a cell)",
            grid.budget.trials
        ),
        x_desc: "accuracy (%)".into(),
        kinds: vec![
            "ours, paper's criterion".into(),
            "ours, authors' code".into(),
            "paper".into(),
        ],
        rows,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_grid_s_relative_paths_drop_their_parent_steps() {
        let j = |d: &str, r: &str| joined(Path::new(d), Path::new(r));
        assert_eq!(
            j("lab/grids", "../../runs/grid-x"),
            Path::new("runs/grid-x")
        );
        assert_eq!(j("/a/b", "../c"), Path::new("/a/c"));
        assert_eq!(j("lab", "../.."), Path::new(".."));
        assert_eq!(j("", "x.toml"), Path::new("x.toml"));
        assert_eq!(j("lab", ".."), Path::new("."));
        assert_eq!(j("a", "/abs/out"), Path::new("/abs/out"));
    }

    fn grid(presets: &[&str]) -> Grid {
        Grid {
            base: "cpu-small.toml".into(),
            out: "out".into(),
            presets: presets.iter().map(|s| s.parse().unwrap()).collect(),
            mixings: vec![Mixing::Mvae, Mixing::Mmvae],
            recons: vec![Recon::Sigma],
            budget: Budget {
                demos: 10,
                epochs: 1,
                batch_size: None,
                trials: 2,
                data_seed: 1,
                eval_seed: 2,
                arm: ArmDrive::Motors,
            },
            train: TrainOverrides::default(),
        }
    }

    #[test]
    fn tables_show_ours_beside_the_paper_and_only_the_grids_rows() {
        let g = grid(&["reach-random", "reach-var2"]);
        let md = tables(&g, &|c| {
            (c.preset.name() == "reach-random" && c.mixing == Mixing::Mvae).then_some(Outcome {
                paper: 0.985,
                code: 0.99,
                mark: "",
            })
        });
        assert!(
            md.contains("| 1 random | mvae | **98** (99) / 97 | - / 67 |"),
            "{md}"
        );
        // A cell of the grid without a result yet, and a preset outside the grid.
        assert!(
            md.contains("| 1 random | mmvae | - / 35 | - / 13 |"),
            "{md}"
        );
        assert!(!md.contains("| 1 fixed |"), "{md}");
        assert!(
            md.contains("| reach | mvae | - / 100 | - / 97 | - / 92 |"),
            "{md}"
        );
        assert!(!md.contains("+close"), "{md}");
    }

    #[test]
    fn bars_show_ours_under_both_criteria_beside_the_paper() {
        let g = grid(&["reach-random", "reach-var2"]);
        let chart = bar_chart(&g, &|c| {
            (c.preset.name() == "reach-random" && c.mixing == Mixing::Mvae).then_some(Outcome {
                paper: 0.5,
                code: 0.75,
                mark: "",
            })
        });
        assert_eq!(chart.rows.len(), 4);
        assert_eq!(chart.rows[0].0, "reach-random mvae sigma");
        assert_eq!(chart.rows[0].1, [Some(50.0), Some(75.0), Some(97.0)]);
        // No result yet for MMVAE; Table II has MMVAE sigma-VAE numbers.
        assert_eq!(chart.rows[3].1, [None, None, Some(67.0)]);
    }

    #[test]
    fn cells_are_preset_major_and_have_their_own_folders() {
        let g = grid(&["reach-fixed", "left-fixed"]);
        let cells = g.cells();
        assert_eq!(cells.len(), 4);
        assert_eq!(cells[1].preset.name(), "reach-fixed");
        assert_eq!(cells[1].mixing, Mixing::Mmvae);
        assert_eq!(
            g.cell_dir(&cells[1]),
            Path::new("out/reach-fixed/mmvae-sigma")
        );
        assert_eq!(g.data_dir(g.presets[1]), Path::new("out/data/left-fixed"));
    }

    #[test]
    fn a_bad_grid_names_what_is_wrong() {
        let dir = tempfile::tempdir().unwrap();
        let write = |body: &str| {
            let p = dir.path().join("g.toml");
            std::fs::write(&p, body).unwrap();
            Grid::from_file(&p).unwrap_err()
        };
        let ok_budget =
            "[budget]\ndemos = 5\nepochs = 1\ntrials = 1\ndata_seed = 1\neval_seed = 2\n";
        let head = "base = \"b.toml\"\nout = \"o\"\nmixings = [\"mvae\"]\nrecons = [\"sigma\"]\n";
        let e = write(&format!("{head}presets = [\"reach-nowhere\"]\n{ok_budget}"));
        assert!(format!("{e:#}").contains("reach-nowhere"), "{e:#}");
        let e = write(&format!("{head}presets = []\n{ok_budget}"));
        assert!(format!("{e:#}").contains("presets"), "{e:#}");
        let e = write(&format!(
            "{head}presets = [\"reach-fixed\"]\n{}",
            ok_budget.replace("epochs = 1", "epochs = 0")
        ));
        assert!(format!("{e:#}").contains("budget.epochs"), "{e:#}");
        let e = write(&format!(
            "{head}presets = [\"reach-fixed\"]\nmixing = 3\n{ok_budget}"
        ));
        assert!(format!("{e:#}").contains("mixing"), "{e:#}");

        // The base config and the [train] keys are checked when the grid is read.
        let cpu_small = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../trainer/configs/cpu-small.toml"
        );
        let base = std::fs::read_to_string(cpu_small).unwrap().replacen(
            "[model]\n",
            "[model]\nlatent_dimm = 3\n",
            1,
        );
        std::fs::write(dir.path().join("b.toml"), base).unwrap();
        let grid = format!("{head}presets = [\"reach-fixed\"]\n{ok_budget}");
        let e = format!("{:#}", write(&grid));
        assert!(
            e.contains("`latent_dimm`") && e.contains("b.toml") && e.contains("g.toml"),
            "{e}"
        );
        let grid = grid.replace("b.toml", cpu_small) + "[train]\nepochz = 3\n";
        let e = format!("{:#}", write(&grid));
        assert!(e.contains("epochz") && e.contains("g.toml"), "{e}");
    }

    #[test]
    fn an_eval_report_without_accuracy_is_an_error() {
        let o = Outcome::from_eval_json(r#"{"accuracy_paper": 0.5, "accuracy_code": 0.25}"#);
        assert_eq!(
            o.unwrap(),
            Outcome {
                paper: 0.5,
                code: 0.25,
                mark: ""
            }
        );
        let e = Outcome::from_eval_json(r#"{"accuracy_paper": 0.5}"#).unwrap_err();
        assert!(e.to_string().contains("accuracy_code"), "{e}");
    }
}
