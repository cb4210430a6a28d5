//! How far from an object's centre a grasp may close: the expert's demonstration of each test
//! scene of a preset, replayed shifted by a constant offset along one axis, judged under the
//! paper's text; the success rate per named object kind at each offset (docs/sim.md, "Grasp
//! tolerance").
//!
//! Usage: grasp_tolerance PRESET SCENES [ARM] [STEP_MM] [STEPS]
//! (defaults: kinematic, 1.5 mm, 8: offsets -12 to +12 mm along x and y, 0 to +12 mm along z)

use mmvae_sim::expert::demonstrate;
use mmvae_sim::presets::Preset;
use mmvae_sim::replay::replay_with;
use mmvae_sim::scene::ObjectKind;
use mmvae_sim::settings::{ArmDrive, SimSettings};
use mmvae_sim::success::DEFAULT_STEPS;
use rayon::prelude::*;

/// Test scenes of the preset's seed 2026, as `mmvae eval --seed 2026` draws them.
const SEED: u64 = 2026;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let usage = "usage: grasp_tolerance PRESET SCENES [ARM] [STEP_MM] [STEPS]";
    let preset: Preset = args.first().ok_or(usage)?.parse()?;
    let scenes: usize = args.get(1).ok_or(usage)?.parse()?;
    let arm: ArmDrive = match args.get(2) {
        Some(a) => a.parse::<ArmDrive>()?,
        None => ArmDrive::Kinematic,
    };
    let step_mm: f32 = args.get(3).map_or(Ok(1.5), |s| s.parse())?;
    let steps: i32 = args.get(4).map_or(Ok(8), |s| s.parse())?;
    let settings = SimSettings {
        arm,
        ..SimSettings::default()
    };
    let demos: Vec<_> = (0..scenes)
        .into_par_iter()
        .map(|i| {
            let scene = mmvae_sim::test_scene(&preset, SEED, i);
            let demo = demonstrate(&scene, &settings);
            (scene, demo.trajectory)
        })
        .collect();
    println!("| axis | offset mm | apple % | lemon % | soap % |");
    println!("|---|---:|---:|---:|---:|");
    for (axis, name) in ["x", "y", "z"].iter().enumerate() {
        // Below the centre along z the fingertips would press into the table.
        let from = if axis == 2 { 0 } else { -steps };
        for k in from..=steps {
            let off = 0.001 * step_mm * k as f32;
            let results: Vec<(ObjectKind, bool)> = demos
                .par_iter()
                .map(|(scene, trajectory)| {
                    let shifted: Vec<[f32; 4]> = trajectory
                        .iter()
                        .map(|s| {
                            let mut s = *s;
                            s[axis] += off;
                            s
                        })
                        .collect();
                    let v = replay_with(scene, &shifted, DEFAULT_STEPS, &settings);
                    (scene.objects[scene.target].kind, v.paper)
                })
                .collect();
            let rate = |kind: ObjectKind| {
                let (n, ok) = results
                    .iter()
                    .filter(|r| r.0 == kind)
                    .fold((0, 0), |(n, ok), r| (n + 1, ok + usize::from(r.1)));
                match n {
                    0 => "-".to_string(),
                    _ => format!("{:.0}", 100.0 * ok as f64 / n as f64),
                }
            };
            println!(
                "| {name} | {:+.1} | {} | {} | {} |",
                1000.0 * off,
                rate(ObjectKind::Apple),
                rate(ObjectKind::Lemon),
                rate(ObjectKind::Soap)
            );
        }
    }
    Ok(())
}
