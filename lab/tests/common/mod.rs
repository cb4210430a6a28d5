//! Shared fixture: a tiny grid over the trainer's tiny model config.

use std::path::Path;

use mmvae_trainer::synthetic::tiny_toml;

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
