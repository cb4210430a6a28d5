//! 2-D convolution as im2col followed by one matrix product (weights `[out, in, k, k]`).

use super::matmul::{gemm, Accum, Par, Rhs, Strided};
use super::simd::dispatch;

/// Shape of one convolution: input `(channels, side, side)`, square kernel, stride, padding.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvDims {
    pub channels: usize,
    pub side: usize,
    pub out: usize,
    pub kernel: usize,
    pub stride: usize,
    pub padding: usize,
}

impl ConvDims {
    /// Side of the output map (the config guarantees the kernel fits).
    pub fn out_side(&self) -> usize {
        (self.side + 2 * self.padding - self.kernel) / self.stride + 1
    }

    /// Rows of the im2col matrix: one per (channel, kernel row, kernel column).
    fn patch(&self) -> usize {
        self.channels * self.kernel * self.kernel
    }
}

/// Workspace of [`conv2d`]: the im2col matrix `(channels · k · k, out_side²)`, then the
/// zero-padded input `(channels, side + 2p, side + 2p)`.
pub fn conv2d_scratch(dims: &ConvDims) -> usize {
    let width = dims.side + 2 * dims.padding;
    dims.patch() * dims.out_side() * dims.out_side() + dims.channels * width * width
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

/// The input is first copied once into the middle of `padded (c, side + 2p, side + 2p)`, so
/// every row of `col` is then s-strided copies from it, without bounds arithmetic.
#[inline(always)]
fn im2col_body(col: &mut [f32], padded: &mut [f32], x: &[f32], dims: &ConvDims) {
    let (side, k, s, p) = (dims.side, dims.kernel, dims.stride, dims.padding);
    let (os, width) = (dims.out_side(), side + 2 * p);
    let (pixels, plane) = (os * os, width * width);
    let padded = &mut padded[..dims.channels * plane];
    padded.fill(0.0);
    for (dst, src) in padded
        .chunks_exact_mut(plane)
        .zip(x.chunks_exact(side * side))
    {
        for (d, r) in dst[p * width..]
            .chunks_exact_mut(width)
            .zip(src.chunks_exact(side))
        {
            d[p..p + side].copy_from_slice(r);
        }
    }
    let mut rows = col[..dims.patch() * pixels].chunks_exact_mut(pixels);
    for padded_c in padded.chunks_exact(plane) {
        for ki in 0..k {
            for kj in 0..k {
                let Some(row) = rows.next() else { return };
                // output row oy reads padded row oy·s + ki from column kj
                for (oy, r) in row.chunks_exact_mut(os).enumerate() {
                    let start = (oy * s + ki) * width + kj;
                    every_nth(r, &padded_c[start..start + s * (os - 1) + 1], s);
                }
            }
        }
    }
}

dispatch! {
    /// `col (c·k·k, ho·wo)`: each column is the zero-padded input patch under one output pixel;
    /// `padded (c, side + 2p, side + 2p)` is workspace.
    pub fn im2col(col: &mut [f32], padded: &mut [f32], x: &[f32], dims: &ConvDims) => im2col_body;
}

/// `out (out, ho·wo) = w (out, c·k·k) @ im2col(x (c, side, side)) + bias`.
pub fn conv2d(
    out: &mut [f32],
    x: &[f32],
    w: &[f32],
    bias: &[f32],
    par: Par,
    scratch: &mut [f32],
    dims: &ConvDims,
) {
    let os = dims.out_side();
    let (patch, pixels) = (dims.patch(), os * os);
    let (col, padded) = scratch.split_at_mut(patch * pixels);
    im2col(col, padded, x, dims);
    for (row, &b) in out[..dims.out * pixels].chunks_exact_mut(pixels).zip(bias) {
        row.fill(b);
    }
    gemm(
        out,
        pixels,
        Strided { data: w, ld: patch },
        Strided {
            data: col,
            ld: pixels,
        },
        Rhs::Plain,
        1.0,
        Accum::Add,
        par,
        (dims.out, patch, pixels),
    );
}
