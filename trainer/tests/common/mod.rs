//! Shared fixtures: the synthetic dataset at 16 pixels and 8 steps, a tiny model config.
#![allow(dead_code)]

use std::path::Path;

use mmvae_sim::dataset::{shard_file_name, write_shard, DatasetMeta, Sample, ShardInfo};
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

/// A grid file `file` in `dir` over the tiny model (its decoder grown to the simulator's 64
/// pixels): reach-fixed x `mixings` x sigma, 12 demonstrations, 1 epoch, 3 test scenes, output
/// in `dir/runs`. Grids written into one folder share their base config and output folder.
pub fn tiny_grid(dir: &Path, file: &str, mixings: &[&str]) -> std::path::PathBuf {
    let conv = "{ out = 8, kernel = 4, stride = 2, padding = 1 }";
    let base = tiny_toml("mvae", true, "spatial_softmax", "").replace(
        &format!("dec_convs = [{conv}, {{ out = 3, kernel = 4, stride = 2, padding = 1 }}]"),
        &format!(
            "dec_convs = [{conv}, {conv}, {conv}, {{ out = 3, kernel = 4, stride = 2, padding = 1 }}]"
        ),
    );
    assert!(
        base.contains(&format!("{conv}, {conv}")),
        "the decoder was not grown"
    );
    std::fs::write(dir.join("base.toml"), base).unwrap();
    let mixings: Vec<String> = mixings.iter().map(|m| format!("\"{m}\"")).collect();
    let grid = dir.join(file);
    std::fs::write(
        &grid,
        format!(
            r#"
base = "base.toml"
out = "runs"
presets = ["reach-fixed"]
mixings = [{}]
recons = ["sigma"]
[budget]
demos = 12
epochs = 1
batch_size = 4
trials = 3
data_seed = 1
eval_seed = 7
[train]
test_path_weight = 0.5
"#,
            mixings.join(", ")
        ),
    )
    .unwrap();
    grid
}
