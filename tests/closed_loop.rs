//! The shipped models (trained by our trainer on our simulator's data), loaded through the
//! runtime, generate trajectories for 50 seeded unseen scenes that the Rapier simulation
//! executes; each model's accuracy stays above a floor set from its measured figure with a
//! margin (docs/results.md).

use mmvae::{GenerateOptions, Model, Session};
use mmvae_sim::presets::Preset;
use mmvae_sim::settings::{ArmDrive, SimSettings};

const TRIALS: usize = 50;
/// Seed of the test scene stream: the scenes of the figures in docs/results.md.
const SEED: u64 = 2026;

/// Accuracy (paper's criterion) of `models/<file>` on `TRIALS` unseen scenes of `preset`, the
/// trajectories executed by `arm`.
fn accuracy(file: &str, preset: &str, arm: ArmDrive) -> f64 {
    let settings = SimSettings {
        arm,
        ..SimSettings::default()
    };
    let path = format!("{}/models/{file}", env!("CARGO_MANIFEST_DIR"));
    let model = Model::from_path(&path).expect("the shipped model loads");
    let mut session = Session::new(&model).unwrap();
    let preset = Preset::from_name(preset).unwrap();
    let traj_cfg = model.config().trajectory.clone().unwrap();
    let mut out = vec![0f32; traj_cfg.max_len * traj_cfg.dim];
    let mut successes = 0;
    for i in 0..TRIALS {
        let scene = mmvae_sim::test_scene(&preset, SEED, i);
        let image = mmvae_sim::render(&scene);
        let tokens = mmvae_sim::instruction_tokens(&scene);
        let n = session
            .generate(
                &model,
                &image,
                &tokens,
                &mut out,
                &GenerateOptions::default(),
            )
            .unwrap();
        let steps: Vec<[f32; 4]> = out[..n * 4]
            .chunks_exact(4)
            .map(|c| [c[0], c[1], c[2], c[3]])
            .collect();
        let verdict = mmvae_sim::replay::replay_with(&scene, &steps, 70, &settings);
        successes += verdict.paper as usize;
    }
    successes as f64 / TRIALS as f64
}

/// The default model, one fixed object: measured 100 % on these scenes.
#[test]
fn shipped_fixed_scene_model_reaches_in_simulation() {
    let a = accuracy("reach-fixed.safetensors", "reach-fixed", ArmDrive::Motors);
    assert!(a >= 0.90, "accuracy {a} below the floor 0.90");
}

/// One object anywhere on the table: the image alone tells where. Measured 100 % on these
/// scenes (and on 100 with the same seed); a model that ignores the image and generates the
/// mean trajectory scores 11-14 % (docs/results.md).
#[test]
fn shipped_random_scene_model_reaches_wherever_the_object_lies() {
    let a = accuracy("reach-random.safetensors", "reach-random", ArmDrive::Motors);
    assert!(a >= 0.90, "accuracy {a} below the floor 0.90");
}

/// The same, executed by the kinematic arm (an ideal joint servo) that generated this model's
/// training data. Measured 100 % on these scenes (as with the motor-driven arm).
#[test]
fn shipped_random_scene_model_reaches_with_the_kinematic_arm() {
    let a = accuracy(
        "reach-random.safetensors",
        "reach-random",
        ArmDrive::Kinematic,
    );
    assert!(a >= 0.90, "accuracy {a} below the floor 0.90");
}

/// One distractor beside the named object, so the instruction chooses where to go: the
/// tabletop model, which serves this preset in the catalog, scores 100 % on 500 scenes of this
/// seed with either arm (docs/results.md). A model that ignored the instruction would pick the
/// wrong object about half the time.
#[test]
fn shipped_distractor_model_goes_to_the_named_object() {
    let a = accuracy(
        "tabletop.safetensors",
        "reach-1distractor",
        ArmDrive::Motors,
    );
    assert!(a >= 0.90, "accuracy {a} below the floor 0.90");
}
