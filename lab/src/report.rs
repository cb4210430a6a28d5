//! The results page (docs/results.md) built from a folder of cell summaries (summary.rs): the
//! shipped models, our cells beside the paper's in its Table I / II layout with one legend of
//! recipes, the reach-threshold curves, and every figure with its command and machine.
//! `mmvae report` (cli/report.rs) writes it; a test holds the committed page to `results/`.

use std::collections::BTreeSet;
use std::fmt::Write;
use std::path::{Path, PathBuf};

use anyhow::bail;
use mmvae_runtime::{Mixing, Model};
use mmvae_sim::presets::Preset;
use mmvae_sim::settings::ArmDrive;
use mmvae_trainer::config::{RunConfig, TrainOverrides};
use mmvae_trainer::loss::Recon;

use crate::catalog::Catalog;
use crate::experiment::{mixing_name, recon_name, tables, Budget, Cell, Grid, Outcome};
use crate::summary::{read_dir, Evaluation, Summary, TrainBudget};

/// Legend marks of the recipes after the most common one (which is unmarked).
const MARKS: [&str; 12] = ["", "ᵃ", "ᵇ", "ᶜ", "ᵈ", "ᵉ", "ᶠ", "ᵍ", "ʰ", "ⁱ", "ʲ", "ᵏ"];

/// How a set of models was made: everything a summary says before its evaluations.
#[derive(Debug, PartialEq)]
struct Recipe<'a> {
    config: &'a str,
    budget: TrainBudget,
    train: &'a [String],
    machine: &'a str,
}

impl<'a> Recipe<'a> {
    fn of(s: &'a Summary) -> Self {
        Recipe {
            config: &s.config,
            budget: s.budget,
            train: &s.train,
            machine: &s.machine,
        }
    }
}

/// Write the page that `results` (and the shipped models' `catalog`) make to `out`.
pub fn write_page(results: &Path, catalog: Option<&Path>, out: &Path) -> anyhow::Result<()> {
    mmvae_sim::atomic::write_atomic(out, page(results, catalog)?.as_bytes())?;
    Ok(())
}

/// The results page, Markdown, from every summary in `results`, opened by the catalog of
/// shipped models (`models/models.json`) where one is given.
pub fn page(results: &Path, catalog: Option<&Path>) -> anyhow::Result<String> {
    let cells = read_dir(results)?;
    if cells.is_empty() {
        bail!("{} holds no summary (*.json)", results.display());
    }
    for (i, (a, s)) in cells.iter().enumerate() {
        if let Some((b, _)) = cells[..i].iter().find(|(_, t)| cell_of(t) == cell_of(s)) {
            bail!(
                "{} and {} are both the cell {}",
                b.display(),
                a.display(),
                cell_name(s)
            );
        }
    }
    let mut md = String::from(INTRO);
    if let Some(path) = catalog {
        let read = Catalog::read(path)?;
        md += &catalog_section(&read)?;
        md += &tabletop_section(&read, path.parent().unwrap_or(Path::new(".")))?;
    }
    md += &shipped(&cells, results)?;
    md += &grid_section(&cells, results)?;
    md += &curves(&cells);
    md += &figures(&cells, results)?;
    Ok(md)
}

const INTRO: &str = "# Results

<!-- Made by `mmvae report results --catalog models/models.json -o docs/results.md` from the
cell summaries in `results/` and the catalog of shipped models; edit those, not this page. -->

Every figure here was measured through the whole system: demonstrations from our simulator,
our candle trainer, the exported model file, the runtime generating the trajectory from the
image and the instruction alone, and the Rapier simulation executing the first steps and
judging them under both protocols of docs/spec.md §6: the paper's text and the authors' code.
Captioning is the share of scenes whose instruction the model names exactly from the expert's
trajectory and the image. Each figure's command and machine are in the last section; each
`mmvae eval` also writes `reach_curve.png` (the reach-threshold curve, axes labelled) and
`mmvae experiment` writes `summary.json` into each finished cell's folder, the file this page is
made from.
";

fn cell_of(s: &Summary) -> Cell {
    Cell {
        preset: s.preset,
        mixing: s.mixing,
        recon: s.recon,
    }
}

fn cell_name(s: &Summary) -> String {
    format!(
        "{} {} {}",
        s.preset,
        mixing_name(s.mixing),
        recon_name(s.recon)
    )
}

fn percent(f: f64) -> String {
    format!("{:.0}", 100.0 * f)
}

fn caption(f: Option<f64>) -> String {
    f.map_or("-".into(), |f| format!("{} %", percent(f)))
}

/// Distinct recipes, most used first (ties in file order), and each summary's recipe index.
fn recipes(cells: &[(PathBuf, Summary)]) -> (Vec<Recipe<'_>>, Vec<usize>) {
    let mut distinct: Vec<(Recipe, usize)> = Vec::new();
    for (_, s) in cells {
        match distinct.iter_mut().find(|(r, _)| *r == Recipe::of(s)) {
            Some((_, n)) => *n += 1,
            None => distinct.push((Recipe::of(s), 1)),
        }
    }
    // A stable sort keeps file order among recipes used equally often.
    distinct.sort_by_key(|(_, n)| std::cmp::Reverse(*n));
    let distinct: Vec<Recipe> = distinct.into_iter().map(|(r, _)| r).collect();
    let index = cells
        .iter()
        .map(|(_, s)| distinct.iter().position(|r| *r == Recipe::of(s)).unwrap())
        .collect();
    (distinct, index)
}

/// The columns after the first of a table of evaluations, and its separator line.
const FIGURES_HEAD: &str = " | scenes (seed) | arm | paper's text | authors' code | captioning |
|---|---|---|---|---|---|
";

/// One evaluation's row: preset, scenes (seed), arm, (paper's text, authors' code, captioning).
fn figures_row(
    preset: Preset,
    trials: usize,
    seed: u64,
    arm: ArmDrive,
    (paper, code, captioned): (f64, f64, Option<f64>),
) -> String {
    format!(
        "| `{preset}` | {trials} ({seed}) | {arm} | {} % | {} % | {} |\n",
        percent(paper),
        percent(code),
        caption(captioned)
    )
}

/// Every shipped model's figures per preset served, from `models/models.json`.
fn catalog_section(catalog: &Catalog) -> anyhow::Result<String> {
    let mut md = String::from(
        "\n## The catalog of shipped models\n\n`models/models.json` (`mmvae catalog` writes it; \
         `lab/tests/catalog.rs` re-checks every figure on scenes of another seed): each model \
         file of `models/`, its run config, and per preset it serves the accuracy under the \
         paper's text and the authors' code and the captioning accuracy, %.\n",
    );
    for m in &catalog.models {
        writeln!(
            md,
            "\n### `models/{}` (run config `models/{}`)\n",
            m.file, m.recipe
        )?;
        md += &format!("| preset{FIGURES_HEAD}");
        for f in &m.presets {
            let a = (f.accuracy_paper, f.accuracy_code, f.caption_accuracy);
            md += &figures_row(f.preset, f.trials, f.seed, f.arm, a);
        }
        md += "\n```sh\n";
        for f in &m.presets {
            writeln!(md, "{}", f.command)?;
        }
        md += "```\n";
    }
    Ok(md)
}

/// The catalog's models that serve several presets (one model per mixing for the whole
/// tabletop) in the paper's Table I layout: a cell is the figure of its row's mixing's model on
/// its column's preset. The mixing is the model file's, the loss its run config's.
fn tabletop_section(catalog: &Catalog, dir: &Path) -> anyhow::Result<String> {
    let mut served: Vec<(Cell, Outcome, &str)> = Vec::new();
    let mut legend = String::new();
    // The kinematic arm's figures: the drive of the published grid (the catalog above lists the
    // motor-driven arm's beside them where measured).
    let kinematic = catalog.models.iter().map(|m| {
        let figures: Vec<_> = m
            .presets
            .iter()
            .filter(|f| f.arm == ArmDrive::Kinematic)
            .collect();
        (m, figures)
    });
    for (m, figures) in kinematic.filter(|(_, f)| f.len() > 1) {
        let mixing = Model::from_path(dir.join(&m.file))
            .map_err(|e| anyhow::anyhow!("models/{}: {e}", m.file))?
            .config()
            .mixing;
        let recon = RunConfig::from_file(&dir.join(&m.recipe))?.train.recon;
        for f in figures {
            let cell = Cell {
                preset: f.preset,
                mixing,
                recon,
            };
            if let Some((_, _, other)) = served.iter().find(|(c, _, _)| *c == cell) {
                bail!(
                    "models/{other} and models/{} both serve {} with {} mixing",
                    m.file,
                    f.preset,
                    mixing_name(mixing)
                );
            }
            let outcome = Outcome {
                paper: f.accuracy_paper,
                code: f.accuracy_code,
                mark: "",
            };
            served.push((cell, outcome, &m.file));
        }
        writeln!(
            legend,
            "- {}: `models/{}`, run config `models/{}`.",
            mixing_name(mixing),
            m.file,
            m.recipe
        )?;
    }
    if served.is_empty() {
        return Ok(String::new());
    }
    let mut md = String::from(
        "\n## One model per mixing for many presets, beside the paper\n\nEach row's \
         figures are the catalog's models' on the kinematic arm, as the catalog above lists \
         them: a model trained once on the demonstrations of every preset it serves (one for \
         the tabletop presets, one per drawer task for its three variabilities). A 2- or \
         3-action preset's scenes take its tasks in turn, so a model of the single actions \
         serves it. The mse tables are the loss comparison: each `NAME-mse` model is `NAME`'s recipe \
         and data with the plain squared-error loss. `-`: no model serves the preset, or the paper \
         has no figure.\n",
    );
    let outcome = |c: &Cell| {
        let (_, o, _) = served.iter().find(|(s, _, _)| s == c)?;
        Some(*o)
    };
    for r in [Recon::Sigma, Recon::Mse] {
        let presets: BTreeSet<Preset> = served
            .iter()
            .filter(|(c, _, _)| c.recon == r)
            .map(|(c, _, _)| c.preset)
            .collect();
        if !presets.is_empty() {
            md += &tables(&table_grid(presets.into_iter().collect(), r), &outcome);
        }
    }
    md += &loss_comparison(&served);
    md += "\nThe models:\n\n";
    md += &legend;
    Ok(md)
}

/// The paper's loss comparison at our recipes: over the (preset, mixing) cells that a model of
/// each loss serves, both losses' mean accuracy per mixing and table, and whether the paper's
/// conclusion (the sigma-VAE loss above MSE) holds beyond noise for each ([`paired_verdict`]).
/// Empty where no cell has both.
fn loss_comparison(served: &[(Cell, Outcome, &str)]) -> String {
    let outcome = |c: Cell| served.iter().find(|(s, _, _)| *s == c).map(|(_, o, _)| *o);
    // (sigma, mse) of each cell both losses serve, with whether it is a Table I cell
    let pairs_of = |mixing: Mixing| -> Vec<(bool, Outcome, Outcome)> {
        served
            .iter()
            .filter(|(c, _, _)| c.mixing == mixing && c.recon == Recon::Sigma)
            .filter_map(|(c, o, _)| {
                let mse = outcome(Cell {
                    recon: Recon::Mse,
                    ..*c
                })?;
                Some((c.preset.has_language(), *o, mse))
            })
            .collect()
    };
    // the row of some pairs: each loss's mean accuracy, %, and the cells each wins
    let row = |rows: &mut String,
               table: &str,
               mixing: Mixing,
               pairs: &[&(bool, Outcome, Outcome)]| {
        let side = |f: fn(&(bool, Outcome, Outcome)) -> f64| {
            100.0 * pairs.iter().map(|p| f(p)).sum::<f64>() / pairs.len() as f64
        };
        let (sigma, mse) = (side(|p| p.1.paper), side(|p| p.2.paper));
        let (sigma_code, mse_code) = (side(|p| p.1.code), side(|p| p.2.code));
        let above = pairs.iter().filter(|p| p.1.paper > p.2.paper).count();
        let below = pairs.iter().filter(|p| p.1.paper < p.2.paper).count();
        let _ = writeln!(
            rows,
            "| {table} | {} | {} | {sigma:.1} ({sigma_code:.1}) | {mse:.1} ({mse_code:.1}) | {above} | {below} |",
            mixing_name(mixing),
            pairs.len(),
        );
    };
    let mut rows = String::new();
    // per mixing and table: sigma better, within noise, the squared error better
    let mut verdicts: [Vec<String>; 3] = Default::default();
    for mixing in [Mixing::Mvae, Mixing::Mmvae, Mixing::Mopoe] {
        let pairs = pairs_of(mixing);
        if pairs.is_empty() {
            continue;
        }
        for (table, first) in [("I", true), ("II", false)] {
            let of_table: Vec<_> = pairs.iter().filter(|p| p.0 == first).collect();
            if !of_table.is_empty() {
                row(&mut rows, table, mixing, &of_table);
                let diffs: Vec<f64> = of_table.iter().map(|p| p.1.paper - p.2.paper).collect();
                verdicts[paired_verdict(&diffs)]
                    .push(format!("{} on Table {table}", mixing_name(mixing)));
            }
        }
        row(&mut rows, "both", mixing, &pairs.iter().collect::<Vec<_>>());
    }
    if rows.is_empty() {
        return String::new();
    }
    let parts: Vec<String> = [
        "holds here for",
        "is within noise here (neither loss does better beyond it) for",
        "is reversed here (the squared error does better) for",
    ]
    .iter()
    .zip(&verdicts)
    .filter(|(_, m)| !m.is_empty())
    .map(|(say, m)| format!("{say} {}", m.join(", ")))
    .collect();
    let verdict = parts.join("; it ");
    format!(
        "\n### The loss comparison\n\nThe cells above that a model of each loss serves (the \
         same recipe and data, `recon` the only difference), kinematic arm: the mean accuracy \
         of each loss under the paper's text (the authors' code), %, and in how many cells each \
         loss scores higher under the paper's text, per table (I: the tabletop presets, II: the \
         drawer presets) and over both.\n\n\
         | table | mixing | cells | sigma | mse | sigma higher | mse higher |\n\
         |---|---|---|---|---|---|---|\n{rows}\n\
         The paper's conclusion, that the sigma-VAE loss does better than the squared error, \
         {verdict} (a loss does better when the mean of the cells' differences exceeds twice \
         its standard error).\n"
    )
}

/// 0 when the paired differences `sigma - mse` are above zero by more than twice their mean's
/// standard error, 2 when below by as much, else 1 (a single cell is within noise).
fn paired_verdict(diffs: &[f64]) -> usize {
    let n = diffs.len() as f64;
    if diffs.len() < 2 {
        return 1;
    }
    let mean = diffs.iter().sum::<f64>() / n;
    let var = diffs.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / (n - 1.0);
    let se = (var / n).sqrt();
    match mean {
        m if m > 2.0 * se => 0,
        m if m < -2.0 * se => 2,
        _ => 1,
    }
}

/// One sentence of a budget: demonstrations, epochs, batch, arm.
fn budget_text(b: &TrainBudget) -> String {
    format!(
        "{} demonstrations (seed {}, a tenth held out), {} epochs in batches of {}, {} arm",
        b.demos, b.data_seed, b.epochs, b.batch_size, b.arm
    )
}

fn shipped(cells: &[(PathBuf, Summary)], results: &Path) -> anyhow::Result<String> {
    if cells.iter().all(|(_, s)| s.shipped.is_none()) {
        return Ok(String::new());
    }
    let mut md = String::from("\n## The shipped models\n");
    for (path, s) in cells.iter().filter(|(_, s)| s.shipped.is_some()) {
        let file = s.shipped.as_deref().unwrap_or_default();
        writeln!(md, "\n### `{file}`\n")?;
        writeln!(
            md,
            "{} (trained on `{}`, {}, {} loss), {}; `{}`.",
            mixing_name(s.mixing).to_uppercase(),
            s.preset,
            budget_text(&s.budget),
            recon_name(s.recon),
            s.config,
            summary_file(path, results)
        )?;
        if let Some(note) = &s.note {
            writeln!(md, "\n{note}")?;
        }
        md += &format!("\n| evaluated on{FIGURES_HEAD}");
        for e in &s.evaluations {
            let a = (e.accuracy_paper, e.accuracy_code, e.caption_accuracy);
            md += &figures_row(e.preset, e.trials, e.seed, e.arm, a);
        }
        md += "\n```sh\n";
        for c in s
            .train
            .iter()
            .chain(s.evaluations.iter().map(|e| &e.command))
        {
            writeln!(md, "{c}")?;
        }
        writeln!(md, "```\n\nMachine: {}.", s.machine)?;
    }
    Ok(md)
}

/// The summary's file as the page names it: inside the results folder's name.
fn summary_file(path: &Path, results: &Path) -> String {
    let folder = results.file_name().unwrap_or_default().to_string_lossy();
    let name = path.file_name().unwrap_or_default().to_string_lossy();
    format!("{folder}/{name}")
}

fn grid_section(cells: &[(PathBuf, Summary)], results: &Path) -> anyhow::Result<String> {
    let (recipes, index) = recipes(cells);
    if recipes.len() > MARKS.len() {
        bail!(
            "{} holds {} recipes (config, budget, commands, machine); the legend has marks for {}",
            results.display(),
            recipes.len(),
            MARKS.len()
        );
    }
    let outcome = |c: &Cell| {
        let i = cells.iter().position(|(_, s)| cell_of(s) == *c)?;
        let e = &cells[i].1.evaluations[0];
        Some(Outcome {
            paper: e.accuracy_paper,
            code: e.accuracy_code,
            mark: MARKS[index[i]],
        })
    };
    let mut md = String::from(
        "\n## Our cells beside the paper's\n\n\
         The paper trained on 10,000 demonstrations per task (20,000 and 30,000 for 2 and 3 \
         actions) for 400 epochs and tested on 500 scenes; our cells have the budgets of the \
         legend below: a mark after our figure names the cell's recipe, and unmarked cells have the \
         first. `-`: not run, or no figure in the paper.\n",
    );
    for r in [Recon::Sigma, Recon::Mse] {
        let presets: BTreeSet<Preset> = cells
            .iter()
            .filter(|(_, s)| s.recon == r)
            .map(|(_, s)| s.preset)
            .collect();
        if !presets.is_empty() {
            md += &tables(&table_grid(presets.into_iter().collect(), r), &outcome);
        }
    }
    md += "\n### Legend: the recipes\n\n";
    for (i, r) in recipes.iter().enumerate() {
        let name = match i {
            0 => "Unmarked".to_string(),
            _ => MARKS[i].to_string(),
        };
        let n = index.iter().filter(|&&j| j == i).count();
        writeln!(
            md,
            "- {name} ({n} model{}): `{}`, {}; on {}. Made by `{}`.",
            if n == 1 { "" } else { "s" },
            r.config,
            budget_text(&r.budget),
            r.machine,
            r.train.join(" && ")
        )?;
    }
    md += "\nThe configs' own comments and docs/training.md say what each recipe's keys do.\n";
    Ok(md)
}

/// A grid of the given presets, every mixing and one loss, for laying cells out as the paper's
/// tables; only its presets, mixings and losses are read, so the rest is left empty.
fn table_grid(presets: Vec<Preset>, recon: Recon) -> Grid {
    Grid {
        base: PathBuf::new(),
        out: PathBuf::new(),
        presets,
        mixings: vec![Mixing::Mvae, Mixing::Mmvae, Mixing::Mopoe],
        recons: vec![recon],
        budget: Budget {
            demos: 0,
            epochs: 0,
            batch_size: None,
            trials: 0,
            data_seed: 0,
            eval_seed: 0,
            arm: ArmDrive::Motors,
        },
        train: TrainOverrides::default(),
    }
}

fn curves(cells: &[(PathBuf, Summary)]) -> String {
    let recorded: Vec<(&Summary, &Evaluation)> = cells
        .iter()
        .flat_map(|(_, s)| s.evaluations.iter().map(move |e| (s, e)))
        .filter(|(_, e)| e.reach_curve.is_some())
        .collect();
    fn curve(e: &Evaluation) -> &[(f32, f64)] {
        e.reach_curve.as_deref().unwrap_or_default()
    }
    let total: usize = cells.iter().map(|(_, s)| s.evaluations.len()).sum();
    let mut md = format!(
        "\n## Reach-threshold curves\n\nThe paper's Fig. 4: the share of the test scenes whose \
         grasp point came within so many centimetres of the named object (the paper's criterion \
         is 6 cm). Recorded for {} of the {total} evaluations below; the others are `null` in \
         their summaries, and `-` marks a threshold not recorded.\n",
        recorded.len()
    );
    if recorded.is_empty() {
        return md;
    }
    // Thresholds in centimetres, so that 0.06 m and 0.060000002 m are one column.
    let cm = |t: f32| (t * 100.0).round() as u32;
    let columns: BTreeSet<u32> = recorded
        .iter()
        .flat_map(|(_, e)| curve(e).iter().map(|&(t, _)| cm(t)))
        .collect();
    md += "\n| model | evaluated on, arm |";
    for c in &columns {
        md += &format!(" {c} cm |");
    }
    md += &format!("\n|---|---|{}\n", "---|".repeat(columns.len()));
    for (s, e) in recorded {
        let curve = curve(e);
        md += &format!("| {} | `{}`, {} |", cell_name(s), e.preset, e.arm);
        for c in &columns {
            let v = curve.iter().find(|&&(t, _)| cm(t) == *c);
            md += &format!(" {} |", v.map_or("-".into(), |&(_, f)| percent(f)));
        }
        md += "\n";
    }
    md
}

fn figures(cells: &[(PathBuf, Summary)], results: &Path) -> anyhow::Result<String> {
    let (_, index) = recipes(cells);
    let mut md = String::from(
        "\n## Every figure, its command and its machine\n\n\
         The recipe column names the legend's line that made the model; the command evaluates \
         it (the model's path is where its recipe leaves it). Accuracy: the paper's text \
         (the authors' code), %. Captioning `-`: the model has no language (Table II's tasks \
         have no instruction) or the figure was not recorded.\n\n\
         | model | recipe | evaluated on, arm | accuracy | captioning | command | summary |\n\
         |---|---|---|---|---|---|---|\n",
    );
    for ((path, s), &i) in cells.iter().zip(&index) {
        let recipe = match i {
            0 => "unmarked",
            _ => MARKS[i],
        };
        for e in &s.evaluations {
            writeln!(
                md,
                "| {} | {recipe} | `{}`, {} | {} ({}) | {} | `{}` | `{}` |",
                cell_name(s),
                e.preset,
                e.arm,
                percent(e.accuracy_paper),
                percent(e.accuracy_code),
                caption(e.caption_accuracy),
                e.command,
                summary_file(path, results)
            )?;
        }
    }
    let notes: Vec<_> = cells
        .iter()
        .filter(|(_, s)| s.shipped.is_none())
        .filter_map(|(_, s)| Some((cell_name(s), s.note.as_ref()?)))
        .collect();
    if !notes.is_empty() {
        md += "\nNotes:\n\n";
        for (name, note) in notes {
            writeln!(md, "- {name}: {note}")?;
        }
    }
    Ok(md)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::summary::tests::example;

    #[test]
    fn the_committed_page_is_what_report_makes_of_results() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let catalog = root.join("models/models.json");
        let made = page(&root.join("results"), Some(&catalog)).unwrap_or_else(|e| panic!("{e:#}"));
        let committed = std::fs::read_to_string(root.join("docs/results.md")).unwrap();
        assert!(
            made == committed,
            "docs/results.md is not what `mmvae report results --catalog models/models.json -o \
             docs/results.md` makes; rerun it"
        );
    }

    #[test]
    fn a_cell_of_a_second_recipe_is_marked_and_the_legend_names_it() {
        let dir = tempfile::tempdir().unwrap();
        let mut longer = example("left-random", Mixing::Mvae, 0.5);
        longer.budget.epochs = 40;
        longer.evaluations[0].reach_curve = Some(vec![(0.02, 0.25), (0.06, 0.75)]);
        for (name, s) in [
            ("a.json", example("reach-random", Mixing::Mvae, 0.9)),
            ("b.json", example("reach-random", Mixing::Mopoe, 0.8)),
            ("c.json", longer),
        ] {
            s.write(&dir.path().join(name)).unwrap();
        }
        let md = page(dir.path(), None).unwrap();
        assert!(
            md.contains("| 1 random | mvae | **90** (45) / 97 | **50**ᵃ (25) / 67 |"),
            "{md}"
        );
        assert!(
            md.contains("| 1 random | mopoe | **80** (40) / 60 |"),
            "{md}"
        );
        assert!(
            md.contains("- Unmarked (2 models): `lab/grids/grid-cpu.toml`"),
            "{md}"
        );
        assert!(md.contains("- ᵃ (1 model): `lab/grids/grid-cpu.toml`, 600 demonstrations (seed 1, a tenth held out), 40 epochs"), "{md}");
        // Only the tables with cells: no MSE table, no Table II.
        assert!(
            !md.contains("mse loss") && !md.contains("Table II layout"),
            "{md}"
        );
        assert!(!md.contains("## The shipped models"), "{md}");
        assert!(md.contains("Recorded for 1 of the 3 evaluations"), "{md}");
        assert!(
            md.contains("| left-random mvae sigma | `left-random`, kinematic | 25 | 75 |"),
            "{md}"
        );

        // The same cell twice is an error naming both files.
        example("reach-random", Mixing::Mvae, 0.1)
            .write(&dir.path().join("d.json"))
            .unwrap();
        let e = format!("{:#}", page(dir.path(), None).unwrap_err());
        assert!(
            e.contains("a.json") && e.contains("d.json") && e.contains("reach-random mvae sigma"),
            "{e}"
        );
    }

    #[test]
    fn the_loss_comparison_pairs_the_cells_both_losses_serve_and_says_where_sigma_wins() {
        let cell = |preset: &str, mixing, recon| Cell {
            preset: preset.parse().unwrap(),
            mixing,
            recon,
        };
        let o = |paper, code| Outcome {
            paper,
            code,
            mark: "",
        };
        let (s, m) = (Recon::Sigma, Recon::Mse);
        let served = vec![
            (cell("reach-fixed", Mixing::Mvae, s), o(1.0, 1.0), "e"),
            (cell("reach-fixed", Mixing::Mvae, m), o(0.8, 0.6), "f"),
            (cell("reach-var1", Mixing::Mvae, s), o(1.0, 0.9), "a"),
            (cell("reach-var2", Mixing::Mvae, s), o(0.8, 0.8), "a"),
            (cell("reach-var1", Mixing::Mvae, m), o(0.6, 0.5), "b"),
            (cell("reach-var2", Mixing::Mvae, m), o(0.5, 0.7), "b"),
            (cell("reach-var1", Mixing::Mmvae, s), o(0.5, 0.5), "g"),
            (cell("reach-var2", Mixing::Mmvae, s), o(0.4, 0.4), "g"),
            (cell("reach-var1", Mixing::Mmvae, m), o(0.8, 0.8), "h"),
            (cell("reach-var2", Mixing::Mmvae, m), o(0.75, 0.75), "h"),
            // No MSE twin: left out of the comparison.
            (cell("reach-var3", Mixing::Mvae, s), o(0.0, 0.0), "a"),
            (cell("reach-var1", Mixing::Mopoe, s), o(0.5, 0.5), "c"),
            (cell("reach-var1", Mixing::Mopoe, m), o(0.7, 0.6), "d"),
        ];
        let md = loss_comparison(&served);
        for row in [
            "| I | mvae | 1 | 100.0 (100.0) | 80.0 (60.0) | 1 | 0 |",
            "| II | mvae | 2 | 90.0 (85.0) | 55.0 (60.0) | 2 | 0 |",
            "| both | mvae | 3 | 93.3 (90.0) | 63.3 (60.0) | 3 | 0 |",
            "| II | mmvae | 2 | 45.0 (45.0) | 77.5 (77.5) | 0 | 2 |",
            "| II | mopoe | 1 | 50.0 (50.0) | 70.0 (60.0) | 0 | 1 |",
            "| both | mopoe | 1 | 50.0 (50.0) | 70.0 (60.0) | 0 | 1 |",
        ] {
            assert!(md.contains(row), "{row} in {md}");
        }
        assert!(
            !md.contains("| I | mopoe |") && !md.contains("| I | mmvae |"),
            "{md}"
        );
        // Table II: mvae's differences 0.4, 0.3 above twice their standard error (0.05),
        // mmvae's -0.3, -0.35 below; one cell (mvae and mopoe elsewhere) is within noise
        assert!(
            md.contains(
                "holds here for mvae on Table II; it is within noise here (neither loss does \
                 better beyond it) for mvae on Table I, mopoe on Table II; it is reversed here \
                 (the squared error does better) for mmvae on Table II (a loss"
            ),
            "{md}"
        );
        assert_eq!(loss_comparison(&served[2..4]), "");
    }

    #[test]
    fn models_serving_several_presets_fill_a_table_of_their_own() {
        use crate::catalog::{Figures, ShippedModel};
        use crate::eval::Plan;
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models");
        let dir = tempfile::tempdir().unwrap();
        for f in ["a.safetensors", "b.safetensors"] {
            std::fs::copy(root.join("tabletop.safetensors"), dir.path().join(f)).unwrap();
        }
        std::fs::copy(root.join("tabletop.train.toml"), dir.path().join("r.toml")).unwrap();
        let figures = |file: &str, preset: &str, paper: f64| {
            let preset: Preset = preset.parse().unwrap();
            let plan = Plan {
                trials: 500,
                seed: 2026,
                steps: mmvae_sim::success::DEFAULT_STEPS,
                arm: ArmDrive::Kinematic,
                scored_draws: 0,
            };
            let name = dir.path().file_name().unwrap().to_string_lossy();
            Figures {
                preset,
                trials: plan.trials,
                seed: plan.seed,
                arm: plan.arm,
                accuracy_paper: paper,
                accuracy_code: paper / 2.0,
                caption_accuracy: Some(1.0),
                command: Figures::command_for(&format!("{name}/{file}"), preset, &plan),
            }
        };
        let model = |file: &str, presets: &[(&str, f64)]| ShippedModel {
            file: file.into(),
            recipe: "r.toml".into(),
            presets: presets.iter().map(|&(p, a)| figures(file, p, a)).collect(),
        };
        let path = dir.path().join("models.json");
        let write = |models: Vec<ShippedModel>| {
            Catalog { models }.write(&path).unwrap();
            Catalog::read(&path).unwrap()
        };
        let one = write(vec![
            model(
                "a.safetensors",
                &[("reach-random", 0.9), ("left-random", 0.8)],
            ),
            model("b.safetensors", &[("lift-random", 0.5)]),
        ]);
        let mut one = one;
        let mut motors = one.models[0].presets[0].clone();
        motors.arm = ArmDrive::Motors;
        motors.accuracy_paper = 0.1;
        one.models[0].presets.push(motors);
        let md = tabletop_section(&one, dir.path()).unwrap();
        // b serves one preset: not a tabletop model, so lift is `-`.
        assert!(
            md.contains(
                "| 1 random | mvae | **90** (45) / 97 | **80** (40) / 67 | - / 63 | - / 54 |"
            ),
            "{md}"
        );
        assert!(
            md.contains("- mvae: `models/a.safetensors`, run config `models/r.toml`."),
            "{md}"
        );
        assert!(
            !md.contains("b.safetensors") && !md.contains("+1 distractor"),
            "{md}"
        );

        let two = write(vec![
            model(
                "a.safetensors",
                &[("reach-random", 0.9), ("left-random", 0.8)],
            ),
            model(
                "b.safetensors",
                &[("lift-random", 0.5), ("left-random", 0.7)],
            ),
        ]);
        let e = format!("{:#}", tabletop_section(&two, dir.path()).unwrap_err());
        assert!(
            e.contains("a.safetensors") && e.contains("b.safetensors") && e.contains("left-random"),
            "{e}"
        );
    }
}
