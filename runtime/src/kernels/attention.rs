//! Multi-head scaled dot-product attention: `softmax(Q Kᵀ / sqrt(d/heads)) V` per head.
//!
//! Heads are contiguous slices of the width `d`. Keys past `tk` are masked: a key-padding mask
//! adds -inf to their scores, which makes their softmax weight exactly 0, so they are skipped.

use super::activations::softmax_in_place;
use super::matmul::{gemm, Accum, Par, Rhs, Strided};

/// Workspace of [`attention`]: one head's score matrix.
pub fn attention_scratch(tq: usize, tk: usize) -> usize {
    tq * tk
}

/// `out (tq, d)` = attention of `q (tq, d)` over keys `k (tk, d)` and values `v (tk, d)`.
#[allow(clippy::too_many_arguments)]
pub fn attention(
    out: &mut [f32],
    q: &[f32],
    k: &[f32],
    v: &[f32],
    par: Par,
    scratch: &mut [f32],
    tq: usize,
    tk: usize,
    d: usize,
    heads: usize,
) {
    let dh = d / heads;
    let scale = 1.0 / libm::sqrtf(dh as f32);
    let scores = &mut scratch[..tq * tk];
    for h in 0..heads {
        let off = h * dh;
        // scores (tq, tk) = scale · Q_h (tq, dh) @ K_h (tk, dh)ᵀ
        gemm(
            scores,
            tk,
            Strided {
                data: &q[off..],
                ld: d,
            },
            Strided {
                data: &k[off..],
                ld: d,
            },
            Rhs::Transposed,
            scale,
            Accum::Replace,
            par,
            (tq, dh, tk),
        );
        for row in scores.chunks_exact_mut(tk) {
            softmax_in_place(row, tk);
        }
        // out_h (tq, dh) = scores (tq, tk) @ V_h (tk, dh)
        gemm(
            &mut out[off..],
            d,
            Strided {
                data: scores,
                ld: tk,
            },
            Strided {
                data: &v[off..],
                ld: d,
            },
            Rhs::Plain,
            1.0,
            Accum::Replace,
            par,
            (tq, tk, dh),
        );
    }
}
