//! A slice shorter than one vector, loaded and stored through a zero-padded copy on the stack.
//! pulp's own `partial_load` / `partial_store` go through a table of function pointers on
//! x86-64: an indirect call per use, which in a row loop cost more than the row's arithmetic.

use pulp::Simd;

/// Floats of the widest vector of any instruction set (AVX-512).
const MAX_LANES: usize = 16;

/// `src` (at most one vector's worth) as one vector, zero-padded.
#[inline(always)]
pub fn load<S: Simd>(_: S, src: &[f32]) -> S::f32s {
    let mut buf = [0.0f32; MAX_LANES];
    for (b, &v) in buf.iter_mut().zip(src) {
        *b = v;
    }
    S::as_simd_f32s(&buf[..S::F32_LANES]).0[0]
}

/// The first `dst.len()` values of `v` into `dst` (at most one vector's worth), from lane
/// `from` on.
#[inline(always)]
pub fn store<S: Simd>(_: S, dst: &mut [f32], v: S::f32s, from: usize) {
    let mut buf = [0.0f32; MAX_LANES];
    S::as_mut_simd_f32s(&mut buf[..S::F32_LANES]).0[0] = v;
    for (d, &b) in dst.iter_mut().zip(&buf[from..S::F32_LANES]) {
        *d = b;
    }
}
