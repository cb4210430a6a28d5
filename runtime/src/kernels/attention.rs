//! Multi-head scaled dot-product attention: `softmax(Q Kᵀ / sqrt(d/heads)) V` per head.
//!
//! Heads are contiguous slices of the width `d`. Keys past `tk` are masked: a key-padding mask
//! adds -inf to their scores, which makes their softmax weight exactly 0, so they are skipped.

use super::activations::softmax_rows;
use super::gemm::{gemm, Accum, Strided};
use super::Isa;

/// Workspace of [`attention`]: one head's score matrix `(tq, tk)` and its keys transposed,
/// `(d / heads, tk)`.
pub fn attention_scratch(tq: usize, tk: usize, d: usize, heads: usize) -> usize {
    tq * tk + (d / heads.max(1)) * tk
}

/// `out (tq, d)` = attention of `q (tq, d)` over keys `k (tk, d)` and values `v (tk, d)`.
#[allow(clippy::too_many_arguments)]
pub fn attention(
    out: &mut [f32],
    q: &[f32],
    k: &[f32],
    v: &[f32],
    isa: Isa,
    scratch: &mut [f32],
    tq: usize,
    tk: usize,
    d: usize,
    heads: usize,
) {
    let dh = d / heads;
    let scale = 1.0 / libm::sqrtf(dh as f32);
    let (scores, keys_t) = scratch[..tq * tk + dh * tk].split_at_mut(tq * tk);
    for h in 0..heads {
        let off = h * dh;
        // K_h transposed, (dh, tk), so the product runs along contiguous keys
        for (j, key) in k.chunks(d).take(tk).enumerate() {
            for (c, &x) in key[off..off + dh].iter().enumerate() {
                keys_t[c * tk + j] = x;
            }
        }
        // scores (tq, tk) = Q_h (tq, dh) @ K_hᵀ (dh, tk), scaled by 1 / sqrt(dh)
        let q_h = Strided {
            data: &q[off..],
            ld: d,
        };
        let k_t = Strided {
            data: keys_t,
            ld: tk,
        };
        gemm(isa, scores, tk, q_h, k_t, Accum::Replace, (tq, dh, tk));
        softmax_rows(isa, scores, tk, scale);
        // out_h (tq, dh) = scores (tq, tk) @ V_h (tk, dh)
        let s = Strided {
            data: scores,
            ld: tk,
        };
        let v_h = Strided {
            data: &v[off..],
            ld: d,
        };
        gemm(
            isa,
            &mut out[off..],
            d,
            s,
            v_h,
            Accum::Replace,
            (tq, tk, dh),
        );
    }
}
