//! Throughput of the simulator: physics steps per second, demonstrations per second on one
//! core, and dataset generation on all cores. `cargo run --release -p mmvae-sim --bin sim-bench
//! -- [PRESET] [N]`.

use std::time::Instant;

use mmvae_sim::generate::{generate_dataset, make_sample, settle};
use mmvae_sim::presets::{Preset, Stream};
use mmvae_sim::settings::SimSettings;
use mmvae_sim::world::{World, WorldOptions};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let preset = Preset::from_name(&args.next().unwrap_or("right-left-lift-2distractors".into()))?;
    let n: usize = args.next().map(|s| s.parse()).transpose()?.unwrap_or(200);
    let settings = SimSettings::default();

    // Physics alone: the lift expert's world stepped with the arm moving.
    let scene = settle(&preset.draw_scene(Stream::Train, 0, 0, 0), &settings);
    let mut world = World::new(&scene, &settings, &WorldOptions::default());
    let t = Instant::now();
    for i in 0..500 {
        let z = 0.1 + 0.1 * ((i as f32) * 0.1).sin();
        world.control_step([0.0, 0.0, z, 1.0]);
    }
    let secs = t.elapsed().as_secs_f64();
    println!(
        "physics: {} steps in {secs:.2} s = {:.0} physics steps/s (with IK every 20 steps)",
        world.physics_steps,
        world.physics_steps as f64 / secs
    );

    // One core: whole samples (settle, expert, render).
    let t = Instant::now();
    let mut steps = 0;
    for i in 0..n {
        steps += make_sample(&preset, 1, i, &settings)?.0.trajectory.len();
    }
    let secs = t.elapsed().as_secs_f64();
    println!(
        "one core: {n} demonstrations of {} in {secs:.2} s = {:.1} demos/s ({steps} control steps)",
        preset.name,
        n as f64 / secs
    );

    // All cores: the dataset writer.
    let dir = std::env::temp_dir().join(format!("mmvae-sim-bench-{}", std::process::id()));
    let t = Instant::now();
    generate_dataset(&preset, n, 2, &dir, |_| {})?;
    let secs = t.elapsed().as_secs_f64();
    std::fs::remove_dir_all(&dir)?;
    println!(
        "all cores ({} threads): {n} demonstrations in {secs:.2} s = {:.1} demos/s",
        rayon::current_num_threads(),
        n as f64 / secs
    );
    Ok(())
}
