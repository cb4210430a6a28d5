//! Post-LN transformer encoder and decoder stacks (torch's `nn.Transformer{Encoder,Decoder}Layer`,
//! `norm_first=False`, exact GELU, eps 1e-5, no dropout).

use alloc::vec;
use alloc::vec::Vec;

use crate::kernels::activations::{bias_gelu_in_place, layer_norm};
use crate::kernels::attention::{attention, attention_scratch};
use crate::kernels::linear::{linear, product};
use crate::kernels::Isa;
use crate::layers::{
    Attention, Decoder, DecoderLayer, Encoder, EncoderLayer, LayerNorm, Linear, Width,
};

/// Activations of one transformer pass; sized for the longest sequence and widest model.
#[derive(Debug, Clone)]
pub struct TransformerBuffers {
    x: Vec<f32>,       // (rows, d): the running activations
    q: Vec<f32>,       // (rows, d)
    k: Vec<f32>,       // (keys, d): keys = max(rows, memory tokens)
    v: Vec<f32>,       // (keys, d)
    a: Vec<f32>,       // (rows, d): concatenated heads, before o_proj
    s: Vec<f32>,       // (rows, d): sublayer output, then plus the residual
    h: Vec<f32>,       // (rows, ff): feed-forward hidden
    mem: Vec<f32>,     // (memory, d): decoder memory latent_proj(z); encoder mean-pooled output
    mem_v: Vec<f32>,   // (d,): v_proj(mem) of a one-token memory
    cross: Vec<f32>,   // (d,): o_proj(v_proj(mem)), the cross-attention output of every query
    scratch: Vec<f32>, // attention_scratch(rows, keys, d, 1): enough for any head count
    isa: Isa,          // the instruction set every kernel of the pass runs on
}

impl TransformerBuffers {
    /// For sequences of up to `rows` positions of width up to `d`, and decoder memories of up
    /// to `memory` tokens.
    pub fn new(rows: usize, d: usize, ff: usize, memory: usize, isa: Isa) -> Self {
        let keys = rows.max(memory);
        TransformerBuffers {
            x: vec![0.0; rows * d],
            q: vec![0.0; rows * d],
            k: vec![0.0; keys * d],
            v: vec![0.0; keys * d],
            a: vec![0.0; rows * d],
            s: vec![0.0; rows * d],
            h: vec![0.0; rows * ff],
            mem: vec![0.0; memory.max(1) * d],
            mem_v: vec![0.0; d],
            cross: vec![0.0; d],
            scratch: vec![0.0; attention_scratch(rows, keys, d, 1)],
            isa,
        }
    }

    pub fn bytes(&self) -> usize {
        let floats = [
            &self.x,
            &self.q,
            &self.k,
            &self.v,
            &self.a,
            &self.s,
            &self.h,
            &self.mem,
            &self.mem_v,
            &self.cross,
            &self.scratch,
        ]
        .iter()
        .map(|b| b.len())
        .sum::<usize>();
        floats * 4
    }

    /// The input rows of the first layer: `(rows, d)`.
    pub fn input(&mut self) -> &mut [f32] {
        &mut self.x
    }

    /// The instruction set the pass runs on.
    pub fn isa(&self) -> Isa {
        self.isa
    }
}

fn apply(isa: Isa, out: &mut [f32], x: &[f32], l: &Linear, rows: usize) {
    linear(isa, out, x, &l.weight_t, &l.bias, rows, l.inp, l.out);
}

/// `s = o_proj(attention(q, k, v))` over `rows` queries and `keys` keys already projected.
fn attend(b: &mut TransformerBuffers, att: &Attention, rows: usize, keys: usize, w: Width) {
    attention(
        &mut b.a,
        &b.q,
        &b.k,
        &b.v,
        b.isa,
        &mut b.scratch,
        rows,
        keys,
        w.d,
        w.heads,
    );
    apply(b.isa, &mut b.s, &b.a, &att.o, rows);
}

/// `s = o_proj(attention(q_proj(x), k_proj(x), v_proj(x)))` over `rows` queries and keys.
fn self_attention(b: &mut TransformerBuffers, att: &Attention, rows: usize, w: Width) {
    apply(b.isa, &mut b.q, &b.x, &att.q, rows);
    apply(b.isa, &mut b.k, &b.x, &att.k, rows);
    apply(b.isa, &mut b.v, &b.x, &att.v, rows);
    attend(b, att, rows, rows, w);
}

/// `s = o_proj(attention(q_proj(x), k_proj(mem), v_proj(mem)))` over `rows` queries and the
/// `tokens` memory rows. On a one-token memory the softmax over a single key is exactly 1, so
/// every query receives `o_proj(v_proj(mem))`: the q / k projections cannot change the result
/// and are skipped.
fn cross_attention(
    b: &mut TransformerBuffers,
    att: &Attention,
    rows: usize,
    tokens: usize,
    w: Width,
) {
    let d = w.d;
    if tokens == 1 {
        apply(b.isa, &mut b.mem_v, &b.mem, &att.v, 1);
        apply(b.isa, &mut b.cross, &b.mem_v, &att.o, 1);
        for row in b.s[..rows * d].chunks_exact_mut(d) {
            row.copy_from_slice(&b.cross[..d]);
        }
        return;
    }
    apply(b.isa, &mut b.q, &b.x, &att.q, rows);
    apply(b.isa, &mut b.k, &b.mem, &att.k, tokens);
    apply(b.isa, &mut b.v, &b.mem, &att.v, tokens);
    attend(b, att, rows, tokens, w);
}

/// `s = linear2(gelu(linear1(x)))`; linear1's bias is added in the GELU pass.
fn feed_forward(b: &mut TransformerBuffers, l1: &Linear, l2: &Linear, rows: usize) {
    let (k, n) = (l1.inp, l1.out);
    product(b.isa, &mut b.h, &b.x, &l1.weight_t, rows, k, n);
    bias_gelu_in_place(b.isa, &mut b.h[..rows * n], &l1.bias);
    apply(b.isa, &mut b.s, &b.h, l2, rows);
}

/// `x = norm(x + s)`.
fn add_and_norm(b: &mut TransformerBuffers, norm: &LayerNorm, rows: usize, d: usize) {
    for (s, x) in b.s[..rows * d].iter_mut().zip(&b.x) {
        *s += x;
    }
    layer_norm(b.isa, &mut b.x, &b.s, &norm.weight, &norm.bias, rows, d);
}

fn encoder_layer(b: &mut TransformerBuffers, l: &EncoderLayer, rows: usize, w: Width) {
    // x = norm1(x + SA(x))
    self_attention(b, &l.self_attn, rows, w);
    add_and_norm(b, &l.norm1, rows, w.d);
    // x = norm2(x + FF(x))
    feed_forward(b, &l.linear1, &l.linear2, rows);
    add_and_norm(b, &l.norm2, rows, w.d);
}

/// Decoder layer `l` after its self-attention block (`x` already `norm1(x + SA(x))`).
fn decoder_layer_after_self_attention(
    b: &mut TransformerBuffers,
    l: &DecoderLayer,
    rows: usize,
    tokens: usize,
    w: Width,
) {
    // x = norm2(x + CA(x, mem))
    cross_attention(b, &l.cross_attn, rows, tokens, w);
    add_and_norm(b, &l.norm2, rows, w.d);
    // x = norm3(x + FF(x))
    feed_forward(b, &l.linear1, &l.linear2, rows);
    add_and_norm(b, &l.norm3, rows, w.d);
}

/// `mu`, `logvar (z,)` of the `len` valid rows already in [`TransformerBuffers::input`].
///
/// Padded positions are masked as keys and excluded from the mean, and every other step works
/// row by row, so they cannot change the result: only the `len` valid rows are computed.
pub fn encode(
    b: &mut TransformerBuffers,
    enc: &Encoder,
    len: usize,
    mu: &mut [f32],
    logvar: &mut [f32],
) {
    let d = enc.width.d;
    for l in &enc.layers {
        encoder_layer(b, l, len, enc.width);
    }
    // mean over the valid rows
    b.mem[..d].fill(0.0);
    for row in b.x[..len * d].chunks_exact(d) {
        for (m, v) in b.mem.iter_mut().zip(row) {
            *m += v;
        }
    }
    let inv = 1.0 / len as f32;
    b.mem[..d].iter_mut().for_each(|m| *m *= inv);
    // posterior heads
    apply(b.isa, mu, &b.mem, &enc.mu, 1);
    apply(b.isa, logvar, &b.mem, &enc.logvar, 1);
}

/// `queries (rows, d)`: the decoder's first layer's input after its self-attention block,
/// `norm1(pe + SA(pe))`, or `pe` itself for a decoder without layers. The queries are the
/// positional encodings, so this does not depend on the latent: made once per session.
pub fn decoder_queries(
    b: &mut TransformerBuffers,
    dec: &Decoder,
    pe: &[f32],
    rows: usize,
    queries: &mut [f32],
) {
    let d = dec.width.d;
    b.x[..rows * d].copy_from_slice(&pe[..rows * d]);
    if let Some(l) = dec.layers.first() {
        self_attention(b, &l.self_attn, rows, dec.width);
        add_and_norm(b, &l.norm1, rows, d);
    }
    queries[..rows * d].copy_from_slice(&b.x[..rows * d]);
}

/// `out (rows, n)` = the decoder's outputs for latent `z`, from the [`decoder_queries`].
pub fn decode(
    b: &mut TransformerBuffers,
    dec: &Decoder,
    z: &[f32],
    queries: &[f32],
    rows: usize,
    out: &mut [f32],
) {
    let d = dec.width.d;
    // memory = latent_proj(z), read as `memory_tokens` rows of d
    apply(b.isa, &mut b.mem, z, &dec.latent_proj, 1);
    b.x[..rows * d].copy_from_slice(&queries[..rows * d]);
    for (i, l) in dec.layers.iter().enumerate() {
        if i > 0 {
            // x = norm1(x + SA(x)); the first layer's is in the queries
            self_attention(b, &l.self_attn, rows, dec.width);
            add_and_norm(b, &l.norm1, rows, d);
        }
        decoder_layer_after_self_attention(b, l, rows, dec.memory_tokens, dec.width);
    }
    apply(b.isa, out, &b.x, &dec.output, rows);
}
