//! Gaussian posteriors and how they combine: product of experts in precision form, the
//! uniform mixtures of MMVAE and MoPoE, their point estimates, KL and log-densities.

use candle_core::{Result, Tensor, D};

/// A diagonal Gaussian, each (b, latent).
#[derive(Debug, Clone)]
pub struct Gaussian {
    pub mu: Tensor,
    pub logvar: Tensor,
}

const LOG_2PI: f64 = 1.837_877_066_409_345_3;

impl Gaussian {
    pub fn var(&self) -> Result<Tensor> {
        self.logvar.exp()
    }

    /// Both parameters cut from the graph (DReG's stop-gradient in log q).
    pub fn detach(&self) -> Gaussian {
        Gaussian {
            mu: self.mu.detach(),
            logvar: self.logvar.detach(),
        }
    }

    /// Reparameterised sample `mu + sigma * eps`, eps (.., b, latent) broadcast.
    pub fn sample(&self, eps: &Tensor) -> Result<Tensor> {
        eps.broadcast_mul(&(&self.logvar * 0.5)?.exp()?)?
            .broadcast_add(&self.mu)
    }

    /// log N(z; mu, var) summed over the latent axis: z (.., b, latent) -> (.., b).
    pub fn log_density(&self, z: &Tensor) -> Result<Tensor> {
        let d = z.broadcast_sub(&self.mu)?;
        let quad = d.sqr()?.broadcast_div(&self.var()?)?;
        let per = (quad.broadcast_add(&self.logvar)? + LOG_2PI)?;
        per.sum(D::Minus1)? * -0.5
    }

    /// KL(q || N(0, I)) per row: 0.5 * sum(var + mu^2 - 1 - logvar) -> (b,).
    pub fn kl_to_standard(&self) -> Result<Tensor> {
        let t = ((self.var()? + self.mu.sqr()?)? - &self.logvar)?;
        (t - 1.0)?.sum(D::Minus1)? * 0.5
    }
}

/// log N(z; 0, I) summed over the latent axis: z (.., latent) -> (..).
pub fn log_standard_normal(z: &Tensor) -> Result<Tensor> {
    (z.sqr()? + LOG_2PI)?.sum(D::Minus1)? * -0.5
}

/// Product of the experts, with a N(0, I) prior expert when `prior`. Precision form through
/// log-sum-exp: log T = logsumexp(0?, -logvar_i), mu = sum mu_i exp(-logvar_i - log T), so no
/// precision is formed outside the exponent.
pub fn product_of_experts(experts: &[&Gaussian], prior: bool) -> Result<Gaussian> {
    let mut neg_logvars: Vec<Tensor> = experts
        .iter()
        .map(|e| e.logvar.neg())
        .collect::<Result<_>>()?;
    if prior {
        neg_logvars.push(experts[0].logvar.zeros_like()?);
    }
    let stacked = Tensor::stack(&neg_logvars, 0)?; // (n, b, latent)
    let log_t = stacked.log_sum_exp(0)?; // (b, latent)
    let weights = stacked.broadcast_sub(&log_t)?.exp()?;
    let mut mus: Vec<Tensor> = experts.iter().map(|e| e.mu.clone()).collect();
    if prior {
        mus.push(experts[0].mu.zeros_like()?);
    }
    let mu = (weights * Tensor::stack(&mus, 0)?)?.sum(0)?;
    Ok(Gaussian {
        mu,
        logvar: log_t.neg()?,
    })
}

/// Per row, the mean and variance of the component whose mean is the mixture's most probable
/// point, `argmax_c log Σ_k N(mu_c; mu_k, var_k)` (docs/model-format.md, "Inference semantics").
pub fn mixture_mode(components: &[Gaussian]) -> Result<(Tensor, Tensor)> {
    let stack = |f: fn(&Gaussian) -> &Tensor| {
        Tensor::stack(&components.iter().map(f).collect::<Vec<_>>(), 1)
    };
    let (mus, logvars) = (stack(|c| &c.mu)?, stack(|c| &c.logvar)?); // (b, k, z)
    let (b, _, z) = mus.dims3()?;
    // (b, c, k): log N(mu_c; mu_k, var_k) without the 2π term, which all share.
    let diff = mus.unsqueeze(2)?.broadcast_sub(&mus.unsqueeze(1)?)?;
    let log_n = (diff
        .sqr()?
        .broadcast_div(&logvars.exp()?.unsqueeze(1)?)?
        .broadcast_add(&logvars.unsqueeze(1)?)?
        .sum(3)?
        * -0.5)?;
    let best = log_n.log_sum_exp(2)?.argmax_keepdim(1)?; // (b, 1)
    let idx = best.unsqueeze(2)?.broadcast_as((b, 1, z))?.contiguous()?;
    let pick = |t: &Tensor| t.gather(&idx, 1)?.squeeze(1);
    Ok((pick(&mus)?, pick(&logvars)?.exp()?))
}

/// Every non-empty subset of `n` experts as index lists, in bitmask order (1, 2, 3, ..).
pub fn nonempty_subsets(n: usize) -> Vec<Vec<usize>> {
    (1..(1usize << n))
        .map(|mask| (0..n).filter(|i| mask >> i & 1 == 1).collect())
        .collect()
}
