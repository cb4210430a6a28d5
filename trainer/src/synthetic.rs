//! A synthetic dataset for tests and benches: the trajectory depends on a red square's position
//! in the image and on the instruction ("reach the apple" descends onto it, "lift" also rises),
//! so each modality carries information the others need.

use mmvae_sim::dataset::{DatasetMeta, Sample, GENERATOR_VERSION};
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
