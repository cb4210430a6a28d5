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
/// `0.5 ln(2 pi)`: the Gaussian's normalising term per value, at unit sigma.
pub const HALF_LOG_2PI: f64 = 0.918_938_533_204_672_7;
/// Added to the MSE inside the log, so that a perfect fit keeps a finite log sigma.
pub const MSE_EPS: f64 = 1e-12;

/// The operations of the sigma-VAE's formulas ([`log_sigma`], [`sigma_nll`]), over one number
/// (f64: the fused op, `fused::gaussian_nll`) or a tensor of them (the composition other devices
/// run, [`gaussian_recon`]): both take the same steps in the same order.
pub trait SigmaMath: Sized {
    /// `self * mul + add`.
    fn affine(&self, mul: f64, add: f64) -> Result<Self>;
    fn ln(&self) -> Result<Self>;
    fn exp(&self) -> Result<Self>;
    /// `ln(1 + e^x)` without overflow: `relu(x) + ln(1 + e^-|x|)`.
    fn softplus(&self) -> Result<Self>;
    /// `self * other`, `other` broadcast to `self`'s shape.
    fn times(&self, other: &Self) -> Result<Self>;
    /// `self + other`, `other` broadcast to `self`'s shape.
    fn plus(&self, other: &Self) -> Result<Self>;
}

impl SigmaMath for f64 {
    fn affine(&self, mul: f64, add: f64) -> Result<f64> {
        Ok(self * mul + add)
    }
    fn ln(&self) -> Result<f64> {
        Ok(f64::ln(*self))
    }
    fn exp(&self) -> Result<f64> {
        Ok(f64::exp(*self))
    }
    fn softplus(&self) -> Result<f64> {
        Ok(self.max(0.0) + (-self.abs()).exp().ln_1p())
    }
    fn times(&self, other: &f64) -> Result<f64> {
        Ok(self * other)
    }
    fn plus(&self, other: &f64) -> Result<f64> {
        Ok(self + other)
    }
}

impl SigmaMath for Tensor {
    fn affine(&self, mul: f64, add: f64) -> Result<Tensor> {
        Tensor::affine(self, mul, add)
    }
    fn ln(&self) -> Result<Tensor> {
        self.log()
    }
    fn exp(&self) -> Result<Tensor> {
        Tensor::exp(self)
    }
    fn softplus(&self) -> Result<Tensor> {
        self.relu()? + (self.abs()?.neg()?.exp()? + 1.0)?.log()?
    }
    fn times(&self, other: &Tensor) -> Result<Tensor> {
        self.broadcast_mul(other)
    }
    fn plus(&self, other: &Tensor) -> Result<Tensor> {
        self.broadcast_add(other)
    }
}

/// The soft floor's argument, `0.5 ln(mse + eps) - floor`: log sigma at the analytic optimum
/// sigma^2 = `mse`, less the floor.
pub fn unfloored_log_sigma<N: SigmaMath>(mse: &N) -> Result<N> {
    mse.affine(1.0, MSE_EPS)?
        .ln()?
        .affine(0.5, -LOG_SIGMA_FLOOR)
}

/// The sigma-VAE's log sigma for the mean squared error `mse`, soft-floored:
/// `floor + softplus(0.5 ln(mse + eps) - floor)`.
pub fn log_sigma<N: SigmaMath>(mse: &N) -> Result<N> {
    unfloored_log_sigma(mse)?
        .softplus()?
        .affine(1.0, LOG_SIGMA_FLOOR)
}

/// d log_sigma / d mse: `sigmoid(u) / (2 (mse + eps))`, u the soft floor's argument.
pub fn log_sigma_slope(mse: f64) -> Result<f64> {
    let sigmoid = 1.0 / (1.0 + (-unfloored_log_sigma(&mse)?).exp());
    Ok(sigmoid * 0.5 / (mse + MSE_EPS))
}

/// The Gaussian NLL of `values` values whose squared errors sum to `sq`, all under one
/// `log_sigma`: `0.5 sq / sigma^2 + values (log sigma + 0.5 ln 2 pi)`.
pub fn sigma_nll<N: SigmaMath>(sq: &N, values: f64, log_sigma: &N) -> Result<N> {
    let inv_var = log_sigma.affine(-2.0, 0.0)?.exp()?;
    let quad = sq.times(&inv_var)?.affine(0.5, 0.0)?;
    quad.plus(&log_sigma.affine(1.0, HALF_LOG_2PI)?.affine(values, 0.0)?)
}

/// Per-row reconstruction loss of `x` against the decoder means `mean`, both (rows, ..).
pub fn gaussian_recon(x: &Tensor, mean: &Tensor, kind: Recon) -> Result<Tensor> {
    let d2 = (x - mean)?.flatten_from(1)?.sqr()?;
    match kind {
        Recon::Mse => d2.sum(1),
        Recon::Sigma => {
            // Analytic optimum sigma^2 = MSE, one per modality and batch, gradient kept; the
            // NLL value by value (each its own squared error), summed per row.
            let log_sigma = log_sigma(&d2.mean_all()?)?;
            sigma_nll(&d2, 1.0, &log_sigma)?.sum(1)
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
