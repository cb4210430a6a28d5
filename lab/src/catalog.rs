//! `models/models.json`, the catalog of shipped models: each model file, its run config, the
//! presets it serves and, per preset, the figures of one closed-loop evaluation (both success
//! protocols and captioning) with the scenes they were measured on and the command that
//! measures them again.

use std::path::Path;

use anyhow::{ensure, Context};
use mmvae_runtime::Model;
use mmvae_sim::presets::Preset;
use mmvae_sim::settings::ArmDrive;
use serde::{Deserialize, Serialize};

use crate::eval::{evaluate, Plan};
use mmvae_sim::success::DEFAULT_STEPS;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Catalog {
    pub models: Vec<ShippedModel>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShippedModel {
    /// The model file, relative to the catalog's folder.
    pub file: String,
    /// The run config it was trained from (`mmvae train --config`), relative to the same.
    pub recipe: String,
    /// The presets it serves, in the order they were evaluated.
    pub presets: Vec<Figures>,
}

/// One evaluation: `trials` unseen scenes of `preset` from the test stream `seed`, executed
/// by `arm` (70 steps, grasp assist off, as `mmvae eval` runs them).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Figures {
    pub preset: Preset,
    pub trials: usize,
    pub seed: u64,
    pub arm: ArmDrive,
    /// Fraction of the scenes solved under the paper's text / the authors' code.
    pub accuracy_paper: f64,
    pub accuracy_code: f64,
    /// Fraction captioned right (action and object) from the expert's trajectory and the
    /// image; absent for a model without language.
    pub caption_accuracy: Option<f64>,
    /// The command, from the repository root, that prints these figures.
    pub command: String,
}

impl Figures {
    /// The `mmvae eval` command for `model` (as the command line names it) under `plan`.
    pub fn command_for(model: &str, preset: Preset, plan: &Plan) -> String {
        format!(
            "mmvae eval {model} --preset {preset} --trials {} --seed {} --arm {}",
            plan.trials, plan.seed, plan.arm
        )
    }

    /// The plan that measured these figures.
    pub fn plan(&self) -> Plan {
        Plan {
            trials: self.trials,
            seed: self.seed,
            steps: DEFAULT_STEPS,
            arm: self.arm,
            scored_draws: 0,
        }
    }
}

/// How a command from the repository root names `file` of the catalog's folder `dir`
/// (`models/tabletop.safetensors` for `models/models.json`).
fn model_arg(dir: &Path, file: &str) -> String {
    match dir.file_name() {
        Some(name) => format!("{}/{file}", name.to_string_lossy()),
        None => file.to_string(),
    }
}

impl Catalog {
    /// Read and check `path`: an unknown key, a missing file, an unknown preset, a figure
    /// outside [0, 1] or a command that does not match its figures is named.
    pub fn read(path: &Path) -> anyhow::Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let de = &mut serde_json::Deserializer::from_str(&text);
        let catalog: Catalog = serde_path_to_error::deserialize(de)
            .map_err(|e| anyhow::anyhow!("{}: `{}`: {}", path.display(), e.path(), e.inner()))?;
        catalog
            .check(path.parent().unwrap_or(Path::new(".")))
            .with_context(|| path.display().to_string())?;
        Ok(catalog)
    }

    fn check(&self, dir: &Path) -> anyhow::Result<()> {
        for m in &self.models {
            for file in [&m.file, &m.recipe] {
                ensure!(
                    dir.join(file).is_file(),
                    "{file}: no such file beside the catalog"
                );
            }
            ensure!(!m.presets.is_empty(), "{}: serves no preset", m.file);
            let model = model_arg(dir, &m.file);
            for f in &m.presets {
                let figures = [
                    Some(f.accuracy_paper),
                    Some(f.accuracy_code),
                    f.caption_accuracy,
                ];
                ensure!(
                    figures.iter().flatten().all(|a| (0.0..=1.0).contains(a)),
                    "{} on {}: a figure outside [0, 1]",
                    m.file,
                    f.preset
                );
                ensure!(f.trials > 0, "{} on {}: no trials", m.file, f.preset);
                let want = Figures::command_for(&model, f.preset, &f.plan());
                ensure!(
                    f.command == want,
                    "{} on {}: the command `{}` is not the figures' `{want}`",
                    m.file,
                    f.preset,
                    f.command
                );
            }
        }
        Ok(())
    }

    /// Write the catalog to `path` atomically.
    pub fn write(&self, path: &Path) -> anyhow::Result<()> {
        let json = serde_json::to_string_pretty(self)? + "\n";
        Ok(mmvae_sim::atomic::write_atomic(path, json.as_bytes())?)
    }
}

/// Evaluate the model file `model` on each of `presets` under `plan` and enter it in the
/// catalog at `path` (created if absent) with its run config `recipe`: figures of a preset and
/// arm the file's entry already has are replaced, others added (a model lists both arms' by two
/// calls); both files must lie in the catalog's folder. `on_preset` hears each
/// preset's figures as they come.
pub fn record(
    path: &Path,
    model: &Path,
    recipe: &Path,
    presets: &[Preset],
    plan: &Plan,
    on_preset: impl Fn(&Figures),
) -> anyhow::Result<ShippedModel> {
    let dir = path.parent().unwrap_or(Path::new("."));
    let beside = |file: &Path| -> anyhow::Result<String> {
        ensure!(
            file.parent().unwrap_or(Path::new(".")) == dir,
            "{} is not in the catalog's folder {}",
            file.display(),
            dir.display()
        );
        Ok(file
            .file_name()
            .unwrap_or_default()
            .to_string_lossy()
            .into())
    };
    let (file, recipe) = (beside(model)?, beside(recipe)?);
    // Read the catalog before the minutes of evaluation, so a malformed one fails first.
    let mut catalog = if path.exists() {
        Catalog::read(path)?
    } else {
        Catalog { models: Vec::new() }
    };
    let loaded =
        Model::from_path(model).map_err(|e| anyhow::anyhow!("{}: {e}", model.display()))?;
    let mut figures = Vec::with_capacity(presets.len());
    for preset in presets {
        let report = evaluate(&loaded, preset, plan, || {})?;
        let f = Figures {
            preset: *preset,
            trials: plan.trials,
            seed: plan.seed,
            arm: plan.arm,
            accuracy_paper: report.accuracy_paper,
            accuracy_code: report.accuracy_code,
            caption_accuracy: report.caption_accuracy,
            command: Figures::command_for(&model_arg(dir, &file), *preset, plan),
        };
        on_preset(&f);
        figures.push(f);
    }
    let entry = ShippedModel {
        file,
        recipe,
        presets: figures,
    };
    match catalog.models.iter_mut().find(|m| m.file == entry.file) {
        // New figures replace those of the same preset and arm; the other arm's stay.
        Some(m) => {
            m.recipe = entry.recipe.clone();
            for f in &entry.presets {
                match m
                    .presets
                    .iter_mut()
                    .find(|old| (old.preset, old.arm) == (f.preset, f.arm))
                {
                    Some(old) => *old = f.clone(),
                    None => m.presets.push(f.clone()),
                }
            }
        }
        None => catalog.models.push(entry.clone()),
    }
    catalog.write(path)?;
    Ok(entry)
}
