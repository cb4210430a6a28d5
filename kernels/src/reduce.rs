//! Sums and maxima in a fixed order: [`LANES`] logical lanes (term i into lane i % LANES),
//! added pairwise at the end, then the tail in order. The loops over the lanes vectorise at any
//! width, and the order, so the bits, is the same whatever the width.

use pulp::{Scalar, Simd};

/// Logical lanes of the partial sums: one AVX-512 register of f32.
pub const LANES: usize = 16;

/// Σ x in f32 (see the module docs), on `s`'s vectors: LANES / width vector accumulators
/// hold the logical lanes.
#[inline(always)]
pub fn sum_v<S: Simd>(s: S, x: &[f32]) -> f32 {
    let per = LANES / S::F32_LANES;
    let mut acc = [s.splat_f32s(0.0); LANES];
    let chunks = x.chunks_exact(LANES);
    let tail = chunks.remainder();
    for c in chunks {
        let (v, _) = S::as_simd_f32s(c);
        for i in 0..per {
            acc[i] = s.add_f32s(acc[i], v[i]);
        }
    }
    let mut lanes = [0.0f32; LANES];
    for i in 0..per {
        let (dst, _) = S::as_mut_simd_f32s(&mut lanes[i * S::F32_LANES..(i + 1) * S::F32_LANES]);
        dst[0] = acc[i];
    }
    let mut width = LANES;
    while width > 1 {
        width /= 2;
        for i in 0..width {
            lanes[i] += lanes[i + width];
        }
    }
    tail.iter().fold(lanes[0], |t, &v| t + v)
}

/// [`sum_v`] on the build's baseline.
#[inline(always)]
pub fn sum(x: &[f32]) -> f32 {
    sum_v(Scalar::new(), x)
}

/// max x (-inf for none), on `s`'s vectors: exact, so any order gives the same value. NaN is
/// skipped (a comparison with NaN is false).
#[inline(always)]
pub fn max_v<S: Simd>(s: S, x: &[f32]) -> f32 {
    let (head, tail) = S::as_simd_f32s(x);
    let mut acc = s.splat_f32s(f32::NEG_INFINITY);
    for &v in head {
        acc = s.select_f32s(s.greater_than_f32s(v, acc), v, acc);
    }
    let mut lanes = [f32::NEG_INFINITY; LANES];
    let (dst, _) = S::as_mut_simd_f32s(&mut lanes[..S::F32_LANES]);
    dst[0] = acc;
    lanes
        .iter()
        .chain(tail)
        .fold(f32::NEG_INFINITY, |m, &v| if v > m { v } else { m })
}

/// [`max_v`] on the build's baseline.
#[inline(always)]
pub fn max(x: &[f32]) -> f32 {
    max_v(Scalar::new(), x)
}

/// Σ f(a[i], b[i]) in f64 over two slices of one length, the terms into the lanes as in [`sum`]
/// and the tail into the lanes too (the gradients' sums: f64 keeps a sum over a batch exact to
/// f32's precision).
#[inline(always)]
pub fn sum_of_f64<T: Copy>(a: &[T], b: &[T], f: impl Fn(T, T) -> f64) -> f64 {
    debug_assert_eq!(a.len(), b.len());
    let mut lanes = [0f64; LANES];
    let (mut ca, mut cb) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
    for (x, y) in (&mut ca).zip(&mut cb) {
        for ((l, &x), &y) in lanes.iter_mut().zip(x).zip(y) {
            *l += f(x, y);
        }
    }
    for ((l, &x), &y) in lanes.iter_mut().zip(ca.remainder()).zip(cb.remainder()) {
        *l += f(x, y);
    }
    let mut width = LANES;
    while width > 1 {
        width /= 2;
        for k in 0..width {
            lanes[k] += lanes[k + width];
        }
    }
    lanes[0]
}
