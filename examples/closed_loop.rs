//! Rust example: the shipped model generates a trajectory for an unseen scene from its image and
//! instruction, and the Rapier simulation executes and judges it.
//!
//! `cargo run --example closed_loop [PRESET] [SEED]` (defaults: reach-fixed, 1).

use mmvae::{GenerateOptions, Model, Session};
use mmvae_sim::presets::Preset;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let preset = Preset::from_name(&args.next().unwrap_or_else(|| "reach-fixed".into()))?;
    let seed: u64 = args.next().map(|s| s.parse()).transpose()?.unwrap_or(1);
    let model = Model::from_path(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/models/reach-fixed.safetensors"
    ))?;
    let mut session = Session::new(&model)?;
    println!("session workspace: {} bytes", session.workspace_bytes());

    let scene = mmvae_sim::test_scene(&preset, seed, 0);
    let image = mmvae_sim::render(&scene);
    let words = mmvae_sim::language::instruction(&scene).join(" ");
    let mut tokens = [0u32; 8];
    let n = model.tokenize(&words, &mut tokens)?;
    let cfg = model
        .config()
        .trajectory
        .as_ref()
        .ok_or("the model has no trajectory")?;
    let mut out = vec![0f32; cfg.max_len * cfg.dim];
    let steps = session.generate(
        &model,
        &image,
        &tokens[..n],
        &mut out,
        &GenerateOptions::default(),
    )?;

    let trajectory: Vec<[f32; 4]> = out[..steps * 4]
        .chunks_exact(4)
        .map(|c| [c[0], c[1], c[2], c[3]])
        .collect();
    for (t, s) in trajectory.iter().enumerate().step_by(5) {
        println!(
            "step {t:3}: x {:+.3} y {:+.3} z {:+.3} gripper {:+.2}",
            s[0], s[1], s[2], s[3]
        );
    }
    let verdict = mmvae_sim::replay::replay(&scene, &trajectory, 70);
    println!(
        "\"{words}\": paper's text {}, authors' code {}, {:?}",
        verdict.paper, verdict.code, verdict.distances
    );
    Ok(())
}
