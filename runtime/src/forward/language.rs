//! The language encoder (embed, + pe, encoder stack, mean over the words, mu / logvar) and
//! decoder (queries = pe, memory = latent_proj(z), logits over the vocabulary, argmax).

use super::transformer::{decode as decode_stack, encode as encode_stack, TransformerBuffers};
use crate::config::LanguageConfig;
use crate::model::LanguageWeights;

/// `mu`, `logvar (z,)` of the `words` valid ids (all < V) at the start of `tokens`.
#[allow(clippy::too_many_arguments)]
pub fn encode(
    b: &mut TransformerBuffers,
    w: &LanguageWeights,
    cfg: &LanguageConfig,
    pe: &[f32],
    tokens: &[u32],
    words: usize,
    mu: &mut [f32],
    logvar: &mut [f32],
) {
    let d = cfg.size.d_model;
    // embedding rows + pe
    let x = b.input();
    for (t, (row, &id)) in x[..words * d].chunks_exact_mut(d).zip(tokens).enumerate() {
        let e = &w.embed[id as usize * d..][..d];
        for ((v, &ev), &p) in row.iter_mut().zip(e).zip(&pe[t * d..]) {
            *v = ev + p;
        }
    }
    encode_stack(b, &w.encoder, words, mu, logvar);
}

/// Writes the caption of latent `z` into `out[..n]` and returns `n`: the argmax id of each
/// position up to the first `<pad>`. `logits (max_len, V)` is workspace.
pub fn decode(
    b: &mut TransformerBuffers,
    w: &LanguageWeights,
    cfg: &LanguageConfig,
    pe: &[f32],
    z: &[f32],
    logits: &mut [f32],
    out: &mut [u32],
) -> usize {
    let v = cfg.vocab.len();
    decode_stack(b, &w.decoder, z, pe, cfg.max_len, logits);
    let mut n = 0;
    for row in logits[..cfg.max_len * v].chunks_exact(v) {
        // first maximum, as torch's argmax
        let id = row
            .iter()
            .enumerate()
            .fold((0, f32::NEG_INFINITY), |best, (i, &x)| {
                if x > best.1 {
                    (i, x)
                } else {
                    best
                }
            })
            .0;
        if id == 0 {
            break;
        }
        out[n] = id as u32;
        n += 1;
    }
    n
}
