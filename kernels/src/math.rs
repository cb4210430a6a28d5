//! exp, erf and GELU in f32, written once over pulp's vectors: the vector forms serve the
//! slice kernels, and the scalar forms (the same function on [`pulp::Scalar`], one lane) serve
//! loops that the compiler vectorises itself. Both are the same sequence of correctly rounded
//! operations and fused multiply-adds for every value, so they give the same bits on every
//! instruction set.
//!
//! Branch-free by design: a library call per value (libm's `expf`, `erff`) keeps a loop scalar.

use core::f32::consts::{FRAC_1_SQRT_2, LOG2_E};

use pulp::{Scalar, Simd};

/// `x` clamped to `[lo, hi]`, NaN kept: ordered comparisons are false for NaN on every
/// instruction set, where vector `min` / `max` disagree about NaN between them.
#[inline(always)]
fn clamp<S: Simd>(s: S, x: S::f32s, lo: f32, hi: f32) -> S::f32s {
    let (lo, hi) = (s.splat_f32s(lo), s.splat_f32s(hi));
    let x = s.select_f32s(s.less_than_f32s(x, lo), lo, x);
    s.select_f32s(s.greater_than_f32s(x, hi), hi, x)
}

/// e^x for x in [-87, 88] (clamped outside, NaN kept): `2^n · e^r` with `r = x - n ln 2` in
/// ±ln2/2 (ln 2 in two parts, Cody & Waite) and a degree-7 Taylor polynomial; relative error
/// under 3e-7 (tested). `exp(0)` is exactly 1.
#[inline(always)]
pub fn exp_v<S: Simd>(s: S, x: S::f32s) -> S::f32s {
    exp_n(s, [x])[0]
}

/// [`exp_v`] of `N` vectors, each step across all of them before the next: `N` independent
/// chains side by side, which the core overlaps (one vector at a time, its long chain keeps
/// the multiply-add units waiting). The same operations on every lane, so the same bits.
#[inline(always)]
pub fn exp_n<S: Simd, const N: usize>(s: S, x: [S::f32s; N]) -> [S::f32s; N] {
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    // Adding 1.5 · 2^23 rounds to an integer in f32 arithmetic (no `round` in core).
    const ROUND: f32 = 12_582_912.0;
    let mut x = x;
    for v in &mut x {
        *v = clamp(s, *v, -87.0, 88.0);
    }
    let (mut shifted, mut r) = (x, x);
    for i in 0..N {
        shifted[i] = s.mul_add_f32s(x[i], s.splat_f32s(LOG2_E), s.splat_f32s(ROUND));
    }
    for i in 0..N {
        let neg_n = s.neg_f32s(s.sub_f32s(shifted[i], s.splat_f32s(ROUND)));
        r[i] = s.mul_add_f32s(
            neg_n,
            s.splat_f32s(LN2_LO),
            s.mul_add_f32s(neg_n, s.splat_f32s(LN2_HI), x[i]),
        );
    }
    let mut p = [s.splat_f32s(1.0 / 5040.0); N];
    for c in [
        1.0 / 720.0,
        1.0 / 120.0,
        1.0 / 24.0,
        1.0 / 6.0,
        0.5,
        1.0,
        1.0,
    ] {
        for i in 0..N {
            p[i] = s.mul_add_f32s(p[i], r[i], s.splat_f32s(c));
        }
    }
    for i in 0..N {
        // 2^n from the bits of `shifted`, which are ROUND's plus n (n in [-126, 127]).
        let biased = s.add_u32s(
            s.sub_u32s(
                s.transmute_u32s_f32s(shifted[i]),
                s.splat_u32s(ROUND.to_bits()),
            ),
            s.splat_u32s(127),
        );
        let scale = s.wrapping_dyn_shl_u32s(biased, s.splat_u32s(23));
        p[i] = s.mul_f32s(p[i], s.transmute_f32s_u32s(scale));
    }
    p
}

/// erf(x) as the rational `x · P(x²) / Q(x²)` on x clamped to [-4, 4] (Eigen's and XLA's f32
/// erf); within 5e-7 of the exact value (tested).
#[inline(always)]
pub fn erf_v<S: Simd>(s: S, x: S::f32s) -> S::f32s {
    erf_n(s, [x])[0]
}

/// [`erf_v`] of `N` vectors step by step, as [`exp_n`].
#[inline(always)]
pub fn erf_n<S: Simd, const N: usize>(s: S, x: [S::f32s; N]) -> [S::f32s; N] {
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
    let mut x = x;
    for v in &mut x {
        *v = clamp(s, *v, -4.0, 4.0);
    }
    let mut x2 = x;
    for i in 0..N {
        x2[i] = s.mul_f32s(x[i], x[i]);
    }
    let mut p = [s.splat_f32s(P[0]); N];
    for c in &P[1..] {
        for i in 0..N {
            p[i] = s.mul_add_f32s(p[i], x2[i], s.splat_f32s(*c));
        }
    }
    let mut q = [s.splat_f32s(Q[0]); N];
    for c in &Q[1..] {
        for i in 0..N {
            q[i] = s.mul_add_f32s(q[i], x2[i], s.splat_f32s(*c));
        }
    }
    for i in 0..N {
        p[i] = s.div_f32s(s.mul_f32s(p[i], x[i]), q[i]);
    }
    p
}

/// The exact GELU `u · Φ(u) = 0.5 · u · (1 + erf(u / √2))` (torch's `approximate="none"`),
/// as `fma(u/2, erf(u/√2), u/2)`.
#[inline(always)]
pub fn gelu_v<S: Simd>(s: S, u: S::f32s) -> S::f32s {
    gelu_n(s, [u])[0]
}

/// [`gelu_v`] of `N` vectors step by step, as [`exp_n`].
#[inline(always)]
pub fn gelu_n<S: Simd, const N: usize>(s: S, u: [S::f32s; N]) -> [S::f32s; N] {
    let (mut half, mut arg) = (u, u);
    for i in 0..N {
        half[i] = s.mul_f32s(s.splat_f32s(0.5), u[i]);
        arg[i] = s.mul_f32s(u[i], s.splat_f32s(FRAC_1_SQRT_2));
    }
    let mut out = erf_n(s, arg);
    for i in 0..N {
        out[i] = s.mul_add_f32s(half[i], out[i], half[i]);
    }
    out
}

/// GELU's derivative `Φ(u) + u · φ(u)`, with `φ(u) = e^(-u²/2) / √(2π)`.
#[inline(always)]
pub fn gelu_grad_v<S: Simd>(s: S, u: S::f32s) -> S::f32s {
    gelu_grad_n(s, [u])[0]
}

/// [`gelu_grad_v`] of `N` vectors step by step, as [`exp_n`].
#[inline(always)]
pub fn gelu_grad_n<S: Simd, const N: usize>(s: S, u: [S::f32s; N]) -> [S::f32s; N] {
    const FRAC_1_SQRT_2PI: f32 = 0.398_942_3;
    let half = s.splat_f32s(0.5);
    let (mut arg, mut neg_half_sq) = (u, u);
    for i in 0..N {
        arg[i] = s.mul_f32s(u[i], s.splat_f32s(FRAC_1_SQRT_2));
        neg_half_sq[i] = s.mul_f32s(s.mul_f32s(s.splat_f32s(-0.5), u[i]), u[i]);
    }
    let (erf, e) = (erf_n(s, arg), exp_n(s, neg_half_sq));
    let mut out = u;
    for i in 0..N {
        let cdf = s.mul_add_f32s(half, erf[i], half);
        let pdf = s.mul_f32s(s.splat_f32s(FRAC_1_SQRT_2PI), e[i]);
        out[i] = s.mul_add_f32s(u[i], pdf, cdf);
    }
    out
}

/// [`exp_v`] of one value.
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    exp_v(Scalar::new(), x)
}

/// [`erf_v`] of one value.
#[inline(always)]
pub fn erf(x: f32) -> f32 {
    erf_v(Scalar::new(), x)
}

/// [`gelu_v`] of one value.
#[inline(always)]
pub fn gelu(u: f32) -> f32 {
    gelu_v(Scalar::new(), u)
}

/// [`gelu_grad_v`] of one value.
#[inline(always)]
pub fn gelu_grad(u: f32) -> f32 {
    gelu_grad_v(Scalar::new(), u)
}
