//! Shared fixtures: a tiny synthetic dataset whose trajectory depends on a red square's position
//! in the image and on the instruction, a tiny model config, and helpers.
#![allow(dead_code)]

use std::path::Path;

use mmvae_sim::dataset::{
    shard_file_name, write_shard, DatasetMeta, Sample, ShardInfo, GENERATOR_VERSION,
};
use mmvae_sim::scene::{ObjectKind, Placement, Scene, Task};
use mmvae_sim::settings::SimSettings;
use mmvae_trainer::config::RunConfig;

pub const SIZE: usize = 16;
pub const T: usize = 8;
pub const L: usize = 4;

pub fn vocab() -> Vec<String> {
    [
        "<pad>", "move", "left", "right", "lift", "reach", "the", "lemon", "apple", "soap",
    ]
    .map(String::from)
    .to_vec()
}

pub fn meta(count: usize, image_size: usize, t: usize) -> DatasetMeta {
    DatasetMeta {
        generator_version: GENERATOR_VERSION,
        preset: "lift-1random".into(),
        seed: 7,
        count,
        discarded: 0,
        shard_size: 64,
        shards: Vec::new(),
        vocab: vocab(),
        image_size,
        max_traj_len: t,
        max_sentence_len: L,
        sim: SimSettings::default(),
    }
}

/// Sample `i`: a 4x4 red square at a pseudo-random cell; "reach the apple" descends onto it in
/// 6 steps, "lift" also rises in 8.
pub fn sample(i: usize) -> Sample {
    let px = (i * 7 + 3) % 13;
    let py = (i * 5 + 1) % 13;
    let lift = i.is_multiple_of(2);
    let mut image = vec![128u8; SIZE * SIZE * 3];
    for r in py..py + 4 {
        for c in px..px + 4 {
            image[(r * SIZE + c) * 3..(r * SIZE + c) * 3 + 3].copy_from_slice(&[255, 0, 0]);
        }
    }
    let (x, y) = (0.24 * px as f32 / 12.0, -0.12 + 0.24 * py as f32 / 12.0);
    let mut trajectory: Vec<[f32; 4]> = (1..=3)
        .map(|s| [x * s as f32 / 3.0, y * s as f32 / 3.0, 0.25, 1.0])
        .collect();
    trajectory.push([x, y, 0.14, 1.0]);
    trajectory.push([x, y, 0.03, 1.0]);
    trajectory.push([x, y, 0.03, -1.0]);
    if lift {
        trajectory.push([x, y, 0.13, -1.0]);
        trajectory.push([x, y, 0.23, -1.0]);
    }
    Sample {
        image,
        trajectory,
        tokens: if lift { vec![4] } else { vec![5, 6, 8] },
        scene: Scene {
            seed: i as u64,
            task: if lift { Task::Lift } else { Task::Reach },
            objects: vec![Placement {
                kind: ObjectKind::Apple,
                pose: [x, y, 0.03, 0.0, 0.0, 0.0, 1.0],
            }],
            target: 0,
            drawer: None,
            robot_base: [-0.6, 0.0, 0.0],
        },
    }
}

pub fn samples(n: usize) -> Vec<Sample> {
    (0..n).map(sample).collect()
}

/// Write `samples` as a dataset folder.
pub fn write_dataset(dir: &Path, samples: &[Sample]) -> DatasetMeta {
    let mut m = meta(samples.len(), SIZE, T);
    for (k, chunk) in samples.chunks(m.shard_size).enumerate() {
        let file = shard_file_name(k);
        write_shard(&dir.join(&file), chunk, &m).unwrap();
        m.shards.push(ShardInfo {
            file,
            count: chunk.len(),
        });
    }
    m.write(dir).unwrap();
    m
}

/// The tiny model: every option of the image encoder reachable through `coord_conv` / `head`.
pub fn tiny_toml(mixing: &str, coord_conv: bool, head: &str, extra_train: &str) -> String {
    format!(
        r#"
[model]
mixing = "{mixing}"
latent_dim = 8

[model.image]
channels = 3
coord_conv = {coord_conv}
enc_convs = [{{ out = 8, kernel = 4, stride = 2, padding = 1 }}, {{ out = 8, kernel = 3, stride = 1, padding = 1 }}]
enc_head = "{head}"
enc_hidden = 32
dec_hidden = [32, 128]
dec_channels = 8
dec_size = 4
dec_convs = [{{ out = 8, kernel = 4, stride = 2, padding = 1 }}, {{ out = 3, kernel = 4, stride = 2, padding = 1 }}]

[model.trajectory]
d_model = 16
heads = 2
ff = 32
enc_layers = 1
dec_layers = 1

[model.language]
d_model = 16
heads = 2
ff = 32
enc_layers = 1
dec_layers = 1

[train]
seed = 3
epochs = 2
batch_size = 16
lr = 3e-3
val_fraction = 0.1
recon = "sigma"
mvae_subsets = "original"
mmvae_objective = "dreg"
k = 2
{extra_train}
"#
    )
}

pub fn tiny_run(mixing: &str) -> RunConfig {
    RunConfig::parse(&tiny_toml(mixing, true, "spatial_softmax", "")).unwrap()
}

/// `configs/NAME.toml` of this crate.
pub fn preset(name: &str) -> RunConfig {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("configs")
        .join(format!("{name}.toml"));
    RunConfig::from_file(&path).unwrap()
}
