//! The scripted expert succeeds on seeded scenes of every task type, under both protocols.

use mmvae_sim::expert::demonstrate;
use mmvae_sim::generate::settle;
use mmvae_sim::presets::{Preset, Stream};
use mmvae_sim::settings::SimSettings;

/// One preset per task type, in its hardest layout.
const PRESETS: [&str; 7] = [
    "reach-2distractors",
    "lift-2distractors",
    "left-2distractors",
    "right-2distractors",
    "reach-lift-var3",
    "reach-lift-insert-var3",
    "reach-lift-insert-close-var3",
];

/// Run `n` scenes of each preset; fail below `min_rate` success on either protocol.
fn check_expert(n: u64, min_rate: f64) {
    let settings = SimSettings::default();
    for name in PRESETS {
        let preset = Preset::from_name(name).unwrap();
        let (mut paper, mut code, mut max_len, mut failures) = (0, 0, 0, Vec::new());
        for i in 0..n {
            let scene = settle(&preset.draw_scene(Stream::Train, 2024, i, 0), &settings);
            let demo = demonstrate(&scene, &settings);
            paper += demo.verdict.paper as u64;
            code += demo.verdict.code as u64;
            max_len = max_len.max(demo.trajectory.len());
            if !(demo.verdict.paper && demo.verdict.code) && failures.len() < 3 {
                failures.push((i, demo.verdict.distances));
            }
        }
        eprintln!("{name}: paper {paper}/{n}, code {code}/{n}, longest {max_len} steps");
        let rate = paper.min(code) as f64 / n as f64;
        assert!(
            rate >= min_rate,
            "{name}: success {rate}; first failures {failures:?}"
        );
    }
}

#[test]
fn expert_succeeds_on_20_scenes_per_task() {
    check_expert(20, 0.95);
}

#[test]
#[ignore = "200 scenes per task: about a minute optimised; run with --ignored"]
fn expert_succeeds_on_200_scenes_per_task() {
    check_expert(200, 0.98);
}
