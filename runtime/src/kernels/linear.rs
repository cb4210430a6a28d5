//! `nn.Linear` over rows, with the weight stored transposed, `(in, out)`: the product's
//! vectors then run along contiguous output columns (`mmvae_kernels::gemm`).

use super::gemm::{gemm, Accum, Strided};
use super::Isa;

/// `out (m, n) = x (m, k) @ w_t (k, n) + bias (n,)`: torch's `nn.Linear` applied to m rows,
/// each value's sum started from its bias.
#[allow(clippy::too_many_arguments)]
pub fn linear(
    isa: Isa,
    out: &mut [f32],
    x: &[f32],
    w_t: &[f32],
    bias: &[f32],
    m: usize,
    k: usize,
    n: usize,
) {
    for row in out[..m * n].chunks_exact_mut(n) {
        row.copy_from_slice(&bias[..n]);
    }
    x_w(isa, out, x, w_t, Accum::Add, (m, k, n));
}

/// `out (m, n) = x (m, k) @ w_t (k, n)`: [`linear`] without the bias, for a caller that adds it
/// in its next pass over `out`.
pub fn product(isa: Isa, out: &mut [f32], x: &[f32], w_t: &[f32], m: usize, k: usize, n: usize) {
    x_w(isa, out, x, w_t, Accum::Replace, (m, k, n));
}

fn x_w(isa: Isa, out: &mut [f32], x: &[f32], w_t: &[f32], acc: Accum, mkn: (usize, usize, usize)) {
    let (_, k, n) = mkn;
    let (lhs, rhs) = (Strided { data: x, ld: k }, Strided { data: w_t, ld: n });
    gemm(isa, out, n, lhs, rhs, acc, mkn);
}
