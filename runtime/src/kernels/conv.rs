//! 2-D convolution as im2col followed by one matrix product (weights `[out, in, k, k]`).

use super::matmul::{gemm, Accum, Par, Rhs, Strided};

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

/// Workspace of [`conv2d`]: the im2col matrix `(channels · k · k, out_side²)`.
pub fn conv2d_scratch(dims: &ConvDims) -> usize {
    dims.patch() * dims.out_side() * dims.out_side()
}

/// `col (c·k·k, ho·wo)`: each column is the zero-padded input patch under one output pixel.
fn im2col(col: &mut [f32], x: &[f32], dims: &ConvDims) {
    let (side, k, s, p) = (dims.side, dims.kernel, dims.stride, dims.padding);
    let os = dims.out_side();
    let mut rows = col[..dims.patch() * os * os].chunks_exact_mut(os * os);
    for c in 0..dims.channels {
        let plane = &x[c * side * side..(c + 1) * side * side];
        for ki in 0..k {
            for kj in 0..k {
                let Some(row) = rows.next() else { return };
                for (oy, r) in row.chunks_exact_mut(os).enumerate() {
                    // Padded coordinates: the input pixel is at (y - p, x - p) when in range.
                    let y = (oy * s + ki).wrapping_sub(p);
                    for (ox, v) in r.iter_mut().enumerate() {
                        let xx = (ox * s + kj).wrapping_sub(p);
                        *v = if y < side && xx < side {
                            plane[y * side + xx]
                        } else {
                            0.0
                        };
                    }
                }
            }
        }
    }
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
    let col = &mut scratch[..patch * pixels];
    im2col(col, x, dims);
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
