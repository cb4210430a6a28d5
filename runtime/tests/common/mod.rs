//! Fixtures shared by the runtime's integration tests.
#![allow(dead_code)]

use mmvae_runtime::ModelConfig;

/// A small config with all three modalities, CoordConv and the spatial-softmax head.
pub const SMALL_CONFIG_JSON: &str = r#"{
  "format_version": "1.0",
  "mixing": "mvae",
  "latent_dim": 8,
  "image": {
    "size": 16, "channels": 3, "coord_conv": true,
    "enc_convs": [{"out": 4, "kernel": 4, "stride": 2, "padding": 1},
                  {"out": 6, "kernel": 3, "stride": 1, "padding": 1}],
    "enc_head": "spatial_softmax", "enc_hidden": 12,
    "dec_hidden": [10, 32], "dec_channels": 2, "dec_size": 4,
    "dec_convs": [{"out": 3, "kernel": 4, "stride": 2, "padding": 1},
                  {"out": 3, "kernel": 4, "stride": 2, "padding": 1}]
  },
  "trajectory": {
    "max_len": 12, "dim": 4, "d_model": 8, "heads": 2, "ff": 16,
    "enc_layers": 2, "dec_layers": 3,
    "mean": [0.1, 0.0, 0.2, 0.0], "std": [0.1, 0.1, 0.05, 1.0]
  },
  "language": {
    "vocab": ["<pad>", "move", "left", "right", "lift", "reach", "the", "lemon", "apple", "soap"],
    "max_len": 4, "d_model": 6, "heads": 2, "ff": 10, "enc_layers": 1, "dec_layers": 1
  }
}"#;

pub fn small_config() -> ModelConfig {
    ModelConfig::from_json(SMALL_CONFIG_JSON).expect("fixture is valid")
}
