//! 2-D convolution as im2col followed by one matrix product (weights `[out, in, k, k]`).

use super::gemm::{gemm, Accum, Strided};
use super::Isa;
use mmvae_kernels::{Simd, WithSimd};

pub use mmvae_kernels::conv::ConvDims;

/// Side of one stride phase of the zero-padded input (`ConvDims::padded_phase_side`).
fn phase_side(dims: &ConvDims) -> usize {
    dims.padded_phase_side()
}

/// Workspace of [`conv2d`]: the im2col matrix `(channels · k · k, out_side²)`, then the
/// zero-padded input split into its stride phases `(channels, stride, stride, ps, ps)`.
pub fn conv2d_scratch(dims: &ConvDims) -> usize {
    let (s, ps) = (dims.stride, phase_side(dims));
    dims.patch() * dims.out_side() * dims.out_side() + dims.channels * s * s * ps * ps
}

/// `dst = src` as 16-value block moves and a short tail: im2col rows are 4-32 values, where the
/// `memcpy` call that `copy_from_slice` becomes costs more than the copy.
#[inline(always)]
fn copy_row(dst: &mut [f32], src: &[f32]) {
    let mut d = dst.chunks_exact_mut(16);
    let mut s = src.chunks_exact(16);
    for (a, b) in (&mut d).zip(&mut s) {
        let b: &[f32; 16] = b.try_into().unwrap_or(&[0.0; 16]);
        a.copy_from_slice(b);
    }
    for (a, &b) in d.into_remainder().iter_mut().zip(s.remainder()) {
        *a = b;
    }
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
    let (side, s, p, ps) = (dims.side, dims.stride, dims.padding, phase_side(dims));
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

#[inline(always)]
fn im2col_body(col: &mut [f32], phases: &mut [f32], x: &[f32], dims: &ConvDims) {
    let (k, s, os, ps) = (dims.kernel, dims.stride, dims.out_side(), phase_side(dims));
    split_phases(phases, x, dims);
    let pixels = os * os;
    let mut rows = col[..dims.patch() * pixels].chunks_exact_mut(pixels);
    for planes in phases.chunks_exact(s * s * ps * ps).take(dims.channels) {
        for ki in 0..k {
            for kj in 0..k {
                let Some(row) = rows.next() else { return };
                // output (oy, ox) reads padded (oy·s + ki, ox·s + kj): phase (ki % s, kj % s),
                // at (oy + ki / s, ox + kj / s), so each output row is one contiguous run
                let plane = &planes[((ki % s) * s + kj % s) * ps * ps..][..ps * ps];
                for (oy, r) in row.chunks_exact_mut(os).enumerate() {
                    let start = (oy + ki / s) * ps + kj / s;
                    copy_row(r, &plane[start..start + os]);
                }
            }
        }
    }
}

/// `col (c·k·k, ho·wo)`: each column is the zero-padded input patch under one output pixel;
/// `phases (c, s, s, ps, ps)` is workspace (see `conv2d_scratch`). Copies only, compiled for the
/// instruction set's vectors.
pub fn im2col(isa: Isa, col: &mut [f32], phases: &mut [f32], x: &[f32], dims: &ConvDims) {
    struct K<'a>(&'a mut [f32], &'a mut [f32], &'a [f32], &'a ConvDims);
    impl WithSimd for K<'_> {
        type Output = ();
        #[inline(always)]
        fn with_simd<S: Simd>(self, _: S) {
            im2col_body(self.0, self.1, self.2, self.3)
        }
    }
    isa.run(K(col, phases, x, dims))
}

/// `out (out, ho·wo) = w (out, c·k·k) @ im2col(x (c, side, side)) + bias`.
pub fn conv2d(
    out: &mut [f32],
    x: &[f32],
    w: &[f32],
    bias: &[f32],
    isa: Isa,
    scratch: &mut [f32],
    dims: &ConvDims,
) {
    let os = dims.out_side();
    let (patch, pixels) = (dims.patch(), os * os);
    let (col, phases) = scratch.split_at_mut(patch * pixels);
    im2col(isa, col, phases, x, dims);
    for (row, &b) in out[..dims.out * pixels].chunks_exact_mut(pixels).zip(bias) {
        row.fill(b);
    }
    let w = Strided { data: w, ld: patch };
    let col = Strided {
        data: col,
        ld: pixels,
    };
    gemm(
        isa,
        out,
        pixels,
        w,
        col,
        Accum::Add,
        (dims.out, patch, pixels),
    );
}
