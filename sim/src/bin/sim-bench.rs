//! Throughput of the simulator under each arm drive: physics steps per second, demonstrations
//! per second on one core, dataset generation on all cores, and what that makes of a
//! 10,000-demonstration dataset.
//! `cargo run [--release] -p mmvae-sim --bin sim-bench -- [PRESET] [N]`.
//!
//! The machine is often shared, so every figure comes with the load average and the CPU time
//! the process got: wall time under load, and CPU time / cores as the idle-machine estimate.

use std::time::Instant;

use mmvae_sim::generate::{generate_with, make_sample, settle, GenerateOptions};
use mmvae_sim::presets::{Preset, Stream};
use mmvae_sim::scene::Scene;
use mmvae_sim::settings::{ArmDrive, SimSettings};
use mmvae_sim::world::{World, WorldOptions};

/// Demonstrations of the dataset size the goal names.
const GOAL_DEMOS: f64 = 10_000.0;

/// The 1-minute load average, as `uptime` prints it ("?" where /proc is missing).
fn load() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().map(String::from))
        .unwrap_or_else(|| "?".into())
}

/// CPU seconds this process has used, all threads (Linux /proc; clock ticks of 1/100 s, the
/// USER_HZ every Linux ABI fixes). None elsewhere.
fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the command name (which may hold spaces) start at state, field 3.
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

/// Run `f`, returning its result, wall seconds and CPU seconds (NaN without /proc).
fn timed<T>(f: impl FnOnce() -> T) -> (T, f64, f64) {
    let (t, c) = (Instant::now(), cpu_seconds());
    let out = f();
    let cpu = match (c, cpu_seconds()) {
        (Some(a), Some(b)) => b - a,
        _ => f64::NAN,
    };
    (out, t.elapsed().as_secs_f64(), cpu)
}

/// Physics steps per wall second and per CPU second in `scene`'s world with the arm moving up
/// and down (IK every control step), and the steps taken.
fn physics_rate(scene: &Scene, settings: &SimSettings) -> (f64, f64, u64) {
    let mut world = World::new(scene, settings, &WorldOptions::default());
    let (_, secs, cpu) = timed(|| {
        for i in 0..500 {
            let z = 0.1 + 0.1 * ((i as f32) * 0.1).sin();
            world.control_step([0.0, 0.0, z, 1.0]);
        }
    });
    let steps = world.physics_steps;
    (steps as f64 / secs, steps as f64 / cpu, steps)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let preset = Preset::from_name(&args.next().unwrap_or("right-left-lift-2distractors".into()))?;
    let n: usize = args.next().map(|s| s.parse()).transpose()?.unwrap_or(200);
    for arm in [ArmDrive::Motors, ArmDrive::Kinematic] {
        println!("{arm} arm:");
        bench(
            &preset,
            n,
            &SimSettings {
                arm,
                ..SimSettings::default()
            },
        )?;
    }
    Ok(())
}

fn bench(
    preset: &Preset,
    n: usize,
    settings: &SimSettings,
) -> Result<(), Box<dyn std::error::Error>> {
    let threads = rayon::current_num_threads();
    // Physics alone: the preset's first world stepped with the arm moving.
    let scene = settle(&preset.draw_scene(Stream::Train, 0, 0, 0), settings);
    let (wall, cpu, steps) = physics_rate(&scene, settings);
    println!(
        "  physics: {wall:.0} physics steps/s, {cpu:.0} per CPU second, over {steps} (IK every \
         {}; load {})",
        settings.substeps,
        load()
    );

    // One core: whole samples (settle, expert, render).
    let (steps, secs, _) = timed(|| -> Result<usize, Box<dyn std::error::Error>> {
        let mut steps = 0;
        for i in 0..n {
            steps += make_sample(preset, 1, i, settings)?.0.trajectory.len();
        }
        Ok(steps)
    });
    println!(
        "  one core: {n} demonstrations of {} in {secs:.2} s = {:.1} demos/s ({} control steps; \
         load {})",
        preset,
        n as f64 / secs,
        steps?,
        load()
    );

    // All cores: the dataset writer, as `mmvae data gen` runs it.
    let dir = std::env::temp_dir().join(format!("mmvae-sim-bench-{}", std::process::id()));
    let opts = GenerateOptions {
        settings: settings.clone(),
        ..GenerateOptions::default()
    };
    let (written, secs, cpu) = timed(|| generate_with(preset, n, 2, &dir, &opts, |_| {}));
    written?;
    std::fs::remove_dir_all(&dir)?;
    println!(
        "  all cores ({threads} threads): {n} demonstrations in {secs:.2} s = {:.1} demos/s \
         ({cpu:.2} CPU s; load {})",
        n as f64 / secs,
        load()
    );
    let per_demo_cpu = cpu / n as f64;
    println!(
        "  10,000 demonstrations: {:.1} min at this load, {:.1} min on {threads} idle cores \
         (CPU time / cores)",
        GOAL_DEMOS * secs / n as f64 / 60.0,
        GOAL_DEMOS * per_demo_cpu / threads as f64 / 60.0
    );
    Ok(())
}
