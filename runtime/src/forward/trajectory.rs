//! The trajectory encoder (normalise, `input` per step, + pe, encoder stack, mean, mu / logvar)
//! and decoder (queries from pe, memory = latent_proj(z), `output` per step, de-normalise).

use super::transformer::{decode as decode_stack, encode as encode_stack, TransformerBuffers};
use crate::config::TrajectoryConfig;
use crate::kernels::linear::linear;
use crate::model::TrajectoryWeights;

/// `mu`, `logvar (z,)` of `steps` steps of `traj (steps, dim)` (1 <= steps <= max_len).
#[allow(clippy::too_many_arguments)]
pub fn encode(
    b: &mut TransformerBuffers,
    w: &TrajectoryWeights,
    cfg: &TrajectoryConfig,
    pe: &[f32],
    traj: &[f32],
    steps: usize,
    norm: &mut [f32],
    mu: &mut [f32],
    logvar: &mut [f32],
) {
    let (n, d) = (cfg.dim, cfg.size.d_model);
    // (x - mean) / std per value
    for (row_out, row) in norm[..steps * n]
        .chunks_exact_mut(n)
        .zip(traj[..steps * n].chunks_exact(n))
    {
        for (i, (o, &x)) in row_out.iter_mut().zip(row).enumerate() {
            *o = (x - cfg.mean[i]) / cfg.std[i];
        }
    }
    // input linear per step, + pe
    let isa = b.isa();
    let x = b.input();
    linear(isa, x, norm, &w.input.weight_t, &w.input.bias, steps, n, d);
    for (v, p) in x[..steps * d].iter_mut().zip(pe) {
        *v += p;
    }
    encode_stack(b, &w.encoder, steps, mu, logvar);
}

/// `out (max_len, dim)` = the decoded trajectory of latent `z`, in world units; `queries` the
/// decoder's ([`decoder_queries`](super::transformer::decoder_queries) of the positional
/// encodings).
pub fn decode(
    b: &mut TransformerBuffers,
    w: &TrajectoryWeights,
    cfg: &TrajectoryConfig,
    queries: &[f32],
    z: &[f32],
    out: &mut [f32],
) {
    let n = cfg.dim;
    decode_stack(b, &w.decoder, z, queries, cfg.max_len, out);
    // de-normalise: x · std + mean
    for row in out[..cfg.max_len * n].chunks_exact_mut(n) {
        for (i, v) in row.iter_mut().enumerate() {
            *v = *v * cfg.std[i] + cfg.mean[i];
        }
    }
}
