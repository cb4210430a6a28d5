//! Synthetic model files: every tensor of `tensor_specs` filled from a seeded generator, written
//! as safetensors bytes. For tests, benches, the fuzz corpus and the C examples; not for training.

use alloc::format;
use alloc::string::String;
use alloc::vec::Vec;

use crate::config::ModelConfig;
use crate::format::TensorSpec;
use crate::rng::Rng;
use crate::{tensor_specs, CONFIG_KEY};

/// Values like a freshly initialised network: weights uniform in ±1/sqrt(fan_in), biases small,
/// LayerNorm gains near 1.
fn init(spec: &TensorSpec, rng: &mut Rng) -> Vec<f32> {
    let n: usize = spec.shape.iter().product();
    let fan_in: usize = spec.shape.iter().skip(1).product();
    let is_norm_gain = spec.name.contains(".norm") && spec.name.ends_with(".weight");
    let (centre, half) = match spec.shape.len() {
        1 if is_norm_gain => (1.0, 0.1),
        1 => (0.0, 0.1),
        _ => (0.0, 1.0 / libm::sqrt(fan_in as f64)),
    };
    (0..n)
        .map(|_| (centre + half * (2.0 * rng.uniform() - 1.0)) as f32)
        .collect()
}

/// A safetensors file from named tensors and a metadata map of one key (the config).
///
/// `shape` may disagree with the data's length: tests use that to build malformed files.
pub fn safetensors_bytes(
    config_json: Option<&str>,
    tensors: &[(String, Vec<usize>, Vec<f32>)],
) -> Vec<u8> {
    let mut header = String::from("{");
    if let Some(json) = config_json {
        let key = serde_json::to_string(CONFIG_KEY).unwrap_or_default();
        let value = serde_json::to_string(json).unwrap_or_default();
        header += &format!("\"__metadata__\":{{{key}:{value}}}");
    }
    let mut offset = 0;
    for (i, (name, shape, data)) in tensors.iter().enumerate() {
        let end = offset + 4 * data.len();
        let sep = if i == 0 && config_json.is_none() {
            ""
        } else {
            ","
        };
        let name = serde_json::to_string(name).unwrap_or_default();
        header += &format!(
            "{sep}{name}:{{\"dtype\":\"F32\",\"shape\":{shape:?},\"data_offsets\":[{offset},{end}]}}"
        );
        offset = end;
    }
    header += "}";
    let mut bytes = Vec::with_capacity(8 + header.len() + offset);
    bytes.extend_from_slice(&(header.len() as u64).to_le_bytes());
    bytes.extend_from_slice(header.as_bytes());
    for (_, _, data) in tensors {
        for v in data {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
    }
    bytes
}

/// Every tensor of the config, with seeded random values.
pub fn random_tensors(cfg: &ModelConfig, seed: u64) -> Vec<(String, Vec<usize>, Vec<f32>)> {
    let mut rng = Rng::new(seed);
    tensor_specs(cfg)
        .into_iter()
        .map(|s| {
            let data = init(&s, &mut rng);
            (s.name, s.shape, data)
        })
        .collect()
}

/// A complete, valid model file for `cfg` with seeded random weights.
pub fn random_model_bytes(cfg: &ModelConfig, seed: u64) -> Vec<u8> {
    safetensors_bytes(Some(&cfg.to_json()), &random_tensors(cfg, seed))
}
