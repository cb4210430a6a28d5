//! 2-D convolution as one matrix product over the patch matrix of im2col, read in place out of
//! the input's stride phases (weights `[out, in, k, k]`, packed at load by [`conv2d_weights`]).

use alloc::vec::Vec;

use super::gemm::{gemm, gemm_gathered, pack_lhs, Accum, Gathered, Packed, Strided};
use super::Isa;
use mmvae_kernels::{Simd, WithSimd};

pub use mmvae_kernels::conv::ConvDims;

/// The shortest output row read in place whole vectors at a time on every instruction set
/// (AVX-512's 16 floats): shorter or ragged rows are gathered into an im2col matrix first,
/// where the product's blocks can span rows.
const IN_PLACE_ROW: usize = 16;

fn in_place(dims: &ConvDims) -> bool {
    dims.out_side().is_multiple_of(IN_PLACE_ROW)
}

/// Values of the zero-padded input split into its stride phases `(channels, stride, stride,
/// ps, ps)`, what [`split_phases`] (or [`pixels_to_phases`]) writes and
/// [`conv2d`] reads.
pub fn conv2d_phases(dims: &ConvDims) -> usize {
    let (s, ps) = (dims.stride, dims.padded_phase_side());
    dims.channels * s * s * ps * ps
}

/// Workspace of [`conv2d`]: for output sides that are not a multiple of 16, the im2col
/// matrix `(channels · k · k, out_side²)`; none otherwise.
pub fn conv2d_scratch(dims: &ConvDims) -> usize {
    if in_place(dims) {
        0
    } else {
        dims.patch() * dims.out_side() * dims.out_side()
    }
}

/// Where each patch value of output pixel (0, 0) sits in the phases of [`split_phases`], in
/// the order of the weights' `(in, k, k)`: padded `(ki, kj)` is phase `(ki % s, kj % s)` at
/// `(ki / s, kj / s)`, and output `(oy, ox)` reads `oy · ps + ox` further on. Made once per
/// layer, at load.
pub fn conv2d_taps(dims: &ConvDims) -> Vec<u32> {
    let (k, s, ps) = (dims.kernel, dims.stride, dims.padded_phase_side());
    let mut taps = Vec::with_capacity(dims.patch());
    for ci in 0..dims.channels {
        for ki in 0..k {
            for kj in 0..k {
                let plane = ((ci * s + ki % s) * s + kj % s) * ps * ps;
                taps.push((plane + (ki / s) * ps + kj / s) as u32);
            }
        }
    }
    taps
}

/// The weights `(out, in, k, k)` in the product's block order ([`Packed`]): each step of a
/// register block reads its rows' weights as one run. Made once per layer, at load.
pub fn conv2d_weights(w: &[f32], dims: &ConvDims) -> Vec<f32> {
    let patch = dims.patch();
    let mut packed = alloc::vec![0.0; dims.out * patch];
    pack_lhs(
        &mut packed,
        Strided { data: w, ld: patch },
        (dims.out, patch),
    );
    packed
}

/// `v`, or with `RELU` its ReLU `v < 0 ? 0 : v` (the activation kernel's select: NaN and -0
/// pass through as there).
#[inline(always)]
fn rectified<const RELU: bool>(v: f32) -> f32 {
    if RELU && v < 0.0 {
        0.0
    } else {
        v
    }
}

/// `dst[j] = src[S·j]` for as many j as `src` holds; `S` a constant, so the loads vectorise.
#[inline(always)]
fn strided_copy<const S: usize, const RELU: bool>(dst: &mut [f32], src: &[f32]) {
    let full = dst.len().min(src.len() / S);
    for (v, c) in dst[..full].iter_mut().zip(src.chunks_exact(S)) {
        *v = rectified::<RELU>(c[0]);
    }
    // the last value may sit in the final, shorter group
    if let (Some(v), Some(&x)) = (dst.get_mut(full), src.get(full * S)) {
        *v = rectified::<RELU>(x);
    }
}

/// `dst[j] = src[s·j]`, the stride a constant where convolutions use it.
#[inline(always)]
fn every_nth<const RELU: bool>(dst: &mut [f32], src: &[f32], s: usize) {
    match s {
        1 => strided_copy::<1, RELU>(dst, src),
        2 => strided_copy::<2, RELU>(dst, src),
        _ => {
            for (v, &x) in dst.iter_mut().zip(src.iter().step_by(s)) {
                *v = rectified::<RELU>(x);
            }
        }
    }
}

/// `phases (c, s, s, ps, ps)`: phase `(py, px)` of channel `ci` holds the zero-padded input at
/// rows `py + s·r`, columns `px + s·q`, row by row: the padding's zeros, then the input's
/// values (with `relu`, the ReLU of `x`: the previous layer's activation, applied as it is
/// copied). Each input value is read once here; every im2col row is then a contiguous run of
/// one phase.
pub fn split_phases(isa: Isa, phases: &mut [f32], x: &[f32], relu: bool, dims: &ConvDims) {
    struct K<'a, const RELU: bool>(&'a mut [f32], &'a [f32], &'a ConvDims);
    impl<const RELU: bool> WithSimd for K<'_, RELU> {
        type Output = ();
        #[inline(always)]
        fn with_simd<S: Simd>(self, _: S) {
            let K(phases, x, dims) = self;
            let (side, s, p, ps) = (
                dims.side,
                dims.stride,
                dims.padding,
                dims.padded_phase_side(),
            );
            let planes = phases[..conv2d_phases(dims)].chunks_exact_mut(s * s * ps * ps);
            for (planes, src) in planes.zip(x.chunks_exact(side * side)) {
                for (phase, plane) in planes.chunks_exact_mut(ps * ps).enumerate() {
                    let (py, px) = (phase / s, phase % s);
                    let (x0, q0, n) = dims.phase_columns(px);
                    for (r, dst) in plane.chunks_exact_mut(ps).enumerate() {
                        let y = (py + s * r).wrapping_sub(p);
                        if y >= side || n == 0 {
                            dst.fill(0.0);
                            continue;
                        }
                        let (head, rest) = dst.split_at_mut(q0);
                        let (run, tail) = rest.split_at_mut(n);
                        head.fill(0.0);
                        every_nth::<RELU>(run, &src[y * side + x0..], s);
                        tail.fill(0.0);
                    }
                }
            }
        }
    }
    match relu {
        true => isa.run(K::<true>(phases, x, dims)),
        false => isa.run(K::<false>(phases, x, dims)),
    }
}

/// `v / 255` for every byte: a pixel's value in [0, 1], the same bits as the division.
const UNIT: [f32; 256] = {
    let mut t = [0.0; 256];
    let mut v = 0;
    while v < 256 {
        t[v] = v as f32 / 255.0;
        v += 1;
    }
    t
};

/// The first `channels` planes of an input's stride phases ([`split_phases`]' layout) from
/// `pixels (side, side, channels)` u8 HWC, each value in [0, 1]: the pixels go where
/// [`split_phases`] of their CHW image would put them. The other channels and the padding are
/// left as they are (a session writes them once: the coordinate channels and the zeros).
pub fn pixels_to_phases(phases: &mut [f32], pixels: &[u8], channels: usize, dims: &ConvDims) {
    let (side, s, p, ps) = (
        dims.side,
        dims.stride,
        dims.padding,
        dims.padded_phase_side(),
    );
    let plane = s * s * ps * ps;
    let rows = pixels[..side * side * channels].chunks_exact(side * channels);
    for (y, row) in rows.enumerate() {
        let (py, r) = ((y + p) % s, (y + p) / s);
        for px in 0..s {
            let (x0, q0, n) = dims.phase_columns(px);
            if n == 0 {
                continue;
            }
            for c in 0..channels {
                let at = c * plane + ((py * s + px) * ps + r) * ps + q0;
                let src = row[x0 * channels + c..].iter().step_by(s * channels);
                for (v, &b) in phases[at..at + n].iter_mut().zip(src) {
                    *v = UNIT[usize::from(b)];
                }
            }
        }
    }
}

/// `out (out, ho·wo) = w (out, c·k·k) @ im2col(x (c, side, side)) + bias` from `phases`, the
/// input's stride phases ([`split_phases`]), `w` packed by [`conv2d_weights`]: the patch matrix
/// is read out of the phases (`taps` of [`conv2d_taps`]), in place where the output side allows
/// (into `scratch` of [`conv2d_scratch`] otherwise): each value is the chain of
/// [`gemm`] from its bias over `(in, ki, kj)` in order, padding zeros included.
#[allow(clippy::too_many_arguments)]
pub fn conv2d(
    out: &mut [f32],
    phases: &[f32],
    w: &[f32],
    bias: &[f32],
    taps: &[u32],
    isa: Isa,
    scratch: &mut [f32],
    dims: &ConvDims,
) {
    let os = dims.out_side();
    let (patch, pixels) = (dims.patch(), os * os);
    let phases = &phases[..conv2d_phases(dims)];
    for (row, &b) in out[..dims.out * pixels].chunks_exact_mut(pixels).zip(bias) {
        row.fill(b);
    }
    let (w, mkn) = (Packed::new(w, patch), (dims.out, patch, pixels));
    if in_place(dims) {
        let col = Gathered {
            data: phases,
            taps,
            row_len: os,
            pitch: dims.padded_phase_side(),
        };
        gemm_gathered(isa, out, pixels, w, col, Accum::Add, mkn);
    } else {
        let matrix = &mut scratch[..conv2d_scratch(dims)];
        isa.run(Im2col {
            matrix,
            phases,
            taps,
            dims,
        });
        let col = Strided {
            data: matrix,
            ld: pixels,
        };
        gemm(isa, out, pixels, w, col, Accum::Add, mkn);
    }
}

/// `dst = src` as 8-value block moves and a short tail: the rows here are one output row (4 to
/// a few dozen values), where the `memcpy` call that `copy_from_slice` becomes costs more than
/// the copy.
#[inline(always)]
fn copy_short(dst: &mut [f32], src: &[f32]) {
    let mut d = dst.chunks_exact_mut(8);
    let mut s = src.chunks_exact(8);
    for (a, b) in (&mut d).zip(&mut s) {
        let b: &[f32; 8] = b.try_into().unwrap_or(&[0.0; 8]);
        a.copy_from_slice(b);
    }
    for (a, &b) in d.into_remainder().iter_mut().zip(s.remainder()) {
        *a = b;
    }
}

/// The im2col matrix out of the stride phases: copies only, compiled for the instruction
/// set's vectors.
struct Im2col<'a> {
    matrix: &'a mut [f32],
    phases: &'a [f32],
    taps: &'a [u32],
    dims: &'a ConvDims,
}

impl WithSimd for Im2col<'_> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: Simd>(self, _: S) {
        let Im2col {
            matrix,
            phases,
            taps,
            dims,
        } = self;
        let (os, ps) = (dims.out_side(), dims.padded_phase_side());
        for (row, &tap) in matrix.chunks_exact_mut(os * os).zip(taps) {
            for (oy, run) in row.chunks_exact_mut(os).enumerate() {
                let start = tap as usize + oy * ps;
                copy_short(run, &phases[start..start + os]);
            }
        }
    }
}
