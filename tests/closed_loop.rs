//! The shipped default model (`models/reach-fixed.safetensors`, trained by our trainer on our
//! simulator's data), loaded through the runtime, generates trajectories for 50 seeded unseen
//! scenes that the Rapier simulation executes; its accuracy stays above a floor set from the
//! measured figure with a margin (docs/results.md).

use mmvae::{GenerateOptions, Model, Session};
use mmvae_sim::presets::Preset;

const MODEL: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/models/reach-fixed.safetensors"
);
/// Measured on these 50 scenes: 100 % (docs/results.md); the floor leaves a margin.
const FLOOR_PAPER: f64 = 0.90;

#[test]
fn shipped_model_reaches_in_simulation() {
    let model = Model::from_path(MODEL).expect("the shipped model loads");
    let mut session = Session::new(&model).unwrap();
    let preset = Preset::from_name("reach-fixed").unwrap();
    let traj_cfg = model.config().trajectory.clone().unwrap();
    let mut out = vec![0f32; traj_cfg.max_len * traj_cfg.dim];
    let trials = 50;
    let mut successes = 0;
    for i in 0..trials {
        let scene = mmvae_sim::test_scene(&preset, 2026, i);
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
        let verdict = mmvae_sim::replay::replay(&scene, &steps, 70);
        successes += verdict.paper as usize;
    }
    let accuracy = successes as f64 / trials as f64;
    assert!(
        accuracy >= FLOOR_PAPER,
        "accuracy {accuracy} below the floor {FLOOR_PAPER}"
    );
}
