//! Element-wise activations and the row softmax, in place.

use core::f32::consts::FRAC_1_SQRT_2;

use super::simd::{dispatch, fma, max, sum};

#[inline(always)]
fn relu_body(x: &mut [f32]) {
    for v in x {
        *v = v.max(0.0);
    }
}

dispatch! {
    /// `x = max(x, 0)` element-wise.
    pub fn relu_in_place(x: &mut [f32]) => relu_body;
}

#[inline(always)]
fn bias_gelu_body(x: &mut [f32], bias: &[f32]) {
    if bias.is_empty() {
        return;
    }
    for row in x.chunks_exact_mut(bias.len()) {
        for (v, &b) in row.iter_mut().zip(bias) {
            let u = *v + b;
            let half = 0.5 * u;
            *v = fma(half, erf(u * FRAC_1_SQRT_2), half);
        }
    }
}

dispatch! {
    /// `x (rows, n) = gelu(x + bias (n,))`, exact GELU `u · Φ(u) = 0.5 · u · (1 + erf(u / √2))`
    /// (torch's `approximate="none"`): the bias of the product before it, in the same pass.
    pub fn bias_gelu_in_place(x: &mut [f32], bias: &[f32]) => bias_gelu_body;
}

/// erf(x) as the rational `x · P(x²) / Q(x²)` on x clamped to [-4, 4] (Eigen's and XLA's f32
/// erf; |error| < 5e-7 (a few f32 ulps) against the exact value: the `erf` kernel test).
///
/// Branch-free, so the GELU loop vectorises: libm's `erff` branches per range and took half of
/// a `paper` generate call. Horner steps as [`fma`], so every build gives the same bits.
#[inline(always)]
pub fn erf(x: f32) -> f32 {
    const P: [f32; 7] = [
        -2.726_142_3e-10,
        2.770_681_4e-8,
        -2.101_024e-6,
        -5.692_506_4e-5,
        -7.349_906_3e-4,
        -2.954_6e-3,
        -1.609_603_3e-2,
    ];
    const Q: [f32; 5] = [
        -1.456_607_2e-5,
        -2.133_740_6e-4,
        -1.682_827e-3,
        -7.373_329e-3,
        -1.426_474e-2,
    ];
    let x = x.clamp(-4.0, 4.0);
    let x2 = x * x;
    let p = P[1..].iter().fold(P[0], |acc, &c| fma(acc, x2, c)) * x;
    let q = Q[1..].iter().fold(Q[0], |acc, &c| fma(acc, x2, c));
    p / q
}

#[inline(always)]
fn softmax_body(x: &mut [f32], n: usize) {
    let x = &mut x[..n];
    let top = max(x);
    for v in x.iter_mut() {
        *v = exp(*v - top);
    }
    let inv = 1.0 / sum(x);
    for v in x.iter_mut() {
        *v *= inv;
    }
}

dispatch! {
    /// `x = softmax(x)` over the first `n` values: max-subtracted, so one value gives exactly 1.
    pub fn softmax_in_place(x: &mut [f32], n: usize) => softmax_body;
}

/// e^x for x in [-87, 88] (clamped outside): `2^n · e^r` with `r = x - n ln 2` in ±ln2/2 and a
/// degree-7 Taylor polynomial (relative error < 3e-7: the `exp` kernel test).
///
/// Branch-free so the softmax loop vectorises (libm's `expf` was 14 % of a `paper` call), and
/// plain arithmetic and [`fma`], so every build gives the same bits; `exp(0)` is exactly 1.
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    // Adding 1.5 · 2^23 rounds to an integer in f32 arithmetic (no `round` in core).
    const ROUND: f32 = 12_582_912.0;
    let x = x.clamp(-87.0, 88.0);
    let shifted = fma(x, core::f32::consts::LOG2_E, ROUND);
    let n = shifted - ROUND;
    let r = fma(-n, LN2_LO, fma(-n, LN2_HI, x));
    let mut p = 1.0 / 5040.0;
    for c in [
        1.0 / 720.0,
        1.0 / 120.0,
        1.0 / 24.0,
        1.0 / 6.0,
        0.5,
        1.0,
        1.0,
    ] {
        p = fma(p, r, c);
    }
    // 2^n from the bits of `shifted`, which are ROUND's plus n (n in [-126, 127]): integer
    // arithmetic that vectorises, where `n as i32` (a saturating cast) does not.
    let biased = shifted
        .to_bits()
        .wrapping_sub(ROUND.to_bits())
        .wrapping_add(127);
    p * f32::from_bits(biased << 23)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::simd::tests::{same_bits, varied};

    /// The dispatched copies (AVX-512 / AVX2 where this CPU has them) give the plain body's bits.
    #[test]
    fn dispatched_kernels_give_the_plain_bits() {
        let bias = varied(37);
        let (mut a, mut b) = (varied(37 * 5), varied(37 * 5));
        bias_gelu_in_place(&mut a, &bias);
        bias_gelu_body(&mut b, &bias);
        same_bits(&a, &b);
        let (mut a, mut b) = (varied(101), varied(101));
        softmax_in_place(&mut a, 101);
        softmax_body(&mut b, 101);
        same_bits(&a, &b);
        relu_in_place(&mut a);
        relu_body(&mut b);
        same_bits(&a, &b);
    }
}
