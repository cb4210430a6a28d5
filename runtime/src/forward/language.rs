//! The language encoder (embed, + pe, encoder stack, mean over the words, mu / logvar) and
//! decoder (queries from pe, memory = latent_proj(z), logits over the vocabulary: their argmax, or
//! the log-likelihood of given words).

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

/// `logits (max_len, V)` = the decoder's score of every word at every position, from latent `z`;
/// `queries` the decoder's ([`decoder_queries`](super::transformer::decoder_queries) of the
/// positional encodings).
pub fn logits(
    b: &mut TransformerBuffers,
    w: &LanguageWeights,
    cfg: &LanguageConfig,
    queries: &[f32],
    z: &[f32],
    logits: &mut [f32],
) {
    decode_stack(b, &w.decoder, z, queries, cfg.max_len, logits);
}

/// Writes the caption that `logits` spell into `out[..n]` and returns `n`: the argmax id of
/// each position up to the first `<pad>`.
pub fn caption(cfg: &LanguageConfig, logits: &[f32], out: &mut [u32]) -> usize {
    let v = cfg.vocab.len();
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

/// `log p(words | z)` from the latent's `logits`: the sum over the first `words` of `tokens`
/// and the `<pad>` after them (the positions the training loss scores) of each id's
/// log-softmax.
pub fn log_likelihood(cfg: &LanguageConfig, logits: &[f32], tokens: &[u32], words: usize) -> f32 {
    let v = cfg.vocab.len();
    let scored = (words + 1).min(cfg.max_len);
    let target = |t: usize| if t < words { tokens[t] as usize } else { 0 };
    logits[..scored * v]
        .chunks_exact(v)
        .enumerate()
        .map(|(t, row)| {
            let top = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            let sum: f32 = row.iter().map(|&x| libm::expf(x - top)).sum();
            row[target(t)] - top - libm::logf(sum)
        })
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Mixing, ModelConfig};
    use crate::kernels::positional::positional_encoding;
    use crate::model::Model;
    use alloc::vec;

    const CONFIG: &str = r#"{
      "format_version": "1.0", "latent_dim": 4, "mixing": "mvae",
      "trajectory": {
        "max_len": 3, "dim": 4, "d_model": 4, "heads": 2, "ff": 8, "enc_layers": 1,
        "dec_layers": 1, "mean": [0, 0, 0, 0], "std": [1, 1, 1, 1]
      },
      "language": {
        "vocab": ["<pad>", "move", "left", "the", "soap"],
        "max_len": 5, "d_model": 6, "heads": 2, "ff": 8, "enc_layers": 1, "dec_layers": 1
      }
    }"#;

    #[test]
    fn the_log_likelihood_scores_the_words_and_the_first_pad_only() {
        let cfg: ModelConfig = ModelConfig::from_json(CONFIG).unwrap();
        assert_eq!(cfg.mixing, Mixing::Mvae);
        let model = Model::from_safetensors(&crate::synth::random_model_bytes(&cfg, 3)).unwrap();
        let (c, w) = (
            cfg.language.as_ref().unwrap(),
            model.language.as_ref().unwrap(),
        );
        let (l, d, v) = (c.max_len, c.size.d_model, c.vocab.len());
        let isa = crate::kernels::Isa::detect();
        let mut b = TransformerBuffers::new(l, d, c.size.ff, c.size.memory_tokens, isa);
        let mut pe = vec![0.0; l * d];
        positional_encoding(&mut pe, l, d);
        let z = [0.3, -1.2, 0.7, 2.0];
        let mut scores = vec![0.0; l * v];
        logits(&mut b, w, c, &pe, &z, &mut scores);
        let got = log_likelihood(c, &scores, &[1, 2, 3, 4], 2);
        // In f64 from the logits: positions 0 and 1 (ids 1, 2), position 2 (<pad>); the ids
        // after the words are ignored.
        let log_softmax = |logits: &[f32], t: usize, id: usize| {
            let row = &logits[t * v..][..v];
            let sum: f64 = row.iter().map(|&x| f64::from(x).exp()).sum();
            f64::from(row[id]) - sum.ln()
        };
        let want =
            log_softmax(&scores, 0, 1) + log_softmax(&scores, 1, 2) + log_softmax(&scores, 2, 0);
        assert!((f64::from(got) - want).abs() < 1e-5, "{got} vs {want}");
        // All max_len words: no end position is scored.
        let all = log_likelihood(c, &scores, &[1, 2, 3, 4, 3], 5);
        let want: f64 = [1, 2, 3, 4, 3]
            .iter()
            .enumerate()
            .map(|(t, &id)| log_softmax(&scores, t, id))
            .sum();
        assert!((f64::from(all) - want).abs() < 1e-5, "{all} vs {want}");
    }
}
