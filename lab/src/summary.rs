//! A cell's summary: the small JSON file that says how one model was made and what it scored
//! (the config and budget that trained it, the commands that reproduce it, both protocols'
//! accuracy, captioning, the reach-threshold curve, the machine). `mmvae experiment` writes
//! one into each finished cell's folder; `mmvae report` (report.rs) builds docs/results.md
//! from the summaries committed under `results/`.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use mmvae_runtime::Mixing;
use mmvae_sim::presets::Preset;
use mmvae_sim::settings::ArmDrive;
use mmvae_trainer::config::RunConfig;
use mmvae_trainer::loss::Recon;
use serde::{Deserialize, Serialize};

use crate::eval::Report;
use crate::experiment::{Cell, Grid};

/// The file name `mmvae experiment` gives a finished cell's summary, in the cell's folder.
pub const SUMMARY_JSON: &str = "summary.json";

/// How one model was made and what it scored. Absent facts are `null`, never guessed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Summary {
    /// The model file in the repository, where this model is shipped (`models/NAME.safetensors`).
    #[serde(default)]
    pub shipped: Option<String>,
    /// The cell: what it was trained on and how its posteriors are mixed and its losses taken.
    pub preset: Preset,
    pub mixing: Mixing,
    pub recon: Recon,
    /// The grid file or run config that trained it.
    pub config: String,
    pub budget: TrainBudget,
    /// The commands that make the model, in order (the evaluations have their own).
    pub train: Vec<String>,
    /// The machine that trained and evaluated it.
    pub machine: String,
    /// What a reader needs to know beside the numbers.
    #[serde(default)]
    pub note: Option<String>,
    pub evaluations: Vec<Evaluation>,
}

/// The training budget of one model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainBudget {
    /// Demonstrations generated (a tenth held out for validation).
    pub demos: usize,
    pub data_seed: u64,
    pub epochs: usize,
    pub batch_size: usize,
    /// The arm drive that generated the demonstrations.
    pub arm: ArmDrive,
}

/// One closed-loop evaluation of the model on unseen scenes (`mmvae eval`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Evaluation {
    pub preset: Preset,
    pub trials: usize,
    /// Seed of the test scenes.
    pub seed: u64,
    /// Steps of each generated trajectory executed.
    pub steps: usize,
    pub arm: ArmDrive,
    /// Fraction of the scenes that succeed under the paper's text and under the authors' code.
    pub accuracy_paper: f64,
    pub accuracy_code: f64,
    /// `null` where the model has no language modality or the figure was not recorded.
    pub caption_accuracy: Option<f64>,
    /// (threshold m, fraction of scenes whose grasp point came that close to the named object);
    /// `null` where it was not recorded.
    pub reach_curve: Option<Vec<(f32, f64)>>,
    /// The command that reproduces this evaluation.
    pub command: String,
}

impl Summary {
    /// Read and check one summary file; every error names the file.
    pub fn from_file(path: &Path) -> anyhow::Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let s: Summary =
            serde_json::from_str(&text).with_context(|| format!("summary {}", path.display()))?;
        s.check()
            .with_context(|| format!("summary {}", path.display()))?;
        Ok(s)
    }

    fn check(&self) -> anyhow::Result<()> {
        if self.train.is_empty() || self.evaluations.is_empty() {
            bail!("`train` and `evaluations` must not be empty");
        }
        for (i, e) in self.evaluations.iter().enumerate() {
            let fractions = [
                ("accuracy_paper", Some(e.accuracy_paper)),
                ("accuracy_code", Some(e.accuracy_code)),
                ("caption_accuracy", e.caption_accuracy),
            ];
            let curve = e
                .reach_curve
                .iter()
                .flatten()
                .map(|&(_, f)| ("reach_curve", Some(f)));
            for (key, f) in fractions.into_iter().chain(curve) {
                if f.is_some_and(|f| !(0.0..=1.0).contains(&f)) {
                    bail!("evaluations[{i}].{key} must be a fraction in 0..=1");
                }
            }
        }
        Ok(())
    }

    pub fn write(&self, path: &Path) -> anyhow::Result<()> {
        let json = serde_json::to_string_pretty(self)? + "\n";
        mmvae_sim::atomic::write_atomic(path, json.as_bytes())
            .with_context(|| format!("writing {}", path.display()))
    }
}

/// Every `*.json` summary directly in `dir`, sorted by file name.
pub fn read_dir(dir: &Path) -> anyhow::Result<Vec<(PathBuf, Summary)>> {
    let mut paths: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .map(|e| Ok(e?.path()))
        .collect::<std::io::Result<_>>()?;
    paths.retain(|p| p.extension().is_some_and(|x| x == "json"));
    paths.sort();
    paths
        .into_iter()
        .map(|p| Summary::from_file(&p).map(|s| (p, s)))
        .collect()
}

/// The summary of a grid cell that `mmvae experiment GRID` has just trained and evaluated
/// (its eval.json read back), made on this machine.
pub fn of_cell(
    grid_file: &Path,
    grid: &Grid,
    base: &RunConfig,
    c: &Cell,
) -> anyhow::Result<Summary> {
    let dir = grid.cell_dir(c);
    let eval_json = dir.join("eval").join("eval.json");
    let text = std::fs::read_to_string(&eval_json)
        .with_context(|| format!("reading {}", eval_json.display()))?;
    let r: Report =
        serde_json::from_str(&text).with_context(|| format!("{}", eval_json.display()))?;
    let b = &grid.budget;
    let command = format!(
        "mmvae eval {} --preset {} --trials {} --seed {} --steps {} --arm {} --out {}",
        dir.join("model.safetensors").display(),
        r.preset,
        r.trials,
        r.seed,
        r.steps_executed,
        r.arm,
        dir.join("eval").display()
    );
    Ok(Summary {
        shipped: None,
        preset: c.preset,
        mixing: c.mixing,
        recon: c.recon,
        config: grid_file.display().to_string(),
        budget: TrainBudget {
            demos: b.demos,
            data_seed: b.data_seed,
            epochs: b.epochs,
            batch_size: b.batch_size.unwrap_or(base.train.batch_size),
            arm: b.arm,
        },
        train: vec![format!("mmvae experiment {}", grid_file.display())],
        machine: machine(),
        note: None,
        evaluations: vec![Evaluation {
            preset: r.preset,
            trials: r.trials,
            seed: r.seed,
            steps: r.steps_executed,
            arm: r.arm,
            accuracy_paper: r.accuracy_paper,
            accuracy_code: r.accuracy_code,
            caption_accuracy: r.caption_accuracy,
            reach_curve: Some(r.reach_curve),
            command,
        }],
    })
}

/// This machine in words: the CPU's model name, how many cores this process may use, and
/// whether this build can train on a GPU.
pub fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|info| {
            info.lines()
                .find_map(|l| l.strip_prefix("model name")?.split_once(':'))
                .map(|(_, name)| name.trim().to_string())
        })
        .unwrap_or_else(|| std::env::consts::ARCH.to_string());
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let gpu = if cfg!(feature = "cuda") {
        "built with CUDA"
    } else {
        "CPU only"
    };
    format!("{cores} cores of {cpu}, {gpu}")
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A summary of one kinematic evaluation of `preset` at `accuracy`.
    pub(crate) fn example(preset: &str, mixing: Mixing, accuracy: f64) -> Summary {
        let preset: Preset = preset.parse().unwrap();
        Summary {
            shipped: None,
            preset,
            mixing,
            recon: Recon::Sigma,
            config: "lab/grids/grid-cpu.toml".into(),
            budget: TrainBudget {
                demos: 600,
                data_seed: 1,
                epochs: 20,
                batch_size: 16,
                arm: ArmDrive::Kinematic,
            },
            train: vec!["mmvae experiment lab/grids/grid-cpu.toml".into()],
            machine: "2 cores of a test CPU".into(),
            note: None,
            evaluations: vec![Evaluation {
                preset,
                trials: 100,
                seed: 2026,
                steps: 70,
                arm: ArmDrive::Kinematic,
                accuracy_paper: accuracy,
                accuracy_code: accuracy / 2.0,
                caption_accuracy: None,
                reach_curve: None,
                command: format!("mmvae eval M --preset {preset}"),
            }],
        }
    }

    #[test]
    fn a_written_summary_reads_back_the_same() {
        let dir = tempfile::tempdir().unwrap();
        let mut s = example("reach-random", Mixing::Mvae, 0.5);
        s.evaluations[0].reach_curve = Some(vec![(0.01, 0.25), (0.06, 0.5)]);
        s.write(&dir.path().join("a.json")).unwrap();
        assert_eq!(Summary::from_file(&dir.path().join("a.json")).unwrap(), s);
    }

    #[test]
    fn a_bad_summary_names_its_file_and_the_key() {
        let dir = tempfile::tempdir().unwrap();
        let good = serde_json::to_string(&example("reach-random", Mixing::Mvae, 0.5)).unwrap();
        let read = |name: &str, text: String| {
            let p = dir.path().join(name);
            std::fs::write(&p, text).unwrap();
            format!("{:#}", Summary::from_file(&p).unwrap_err())
        };
        let e = read("typo.json", good.replace("\"trials\"", "\"trails\""));
        assert!(e.contains("typo.json") && e.contains("`trails`"), "{e}");
        let e = read("missing.json", good.replace("\"machine\"", "\"_machine\""));
        assert!(e.contains("missing.json") && e.contains("`machine`"), "{e}");
        let e = read("cut.json", good[..good.len() / 2].to_string());
        assert!(e.contains("cut.json"), "{e}");
        let e = read(
            "percent.json",
            good.replace("\"accuracy_paper\":0.5", "\"accuracy_paper\":50"),
        );
        assert!(
            e.contains("percent.json") && e.contains("accuracy_paper"),
            "{e}"
        );
        let e = read("preset.json", good.replace("reach-random", "reach-moon"));
        assert!(e.contains("preset.json") && e.contains("reach-moon"), "{e}");
    }
}
