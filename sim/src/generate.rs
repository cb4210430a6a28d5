//! Dataset generation: settle each drawn scene, render it, run the expert, keep the
//! demonstrations that pass their own checks; shard by shard, resumable, both cores.
//!
//! Slot `i` tries scenes (i, attempt 0), (i, 1), ... of the training stream until the expert
//! succeeds, so the bytes depend only on (preset, seed, n), never on thread timing.

use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

use rayon::prelude::*;

use crate::camera::IMAGE_SIZE;
use crate::dataset::{
    shard_file_name, write_shard, DatasetError, DatasetMeta, Sample, ShardInfo, GENERATOR_VERSION,
};
use crate::expert::demonstrate;
use crate::language::{tokens, MAX_SENTENCE_LEN, VOCAB};
use crate::presets::{Preset, Stream};
use crate::scene::Scene;
use crate::settings::{ArmDrive, SimSettings};
use crate::world::{World, WorldOptions, SETTLE_STEPS};

/// Samples per shard.
pub const SHARD_SIZE: usize = 256;
/// `T`: stored trajectory length; longer demonstrations are discarded.
pub const MAX_TRAJ_LEN: usize = 100;
/// Scenes tried for one slot before giving up.
pub const MAX_ATTEMPTS: u64 = 20;

#[derive(Debug, thiserror::Error)]
pub enum GenerateError {
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    #[error(
        "{dir}: {what} differs from the dataset being resumed ({found} there, {wanted} asked)"
    )]
    Mismatch {
        dir: String,
        what: &'static str,
        found: String,
        wanted: String,
    },
    #[error("the expert failed {MAX_ATTEMPTS} scenes in a row for sample {index}")]
    ExpertFails { index: usize },
    #[error("{0}: {1}")]
    Io(String, std::io::Error),
    #[error("sim.grasp_assist: no grasp assist exists; grasps hold by friction only")]
    GraspAssist,
    #[error("{0}")]
    Settings(String),
}

/// The settings objects settle and are rendered under: the kinematic arm, which stands still
/// at its neutral pose as the multibody does, so a scene and its image are the same whichever
/// drive then executes it.
fn still_arm(settings: &SimSettings) -> SimSettings {
    SimSettings {
        arm: ArmDrive::Kinematic,
        ..settings.clone()
    }
}

/// Drop the scene's objects and let them settle; the scene with their resting poses.
pub fn settle(raw: &Scene, settings: &SimSettings) -> Scene {
    let mut world = World::new(raw, &still_arm(settings), &WorldOptions::default());
    for _ in 0..SETTLE_STEPS {
        world.step_physics();
    }
    let mut scene = raw.clone();
    for (i, o) in scene.objects.iter_mut().enumerate() {
        o.pose = world.object_pose(i);
    }
    scene
}

/// The dataset image of a (settled) scene: built, collision view refreshed, rendered.
pub fn render_scene(scene: &Scene, settings: &SimSettings) -> Vec<u8> {
    let mut world = World::new(scene, &still_arm(settings), &WorldOptions::default());
    world.update_queries();
    crate::camera::render_world(&world, settings.render_size as usize)
}

/// Sample of slot `index`, and how many demonstrations were discarded on the way.
pub fn make_sample(
    preset: &Preset,
    seed: u64,
    index: usize,
    settings: &SimSettings,
) -> Result<(Sample, usize), GenerateError> {
    for attempt in 0..MAX_ATTEMPTS {
        let raw = preset.draw_scene(Stream::Train, seed, index as u64, attempt);
        let scene = settle(&raw, settings);
        let demo = demonstrate(&scene, settings);
        if demo.verdict.paper && demo.verdict.code && demo.trajectory.len() <= MAX_TRAJ_LEN {
            let sample = Sample {
                image: render_scene(&scene, settings),
                trajectory: demo.trajectory,
                tokens: tokens(&scene),
                scene,
            };
            return Ok((sample, attempt as usize));
        }
    }
    Err(GenerateError::ExpertFails { index })
}

/// `dataset.json` of an empty dataset of `preset`.
fn fresh_meta(preset: &Preset, seed: u64, settings: &SimSettings) -> DatasetMeta {
    DatasetMeta {
        generator_version: GENERATOR_VERSION,
        preset: preset.name().to_string(),
        seed,
        count: 0,
        discarded: 0,
        shard_size: SHARD_SIZE,
        shards: Vec::new(),
        vocab: if preset.has_language() {
            VOCAB.map(String::from).to_vec()
        } else {
            Vec::new()
        },
        image_size: IMAGE_SIZE,
        max_traj_len: MAX_TRAJ_LEN,
        max_sentence_len: MAX_SENTENCE_LEN,
        sim: settings.clone(),
    }
}

/// The meta to continue from: the finished shards of an earlier run, checked to match.
fn resume_meta(out_dir: &Path, fresh: DatasetMeta, n: usize) -> Result<DatasetMeta, GenerateError> {
    if !out_dir.join(crate::dataset::META_FILE).exists() {
        return Ok(fresh);
    }
    let old = DatasetMeta::read(out_dir)?;
    let mismatch = |what, found: String, wanted: String| GenerateError::Mismatch {
        dir: out_dir.display().to_string(),
        what,
        found,
        wanted,
    };
    if old.preset != fresh.preset {
        return Err(mismatch("preset", old.preset, fresh.preset));
    }
    if old.seed != fresh.seed {
        return Err(mismatch(
            "seed",
            old.seed.to_string(),
            fresh.seed.to_string(),
        ));
    }
    if old.sim != fresh.sim || old.shard_size != fresh.shard_size {
        return Err(mismatch(
            "sim settings or shard size",
            format!("{:?}", old.sim),
            format!("{:?}", fresh.sim),
        ));
    }
    if old.count > n {
        return Err(mismatch(
            "sample count",
            old.count.to_string(),
            n.to_string(),
        ));
    }
    Ok(old)
}

/// Knobs of [`generate_with`]; defaults in the field docs.
#[derive(Debug, Clone, Default)]
pub struct GenerateOptions {
    /// Simulator settings (SimSettings::default()).
    pub settings: SimSettings,
    /// Samples per shard (None: SHARD_SIZE).
    pub shard_size: Option<usize>,
}

/// Generate (or resume) `n` demonstrations of `preset` from `seed` into `out_dir` under
/// `opts`. `on_progress` receives the number of demonstrations finished so far.
pub fn generate_with(
    preset: &Preset,
    n: usize,
    seed: u64,
    out_dir: &Path,
    opts: &GenerateOptions,
    on_progress: impl Fn(usize) + Sync,
) -> Result<DatasetMeta, GenerateError> {
    let settings = &opts.settings;
    if settings.grasp_assist {
        return Err(GenerateError::GraspAssist);
    }
    settings.check().map_err(GenerateError::Settings)?;
    let shard_size = opts.shard_size.unwrap_or(SHARD_SIZE).max(1);
    std::fs::create_dir_all(out_dir)
        .map_err(|e| GenerateError::Io(out_dir.display().to_string(), e))?;
    let mut fresh = fresh_meta(preset, seed, settings);
    fresh.shard_size = shard_size;
    let mut meta = resume_meta(out_dir, fresh, n)?;
    // A short last shard means an earlier run finished a smaller n: its slots differ.
    if meta.count < n && meta.shards.last().is_some_and(|s| s.count < shard_size) {
        return Err(GenerateError::Mismatch {
            dir: out_dir.display().to_string(),
            what: "sample count (the earlier run finished with a short last shard)",
            found: meta.count.to_string(),
            wanted: n.to_string(),
        });
    }
    let done = AtomicUsize::new(meta.count);
    on_progress(meta.count);
    while meta.count < n {
        let k = meta.shards.len();
        let (start, end) = (k * shard_size, ((k + 1) * shard_size).min(n));
        let results: Vec<(Sample, usize)> = (start..end)
            .into_par_iter()
            .map(|i| {
                let r = make_sample(preset, seed, i, settings);
                on_progress(done.fetch_add(1, Ordering::Relaxed) + 1);
                r
            })
            .collect::<Result<_, _>>()?;
        let discarded: usize = results.iter().map(|r| r.1).sum();
        let samples: Vec<Sample> = results.into_iter().map(|r| r.0).collect();
        let file = shard_file_name(k);
        write_shard(&out_dir.join(&file), &samples, &meta)?;
        meta.shards.push(ShardInfo {
            file,
            count: samples.len(),
        });
        meta.count += samples.len();
        meta.discarded += discarded;
        meta.write(out_dir)?;
    }
    if meta.shards.is_empty() {
        meta.write(out_dir)?;
    }
    Ok(meta)
}
