//! The joint posterior from the unimodal experts: PoE (mvae), MoE (mmvae), MoPoE (mopoe).
//!
//! Every joint is a list of diagonal Gaussian components with uniform weights (one component
//! for mvae). Its point estimate is its most probable component mean (docs/model-format.md);
//! a sample picks a component uniformly, then draws `mu + sqrt(var) · ε`.

use crate::config::Mixing;
use crate::rng::Rng;

/// Experts are at most the three modalities; MoPoE has one component per non-empty subset.
pub const MAX_EXPERTS: usize = 3;
pub const MAX_COMPONENTS: usize = (1 << MAX_EXPERTS) - 1;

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

/// `comp_mu`, `comp_var (k, z)` = the joint's components, `subsets[..k]` the experts each is the
/// product of (bit i = expert i); returns k.
///
/// `given` has bit i set for each expert i present in `expert_mu`, `expert_logvar (3, z)`.
#[allow(clippy::too_many_arguments)]
pub fn components(
    comp_mu: &mut [f32],
    comp_var: &mut [f32],
    subsets: &mut [usize; MAX_COMPONENTS],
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
        subsets[k] = subset;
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

/// The component that the point estimate decodes: [`mode_component`], except that a mixture
/// given image + trajectory whose image expert has read the trajectory (`film_trajectory`,
/// `q(z | image, trajectory)`) decodes that expert: the trajectory's own expert, as sharp,
/// knows the action but not what the table holds.
pub fn point_component(
    comp_mu: &[f32],
    comp_var: &[f32],
    subsets: &[usize; MAX_COMPONENTS],
    k: usize,
    image_reads_trajectory: bool,
    z: usize,
) -> usize {
    let subsets = &subsets[..k.min(MAX_COMPONENTS)];
    let given = subsets.iter().fold(0, |all, s| all | s);
    match subsets.iter().position(|&s| s == 0b001) {
        Some(image) if image_reads_trajectory && given == 0b011 => image,
        _ => mode_component(comp_mu, comp_var, k, z),
    }
}

/// Index of the component whose mean is the mixture's most probable point: the argmax over c of
/// `log Σ_d N(mu_c; mu_d, var_d)` (the uniform weights and 2π are common to all and drop out);
/// ties go to the first. The mixture's mean can lie between components, where none has mass: an
/// instruction's expert, which knows no position, would drag the image expert's mean halfway to
/// its own.
pub fn mode_component(comp_mu: &[f32], comp_var: &[f32], k: usize, z: usize) -> usize {
    let k = k.min(MAX_COMPONENTS);
    // Each component's log-determinant, once (not once per candidate).
    let mut log_det = [0.0f32; MAX_COMPONENTS];
    for (d, l) in log_det[..k].iter_mut().enumerate() {
        *l = comp_var[d * z..][..z].iter().map(|&v| libm::logf(v)).sum();
    }
    let (mut best, mut best_lp) = (0, f32::NEG_INFINITY);
    for c in 0..k {
        let x = &comp_mu[c * z..][..z];
        let mut log_n = [0.0f32; MAX_COMPONENTS];
        for (d, l) in log_n[..k].iter_mut().enumerate() {
            let (mu, var) = (&comp_mu[d * z..][..z], &comp_var[d * z..][..z]);
            let mahalanobis: f32 = (0..z)
                .map(|j| (x[j] - mu[j]) * (x[j] - mu[j]) / var[j])
                .sum();
            *l = -0.5 * (mahalanobis + log_det[d]);
        }
        let top = log_n[..k].iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let lp = top + libm::logf(log_n[..k].iter().map(|&l| libm::expf(l - top)).sum());
        if lp > best_lp {
            (best, best_lp) = (c, lp);
        }
    }
    best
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
        let (mut m, mut v, mut s) = ([0.0; 14], [0.0; 14], [0; MAX_COMPONENTS]);
        let k = components(&mut m, &mut v, &mut s, &MU, &LV, mixing, 0b101, Z);
        let expected: &[usize] = match mixing {
            Mixing::Mvae => &[0b101],
            Mixing::Mmvae => &[0b001, 0b100],
            Mixing::Mopoe => &[0b001, 0b100, 0b101],
        };
        assert_eq!(&s[..k], expected);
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
    fn the_mode_is_the_sharp_component_not_the_mean_between() {
        // N(0, 0.01) and N(10, 100): the mixture's mean is 5, where neither has mass; the
        // density at 0 is about 0.5 · 4.0, at 10 about 0.5 · 0.04.
        assert_eq!(mode_component(&[0.0, 10.0], &[0.01, 100.0], 2, 1), 0);
        assert_eq!(mode_component(&[10.0, 0.0], &[100.0, 0.01], 2, 1), 1);
        // Equal components: the first.
        assert_eq!(mode_component(&[1.0, 1.0], &[1.0, 1.0], 2, 1), 0);
    }

    #[test]
    fn the_mode_weighs_every_component_at_each_candidate() {
        // Components at 0 (var 1), 0.1 (var 1) and 3 (var 0.8): alone, 3 has the highest peak
        // (0.8^-1/2 > 1), but at 0 the two near components add up: log p(0) > log p(3).
        let (mu, var) = ([0.0, 0.1, 3.0], [1.0, 1.0, 0.8]);
        let log_p = |x: f32| {
            mu.iter()
                .zip(var)
                .map(|(m, v)| (-0.5 * ((x - m) * (x - m) / v + libm::logf(v))).exp())
                .sum::<f32>()
                .ln()
        };
        assert!(log_p(0.1) > log_p(0.0) && log_p(0.0) > log_p(3.0));
        assert_eq!(mode_component(&mu, &var, 3, 1), 1);
    }

    #[test]
    fn an_image_expert_that_read_the_trajectory_is_the_point_estimate_of_a_mixture() {
        // image (0) broad, trajectory (1) sharp: the mode is the trajectory's
        let (mu, var) = ([0.0, 5.0, 2.0], [4.0, 0.01, 0.1]);
        let mut subsets = [0; MAX_COMPONENTS];
        subsets[..2].copy_from_slice(&[0b001, 0b010]);
        assert_eq!(point_component(&mu, &var, &subsets, 2, false, 1), 1);
        assert_eq!(point_component(&mu, &var, &subsets, 2, true, 1), 0);
        // MoPoE's components of image + trajectory: {image} at 0 whatever the order
        subsets[..3].copy_from_slice(&[0b010, 0b001, 0b011]);
        assert_eq!(point_component(&mu, &var, &subsets, 3, true, 1), 1);
        // with the words given, or the product of mvae, the mode as before
        subsets[..2].copy_from_slice(&[0b001, 0b100]);
        assert_eq!(point_component(&mu, &var, &subsets, 2, true, 1), 1);
        subsets[0] = 0b011;
        assert_eq!(point_component(&mu, &var, &subsets, 1, true, 1), 0);
    }

    #[test]
    fn a_single_component_is_its_own_mode() {
        assert_eq!(mode_component(&[1.0, 2.0], &[0.5, 0.5], 1, 2), 0);
    }
}
