//! A synthetic dataset for tests and benches: the trajectory depends on a red square's position
//! in the image and on the instruction ("reach the apple" descends onto it, "lift" also rises),
//! so each modality carries information the others need.

use std::path::Path;

use mmvae_sim::dataset::{
    shard_file_name, write_shard, DatasetMeta, Sample, ShardInfo, GENERATOR_VERSION,
};
use mmvae_sim::scene::{ObjectKind, Placement, Scene, Task};
use mmvae_sim::settings::SimSettings;

/// The paper's vocabulary with `<pad>` first.
pub fn vocab() -> Vec<String> {
    [
        "<pad>", "move", "left", "right", "lift", "reach", "the", "lemon", "apple", "soap",
    ]
    .map(String::from)
    .to_vec()
}

/// `dataset.json` for `count` samples of `image_size` pixels and `max_traj_len` steps.
pub fn meta(count: usize, image_size: usize, max_traj_len: usize) -> DatasetMeta {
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
        max_traj_len,
        max_sentence_len: 4,
        sim: SimSettings::default(),
    }
}

/// Sample `i` (deterministic): a square of side `size / 4` at a pseudo-random cell, a cell of
/// its own for each of the first `cells^2` samples (so no two of them share an image while their
/// instructions differ); the trajectory has 6 steps (reach) or 8 (lift), at most `max_len`.
pub fn sample(i: usize, size: usize, max_len: usize) -> Sample {
    let side = size / 4;
    let cells = size - side + 1;
    let (px, py) = ((i * 7 + 3) % cells, (i * 5 + 1 + i / cells) % cells);
    let lift = i.is_multiple_of(2);
    let mut image = vec![128u8; size * size * 3];
    for r in py..py + side {
        for c in px..px + side {
            image[(r * size + c) * 3..(r * size + c) * 3 + 3].copy_from_slice(&[255, 0, 0]);
        }
    }
    let span = (cells - 1).max(1) as f32;
    let (x, y) = (0.24 * px as f32 / span, -0.12 + 0.24 * py as f32 / span);
    let mut trajectory: Vec<[f32; 4]> = (1..=3)
        .map(|s| [x * s as f32 / 3.0, y * s as f32 / 3.0, 0.25, 1.0])
        .collect();
    trajectory.extend([[x, y, 0.14, 1.0], [x, y, 0.03, 1.0], [x, y, 0.03, -1.0]]);
    if lift {
        trajectory.extend([[x, y, 0.13, -1.0], [x, y, 0.23, -1.0]]);
    }
    trajectory.truncate(max_len);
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

pub fn samples(n: usize, size: usize, max_len: usize) -> Vec<Sample> {
    (0..n).map(|i| sample(i, size, max_len)).collect()
}

/// Write `samples` (of `image_size` pixels and at most `max_traj_len` steps) as a dataset folder.
pub fn write_dataset(
    dir: &Path,
    samples: &[Sample],
    image_size: usize,
    max_traj_len: usize,
) -> anyhow::Result<DatasetMeta> {
    let mut m = meta(samples.len(), image_size, max_traj_len);
    for (k, chunk) in samples.chunks(m.shard_size).enumerate() {
        let file = shard_file_name(k);
        write_shard(&dir.join(&file), chunk, &m)?;
        m.shards.push(ShardInfo {
            file,
            count: chunk.len(),
        });
    }
    m.write(dir)?;
    Ok(m)
}

/// The run config of the tests' tiny model (16 pixels, 8 steps): every option of the image encoder reachable through `coord_conv` / `head`.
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_cells_squared_samples_have_images_of_their_own() {
        let (size, cells) = (16, 13);
        let images: std::collections::HashSet<Vec<u8>> = (0..cells * cells)
            .map(|i| sample(i, size, 8).image)
            .collect();
        assert_eq!(images.len(), cells * cells);
        assert_eq!(
            sample(cells * cells, size, 8).image,
            sample(0, size, 8).image
        );
    }
}
