//! `models/models.json` lists every shipped model with figures that hold: its structure checks
//! out (files, presets, commands), and each listed preset, re-evaluated on scenes of another
//! seed, scores no lower than its figure allows by chance; a malformed catalog is named.

use std::path::{Path, PathBuf};

use mmvae_lab::catalog::Catalog;
use mmvae_lab::eval::{evaluate, Plan};
use mmvae_runtime::Model;

/// Scenes re-evaluated per preset.
const SCENES: usize = 10;

fn models_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models")
}

/// The fewest successes out of `n` that a model whose true rate is `p` scores with probability
/// above 1e-3: fewer means the listed figure does not hold (`p` its `lower_bound`).
fn floor(n: usize, p: f64) -> usize {
    let mut below = 0.0; // P(X < k)
    for k in 0..=n {
        let choose = (0..k).fold(1.0, |c, i| c * (n - i) as f64 / (i + 1) as f64);
        let pk = choose * p.powi(k as i32) * (1.0 - p).powi((n - k) as i32);
        if below + pk > 1e-3 {
            return k;
        }
        below += pk;
    }
    n
}

/// A low bound of the true rate behind a figure `p` measured on `n` scenes: two standard
/// errors below, and 3 / n more (the rule of three, for a figure of 100 %).
fn lower_bound(p: f64, n: usize) -> f64 {
    let n = n as f64;
    (p - 2.0 * (p * (1.0 - p) / n).sqrt() - 3.0 / n).max(0.0)
}

#[test]
fn the_binomial_floor_is_the_one_in_a_thousand_tail() {
    assert_eq!(floor(10, 1.0), 10);
    assert_eq!(floor(10, 0.0), 0);
    // p = 0.9, n = 10: P(X <= 4) = 1.5e-4, P(X <= 5) = 1.6e-3.
    assert_eq!(floor(10, 0.9), 5);
    // 100 % on 500 scenes: a true rate of 99.4 %, so two misses in ten are allowed.
    assert_eq!(floor(10, lower_bound(1.0, 500)), 8);
}

#[test]
fn every_shipped_model_is_listed_and_its_figures_hold_on_other_scenes() {
    let dir = models_dir();
    let catalog = Catalog::read(&dir.join("models.json")).unwrap();
    let mut shipped: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|f| f.ends_with(".safetensors"))
        .collect();
    shipped.sort();
    let mut listed: Vec<String> = catalog.models.iter().map(|m| m.file.clone()).collect();
    listed.sort();
    assert_eq!(
        listed, shipped,
        "models.json must list every shipped model file"
    );
    for m in &catalog.models {
        let model = Model::from_path(dir.join(&m.file)).unwrap();
        for f in &m.presets {
            let plan = Plan {
                trials: SCENES,
                seed: f.seed + 1,
                ..f.plan()
            };
            let report = evaluate(&model, &f.preset, &plan, || {}).unwrap();
            let solved = (report.accuracy_paper * SCENES as f64).round() as usize;
            let need = floor(SCENES, lower_bound(f.accuracy_paper, f.trials));
            assert!(
                solved >= need,
                "{} on {}: {solved}/{SCENES} solved, the listed {:.3} needs {need}",
                m.file,
                f.preset,
                f.accuracy_paper
            );
            if let (Some(c), Some(listed)) = (report.caption_accuracy, f.caption_accuracy) {
                let named = (c * SCENES as f64).round() as usize;
                let need = floor(SCENES, lower_bound(listed, f.trials));
                assert!(
                    named >= need,
                    "{} on {}: {named}/{SCENES} captioned, the listed {listed:.3} needs {need}",
                    m.file,
                    f.preset
                );
            }
        }
    }
}

#[test]
fn a_malformed_catalog_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let models = dir.path().join("models");
    std::fs::create_dir(&models).unwrap();
    let good = std::fs::read_to_string(models_dir().join("models.json")).unwrap();
    let first = Catalog::read(&models_dir().join("models.json"))
        .unwrap()
        .models[0]
        .clone();
    for file in [&first.file, &first.recipe] {
        std::fs::copy(models_dir().join(file), models.join(file)).unwrap();
    }
    let only_first = serde_json::json!({ "models": [first] }).to_string();
    let path = models.join("models.json");
    let read = |text: &str| {
        std::fs::write(&path, text).unwrap();
        Catalog::read(&path)
            .map(|_| ())
            .map_err(|e| format!("{e:#}"))
    };
    read(&only_first).unwrap();
    let cases = [
        (only_first.replace("\"trials\"", "\"trails\""), "trails"),
        (
            only_first.replace("--trials 500", "--trials 50"),
            "is not the figures'",
        ),
        (
            only_first.replace(
                &format!("\"preset\":\"{}\"", first.presets[0].preset),
                "\"preset\":\"reach-nowhere\"",
            ),
            "reach-nowhere",
        ),
        (good.clone(), "no such file"),
    ];
    for (text, what) in cases {
        let err = read(&text).unwrap_err();
        assert!(err.contains(what), "{what}: {err}");
    }
}

#[test]
fn figures_of_another_arm_are_added_and_those_of_the_same_arm_replaced() {
    use mmvae_sim::presets::Preset;
    use mmvae_sim::settings::ArmDrive;
    use mmvae_sim::success::DEFAULT_STEPS;

    let dir = tempfile::tempdir().unwrap();
    for file in ["reach-fixed.safetensors", "reach-fixed.train.toml"] {
        std::fs::copy(models_dir().join(file), dir.path().join(file)).unwrap();
    }
    let (path, model, recipe) = (
        dir.path().join("models.json"),
        dir.path().join("reach-fixed.safetensors"),
        dir.path().join("reach-fixed.train.toml"),
    );
    let preset: Preset = "reach-fixed".parse().unwrap();
    let plan = |arm, trials| Plan {
        trials,
        seed: 5,
        steps: DEFAULT_STEPS,
        arm,
        scored_draws: 0,
    };
    let record = |arm, trials| {
        let p = plan(arm, trials);
        mmvae_lab::catalog::record(&path, &model, &recipe, &[preset], &p, |_| {}).unwrap();
        Catalog::read(&path).unwrap().models
    };
    record(ArmDrive::Kinematic, 2);
    let both = record(ArmDrive::Motors, 2);
    assert_eq!(both.len(), 1);
    let arms: Vec<ArmDrive> = both[0].presets.iter().map(|f| f.arm).collect();
    assert_eq!(arms, [ArmDrive::Kinematic, ArmDrive::Motors]);
    let again = record(ArmDrive::Kinematic, 3);
    let trials: Vec<(ArmDrive, usize)> =
        again[0].presets.iter().map(|f| (f.arm, f.trials)).collect();
    assert_eq!(trials, [(ArmDrive::Kinematic, 3), (ArmDrive::Motors, 2)]);
}
