//! Shared fixtures: the synthetic dataset at 16 pixels and 8 steps, a tiny model config.
#![allow(dead_code)]

use std::path::Path;

use mmvae_sim::dataset::{DatasetMeta, Sample};
use mmvae_trainer::config::RunConfig;
use mmvae_trainer::synthetic;

pub const SIZE: usize = 16;
pub const T: usize = 8;
pub const L: usize = 4;

pub fn meta(count: usize, image_size: usize, t: usize) -> DatasetMeta {
    synthetic::meta(count, image_size, t)
}

pub fn samples(n: usize) -> Vec<Sample> {
    synthetic::samples(n, SIZE, T)
}

/// Write `samples` as a dataset folder.
pub fn write_dataset(dir: &Path, samples: &[Sample]) -> DatasetMeta {
    synthetic::write_dataset(dir, samples, SIZE, T).unwrap()
}

pub fn tiny_toml(mixing: &str, coord_conv: bool, head: &str, extra_train: &str) -> String {
    synthetic::tiny_toml(mixing, coord_conv, head, extra_train)
}

pub fn tiny_run(mixing: &str) -> RunConfig {
    RunConfig::parse(&tiny_toml(mixing, true, "spatial_softmax", "")).unwrap()
}

/// `configs/NAME.toml` of this crate.
pub fn recipe(name: &str) -> RunConfig {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("configs")
        .join(format!("{name}.toml"));
    RunConfig::from_file(&path).unwrap()
}
