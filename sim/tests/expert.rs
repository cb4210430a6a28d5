//! The scripted expert succeeds on at least 98 % of 200 seeded scenes of every task type, under
//! both protocols, and the motor-driven arm tracks the commanded grasp point within 5 mm: in CI
//! one preset per task set (its hardest layout), and all 36 presets in an ignored test whose
//! figures docs/sim.md records. The same with the kinematic arm on 20 scenes per task set.

use std::sync::atomic::{AtomicU64, Ordering};

use mmvae_sim::expert::demonstrate;
use mmvae_sim::generate::settle;
use mmvae_sim::presets::{Preset, Stream};
use mmvae_sim::settings::{ArmDrive, SimSettings};
use mmvae_sim::success::Distances;

/// One preset per task set of the issue, each in its hardest layout (two distractors, var3).
const HARDEST: [&str; 9] = [
    "reach-2distractors",
    "left-2distractors",
    "right-2distractors",
    "lift-2distractors",
    "right-lift-2distractors",
    "right-left-lift-2distractors",
    "reach-lift-var3",
    "reach-lift-insert-var3",
    "reach-lift-insert-close-var3",
];

/// Success counts of one preset over its scenes.
#[derive(Debug, Default)]
struct Tally {
    paper: u64,
    code: u64,
    longest: usize,
    /// Largest distance of the measured grasp point from the commanded one, m.
    worst_tracking: f32,
    /// The first few scenes failing either protocol, with the distances behind the verdict.
    failures: Vec<(u64, Distances)>,
}

/// Run scenes 0..n of `preset` (seed 2024, training stream) on every core, scenes dealt out
/// through a shared counter; the tally does not depend on which thread ran which scene.
fn run_scenes(preset: &Preset, n: u64, settings: &SimSettings) -> Tally {
    let next = AtomicU64::new(0);
    let threads = std::thread::available_parallelism().map_or(2, |t| t.get());
    let mut results: Vec<_> = std::thread::scope(|s| {
        let workers: Vec<_> = (0..threads)
            .map(|_| {
                s.spawn(|| {
                    let mut out = Vec::new();
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        if i >= n {
                            return out;
                        }
                        let scene = settle(&preset.draw_scene(Stream::Train, 2024, i, 0), settings);
                        out.push((i, demonstrate(&scene, settings)));
                    }
                })
            })
            .collect();
        workers
            .into_iter()
            .flat_map(|w| w.join().expect("a scene worker panicked"))
            .collect()
    });
    results.sort_by_key(|r| r.0);
    let mut t = Tally::default();
    for (i, demo) in results {
        t.paper += demo.verdict.paper as u64;
        t.code += demo.verdict.code as u64;
        t.longest = t.longest.max(demo.trajectory.len());
        t.worst_tracking = t.worst_tracking.max(demo.worst_tracking);
        if !(demo.verdict.paper && demo.verdict.code) && t.failures.len() < 3 {
            t.failures.push((i, demo.verdict.distances));
        }
    }
    t
}

/// Largest tracking error of the arm allowed during the expert's motions, m.
const MAX_TRACKING: f32 = 0.005;

/// Run `n` scenes of each named preset with `arm`; print the figures, fail any below 98 % on
/// either protocol or tracking worse than MAX_TRACKING.
fn check_expert<'a>(names: impl IntoIterator<Item = &'a str>, n: u64, arm: ArmDrive) {
    let settings = SimSettings {
        arm,
        ..SimSettings::default()
    };
    let mut bad = Vec::new();
    for name in names {
        let t = run_scenes(&Preset::from_name(name).unwrap(), n, &settings);
        eprintln!(
            "{name}: paper {}/{n}, code {}/{n}, longest {} steps, worst tracking {:.2} mm",
            t.paper,
            t.code,
            t.longest,
            t.worst_tracking * 1e3
        );
        if (t.paper.min(t.code) as f64) < 0.98 * n as f64 || t.worst_tracking > MAX_TRACKING {
            bad.push(format!("{name}: {t:?}"));
        }
    }
    assert!(
        bad.is_empty(),
        "{arm:?}: below 98 % or tracking over 5 mm:\n{}",
        bad.join("\n")
    );
}

#[test]
fn expert_succeeds_on_200_scenes_of_every_task_set() {
    check_expert(HARDEST, 200, ArmDrive::Motors);
}

#[test]
fn expert_succeeds_with_the_kinematic_arm_on_20_scenes_of_every_task_set() {
    check_expert(HARDEST, 20, ArmDrive::Kinematic);
}

#[test]
#[ignore = "all 36 presets x 200 scenes: minutes; run with --ignored --nocapture"]
fn expert_succeeds_on_200_scenes_of_every_preset() {
    check_expert(Preset::names(), 200, ArmDrive::Motors);
}
