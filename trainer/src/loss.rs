//! Reconstruction losses: plain MSE, the sigma-VAE Gaussian NLL with the analytic shared sigma,
//! and the masked categorical cross-entropy for words. Each returns a per-row loss (rows,).

use candle_core::{Result, Tensor, D};
use serde::{Deserialize, Serialize};

/// Which reconstruction loss the continuous modalities use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Recon {
    /// Sum of squared errors (a unit-variance Gaussian up to constants): the paper's baseline.
    Mse,
    /// sigma-VAE (Rybkin et al. 2021): sigma^2 = MSE over the batch, log sigma soft-floored at -6.
    Sigma,
}

/// Floor of log sigma, applied softly: `floor + softplus(x - floor)`.
pub const LOG_SIGMA_FLOOR: f64 = -6.0;
const HALF_LOG_2PI: f64 = 0.918_938_533_204_672_7;

/// `ln(1 + e^x)` without overflow: `relu(x) + ln(1 + e^-|x|)`.
pub fn softplus(x: &Tensor) -> Result<Tensor> {
    x.relu()? + (x.abs()?.neg()?.exp()? + 1.0)?.log()?
}

/// Per-row reconstruction loss of `x` against the decoder means `mean`, both (rows, ..).
pub fn gaussian_recon(x: &Tensor, mean: &Tensor, kind: Recon) -> Result<Tensor> {
    let d2 = (x - mean)?.flatten_from(1)?.sqr()?;
    match kind {
        Recon::Mse => d2.sum(1),
        Recon::Sigma => {
            // Analytic optimum sigma^2 = MSE, one per modality and batch, gradient kept.
            let mse = d2.mean_all()?;
            let log_sigma = ((mse + 1e-12)?.log()? * 0.5)?;
            let log_sigma = (softplus(&(log_sigma - LOG_SIGMA_FLOOR)?)? + LOG_SIGMA_FLOOR)?;
            let inv_var = (log_sigma.clone() * -2.0)?.exp()?;
            let quad = (d2.broadcast_mul(&inv_var)? * 0.5)?;
            let per = quad.broadcast_add(&(log_sigma + HALF_LOG_2PI)?)?;
            per.sum(1)
        }
    }
}

/// Cross-entropy over the vocabulary axis, (rows, L, V) logits vs (rows, L) u32 targets. Counted
/// positions: the words and the first `<pad>` after them (the end token); later pads are masked.
pub fn token_ce(logits: &Tensor, tokens: &Tensor, lengths: &[usize]) -> Result<Tensor> {
    let (rows, l, _) = logits.dims3()?;
    let logp = candle_nn::ops::log_softmax(logits, D::Minus1)?;
    let picked = logp.gather(&tokens.unsqueeze(2)?, 2)?.squeeze(2)?; // (rows, L)
    let mask: Vec<f32> = lengths
        .iter()
        .flat_map(|&n| (0..l).map(move |j| if j <= n { 1.0 } else { 0.0 }))
        .collect();
    let mask = Tensor::from_vec(mask, (rows, l), logits.device())?;
    (picked * mask)?.sum(1)?.neg()
}
