//! Element-wise activations and the row softmax, in place.

use core::f32::consts::FRAC_1_SQRT_2;

/// `x = max(x, 0)` element-wise.
pub fn relu_in_place(x: &mut [f32]) {
    for v in x {
        *v = v.max(0.0);
    }
}

/// Exact GELU, `x · Φ(x) = 0.5 · x · (1 + erf(x / √2))` (torch's `approximate="none"`).
pub fn gelu_in_place(x: &mut [f32]) {
    for v in x {
        *v = 0.5 * *v * (1.0 + libm::erff(*v * FRAC_1_SQRT_2));
    }
}

/// `x = softmax(x)` over the first `n` values: max-subtracted, so one value gives exactly 1.
pub fn softmax_in_place(x: &mut [f32], n: usize) {
    let x = &mut x[..n];
    let max = x.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let mut sum = 0.0;
    for v in x.iter_mut() {
        *v = libm::expf(*v - max);
        sum += *v;
    }
    let inv = 1.0 / sum;
    for v in x.iter_mut() {
        *v *= inv;
    }
}
