//! `mmvae experiment` end to end on a tiny grid: datasets from the simulator, training, export,
//! closed-loop evaluation and the tables; a second run resumes and redoes nothing, a third with
//! more epochs continues every cell.

mod common;

use std::process::Command;

use mmvae_lab::experiment::Grid;
use mmvae_sim::settings::ArmDrive;
use mmvae_trainer::config::{RunConfig, TrainConfig};

fn mmvae(args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_mmvae"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn a_tiny_grid_trains_evaluates_tabulates_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let grid = common::tiny_grid(dir.path(), "grid.toml", &["mvae", "mopoe"]);
    let (ok, err) = mmvae(&["experiment", grid.to_str().unwrap()]);
    assert!(ok, "{err}");
    let runs = dir.path().join("runs");
    for cell in ["mvae-sigma", "mopoe-sigma"] {
        let cell = runs.join("reach-fixed").join(cell);
        for f in [
            "config.toml",
            "run/checkpoint.safetensors",
            "model.safetensors",
            "eval/eval.json",
        ] {
            assert!(cell.join(f).exists(), "{} missing", cell.join(f).display());
        }
        // The grid names no arm: the simulator's default drive generated and executed.
        let eval = std::fs::read_to_string(cell.join("eval/eval.json")).unwrap();
        assert!(eval.contains(r#""arm": "motors""#), "{eval}");
        let config = std::fs::read_to_string(cell.join("config.toml")).unwrap();
        assert!(config.contains("epochs = 1"), "{config}");
        assert!(config.contains("batch_size = 4"), "{config}");
        assert!(config.contains("test_path_weight = 0.5"), "{config}");
        // The cell's summary for results/: its budget, the command that made it, what it scored.
        let summary = mmvae_lab::summary::Summary::from_file(&cell.join("summary.json"))
            .unwrap_or_else(|e| panic!("{e:#}"));
        let report: mmvae_lab::eval::Report = serde_json::from_str(&eval).unwrap();
        let e = &summary.evaluations[0];
        assert_eq!(
            (e.accuracy_paper, e.accuracy_code, e.trials, e.seed),
            (report.accuracy_paper, report.accuracy_code, 3, 7)
        );
        assert_eq!(e.reach_curve.as_ref(), Some(&report.reach_curve));
        assert_eq!((summary.budget.epochs, summary.budget.batch_size), (1, 4));
        assert_eq!(
            summary.train,
            [format!("mmvae experiment {}", grid.display())]
        );
        assert!(e.command.starts_with("mmvae eval "), "{}", e.command);
    }
    let tables = std::fs::read_to_string(runs.join("tables.md")).unwrap();
    // Both cells have a number beside the paper's 100; no other row is printed.
    for m in ["mvae", "mopoe"] {
        let row = tables
            .lines()
            .find(|l| l.starts_with(&format!("| 1 fixed | {m} | **")))
            .unwrap_or_else(|| panic!("no {m} row in\n{tables}"));
        assert!(row.contains(" / 100 | - / 100 |"), "{row}");
    }
    assert!(!tables.contains("| 1 random |"), "{tables}");
    for png in ["bars.png", "reach_curve-reach-fixed.png"] {
        let img = image::open(runs.join(png)).unwrap();
        assert!(img.width() >= 800, "{png}");
    }
    let data = std::fs::read_to_string(runs.join("data/reach-fixed/dataset.json")).unwrap();
    assert!(data.contains(r#""arm": "motors""#), "{data}");

    let (ok, err) = mmvae(&["experiment", grid.to_str().unwrap()]);
    assert!(ok, "{err}");
    assert_eq!(err.matches(": done").count(), 2, "{err}");
    assert_eq!(
        std::fs::read_to_string(runs.join("tables.md")).unwrap(),
        tables
    );

    // A raised budget continues every cell's training from its checkpoint and evaluates again.
    let raised = std::fs::read_to_string(&grid)
        .unwrap()
        .replace("epochs = 1", "epochs = 2");
    std::fs::write(&grid, raised).unwrap();
    let evaluated_at = |cell: &str| {
        let eval = runs.join("reach-fixed").join(cell).join("eval/eval.json");
        std::fs::metadata(eval).unwrap().modified().unwrap()
    };
    let before = ["mvae-sigma", "mopoe-sigma"].map(evaluated_at);
    let (ok, err) = mmvae(&["experiment", grid.to_str().unwrap()]);
    assert!(ok, "{err}");
    assert_eq!(err.matches(": done").count(), 0, "{err}");
    for (cell, before) in ["mvae-sigma", "mopoe-sigma"].into_iter().zip(before) {
        let metrics =
            std::fs::read_to_string(runs.join("reach-fixed").join(cell).join("run/metrics.csv"))
                .unwrap();
        // The header, epoch 0 from the first run and epoch 1 from this one.
        assert_eq!(metrics.lines().count(), 3, "{metrics}");
        assert!(
            evaluated_at(cell) > before,
            "{cell} was not evaluated again"
        );
    }
}

/// Two processes on two grids that share the output folder and a dataset: neither fails, the
/// dataset is generated once, and the tables hold the cells of both grids.
#[test]
fn two_processes_share_an_output_folder() {
    let dir = tempfile::tempdir().unwrap();
    let grids = [
        common::tiny_grid(dir.path(), "a.toml", &["mvae"]),
        common::tiny_grid(dir.path(), "b.toml", &["mopoe"]),
    ];
    let runs: Vec<_> = grids
        .iter()
        .map(|g| {
            Command::new(env!("CARGO_BIN_EXE_mmvae"))
                .args(["experiment", g.to_str().unwrap()])
                .stderr(std::process::Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    for run in runs {
        let out = run.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{err}");
    }
    let out = dir.path().join("runs");
    for cell in ["mvae-sigma", "mopoe-sigma"] {
        let eval = out.join("reach-fixed").join(cell).join("eval/eval.json");
        assert!(eval.exists(), "{} missing", eval.display());
    }
    // One generation: the dataset's shards were written once (none left half-written).
    let data = out.join("data/reach-fixed");
    let leftovers: Vec<_> = std::fs::read_dir(&data)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".partial"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
    let tables = std::fs::read_to_string(out.join("tables.md")).unwrap();
    for m in ["mvae", "mopoe"] {
        assert!(
            tables.contains(&format!("| 1 fixed | {m} | **")),
            "no {m} row in\n{tables}"
        );
    }
    // A third process finds both cells done and runs nothing.
    let (ok, err) = mmvae(&["experiment", grids[0].to_str().unwrap()]);
    assert!(ok && err.contains(": done"), "{err}");
}

#[test]
fn a_grid_with_an_unknown_preset_fails_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let grid = dir.path().join("grid.toml");
    std::fs::write(
        &grid,
        "base = \"b.toml\"\nout = \"o\"\npresets = [\"reach-moon\"]\nmixings = [\"mvae\"]\nrecons = [\"sigma\"]\n[budget]\ndemos = 1\nepochs = 1\ntrials = 1\ndata_seed = 1\neval_seed = 2\n",
    )
    .unwrap();
    let (ok, err) = mmvae(&["experiment", grid.to_str().unwrap()]);
    assert!(!ok);
    assert!(err.contains("reach-moon"), "{err}");
}

#[test]
fn the_committed_grids_parse_and_name_real_presets() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("grids");
    for (file, cells, arm) in [
        ("grid-cpu.toml", 36 * 3, ArmDrive::Kinematic),
        ("grid-mse.toml", 4 * 3, ArmDrive::Kinematic),
        ("grid-distractors.toml", 12 * 3, ArmDrive::Kinematic),
        ("grid-paper.toml", 36 * 3 * 2, ArmDrive::Motors),
    ] {
        let grid = mmvae_lab::experiment::Grid::from_file(&dir.join(file)).unwrap();
        assert_eq!(grid.cells().len(), cells, "{file}");
        assert_eq!(grid.budget.arm, arm, "{file}");
    }
}

/// Every grid, run config and shipped model's recipe parses, and a grid's typed `[train]`
/// overrides mean what its keys say: the base's `[train]` with those keys' values put in.
#[test]
fn every_shipped_config_parses_and_grid_overrides_replace_their_keys() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let files = |dir: &str, ending: &str| {
        let mut v: Vec<_> = std::fs::read_dir(root.join(dir))
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.to_string_lossy().ends_with(ending))
            .collect();
        v.sort();
        v
    };
    let grids = files("lab/grids", ".toml");
    let recipes = [
        files("trainer/configs", ".toml"),
        files("models", ".train.toml"),
    ]
    .concat();
    assert!(
        grids.len() >= 5 && recipes.len() >= 8,
        "{grids:?} {recipes:?}"
    );
    for path in &recipes {
        RunConfig::from_file(path).unwrap_or_else(|e| panic!("{e:#}"));
    }
    for path in &grids {
        let grid = Grid::from_file(path).unwrap_or_else(|e| panic!("{e:#}"));
        let base = RunConfig::from_file(&grid.base).unwrap();
        let typed = base.with_train(&grid.train).unwrap().train;
        let text = std::fs::read_to_string(path).unwrap();
        let keys = text.parse::<toml::Table>().unwrap();
        let mut merged = toml::Table::try_from(&base.train).unwrap();
        if let Some(toml::Value::Table(train)) = keys.get("train") {
            merged.extend(train.clone());
        }
        let by_key: TrainConfig = merged.try_into().unwrap();
        assert_eq!(typed, by_key, "{}", path.display());
    }
}
