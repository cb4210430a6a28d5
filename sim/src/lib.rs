//! mmvae-sim: the Rapier tabletop, the scripted expert, the datasets, and closed-loop replay.
//! `spec §N` in comments is section N of docs/spec.md (the paper's facts).
//!
//! - [`scene`]: what a scene is (task, objects, drawer, robot base), independent of physics.
//! - [`settings`]: the simulator settings recorded with every dataset.
//! - [`dataset`]: the on-disk dataset (`docs/dataset-format.md`): write, read, validate.
//! - [`atomic`]: whole-file-or-nothing writes.
//! - [`kinematics`]: the Panda URDF's chain, forward kinematics and IK.
//! - [`world`]: the Rapier world of a scene (table, Panda, objects, cabinet) and its control step.
//! - [`camera`]: the ray-cast top-view camera.
//! - [`expert`]: the scripted demonstrations; [`success`]: both protocols' checks.
//! - [`replay`]: executing any trajectory in a rebuilt scene; [`episode`]: the same, filmed.
//! - [`scene_files`]: one test scene as files for C/C++ programs, and trajectories as CSV.
//! - [`presets`]: the 36 datasets; [`language`]: instructions; [`generate`]: dataset generation.
//! - [`sheet`]: contact sheets of samples with their trajectories drawn in.
#![forbid(unsafe_code)]

pub mod atomic;
pub mod camera;
pub mod dataset;
pub mod episode;
pub mod expert;
pub mod generate;
pub mod kinematics;
pub mod language;
pub mod presets;
pub mod replay;
pub mod scene;
pub mod scene_files;
pub mod settings;
pub mod sheet;
pub mod success;
pub mod world;

use presets::{Preset, Stream};
use scene::Scene;
use settings::SimSettings;

/// Test scene `index` of `seed`: drawn from the test stream (never a training scene), settled.
pub fn test_scene(preset: &Preset, seed: u64, index: usize) -> Scene {
    let raw = preset.draw_scene(Stream::Test, seed, index as u64, 0);
    generate::settle(&raw, &SimSettings::default())
}

/// The 64x64x3 HWC image of a scene, as stored in datasets.
pub fn render(scene: &Scene) -> Vec<u8> {
    generate::render_scene(scene, &SimSettings::default())
}

/// The instruction token ids of a scene (empty for tasks without language).
pub fn instruction_tokens(scene: &Scene) -> Vec<u32> {
    language::tokens(scene)
}
