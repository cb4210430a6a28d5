//! The CNN image encoder: pixels -> (coordinate channels) -> conv + ReLU ... -> head -> fc
//! (-> FiLM by the instruction) + ReLU -> mu, logvar.

use alloc::vec;
use alloc::vec::Vec;

use crate::config::{ImageConfig, ImageHead};
use crate::kernels::activations::relu_in_place;
use crate::kernels::conv::{conv2d, conv2d_scratch};
use crate::kernels::linear::linear;
use crate::kernels::spatial::{coord_channels, hwc_u8_to_chw, spatial_softmax};
use crate::kernels::Isa;
use crate::layers::{ImageEncoder, Linear};

/// Activations of one image encoding.
#[derive(Debug, Clone)]
pub struct ImageBuffers {
    input: Vec<f32>,   // (C0, S, S): RGB in [0, 1], then the coordinate channels
    maps: Vec<f32>,    // (2, largest O·side²): ping-pong feature maps
    head: Vec<f32>,    // (F,): spatial-softmax keypoints
    hidden: Vec<f32>,  // (H,)
    film: Vec<f32>,    // (2 H,): scale, shift; empty without FiLM
    scratch: Vec<f32>, // largest conv2d_scratch
    isa: Isa,          // the instruction set every kernel of the pass runs on
}

impl ImageBuffers {
    pub fn new(cfg: &ImageConfig, enc: &ImageEncoder, isa: Isa) -> Self {
        let map = enc
            .convs
            .iter()
            .map(|c| c.dims.out * c.dims.out_side() * c.dims.out_side())
            .max()
            .unwrap_or(0);
        let scratch = enc
            .convs
            .iter()
            .map(|c| conv2d_scratch(&c.dims))
            .max()
            .unwrap_or(0);
        ImageBuffers {
            input: vec![0.0; cfg.in_channels() * cfg.size * cfg.size],
            maps: vec![0.0; 2 * map],
            head: vec![0.0; cfg.head_features()],
            hidden: vec![0.0; cfg.enc_hidden],
            film: vec![
                0.0;
                if cfg.film || cfg.film_trajectory {
                    2 * cfg.enc_hidden
                } else {
                    0
                }
            ],
            scratch: vec![0.0; scratch],
            isa,
        }
    }

    pub fn bytes(&self) -> usize {
        4 * (self.input.len()
            + self.maps.len()
            + self.head.len()
            + self.hidden.len()
            + self.film.len()
            + self.scratch.len())
    }
}

/// `mu`, `logvar (z,)` of `pixels (S, S, channels)` u8 HWC; `film`, a FiLM layer of the encoder
/// and the expert mean `(z,)` it reads (the words' or the trajectory's), modulates the hidden
/// layer.
pub fn encode(
    b: &mut ImageBuffers,
    enc: &ImageEncoder,
    cfg: &ImageConfig,
    pixels: &[u8],
    film: Option<(&Linear, &[f32])>,
    mu: &mut [f32],
    logvar: &mut [f32],
) {
    let (s, c, isa) = (cfg.size, cfg.channels, b.isa);
    // u8 HWC -> f32 CHW in [0, 1], then x / y coordinate channels
    hwc_u8_to_chw(&mut b.input, pixels, c, s);
    if cfg.coord_conv {
        coord_channels(&mut b.input[c * s * s..], s);
    }
    // convolutions + ReLU, alternating between the two halves of `maps`
    let half = b.maps.len() / 2;
    let (even, odd) = b.maps.split_at_mut(half);
    for (i, conv) in enc.convs.iter().enumerate() {
        let (src, dst): (&[f32], &mut [f32]) = match i {
            0 => (&b.input, &mut *even),
            _ if i % 2 == 1 => (&*even, &mut *odd),
            _ => (&*odd, &mut *even),
        };
        conv2d(
            dst,
            src,
            &conv.weight,
            &conv.bias,
            &conv.taps,
            isa,
            &mut b.scratch,
            &conv.dims,
        );
        let side = conv.dims.out_side();
        relu_in_place(isa, &mut dst[..conv.dims.out * side * side]);
    }
    let last = if enc.convs.len() % 2 == 1 { even } else { odd };
    // head: the channel-major map itself, or its spatial-softmax keypoints
    let features: &[f32] = match (enc.head, enc.convs.last()) {
        (ImageHead::SpatialSoftmax, Some(conv)) => {
            spatial_softmax(isa, &mut b.head, last, conv.dims.out, conv.dims.out_side());
            &b.head
        }
        _ => last,
    };
    // fc, FiLM h * (1 + scale) + shift, ReLU, then the posterior heads
    let fc = &enc.fc;
    linear(
        isa,
        &mut b.hidden,
        features,
        &fc.weight_t,
        &fc.bias,
        1,
        fc.inp,
        fc.out,
    );
    if let Some((f, e)) = film {
        linear(isa, &mut b.film, e, &f.weight_t, &f.bias, 1, f.inp, f.out);
        let (scale, shift) = b.film.split_at(b.hidden.len());
        for ((h, s), t) in b.hidden.iter_mut().zip(scale).zip(shift) {
            *h = *h * (1.0 + s) + t;
        }
    }
    relu_in_place(isa, &mut b.hidden);
    for (out, l) in [(mu, &enc.mu), (logvar, &enc.logvar)] {
        linear(isa, out, &b.hidden, &l.weight_t, &l.bias, 1, l.inp, l.out);
    }
}
