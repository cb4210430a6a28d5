//! LayerNorm over the last dimension (biased variance, eps inside the square root, as torch).

use super::simd::{dispatch, fma, sqrt, sum};

/// LayerNorm eps of every transformer layer (torch's default).
pub const LAYER_NORM_EPS: f32 = 1e-5;

#[inline(always)]
fn layer_norm_body(
    out: &mut [f32],
    x: &[f32],
    weight: &[f32],
    bias: &[f32],
    rows: usize,
    d: usize,
) {
    let (weight, bias) = (&weight[..d], &bias[..d]);
    for (o, xr) in out[..rows * d]
        .chunks_exact_mut(d)
        .zip(x[..rows * d].chunks_exact(d))
    {
        let mean = sum(xr) / d as f32;
        // the centred values go through `out` first, so their sum vectorises like the mean's
        for (oi, &xi) in o.iter_mut().zip(xr) {
            *oi = (xi - mean) * (xi - mean);
        }
        let var = sum(o) / d as f32;
        let inv = 1.0 / sqrt(var + LAYER_NORM_EPS);
        for (((oi, &xi), &w), &b) in o.iter_mut().zip(xr).zip(weight).zip(bias) {
            *oi = fma((xi - mean) * inv, w, b);
        }
    }
}

dispatch! {
    /// `out (rows, d) = (x - mean) / sqrt(var + eps) · weight + bias`, each row on its own.
    pub fn layer_norm(
        out: &mut [f32],
        x: &[f32],
        weight: &[f32],
        bias: &[f32],
        rows: usize,
        d: usize,
    ) => layer_norm_body;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::simd::tests::{same_bits, varied};

    /// The dispatched copies give the plain body's bits, with rows longer than one lane block.
    #[test]
    fn dispatched_layer_norm_gives_the_plain_bits() {
        let (d, rows) = (37, 5);
        let (x, w, b) = (varied(d * rows), varied(d), varied(d + 1));
        let (mut got, mut want) = (alloc::vec![0.0; d * rows], alloc::vec![0.0; d * rows]);
        layer_norm(&mut got, &x, &w, &b[1..], rows, d);
        layer_norm_body(&mut want, &x, &w, &b[1..], rows, d);
        same_bits(&got, &want);
    }
}
