//! The maths against closed forms and hand computations: PoE, KL, log-density, the mixtures' point,
//! the sigma-VAE loss and its gradient, the masked cross-entropy, DReG's weights.

use candle_core::{Device, Tensor, Var};
use mmvae_trainer::fused::gaussian_nll::gaussian_nll;
use mmvae_trainer::loss::{gaussian_recon, token_ce, Recon};
use mmvae_trainer::mixing::{mixture_mode, product_of_experts, Gaussian};
use mmvae_trainer::objective::importance_weights;

fn t1(v: &[f32]) -> Tensor {
    Tensor::from_slice(v, (1, v.len()), &Device::Cpu).unwrap()
}

fn t(v: &[f32], shape: (usize, usize)) -> Tensor {
    Tensor::from_slice(v, shape, &Device::Cpu).unwrap()
}

fn vec(t: &Tensor) -> Vec<f32> {
    t.flatten_all().unwrap().to_vec1().unwrap()
}

fn close(a: &[f32], b: &[f64], tol: f64) {
    assert_eq!(a.len(), b.len());
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert!(
            (*x as f64 - y).abs() <= tol * (1.0 + y.abs()),
            "index {i}: {x} vs {y}"
        );
    }
}

fn gauss(mu: &[f32], var: &[f32]) -> Gaussian {
    let lv: Vec<f32> = var.iter().map(|v| v.ln()).collect();
    Gaussian {
        mu: t1(mu),
        logvar: t1(&lv),
    }
}

#[test]
fn poe_with_prior_equals_the_closed_form() {
    let (a, b) = (
        gauss(&[1.0, -2.0, 0.5], &[0.5, 2.0, 1e-3]),
        gauss(&[3.0, 1.0, -0.5], &[1.5, 0.25, 4.0]),
    );
    let q = product_of_experts(&[&a, &b], true).unwrap();
    let (ma, va, mb, vb) = (
        [1.0, -2.0, 0.5],
        [0.5, 2.0, 1e-3],
        [3.0, 1.0, -0.5],
        [1.5, 0.25, 4.0],
    );
    let prec: Vec<f64> = (0..3).map(|i| 1.0 + 1.0 / va[i] + 1.0 / vb[i]).collect();
    let mu: Vec<f64> = (0..3)
        .map(|i| (ma[i] / va[i] + mb[i] / vb[i]) / prec[i])
        .collect();
    close(&vec(&q.mu), &mu, 1e-5);
    close(
        &vec(&q.var().unwrap()),
        &prec.iter().map(|p| 1.0 / p).collect::<Vec<_>>(),
        1e-5,
    );
    // Without the prior expert: the product of the two alone.
    let q = product_of_experts(&[&a, &b], false).unwrap();
    let mu: Vec<f64> = (0..3)
        .map(|i| (ma[i] / va[i] + mb[i] / vb[i]) / (1.0 / va[i] + 1.0 / vb[i]))
        .collect();
    close(&vec(&q.mu), &mu, 1e-5);
}

#[test]
fn poe_stays_finite_for_extreme_log_variances() {
    let a = Gaussian {
        mu: t1(&[1.0, 2.0]),
        logvar: t1(&[-120.0, 120.0]),
    };
    let b = Gaussian {
        mu: t1(&[-1.0, 5.0]),
        logvar: t1(&[-119.0, 100.0]),
    };
    let q = product_of_experts(&[&a, &b], true).unwrap();
    let (mu, lv) = (vec(&q.mu), vec(&q.logvar));
    assert!(mu.iter().chain(&lv).all(|v| v.is_finite()), "{mu:?} {lv:?}");
    // Precisions e^120 and e^119: mu = (1 * e + -1 * 1) / (e + 1); the second dim is the prior.
    let e = std::f64::consts::E;
    close(&mu, &[(e - 1.0) / (e + 1.0), 0.0], 1e-5);
}

#[test]
fn kl_and_log_density_match_hand_values() {
    let q = gauss(&[0.5, -1.0], &[2.0, 0.5]);
    // 0.5 * ((2 + 0.25 - 1 - ln 2) + (0.5 + 1 - 1 + ln 2)) = 0.875
    close(&vec(&q.kl_to_standard().unwrap()), &[0.875], 1e-6);
    let z = t1(&[1.5, 0.0]);
    let want = -0.5
        * ((1.0f64 / 2.0 + 2f64.ln())
            + (1.0 / 0.5 + 0.5f64.ln())
            + 2.0 * (2.0 * std::f64::consts::PI).ln());
    close(&vec(&q.log_density(&z).unwrap()), &[want], 1e-6);
}

#[test]
fn mixture_mode_picks_per_row_the_most_probable_component_mean() {
    // Row 0: N(0, 0.01) against N(10, 100): the sharp one (the mixture's mean, 5, has no mass).
    // Row 1: N(0, 1) against N(0.5, 0.8): the density is 2.00 at 0.5, 1.96 at 0 (up to common
    // factors): the second.
    let a = Gaussian {
        mu: t(&[0.0, 0.0], (2, 1)),
        logvar: t(&[0.01f32.ln(), 0.0], (2, 1)),
    };
    let b = Gaussian {
        mu: t(&[10.0, 0.5], (2, 1)),
        logvar: t(&[100f32.ln(), 0.8f32.ln()], (2, 1)),
    };
    let (mean, var) = mixture_mode(&[a, b]).unwrap();
    close(&vec(&mean), &[0.0, 0.5], 1e-6);
    close(&vec(&var), &[0.01, 0.8], 1e-6);
}

/// The sigma-VAE loss and d(sum of rows)/d(mean) computed by hand in f64.
fn sigma_vae_by_hand(x: &[f64], m: &[f64], rows: usize) -> (Vec<f64>, Vec<f64>) {
    let n = x.len() as f64;
    let d: Vec<f64> = x.iter().zip(m).map(|(a, b)| a - b).collect();
    let mse = d.iter().map(|v| v * v).sum::<f64>() / n;
    let raw = 0.5 * mse.ln();
    let softplus = |v: f64| v.max(0.0) + (-v.abs()).exp().ln_1p();
    let log_sigma = -6.0 + softplus(raw + 6.0);
    let s2 = (2.0 * log_sigma).exp();
    let c = 0.5 * (2.0 * std::f64::consts::PI).ln();
    let per_row = x.len() / rows;
    let loss = (0..rows)
        .map(|r| {
            d[r * per_row..(r + 1) * per_row]
                .iter()
                .map(|v| 0.5 * v * v / s2 + log_sigma + c)
                .sum()
        })
        .collect();
    let sig = 1.0 / (1.0 + (-(raw + 6.0)).exp());
    let dl_dlogsigma = n - d.iter().map(|v| v * v).sum::<f64>() / s2;
    let grad = d
        .iter()
        .map(|di| -di / s2 + dl_dlogsigma * sig * 0.5 / mse * (-2.0 * di / n))
        .collect();
    (loss, grad)
}

/// The elementary composition and the fused pass both against the hand computation; returns
/// the fused pass's gradient.
fn check_sigma_vae(x: &[f32], m: &[f32]) -> Vec<f32> {
    let xt = Tensor::from_slice(x, (2, x.len() / 2), &Device::Cpu).unwrap();
    let mv =
        Var::from_tensor(&Tensor::from_slice(m, (2, m.len() / 2), &Device::Cpu).unwrap()).unwrap();
    let f = |v: &[f32]| v.iter().map(|&a| a as f64).collect::<Vec<_>>();
    let (loss, want) = sigma_vae_by_hand(&f(x), &f(m), 2);
    let mut g = Vec::new();
    for rows in [
        gaussian_recon(&xt, mv.as_tensor(), Recon::Sigma).unwrap(),
        gaussian_nll(&xt, mv.as_tensor(), Recon::Sigma, 1, None).unwrap(),
    ] {
        let grad = rows.sum_all().unwrap().backward().unwrap();
        g = vec(grad.get(mv.as_tensor()).unwrap());
        close(&vec(&rows), &loss, 1e-5);
        close(&g, &want, 1e-4);
    }
    g
}

#[test]
fn sigma_vae_value_and_gradient_match_a_hand_computation() {
    // sigma^2 = MSE = 0.3125, well above the floor: the optimum, the sigma path nearly vanishes.
    check_sigma_vae(&[1.0, 2.0, 3.0, 4.0], &[1.5, 2.0, 2.0, 4.0]);
    // MSE = 1e-6 puts log sigma under the soft floor of -6: the gradient through sigma is large,
    // and the loss's gradient differs from the one with sigma held fixed.
    let (x, m) = ([0.0, 0.0, 0.0, 0.0], [1e-3, -1e-3, 1e-3, -1e-3]);
    let g = check_sigma_vae(&x, &m);
    let (_, full) = sigma_vae_by_hand(&[0.0; 4], &[1e-3, -1e-3, 1e-3, -1e-3], 2);
    let s2 = {
        let raw = 0.5f64 * 1e-6f64.ln();
        (2.0 * (-6.0 + (raw + 6.0).exp().ln_1p())).exp()
    };
    let fixed_sigma = 1e-3 / s2;
    assert!(
        (full[0] - fixed_sigma).abs() > 0.1 * fixed_sigma.abs(),
        "{full:?} vs {fixed_sigma}"
    );
    assert!((g[0] as f64 - fixed_sigma).abs() > 0.1 * fixed_sigma.abs());
}

#[test]
fn mse_is_the_row_sum_of_squares() {
    let x = Tensor::from_slice(&[1f32, 2.0, 3.0, 4.0], (2, 2), &Device::Cpu).unwrap();
    let m = Tensor::from_slice(&[0f32, 2.0, 1.0, 1.0], (2, 2), &Device::Cpu).unwrap();
    for rows in [
        gaussian_recon(&x, &m, Recon::Mse).unwrap(),
        gaussian_nll(&x, &m, Recon::Mse, 1, None).unwrap(),
    ] {
        close(&vec(&rows), &[1.0, 13.0], 1e-6);
    }
}

#[test]
fn cross_entropy_counts_the_words_and_one_end_token() {
    // Uniform logits over 3 words: every counted position costs ln 3.
    let logits = Tensor::zeros((3, 4, 3), candle_core::DType::F32, &Device::Cpu).unwrap();
    let tokens = Tensor::from_slice(
        &[1u32, 2, 0, 0, 1, 0, 0, 0, 1, 2, 1, 2],
        (3, 4),
        &Device::Cpu,
    )
    .unwrap();
    let ce = token_ce(&logits, &tokens, &[2, 1, 4]).unwrap();
    let l3 = 3f64.ln();
    close(&vec(&ce), &[3.0 * l3, 2.0 * l3, 4.0 * l3], 1e-5);
    // The class axis is the vocabulary: a confident right word costs ~0.
    let mut v = [0f32; 12];
    for (i, &tok) in [1usize, 2, 0, 0].iter().enumerate() {
        v[i * 3 + tok] = 30.0;
    }
    let logits = Tensor::from_vec(v[..12].to_vec(), (1, 4, 3), &Device::Cpu).unwrap();
    let tokens = Tensor::from_slice(&[1u32, 2, 0, 0], (1, 4), &Device::Cpu).unwrap();
    assert!(vec(&token_ce(&logits, &tokens, &[2]).unwrap())[0] < 1e-6);
}

#[test]
fn dreg_weights_sum_to_one_over_samples_and_carry_no_gradient() {
    let log_w = Var::from_tensor(
        &Tensor::from_slice(
            &[
                -3f32, 0.5, 2.0, -1.0, 7.0, 7.0, 1.0, -50.0, 0.0, 0.0, 3.0, 3.0,
            ],
            (2, 3, 2),
            &Device::Cpu,
        )
        .unwrap(),
    )
    .unwrap();
    let w = importance_weights(log_w.as_tensor()).unwrap();
    let sums = vec(&w.sum(1).unwrap());
    close(&sums, &[1.0; 4], 1e-6);
    // Softmax over K of expert 0, row 0: (-3, 2, 7).
    let e = [(-3f64).exp(), 2f64.exp(), 7f64.exp()];
    let z: f64 = e.iter().sum();
    let w0: Vec<f32> = vec(&w.narrow(0, 0, 1).unwrap().narrow(2, 0, 1).unwrap());
    close(&w0, &e.map(|v| v / z), 1e-6);
    let loss = (&w * 2.0).unwrap().sum_all().unwrap();
    let grads = loss.backward().unwrap();
    assert!(
        grads.get(log_w.as_tensor()).is_none(),
        "the weights must be detached"
    );
}
