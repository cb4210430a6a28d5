//! Write a model file with seeded random weights for a config JSON (for the fuzz corpus, C
//! examples and benches): `cargo run -p mmvae-runtime --example synth_model -- CONFIG.json SEED OUT`.

use mmvae_runtime::{synth, ModelConfig};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let [_, config, seed, out] = &args[..] else {
        return Err("usage: synth_model CONFIG.json SEED OUT.safetensors".into());
    };
    let cfg = ModelConfig::from_json(&std::fs::read_to_string(config)?)?;
    std::fs::write(out, synth::random_model_bytes(&cfg, seed.parse()?))?;
    Ok(())
}
