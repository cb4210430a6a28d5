//! Where a model's grasps go: per test scene of a preset, the executed grasp point at the first
//! step whose generated gripper command closes, relative to the named object's centre then,
//! beside both verdicts, the object's highest lift and how many steps the command holds within
//! 1 cm of that height after closing (docs/training.md, `grasp_weight`); then the object's
//! lateral displacement (y) at the end and the last executed command's y relative to the
//! object's start, which tell a move that was generated short from one that slipped.
//!
//! Usage: grasp_probe MODEL PRESET SCENES SEED ARM   (one line per scene on stdout)

use anyhow::Context;
use mmvae_lab::eval::{generate_trajectory, SceneInputs};
use mmvae_runtime::{Model, Session};
use mmvae_sim::presets::Preset;
use mmvae_sim::replay::Execution;
use mmvae_sim::settings::SimSettings;
use mmvae_sim::success::DEFAULT_STEPS;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [model, preset, scenes, seed, arm] = args.as_slice() else {
        anyhow::bail!("usage: grasp_probe MODEL PRESET SCENES SEED ARM");
    };
    let model = Model::from_path(model).map_err(|e| anyhow::anyhow!("{model}: {e}"))?;
    let preset: Preset = preset.parse()?;
    let scenes: usize = scenes.parse().context("SCENES")?;
    let seed: u64 = seed.parse().context("SEED")?;
    let settings = SimSettings {
        arm: arm.parse().map_err(anyhow::Error::msg)?,
        ..SimSettings::default()
    };
    let mut session = Session::new(&model).map_err(|e| anyhow::anyhow!("{e}"))?;
    println!(
        "scene kind paper code dx_m dy_m dz_m close_step lift_max_m hold_steps lateral_m shift_m"
    );
    for i in 0..scenes {
        let scene = mmvae_sim::test_scene(&preset, seed, i);
        let inputs = SceneInputs::of(&model, &scene);
        let traj = generate_trajectory(&model, &mut session, &inputs, 0)?;
        let last = *traj.last().context("an empty trajectory")?;
        let command = |s: usize| *traj.get(s).unwrap_or(&last);
        let mut ex = Execution::new(&scene, &settings);
        let start = ex.object();
        let shift = command(DEFAULT_STEPS - 1)[1] - start[1];
        let mut closed = None;
        for s in 0..DEFAULT_STEPS {
            let o = ex.object();
            let e = ex.step(command(s));
            if closed.is_none() && command(s)[3] < 0.0 {
                closed = Some((s, [e[0] - o[0], e[1] - o[1], e[2] - o[2]]));
            }
        }
        let v = ex.finish();
        let kind = scene.objects[scene.target].kind;
        match closed {
            Some((s, d)) => {
                let z = command(s)[2];
                let hold = (s..DEFAULT_STEPS)
                    .take_while(|&k| command(k)[2] < z + 0.01)
                    .count();
                println!(
                    "{i} {kind:?} {} {} {:.4} {:.4} {:.4} {s} {:.4} {hold} {:.4} {shift:.4}",
                    u8::from(v.paper),
                    u8::from(v.code),
                    d[0],
                    d[1],
                    d[2],
                    v.distances.lift_max,
                    v.distances.lateral
                );
            }
            None => println!(
                "{i} {kind:?} {} {} - - - - {:.4} - {:.4} {shift:.4}",
                u8::from(v.paper),
                u8::from(v.code),
                v.distances.lift_max,
                v.distances.lateral
            ),
        }
    }
    Ok(())
}
