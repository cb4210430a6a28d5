//! Seeded initial weights: candle's initialisers draw from an unseedable RNG, so every variable
//! is overwritten here, in name order, from our own stream.

use candle_core::Tensor;
use candle_nn::VarMap;

use crate::noise::Noise;

/// torch-like defaults: LayerNorm weight 1 and bias 0; embeddings N(0, 1); other weights
/// U(-1/sqrt(fan_in), 1/sqrt(fan_in)) with fan_in = the product of all but the first axis
/// (transposed convolutions: out * k * k, as torch computes it); biases 0.
pub fn seeded_init(varmap: &VarMap, seed: u64) -> candle_core::Result<()> {
    let data = varmap
        .data()
        .lock()
        .map_err(|_| candle_core::Error::Msg("VarMap lock poisoned".into()))?;
    let mut names: Vec<&String> = data.keys().collect();
    names.sort();
    let mut noise = Noise::new(seed, u64::MAX);
    for name in names {
        let var = &data[name];
        let dims = var.dims().to_vec();
        let n: usize = dims.iter().product();
        let is_norm = name.contains(".norm");
        let values: Vec<f32> = if name.ends_with(".bias") {
            vec![0.0; n]
        } else if is_norm {
            vec![1.0; n]
        } else if name.ends_with("embed.weight") {
            noise.normal_vec(n)
        } else {
            let fan_in: usize = dims[1..].iter().product();
            let bound = 1.0 / (fan_in.max(1) as f32).sqrt();
            (0..n).map(|_| noise.uniform(-bound, bound)).collect()
        };
        var.set(&Tensor::from_vec(values, dims, var.device())?)?;
    }
    Ok(())
}
