//! Matrix products: `gemm` over row-major (strided) views, and `linear` (torch's `nn.Linear`).
//!
//! With the `std` feature the product is faer's (SIMD, no allocation once its per-thread packing
//! buffer exists). Without `std`, faer runs scalar code and allocates on every call, so a plain
//! loop of our own is used instead; the two builds agree to rounding, not bit for bit.

/// How many threads a product may use; the runtime always passes `Par::Seq`.
pub use faer::Par;

/// Whether the product overwrites the output or adds to it (`Replace` never reads it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Accum {
    Replace,
    Add,
}

/// How the right-hand operand is stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rhs {
    /// `(k, n)` row-major, rows `ld` apart.
    Plain,
    /// `(n, k)` row-major, rows `ld` apart, used transposed (a weight matrix `[out, in]`).
    Transposed,
}

/// A row-major operand: its data and the distance between the starts of two rows.
#[derive(Debug, Clone, Copy)]
pub struct Strided<'a> {
    pub data: &'a [f32],
    pub ld: usize,
}

/// `out (m, n) [Accum] alpha · lhs (m, k) @ rhs`, rhs `(k, n)` or `(n, k)ᵀ` as `layout` says.
///
/// Every slice must hold its strided matrix: `(rows - 1) · ld + cols` values at least.
#[allow(clippy::too_many_arguments)]
pub fn gemm(
    out: &mut [f32],
    ld_out: usize,
    lhs: Strided<'_>,
    rhs: Strided<'_>,
    layout: Rhs,
    alpha: f32,
    accum: Accum,
    par: Par,
    (m, k, n): (usize, usize, usize),
) {
    #[cfg(feature = "std")]
    faer_gemm(out, ld_out, lhs, rhs, layout, alpha, accum, par, (m, k, n));
    #[cfg(not(feature = "std"))]
    {
        let _ = par;
        loop_gemm(out, ld_out, lhs, rhs, layout, alpha, accum, (m, k, n));
    }
}

#[cfg(feature = "std")]
#[allow(clippy::too_many_arguments)]
fn faer_gemm(
    out: &mut [f32],
    ld_out: usize,
    lhs: Strided<'_>,
    rhs: Strided<'_>,
    layout: Rhs,
    alpha: f32,
    accum: Accum,
    par: Par,
    (m, k, n): (usize, usize, usize),
) {
    use faer::{MatMut, MatRef};
    // faer 0.24.4's `from_row_major_slice_with_stride_mut` builds a column-major view (row
    // stride 1, column stride `row_stride`), which writes out of place and out of bounds; the
    // transpose of the column-major view is the row-major one.
    let dst = MatMut::from_column_major_slice_with_stride_mut(out, n, m, ld_out).transpose_mut();
    let a = MatRef::from_row_major_slice_with_stride(lhs.data, m, k, lhs.ld);
    let b = match layout {
        Rhs::Plain => MatRef::from_row_major_slice_with_stride(rhs.data, k, n, rhs.ld),
        Rhs::Transposed => {
            MatRef::from_row_major_slice_with_stride(rhs.data, n, k, rhs.ld).transpose()
        }
    };
    let beta = match accum {
        Accum::Replace => faer::Accum::Replace,
        Accum::Add => faer::Accum::Add,
    };
    faer::linalg::matmul::matmul(dst, beta, a, b, alpha, par);
}

/// The portable product: one output row at a time, inner loops over contiguous memory.
#[cfg_attr(feature = "std", allow(dead_code))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn loop_gemm(
    out: &mut [f32],
    ld_out: usize,
    lhs: Strided<'_>,
    rhs: Strided<'_>,
    layout: Rhs,
    alpha: f32,
    accum: Accum,
    (m, k, n): (usize, usize, usize),
) {
    for i in 0..m {
        let a = &lhs.data[i * lhs.ld..i * lhs.ld + k];
        let o = &mut out[i * ld_out..i * ld_out + n];
        if accum == Accum::Replace {
            o.fill(0.0);
        }
        match layout {
            Rhs::Plain => {
                for (p, &ap) in a.iter().enumerate() {
                    let s = alpha * ap;
                    let b = &rhs.data[p * rhs.ld..p * rhs.ld + n];
                    for (oj, &bj) in o.iter_mut().zip(b) {
                        *oj += s * bj;
                    }
                }
            }
            Rhs::Transposed => {
                for (j, oj) in o.iter_mut().enumerate() {
                    let b = &rhs.data[j * rhs.ld..j * rhs.ld + k];
                    let dot: f32 = a.iter().zip(b).map(|(x, y)| x * y).sum();
                    *oj += alpha * dot;
                }
            }
        }
    }
}

/// `out (m, n) = x (m, k) @ w (n, k)ᵀ + bias (n,)`: torch's `nn.Linear` applied to m rows.
#[allow(clippy::too_many_arguments)]
pub fn linear(
    out: &mut [f32],
    x: &[f32],
    w: &[f32],
    bias: &[f32],
    par: Par,
    m: usize,
    k: usize,
    n: usize,
) {
    for row in out[..m * n].chunks_exact_mut(n) {
        row.copy_from_slice(&bias[..n]);
    }
    x_wt(out, x, w, Accum::Add, par, (m, k, n));
}

/// `out (m, n) = x (m, k) @ w (n, k)ᵀ`: [`linear`] without the bias, for a caller that adds it
/// in its next pass over `out`.
pub fn product(out: &mut [f32], x: &[f32], w: &[f32], par: Par, m: usize, k: usize, n: usize) {
    x_wt(out, x, w, Accum::Replace, par, (m, k, n));
}

/// `out (m, n) (=|+=) x (m, k) @ w (n, k)ᵀ` over dense row-major operands.
fn x_wt(out: &mut [f32], x: &[f32], w: &[f32], acc: Accum, par: Par, mkn: (usize, usize, usize)) {
    let (_, k, n) = mkn;
    let (lhs, rhs) = (Strided { data: x, ld: k }, Strided { data: w, ld: k });
    gemm(out, n, lhs, rhs, Rhs::Transposed, 1.0, acc, par, mkn);
}
