//! The CNN image encoder: pixels (+ coordinate channels) -> conv + ReLU ... -> head -> fc
//! (-> FiLM by the instruction) + ReLU -> mu, logvar.

use alloc::vec;
use alloc::vec::Vec;

use crate::config::{ImageConfig, ImageHead};
use crate::kernels::activations::relu_in_place;
use crate::kernels::conv::{
    conv2d, conv2d_phases, conv2d_scratch, pixels_to_phases, split_phases, ConvDims,
};
use crate::kernels::linear::linear;
use crate::kernels::spatial::{coord_channels, spatial_softmax};
use crate::kernels::Isa;
use crate::layers::{ImageEncoder, Linear};

/// Activations of one image encoding.
#[derive(Debug, Clone)]
pub struct ImageBuffers {
    first: Vec<f32>,   // the first conv's input phases: RGB in [0, 1], coordinates
    phases: Vec<f32>,  // the largest input phases of the other convs
    maps: Vec<f32>,    // (2, largest O·side²): ping-pong feature maps, before ReLU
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
        let largest = |f: fn(&ConvDims) -> usize, skip| {
            enc.convs
                .iter()
                .skip(skip)
                .map(|c| f(&c.dims))
                .max()
                .unwrap_or(0)
        };
        // The first conv's input phases hold what no image changes, written here once: the
        // padding's zeros and the coordinate channels. `encode` writes the pixels over the rest.
        let first = enc.convs.first().map_or(Vec::new(), |conv| {
            let s = cfg.size;
            let mut chw = vec![0.0; cfg.in_channels() * s * s];
            if cfg.coord_conv {
                coord_channels(&mut chw[cfg.channels * s * s..], s);
            }
            let mut phases = vec![0.0; conv2d_phases(&conv.dims)];
            split_phases(isa, &mut phases, &chw, false, &conv.dims);
            phases
        });
        ImageBuffers {
            first,
            phases: vec![0.0; largest(conv2d_phases, 1)],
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
            scratch: vec![0.0; largest(conv2d_scratch, 0)],
            isa,
        }
    }

    pub fn bytes(&self) -> usize {
        4 * (self.first.len()
            + self.phases.len()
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
    let isa = b.isa;
    // convolutions, alternating between the two halves of `maps`: the first from its input
    // phases, the pixels (u8 HWC -> f32 in [0, 1]) written into them; each next one from the
    // phases of the map before, its ReLU applied as they are split
    let half = b.maps.len() / 2;
    let (even, odd) = b.maps.split_at_mut(half);
    for (i, conv) in enc.convs.iter().enumerate() {
        let dims = &conv.dims;
        let (phases, dst): (&[f32], &mut [f32]) = match i {
            0 => {
                pixels_to_phases(&mut b.first, pixels, cfg.channels, dims);
                (&b.first, &mut *even)
            }
            _ => {
                let (src, dst) = if i % 2 == 1 {
                    (&*even, &mut *odd)
                } else {
                    (&*odd, &mut *even)
                };
                split_phases(isa, &mut b.phases, src, true, dims);
                (&b.phases, dst)
            }
        };
        let (w, bias, taps) = (&conv.weight, &conv.bias, &conv.taps);
        conv2d(dst, phases, w, bias, taps, isa, &mut b.scratch, dims);
    }
    let last = if enc.convs.len() % 2 == 1 { even } else { odd };
    if let Some(conv) = enc.convs.last() {
        let side = conv.dims.out_side();
        relu_in_place(isa, &mut last[..conv.dims.out * side * side]);
    }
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
