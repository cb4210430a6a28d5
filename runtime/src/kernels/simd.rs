//! Runtime ISA dispatch: a loop kernel compiled for the widest vector unit this CPU has.
//!
//! The default x86-64 target only allows SSE2 (4 lanes). [`dispatch!`] wraps a kernel body
//! (an `#[inline(always)]` function of plain arithmetic on slices) into copies compiled with
//! AVX-512F and with AVX2 + FMA enabled, and calls the widest the CPU runs; without `std` (no
//! feature detection) or off x86-64 it calls the body as compiled. Rust never fuses a multiply
//! and an add on its own, a fused one is asked for explicitly ([`fma`], exact in every build),
//! and the bodies keep their reduction order explicit ([`sum`]), so every copy gives the same
//! bits: only the speed changes.

/// Lanes of the partial sums in [`sum`]: one AVX-512 register of f32.
pub const LANES: usize = 16;

/// Σ x in a fixed order: [`LANES`] partial sums over the full chunks (which vectorise), added
/// pairwise, then the tail in order. The same bits whatever the vector width.
#[inline(always)]
pub fn sum(x: &[f32]) -> f32 {
    let chunks = x.chunks_exact(LANES);
    let tail = chunks.remainder();
    let mut acc = [0.0f32; LANES];
    for c in chunks {
        for (a, &v) in acc.iter_mut().zip(c) {
            *a += v;
        }
    }
    let mut width = LANES;
    while width > 1 {
        width /= 2;
        for i in 0..width {
            acc[i] += acc[i + width];
        }
    }
    tail.iter().fold(acc[0], |s, &v| s + v)
}

/// max x (-inf for none) in [`LANES`] partial maxima: exact, so any order gives the same value.
#[inline(always)]
pub fn max(x: &[f32]) -> f32 {
    let chunks = x.chunks_exact(LANES);
    let tail = chunks.remainder();
    let mut acc = [f32::NEG_INFINITY; LANES];
    for c in chunks {
        for (a, &v) in acc.iter_mut().zip(c) {
            *a = if v > *a { v } else { *a };
        }
    }
    acc.iter()
        .chain(tail)
        .fold(f32::NEG_INFINITY, |m, &v| if v > m { v } else { m })
}

/// The correctly rounded square root, so the same bits in every build: the vector unit's
/// instruction with `std`; libm's (whose x86-64 `sqrtss` is a legacy SSE encoding, which stalls
/// on each use inside AVX-512 code) without.
#[inline(always)]
pub fn sqrt(x: f32) -> f32 {
    #[cfg(feature = "std")]
    let root = x.sqrt();
    #[cfg(not(feature = "std"))]
    let root = libm::sqrtf(x);
    root
}

/// `a · b + c` rounded once: the FMA instruction in the dispatched copies, a library call in a
/// plain build (the same exact result, slower), so polynomials take half the operations.
#[inline(always)]
pub fn fma(a: f32, b: f32, c: f32) -> f32 {
    #[cfg(feature = "std")]
    let r = a.mul_add(b, c);
    #[cfg(not(feature = "std"))]
    let r = libm::fmaf(a, b, c);
    r
}

/// `pub fn name(args) { body(args) }`, with the body compiled per ISA (see the module docs).
macro_rules! dispatch {
    ($(#[$doc:meta])* pub fn $name:ident($($arg:ident: $ty:ty),* $(,)?) => $body:ident;) => {
        $(#[$doc])*
        pub fn $name($($arg: $ty),*) {
            #[cfg(all(feature = "std", target_arch = "x86_64"))]
            {
                #[target_feature(enable = "avx512f")]
                fn avx512($($arg: $ty),*) {
                    $body($($arg),*)
                }
                #[target_feature(enable = "avx2,fma")]
                fn avx2($($arg: $ty),*) {
                    $body($($arg),*)
                }
                if std::is_x86_feature_detected!("avx512f") {
                    // SAFETY: this CPU has AVX-512F.
                    return unsafe { avx512($($arg),*) };
                }
                if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
                    // SAFETY: this CPU has AVX2 and FMA.
                    return unsafe { avx2($($arg),*) };
                }
            }
            $body($($arg),*)
        }
    };
}
pub(crate) use dispatch;

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use alloc::vec::Vec;

    /// Values over every branch-free range of the kernels: both clamps of erf and exp, and
    /// signs; a few exact zeros.
    pub(crate) fn varied(n: usize) -> Vec<f32> {
        (0..n)
            .map(|i| libm::sinf(i as f32 * 0.731) * 12.0 * (i % 7) as f32 / 6.0)
            .collect()
    }

    /// Bit-for-bit equality, naming the first index that differs.
    pub(crate) fn same_bits(got: &[f32], want: &[f32]) {
        assert_eq!(got.len(), want.len());
        if let Some(i) = (0..got.len()).find(|&i| got[i].to_bits() != want[i].to_bits()) {
            panic!("index {i}: {} against {}", got[i], want[i]);
        }
    }

    #[test]
    fn sum_adds_lanes_pairwise_then_the_tail() {
        // 2^24 + 1 is not an f32: added one at a time, the two ones would both be lost; lanes
        // 1 and 9 hold them, and they meet (as 2) before lane 0's 2^24.
        let mut x = [0.0f32; LANES + 2];
        x[0] = 16_777_216.0;
        x[1] = 1.0;
        x[9] = 1.0;
        assert_eq!(sum(&x), 16_777_218.0);
        assert_eq!(x.iter().sum::<f32>(), 16_777_216.0);
        let y: [f32; 37] = core::array::from_fn(|i| i as f32);
        assert_eq!(sum(&y), 666.0);
        assert_eq!(sum(&[]), 0.0);
    }

    #[test]
    fn max_finds_the_largest_in_lanes_and_tail() {
        let mut x: [f32; 37] = core::array::from_fn(|i| -(i as f32));
        assert_eq!(max(&x), 0.0);
        x[20] = 5.0;
        assert_eq!(max(&x), 5.0);
        x[36] = 6.0;
        assert_eq!(max(&x), 6.0);
        assert_eq!(max(&[]), f32::NEG_INFINITY);
    }
}
