//! The arithmetic cost of one inference call: FLOP of its matrix products, as the runtime runs
//! them (benches divide it by a latency to report GFLOP/s).
//!
//! A multiply-add counts 2. Element-wise work (LayerNorm, GELU, softmax, exp) is not counted, so
//! the figure is a lower bound of the work done. Cross-attention on a one-token memory costs
//! `v_proj` + `o_proj` of that token only (as `mmvae_runtime::forward::transformer` runs it).

use mmvae_runtime::config::conv_out_size;
use mmvae_runtime::ModelConfig;

/// Self-attention (q, k, v, o projections; scores and weighted values) and the feed-forward of
/// one post-LN layer over `rows` positions.
fn layer_flops(rows: usize, d: usize, ff: usize) -> usize {
    8 * rows * d * d + 4 * rows * rows * d + 4 * rows * d * ff
}

/// Cross-attention of `rows` queries on a memory of `tokens` rows.
fn cross_flops(rows: usize, tokens: usize, d: usize) -> usize {
    if tokens == 1 {
        return 4 * d * d;
    }
    4 * rows * d * d + 4 * tokens * d * d + 4 * rows * tokens * d
}

/// The image encoder: convolutions, `fc`, and the `mu` / `logvar` heads.
fn image_flops(cfg: &ModelConfig) -> usize {
    let Some(c) = &cfg.image else { return 0 };
    let (mut channels, mut side, mut f) = (c.in_channels(), c.size, 0);
    for s in &c.enc_convs {
        side = conv_out_size(side, s).unwrap_or(0);
        f += 2 * s.out * channels * s.kernel * s.kernel * side * side;
        channels = s.out;
    }
    f + 2 * c.head_features() * c.enc_hidden + 4 * c.enc_hidden * cfg.latent_dim
}

/// FLOP of [`Session::generate`](mmvae_runtime::Session::generate) with an instruction of `words` words
/// (0 for a model without language).
pub fn generate_flops(cfg: &ModelConfig, words: usize) -> u64 {
    let z = cfg.latent_dim;
    let mut f = image_flops(cfg);
    if let Some(c) = cfg.image.as_ref().filter(|c| c.film && words > 0) {
        f += 4 * z * c.enc_hidden; // the FiLM linear
    }
    if let Some(l) = &cfg.language {
        f += l.size.enc_layers * layer_flops(words, l.size.d_model, l.size.ff)
            + 4 * l.size.d_model * z;
    }
    if let Some(t) = &cfg.trajectory {
        let (rows, d, m) = (t.max_len, t.size.d_model, t.size.memory_tokens);
        let dec_layer = layer_flops(rows, d, t.size.ff) + cross_flops(rows, m, d);
        f += 2 * z * d * m + t.size.dec_layers * dec_layer + 2 * rows * d * t.dim;
    }
    f as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Counted by hand for a config with one conv, a 1-layer language encoder, a 1-layer decoder.
    #[test]
    fn generate_flops_matches_a_hand_count() {
        let cfg = ModelConfig::from_json(
            r#"{"format_version": "1.0", "mixing": "mvae", "latent_dim": 2,
            "image": {"size": 4, "channels": 1, "coord_conv": false,
              "enc_convs": [{"out": 2, "kernel": 2, "stride": 2, "padding": 0}],
              "enc_head": "flatten", "enc_hidden": 3, "dec_hidden": [4], "dec_channels": 1,
              "dec_size": 2, "dec_convs": [{"out": 1, "kernel": 4, "stride": 2, "padding": 1}]},
            "trajectory": {"max_len": 3, "dim": 4, "d_model": 2, "heads": 1, "ff": 5,
              "enc_layers": 1, "dec_layers": 1, "mean": [0, 0, 0, 0], "std": [1, 1, 1, 1]},
            "language": {"vocab": ["<pad>", "a"], "max_len": 2, "d_model": 2, "heads": 1,
              "ff": 3, "enc_layers": 1, "dec_layers": 1}}"#,
        )
        .unwrap();
        // image 136: conv 2 out x 4 patch x 4 pixels x 2 = 64; fc 8 -> 3 = 48; heads 2 x 12
        // language 80: q k v o 32, scores + values 8, ff 24; heads 2 x (2 -> 2) = 16
        // decoder 360: latent_proj 8; 3 rows: attention 96 + 72, ff 120, cross v + o 16;
        // output 2 -> 4 over 3 rows 48
        assert_eq!(generate_flops(&cfg, 1), 136 + 80 + 360);
        // A memory of 2 tokens: latent_proj 16 (not 8); cross-attention q 24, k + v 32, scores +
        // values 48, o 24 = 128 (not v + o 16).
        let mut two = cfg.clone();
        two.trajectory.as_mut().unwrap().size.memory_tokens = 2;
        assert_eq!(generate_flops(&two, 1), 136 + 80 + 360 + 8 + 112);
    }
}
