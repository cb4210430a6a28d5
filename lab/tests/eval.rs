//! Closed-loop evaluation: reports are consistent with their trials, deterministic for a seed,
//! and refuse a model whose vocabulary or step width is not the simulator's.

use mmvae_lab::eval::{evaluate, Plan};
use mmvae_runtime::{synth, Model, ModelConfig};
use mmvae_sim::presets::Preset;
use mmvae_sim::settings::ArmDrive;

fn config(vocab: &str) -> ModelConfig {
    ModelConfig::from_json(&format!(
        r#"{{"format_version": "1.0", "mixing": "mvae", "latent_dim": 8,
  "image": {{"size": 64, "channels": 3, "coord_conv": true,
    "enc_convs": [{{"out": 4, "kernel": 4, "stride": 2, "padding": 1}}, {{"out": 4, "kernel": 4, "stride": 2, "padding": 1}}],
    "enc_head": "spatial_softmax", "enc_hidden": 8, "dec_hidden": [32], "dec_channels": 2, "dec_size": 4,
    "dec_convs": [{{"out": 2, "kernel": 4, "stride": 2, "padding": 1}}, {{"out": 2, "kernel": 4, "stride": 2, "padding": 1}},
                  {{"out": 2, "kernel": 4, "stride": 2, "padding": 1}}, {{"out": 3, "kernel": 4, "stride": 2, "padding": 1}}]}},
  "trajectory": {{"max_len": 12, "dim": 4, "d_model": 8, "heads": 2, "ff": 16, "enc_layers": 1, "dec_layers": 1,
    "mean": [0.1, 0.0, 0.1, 0.0], "std": [0.1, 0.1, 0.05, 1.0]}},
  "language": {{"vocab": {vocab}, "max_len": 4, "d_model": 8, "heads": 2, "ff": 16, "enc_layers": 1, "dec_layers": 1}}}}"#
    ))
    .unwrap()
}

/// `trials` scenes from `seed`, `steps` executed by the kinematic arm.
fn plan(trials: usize, seed: u64, steps: usize) -> Plan {
    Plan {
        trials,
        seed,
        steps,
        arm: ArmDrive::Kinematic,
        scored_draws: 0,
    }
}

const SIM_VOCAB: &str =
    r#"["<pad>", "move", "left", "right", "lift", "reach", "the", "lemon", "apple", "soap"]"#;

#[test]
fn report_agrees_with_its_trials_and_repeats_for_a_seed() {
    let model = Model::from_safetensors(&synth::random_model_bytes(&config(SIM_VOCAB), 5)).unwrap();
    let preset = Preset::from_name("lift-1distractor").unwrap();
    let calls = std::sync::atomic::AtomicUsize::new(0);
    let report = evaluate(&model, &preset, &plan(4, 3, 20), || {
        calls.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    })
    .unwrap();
    assert_eq!(calls.into_inner(), 4);
    assert_eq!(report.per_trial.len(), 4);
    let paper = report.per_trial.iter().filter(|t| t.verdict.paper).count() as f64 / 4.0;
    assert_eq!(report.accuracy_paper, paper);
    assert!(report.per_trial.iter().all(|t| t.caption_correct.is_some()));
    // Each trial names its scene's target kind, and eval.md's rows per kind add up to the
    // trials when the scenes name more than one kind.
    let mut kinds = std::collections::BTreeMap::new();
    for t in &report.per_trial {
        let scene = mmvae_sim::test_scene(&preset, 3, t.index);
        let kind = scene.objects[scene.target].kind;
        assert_eq!(t.object, Some(kind));
        *kinds.entry(kind.word()).or_insert(0) += 1;
    }
    assert!(kinds.len() > 1, "{kinds:?}: the seed should name two kinds");
    let md = report.markdown();
    for (word, n) in &kinds {
        assert!(md.contains(&format!("| {word} | {n} | ")), "{md}");
    }
    // The reach curve is a cumulative fraction: non-decreasing in the threshold.
    assert!(report.reach_curve.windows(2).all(|w| w[0].1 <= w[1].1));
    // Distinct test scenes, and the same ones again for the same seed.
    let seeds: std::collections::HashSet<u64> =
        report.per_trial.iter().map(|t| t.scene_seed).collect();
    assert_eq!(seeds.len(), 4);
    let again = evaluate(&model, &preset, &plan(4, 3, 20), || {}).unwrap();
    assert_eq!(
        serde_json::to_string(&again).unwrap(),
        serde_json::to_string(&report).unwrap()
    );
}

#[test]
fn foreign_vocabulary_is_refused() {
    let vocab =
        r#"["<pad>", "move", "left", "right", "lift", "reach", "the", "lemon", "apple", "pear"]"#;
    let model = Model::from_safetensors(&synth::random_model_bytes(&config(vocab), 5)).unwrap();
    let preset = Preset::from_name("reach-1distractor").unwrap();
    let err = evaluate(&model, &preset, &plan(1, 1, 5), || {}).unwrap_err();
    assert!(err.to_string().contains("pear"), "{err}");
}

#[test]
fn a_model_whose_steps_are_not_the_simulators_is_refused() {
    let mut cfg = config(SIM_VOCAB);
    let t = cfg.trajectory.as_mut().unwrap();
    (t.dim, t.mean, t.std) = (3, vec![0.0; 3], vec![1.0; 3]);
    let model = Model::from_safetensors(&synth::random_model_bytes(&cfg, 5)).unwrap();
    let preset = Preset::from_name("reach-random").unwrap();
    let err = evaluate(&model, &preset, &plan(1, 1, 5), || {}).unwrap_err();
    assert!(format!("{err:#}").contains("3 values per step"), "{err:#}");
}

#[test]
fn a_model_whose_image_is_not_the_cameras_is_refused() {
    let mut cfg = config(SIM_VOCAB);
    let image = cfg.image.as_mut().unwrap();
    image.channels = 1;
    image.dec_convs.last_mut().unwrap().out = 1;
    let model = Model::from_safetensors(&synth::random_model_bytes(&cfg, 5)).unwrap();
    let preset = Preset::from_name("reach-random").unwrap();
    let err = evaluate(&model, &preset, &plan(1, 1, 5), || {}).unwrap_err();
    assert!(format!("{err:#}").contains("64x64x1"), "{err:#}");
}

#[test]
fn a_model_without_language_is_evaluated_on_a_preset_without_instructions() {
    let mut cfg = config(SIM_VOCAB);
    cfg.language = None;
    let model = Model::from_safetensors(&synth::random_model_bytes(&cfg, 5)).unwrap();
    let preset = Preset::from_name("reach-var1").unwrap();
    let report = evaluate(&model, &preset, &plan(2, 3, 10), || {}).unwrap();
    assert_eq!(report.per_trial.len(), 2);
    assert_eq!(report.caption_accuracy, None);
}

/// The plan's arm is the one that executes: the motor-driven multibody lags its path where the
/// kinematic arm does not, so the same trajectories end elsewhere, and the report says which.
#[test]
fn the_motor_driven_arm_executes_when_the_plan_names_it() {
    let model = Model::from_safetensors(&synth::random_model_bytes(&config(SIM_VOCAB), 5)).unwrap();
    let preset = Preset::from_name("reach-random").unwrap();
    let kinematic = evaluate(&model, &preset, &plan(2, 3, 20), || {}).unwrap();
    let motors = evaluate(
        &model,
        &preset,
        &Plan {
            arm: ArmDrive::Motors,
            ..plan(2, 3, 20)
        },
        || {},
    )
    .unwrap();
    assert_eq!(
        (kinematic.arm, motors.arm),
        (ArmDrive::Kinematic, ArmDrive::Motors)
    );
    assert!(motors.markdown().contains("motor-driven arm"));
    let reach = |r: &mmvae_lab::eval::Report| -> Vec<f32> {
        r.per_trial
            .iter()
            .map(|t| t.verdict.distances.reach_euclidean)
            .collect()
    };
    assert_ne!(reach(&kinematic), reach(&motors));
}
