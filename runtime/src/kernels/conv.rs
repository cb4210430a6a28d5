//! 2-D convolution as one matrix product over the patch matrix of im2col, read in place
//! (weights `[out, in, k, k]`, packed at load by [`conv2d_weights`]).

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

fn phases_len(dims: &ConvDims) -> usize {
    let (s, ps) = (dims.stride, dims.padded_phase_side());
    dims.channels * s * s * ps * ps
}

/// Workspace of [`conv2d`]: the zero-padded input split into its stride phases
/// `(channels, stride, stride, ps, ps)`, then, for output sides that are not a multiple of 16,
/// the im2col matrix `(channels · k · k, out_side²)`.
pub fn conv2d_scratch(dims: &ConvDims) -> usize {
    let col = if in_place(dims) {
        0
    } else {
        dims.patch() * dims.out_side() * dims.out_side()
    };
    phases_len(dims) + col
}

/// Where each patch value of output pixel (0, 0) sits in the phases of [`conv2d_scratch`], in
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

/// `dst[j] = src[S·j]` for as many j as `src` holds; `S` a constant, so the loads vectorise.
#[inline(always)]
fn strided_copy<const S: usize>(dst: &mut [f32], src: &[f32]) {
    let full = dst.len().min(src.len() / S);
    for (v, c) in dst[..full].iter_mut().zip(src.chunks_exact(S)) {
        *v = c[0];
    }
    // the last value may sit in the final, shorter group
    if let (Some(v), Some(&x)) = (dst.get_mut(full), src.get(full * S)) {
        *v = x;
    }
}

/// `dst[j] = src[s·j]`, the stride a constant where convolutions use it.
#[inline(always)]
fn every_nth(dst: &mut [f32], src: &[f32], s: usize) {
    match s {
        1 => strided_copy::<1>(dst, src),
        2 => strided_copy::<2>(dst, src),
        _ => {
            for (v, &x) in dst.iter_mut().zip(src.iter().step_by(s)) {
                *v = x;
            }
        }
    }
}

/// `phases (c, s, s, ps, ps)`: phase `(py, px)` of channel `ci` holds the zero-padded input at
/// rows `py + s·r`, columns `px + s·q`. Each input value is read once here; every im2col row
/// is then a contiguous copy out of one phase.
#[inline(always)]
fn split_phases(phases: &mut [f32], x: &[f32], dims: &ConvDims) {
    let (side, s, p, ps) = (
        dims.side,
        dims.stride,
        dims.padding,
        dims.padded_phase_side(),
    );
    let phases = &mut phases[..dims.channels * s * s * ps * ps];
    phases.fill(0.0);
    for (planes, src) in phases
        .chunks_exact_mut(s * s * ps * ps)
        .zip(x.chunks_exact(side * side))
    {
        for (y, row) in src.chunks_exact(side).enumerate() {
            let (py, r) = ((y + p) % s, (y + p) / s);
            for px in 0..s {
                // the input columns of phase px: x0, x0 + s, ... at q0, q0 + 1, ...
                let x0 = (px + s - p % s) % s;
                if x0 >= side {
                    continue;
                }
                let q0 = (x0 + p) / s;
                let dst = &mut planes[((py * s + px) * ps + r) * ps + q0..];
                every_nth(&mut dst[..(side - x0).div_ceil(s)], &row[x0..], s);
            }
        }
    }
}

/// `out (out, ho·wo) = w (out, c·k·k) @ im2col(x (c, side, side)) + bias`, `w` packed by
/// [`conv2d_weights`], the patch matrix read out of the input's stride phases (`taps` of
/// [`conv2d_taps`]), in place where the output side allows: each value is the chain of
/// [`gemm`] from its bias over `(in, ki, kj)` in order, padding zeros included.
#[allow(clippy::too_many_arguments)]
pub fn conv2d(
    out: &mut [f32],
    x: &[f32],
    w: &[f32],
    bias: &[f32],
    taps: &[u32],
    isa: Isa,
    scratch: &mut [f32],
    dims: &ConvDims,
) {
    let os = dims.out_side();
    let (patch, pixels) = (dims.patch(), os * os);
    let (phases, matrix) = scratch[..conv2d_scratch(dims)].split_at_mut(phases_len(dims));
    isa.run(Im2col {
        phases,
        matrix,
        x,
        taps,
        dims,
    });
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

/// The stride phases of `x`, then (for a layer not [`in_place`]) the im2col matrix out of
/// them: copies only, compiled for the instruction set's vectors.
struct Im2col<'a> {
    phases: &'a mut [f32],
    matrix: &'a mut [f32],
    x: &'a [f32],
    taps: &'a [u32],
    dims: &'a ConvDims,
}

impl WithSimd for Im2col<'_> {
    type Output = ();
    #[inline(always)]
    fn with_simd<S: Simd>(self, _: S) {
        let Im2col {
            phases,
            matrix,
            x,
            taps,
            dims,
        } = self;
        split_phases(phases, x, dims);
        if in_place(dims) {
            return;
        }
        let (os, ps) = (dims.out_side(), dims.padded_phase_side());
        for (row, &tap) in matrix.chunks_exact_mut(os * os).zip(taps) {
            for (oy, run) in row.chunks_exact_mut(os).enumerate() {
                let start = tap as usize + oy * ps;
                copy_short(run, &phases[start..start + os]);
            }
        }
    }
}
