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

/// The fixture config with another mixing method.
pub fn config_with(mixing: mmvae_runtime::Mixing) -> ModelConfig {
    let mut cfg = small_config();
    cfg.mixing = mixing;
    cfg
}

/// A valid model file of the fixture config with seeded random weights.
pub fn model_bytes(mixing: mmvae_runtime::Mixing, seed: u64) -> Vec<u8> {
    mmvae_runtime::synth::random_model_bytes(&config_with(mixing), seed)
}

pub fn model(mixing: mmvae_runtime::Mixing, seed: u64) -> mmvae_runtime::Model {
    mmvae_runtime::Model::from_safetensors(&model_bytes(mixing, seed)).expect("valid model")
}

/// A 16x16 RGB test image: a gradient with a bright square.
pub fn image() -> Vec<u8> {
    (0..16 * 16 * 3)
        .map(|i| {
            let (p, c) = (i / 3, i % 3);
            let (r, col) = (p / 16, p % 16);
            if (4..8).contains(&r) && (9..13).contains(&col) {
                250
            } else {
                (r * 8 + col * 4 + c * 20) as u8
            }
        })
        .collect()
}

/// A 12-step trajectory (x, y, z, gripper) near the fixture's normalisation.
pub fn trajectory() -> Vec<f32> {
    (0..12)
        .flat_map(|t| {
            let s = t as f32 / 11.0;
            [
                0.1 + 0.1 * s,
                -0.05 * s,
                0.2 - 0.1 * s,
                if t < 6 { 1.0 } else { -1.0 },
            ]
        })
        .collect()
}
