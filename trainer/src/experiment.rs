//! The experiment grid (presets x mixings x reconstruction losses at one budget): its TOML
//! file, the folder of every run, and our accuracies laid out as the paper's Tables I and II
//! with the paper's numbers beside them. `mmvae experiment` (cli/experiment.rs) runs it.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use mmvae_runtime::Mixing;
use mmvae_sim::presets::Preset;
use mmvae_sim::settings::{ArmDrive, SimSettings};
use serde::Deserialize;

use crate::loss::Recon;
use crate::plot::BarChart;

/// A grid file. Paths inside it are relative to the file itself.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Grid {
    /// The run config every cell starts from (e.g. `cpu-small.toml`).
    pub base: PathBuf,
    /// Where datasets, runs and tables go.
    pub out: PathBuf,
    pub presets: Vec<String>,
    pub mixings: Vec<Mixing>,
    pub recons: Vec<Recon>,
    pub budget: Budget,
    /// `[train]` keys that replace the base config's in every cell (none when absent).
    #[serde(default)]
    pub train: toml::Table,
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
    pub preset: String,
    pub mixing: Mixing,
    pub recon: Recon,
}

impl Grid {
    /// Read and check a grid file; relative paths are resolved against its folder.
    pub fn from_file(path: &Path) -> anyhow::Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let mut g: Grid =
            toml::from_str(&text).with_context(|| format!("grid {}", path.display()))?;
        let dir = path.parent().unwrap_or(Path::new("."));
        g.base = dir.join(&g.base);
        g.out = dir.join(&g.out);
        g.check()
            .with_context(|| format!("grid {}", path.display()))?;
        // The base config and the grid's [train] keys are checked now, not at the first cell.
        crate::config::RunConfig::from_file(&g.base)
            .and_then(|base| base.with_train(&g.train))
            .with_context(|| format!("grid {}", path.display()))?;
        Ok(g)
    }

    fn check(&self) -> anyhow::Result<()> {
        for p in &self.presets {
            Preset::from_name(p)?;
        }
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
        for preset in &self.presets {
            for &mixing in &self.mixings {
                for &recon in &self.recons {
                    cells.push(Cell {
                        preset: preset.clone(),
                        mixing,
                        recon,
                    });
                }
            }
        }
        cells
    }

    pub fn data_dir(&self, preset: &str) -> PathBuf {
        self.out.join("data").join(preset)
    }

    pub fn cell_dir(&self, c: &Cell) -> PathBuf {
        self.out
            .join(&c.preset)
            .join(format!("{}-{}", mixing_name(c.mixing), recon_name(c.recon)))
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
            let name = preset.file_name().to_string_lossy().into_owned();
            if Preset::from_name(&name).is_err() {
                continue; // data/, tables.md, ...
            }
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
                if !g.presets.contains(&name) {
                    g.presets.push(name.clone());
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

/// Table I's task columns: (preset prefix, heading).
const TABLE1_TASKS: [(&str, &str); 6] = [
    ("reach", "reach"),
    ("left", "move left"),
    ("right", "move right"),
    ("lift", "lift"),
    ("right-lift", "2 actions"),
    ("right-left-lift", "3 actions"),
];
const TABLE1_SCENES: [(&str, &str); 4] = [
    ("fixed", "1 fixed"),
    ("random", "1 random"),
    ("1distractor", "+1 distractor"),
    ("2distractors", "+2 distractors"),
];
const TABLE2_TASKS: [(&str, &str); 4] = [
    ("reach", "reach"),
    ("reach-lift", "reach+lift"),
    ("reach-lift-insert", "+insert"),
    ("reach-lift-insert-close", "+close"),
];

/// The paper's Table I (MSE, sigma-VAE) in task-column order, per scene row and mixing.
fn table1(scene: &str, m: Mixing) -> Option<([u8; 6], [u8; 6])> {
    use Mixing::*;
    Some(match (scene, m) {
        ("fixed", Mvae) => ([100, 100, 100, 100, 59, 28], [100, 100, 100, 100, 67, 30]),
        ("fixed", Mmvae) => ([100, 100, 100, 100, 100, 67], [100; 6]),
        ("fixed", Mopoe) => ([100, 100, 100, 100, 66, 12], [100, 100, 100, 100, 67, 22]),
        ("random", Mvae) => ([67, 50, 51, 39, 22, 18], [97, 67, 63, 54, 28, 20]),
        ("random", Mmvae) => ([7, 5, 1, 4, 4, 1], [35, 13, 5, 9, 4, 6]),
        ("random", Mopoe) => ([5, 11, 8, 2, 4, 10], [60, 11, 17, 10, 15, 21]),
        ("1distractor", Mvae) => ([21, 19, 21, 10, 16, 12], [32, 21, 23, 14, 19, 12]),
        ("1distractor", Mmvae) => ([5, 2, 6, 3, 3, 1], [7, 6, 6, 4, 4, 3]),
        ("1distractor", Mopoe) => ([10, 10, 8, 2, 4, 6], [21, 12, 15, 4, 6, 6]),
        ("2distractors", Mvae) => ([15, 15, 11, 4, 10, 6], [20, 16, 14, 6, 10, 7]),
        ("2distractors", Mmvae) => ([0, 0, 1, 0, 1, 4], [6, 5, 2, 1, 4, 5]),
        ("2distractors", Mopoe) => ([8, 8, 6, 1, 3, 3], [9, 10, 10, 3, 7, 3]),
        _ => return None,
    })
}

/// The paper's Table II (sigma-VAE only; MVAE and MMVAE), Var. 1-3, in task-row order.
fn table2(task: usize, m: Mixing) -> Option<[u8; 3]> {
    let mvae = [[100, 97, 92], [72, 54, 50], [58, 45, 37], [16, 14, 13]];
    let mmvae = [[69, 67, 64], [52, 39, 25], [39, 12, 11], [1, 0, 0]];
    match m {
        Mixing::Mvae => mvae.get(task).copied(),
        Mixing::Mmvae => mmvae.get(task).copied(),
        Mixing::Mopoe => None,
    }
}

/// The paper's accuracy (%) for a preset, mixing and loss, where the paper reports one.
pub fn paper_accuracy(preset: &str, m: Mixing, r: Recon) -> Option<u8> {
    for (i, (task, _)) in TABLE1_TASKS.iter().enumerate() {
        for (scene, _) in TABLE1_SCENES {
            if preset == format!("{task}-{scene}") {
                let (mse, sigma) = table1(scene, m)?;
                return Some(if r == Recon::Mse { mse[i] } else { sigma[i] });
            }
        }
    }
    for (i, (task, _)) in TABLE2_TASKS.iter().enumerate() {
        for v in 1..=3 {
            if preset == format!("{task}-var{v}") && r == Recon::Sigma {
                return table2(i, m).map(|row| row[v - 1]);
            }
        }
    }
    None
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
    presets: &[String],
    outcome: &dyn Fn(&Cell) -> Option<Outcome>,
) -> Option<String> {
    let has = |p: &String| grid.presets.contains(p);
    if !presets.iter().any(has) {
        return None;
    }
    let mut md = format!("| {heading} | {} |", mixing_name(m));
    for preset in presets {
        let cell = Cell {
            preset: preset.clone(),
            mixing: m,
            recon: r,
        };
        let ours = has(preset).then(|| outcome(&cell)).flatten();
        md += &format!(" {} |", cell_text(ours, paper_accuracy(preset, m, r)));
    }
    Some(md + "\n")
}

/// Markdown tables in the layout of the paper's Tables I and II for every (mixing, recon) of
/// the grid; `outcome` looks a finished cell up. Rows with no cell in the grid are left out,
/// and so is a table without rows.
pub fn tables(grid: &Grid, outcome: &dyn Fn(&Cell) -> Option<Outcome>) -> String {
    let mut md = String::new();
    for &r in &grid.recons {
        let mut rows = String::new();
        for (scene, heading) in TABLE1_SCENES {
            let presets = TABLE1_TASKS.map(|(t, _)| format!("{t}-{scene}"));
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
            md += &TABLE1_TASKS.map(|(_, h)| format!(" {h} |")).concat();
            md += &format!("\n|---|---|{}\n{rows}", "---|".repeat(TABLE1_TASKS.len()));
        }
        let mut rows = String::new();
        for (task, heading) in TABLE2_TASKS {
            let presets = [1, 2, 3].map(|v| format!("{task}-var{v}"));
            for &m in &grid.mixings {
                rows += &row(grid, (heading, m, r), &presets, outcome).unwrap_or_default();
            }
        }
        if !rows.is_empty() {
            md += &format!(
                "\n### Table II layout: task length x variability, {} loss\n\n| task | model | Var. 1 | Var. 2 | Var. 3 |\n|---|---|---|---|---|\n{rows}",
                recon_name(r)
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
            let paper = paper_accuracy(&c.preset, c.mixing, c.recon);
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

    fn grid(presets: &[&str]) -> Grid {
        Grid {
            base: "cpu-small.toml".into(),
            out: "out".into(),
            presets: presets.iter().map(|s| s.to_string()).collect(),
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
            train: toml::Table::new(),
        }
    }

    #[test]
    fn paper_numbers_are_looked_up_by_preset_mixing_and_loss() {
        assert_eq!(
            paper_accuracy("reach-random", Mixing::Mvae, Recon::Sigma),
            Some(97)
        );
        assert_eq!(
            paper_accuracy("reach-random", Mixing::Mvae, Recon::Mse),
            Some(67)
        );
        assert_eq!(
            paper_accuracy("right-left-lift-fixed", Mixing::Mmvae, Recon::Sigma),
            Some(100)
        );
        assert_eq!(
            paper_accuracy("lift-2distractors", Mixing::Mopoe, Recon::Mse),
            Some(1)
        );
        assert_eq!(
            paper_accuracy("reach-lift-insert-close-var1", Mixing::Mvae, Recon::Sigma),
            Some(16)
        );
        assert_eq!(
            paper_accuracy("reach-var3", Mixing::Mmvae, Recon::Sigma),
            Some(64)
        );
        // Table II has no MSE column and no MoPoE row.
        assert_eq!(paper_accuracy("reach-var3", Mixing::Mvae, Recon::Mse), None);
        assert_eq!(
            paper_accuracy("reach-var3", Mixing::Mopoe, Recon::Sigma),
            None
        );
    }

    #[test]
    fn every_table_preset_is_a_real_preset() {
        let names: Vec<String> = Preset::all().into_iter().map(|p| p.name).collect();
        for (t, _) in TABLE1_TASKS {
            for (s, _) in TABLE1_SCENES {
                assert!(names.contains(&format!("{t}-{s}")), "{t}-{s}");
            }
        }
        for (t, _) in TABLE2_TASKS {
            for v in 1..=3 {
                assert!(names.contains(&format!("{t}-var{v}")), "{t}-var{v}");
            }
        }
    }

    #[test]
    fn tables_show_ours_beside_the_paper_and_only_the_grids_rows() {
        let g = grid(&["reach-random", "reach-var2"]);
        let md = tables(&g, &|c| {
            (c.preset == "reach-random" && c.mixing == Mixing::Mvae).then_some(Outcome {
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
            (c.preset == "reach-random" && c.mixing == Mixing::Mvae).then_some(Outcome {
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
        assert_eq!(cells[1].preset, "reach-fixed");
        assert_eq!(cells[1].mixing, Mixing::Mmvae);
        assert_eq!(
            g.cell_dir(&cells[1]),
            Path::new("out/reach-fixed/mmvae-sigma")
        );
        assert_eq!(g.data_dir("left-fixed"), Path::new("out/data/left-fixed"));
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
        let cpu_small = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/cpu-small.toml");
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

    /// A table row: its first two labels (empty where the row has fewer) and its "a / b" pairs.
    type PairRow = (String, String, Vec<(u8, u8)>);

    /// The rows of the `| ... |` tables of a Markdown section that hold "a / b" pairs.
    fn pair_rows(section: &str) -> Vec<PairRow> {
        section
            .lines()
            .filter(|l| l.starts_with('|') && l.contains(" / "))
            .map(|l| {
                let cells: Vec<&str> = l.trim_matches('|').split('|').map(str::trim).collect();
                let first = cells.iter().position(|c| c.contains(" / ")).unwrap();
                let pairs = cells[first..]
                    .iter()
                    .map(|c| {
                        let (a, b) = c.split_once(" / ").unwrap();
                        (a.parse().unwrap(), b.parse().unwrap())
                    })
                    .collect();
                let label = |i: usize| cells.get(i).filter(|_| i < first).map_or("", |c| c);
                (label(0).to_string(), label(1).to_string(), pairs)
            })
            .collect()
    }

    #[test]
    fn the_spec_page_holds_the_numbers_of_the_code() {
        let page = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/spec.md"))
            .unwrap();
        let section = &page[page.find("## §7").unwrap()..page.find("## §8").unwrap()];
        let (table_one, table_two) = section.split_at(section.find("Table II").unwrap());
        let mut scene = String::new();
        let mut rows = 0;
        for (label, model, pairs) in pair_rows(table_one) {
            if !label.is_empty() {
                scene = label;
            }
            let key = match scene.as_str() {
                "1 fixed" => "fixed",
                "1 random" => "random",
                "+ 1 distractor" => "1distractor",
                "+ 2 distractors" => "2distractors",
                other => panic!("scene row {other:?}"),
            };
            let m = match model.as_str() {
                "MVAE" => Mixing::Mvae,
                "MMVAE" => Mixing::Mmvae,
                "MoPoE" => Mixing::Mopoe,
                other => panic!("model {other:?}"),
            };
            let (mse, sigma) = table1(key, m).unwrap();
            let code: Vec<(u8, u8)> = mse.into_iter().zip(sigma).collect();
            assert_eq!(pairs, code, "{scene} {model}");
            rows += 1;
        }
        assert_eq!(rows, 12);
        let two = pair_rows(table_two);
        assert_eq!(two.len(), 4);
        for (i, (_, _, pairs)) in two.iter().enumerate() {
            let (mvae, mmvae) = (
                table2(i, Mixing::Mvae).unwrap(),
                table2(i, Mixing::Mmvae).unwrap(),
            );
            let code: Vec<(u8, u8)> = mvae.into_iter().zip(mmvae).collect();
            assert_eq!(pairs, &code, "Table II row {i}");
        }
    }
}
