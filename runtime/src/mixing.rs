//! The joint posterior from the unimodal experts: PoE (mvae), MoE (mmvae), MoPoE (mopoe).
//!
//! Every joint is a list of diagonal Gaussian components with uniform weights (one component
//! for mvae). Its mean and variance are the mixture's moments (`Σ w mu`, `Σ w (var + mu²) − mean²`);
//! a sample picks a component uniformly, then draws `mu + sqrt(var) · ε`.

use crate::config::Mixing;
use crate::rng::Rng;

/// Experts are at most the three modalities; MoPoE has one component per non-empty subset.
pub const MAX_EXPERTS: usize = 3;
pub const MAX_COMPONENTS: usize = (1 << MAX_EXPERTS) - 1;

/// Workspace of the mixing step: experts' (mu, logvar) and components' (mu, var).
pub fn mixing_scratch(latent: usize) -> usize {
    2 * (MAX_EXPERTS + MAX_COMPONENTS) * latent
}

/// `mu`, `var (z,)` = the product of the experts in `subset` (bit i = expert i), with or without
/// a N(0, I) prior expert, in precision form.
fn product_of_experts(
    mu: &mut [f32],
    var: &mut [f32],
    expert_mu: &[f32],
    expert_logvar: &[f32],
    subset: usize,
    prior: bool,
    z: usize,
) {
    for j in 0..z {
        let (mut precision, mut weighted) = (if prior { 1.0 } else { 0.0 }, 0.0);
        for e in (0..MAX_EXPERTS).filter(|e| subset & (1 << e) != 0) {
            let p = libm::expf(-expert_logvar[e * z + j]);
            precision += p;
            weighted += expert_mu[e * z + j] * p;
        }
        var[j] = 1.0 / precision;
        mu[j] = var[j] * weighted;
    }
}

/// `comp_mu`, `comp_var (k, z)` = the joint's components; returns k.
///
/// `given` has bit i set for each expert i present in `expert_mu`, `expert_logvar (3, z)`.
pub fn components(
    comp_mu: &mut [f32],
    comp_var: &mut [f32],
    expert_mu: &[f32],
    expert_logvar: &[f32],
    mixing: Mixing,
    given: usize,
    z: usize,
) -> usize {
    let mut k = 0;
    let mut push = |subset: usize, prior: bool| {
        let (m, v) = (&mut comp_mu[k * z..][..z], &mut comp_var[k * z..][..z]);
        product_of_experts(m, v, expert_mu, expert_logvar, subset, prior, z);
        k += 1;
    };
    match mixing {
        Mixing::Mvae => push(given, true),
        Mixing::Mmvae => (0..MAX_EXPERTS)
            .filter(|e| given & (1 << e) != 0)
            .for_each(|e| push(1 << e, false)),
        Mixing::Mopoe => (1..=MAX_COMPONENTS)
            .filter(|s| s & !given == 0)
            .for_each(|s| push(s, false)),
    }
    k
}

/// `mean`, `var (z,)` = the moments of the uniform mixture of `k` components.
pub fn mixture_moments(
    mean: &mut [f32],
    var: &mut [f32],
    comp_mu: &[f32],
    comp_var: &[f32],
    k: usize,
    z: usize,
) {
    let w = 1.0 / k as f32;
    for j in 0..z {
        let (mut m, mut second) = (0.0, 0.0);
        for c in 0..k {
            let (mu, v) = (comp_mu[c * z + j], comp_var[c * z + j]);
            m += w * mu;
            second += w * (v + mu * mu);
        }
        mean[j] = m;
        var[j] = second - m * m;
    }
}

/// `out (z,)` = a draw from the uniform mixture: component uniformly, then `mu + sqrt(var) · ε`.
pub fn sample(
    out: &mut [f32],
    comp_mu: &[f32],
    comp_var: &[f32],
    k: usize,
    rng: &mut Rng,
    z: usize,
) {
    let c = rng.below(k);
    for j in 0..z {
        out[j] = comp_mu[c * z + j] + libm::sqrtf(comp_var[c * z + j]) * rng.normal();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const Z: usize = 2;
    // Experts 0 and 2 given: mu, logvar (3, 2).
    const MU: [f32; 6] = [1.0, -2.0, 0.0, 0.0, 3.0, 0.5];
    const LV: [f32; 6] = [0.0, 1.0, 0.0, 0.0, -1.0, 0.3];

    fn joint(mixing: Mixing) -> ([f32; 14], [f32; 14], usize) {
        let (mut m, mut v) = ([0.0; 14], [0.0; 14]);
        let k = components(&mut m, &mut v, &MU, &LV, mixing, 0b101, Z);
        (m, v, k)
    }

    #[test]
    fn mvae_is_the_precision_weighted_product_with_the_prior() {
        let (m, v, k) = joint(Mixing::Mvae);
        assert_eq!(k, 1);
        // dim 0: precisions 1 (prior), 1, e; mean (1 + 3e) / (2 + e).
        let e = core::f32::consts::E;
        assert!((v[0] - 1.0 / (2.0 + e)).abs() < 1e-6);
        assert!((m[0] - (1.0 + 3.0 * e) / (2.0 + e)).abs() < 1e-6);
    }

    #[test]
    fn mmvae_components_are_the_experts() {
        let (m, v, k) = joint(Mixing::Mmvae);
        assert_eq!(k, 2);
        assert_eq!(&m[..4], &[1.0, -2.0, 3.0, 0.5]);
        assert!((v[1] - libm::expf(1.0)).abs() < 1e-6);
    }

    #[test]
    fn mopoe_has_one_component_per_subset_without_prior() {
        let (m, v, k) = joint(Mixing::Mopoe);
        assert_eq!(k, 3); // {0}, {2}, {0, 2}
        let e = core::f32::consts::E;
        assert!((v[4] - 1.0 / (1.0 + e)).abs() < 1e-6);
        assert!((m[4] - (1.0 + 3.0 * e) / (1.0 + e)).abs() < 1e-6);
    }

    #[test]
    fn mixture_moments_match_the_closed_form() {
        // Two components N(1, 1) and N(3, 4): mean 2, variance (2 + 13) / 2 - 4 = 3.5.
        let (mut mean, mut var) = ([0.0], [0.0]);
        mixture_moments(&mut mean, &mut var, &[1.0, 3.0], &[1.0, 4.0], 2, 1);
        assert_eq!((mean[0], var[0]), (2.0, 3.5));
    }
}
