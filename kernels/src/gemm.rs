//! The matrix product, in one order: `out[i][j]` is the chain of fused multiply-adds
//! `acc = fma(a[i][p], b[p][j], acc)` for p = 0, 1, ..., k-1, from 0 (or from `out[i][j]` when
//! adding to it). Vectors run across j and blocks across i and j, neither of which reorders a
//! chain, so every instruction set and every block size gives the same bits.
//!
//! faer's product (the `std` one) is faster on large squares but orders its sums by instruction
//! set and block size, runs scalar without `std` and allocates there; the shapes of a generate
//! call are small, and this one serves `std`, `no_std` and every CPU with one answer.

// The register block indexes its constant-size arrays in plain loops (not iterators, not
// `copy_from_slice`): so they unroll and the accumulators stay in registers.
#![allow(clippy::needless_range_loop, clippy::manual_memcpy)]

use pulp::{Simd, WithSimd};

use crate::tail;
use crate::Isa;

/// Whether the product overwrites the output or adds to it (`Replace` never reads it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Accum {
    Replace,
    Add,
}

/// A row-major matrix operand: its data and the distance between the starts of two rows.
#[derive(Debug, Clone, Copy)]
pub struct Strided<'a> {
    pub data: &'a [f32],
    pub ld: usize,
}

/// `b` read out of one buffer at precomputed row offsets: row p of b, column j, is
/// `data[taps[p] + (j / row_len) · pitch + j % row_len]`. A convolution's patch matrix is this
/// over the stride phases of its zero-padded input (an im2col that is never written): column
/// j is output pixel j, `row_len` the output side, `pitch` the phase side, and `taps[p]` where
/// patch value p of output pixel 0 sits.
#[derive(Debug, Clone, Copy)]
pub struct Gathered<'a> {
    pub data: &'a [f32],
    pub taps: &'a [u32],
    pub row_len: usize,
    pub pitch: usize,
}

/// `a` with the rows of each register block interleaved, written once by [`pack_lhs`] (a
/// layer's weights, at load): block `i0` (of [`row_blocks`]) holds
/// `a[i0 + r][p]` at `i0 · k + p · rows + r`, so a block's step reads one run of values where
/// rows a whole row apart would take a pointer each.
#[derive(Debug, Clone, Copy)]
pub struct Packed<'a> {
    data: &'a [f32],
    k: usize,
    from: usize, // the first column read: a product over a k-slice starts further on
}

impl<'a> Packed<'a> {
    /// The packed `(m, k)` matrix in `data` ([`pack_lhs`]'s output). A product reads it with
    /// the m it was packed for: its blocks' row counts are that m's.
    pub fn new(data: &'a [f32], k: usize) -> Self {
        Packed { data, k, from: 0 }
    }
}

/// Rows of the register block (the last blocks of a matrix have the rest: [`row_blocks`]).
pub const MR: usize = 6;

/// Rows of `m` left after its blocks of [`MR`]: the rest, or with a rest of one or two the
/// last full block too (a block of one or two rows has too few chains to keep both
/// multiply-add units busy), split as 4 + 3 or 4 + 4.
fn tail_rows(m: usize) -> usize {
    match m % MR {
        r @ (1 | 2) if m > MR => r + MR,
        r => r,
    }
}

/// The register blocks down `m` rows, as (first row, rows): [`MR`] rows each, then the
/// [`tail_rows`]. Blocks never reorder a chain, so any split gives the same bits; a [`Packed`]
/// matrix and its product split it alike.
pub fn row_blocks(m: usize) -> impl Iterator<Item = (usize, usize)> {
    let (full, tail) = (m - tail_rows(m), tail_rows(m));
    let pieces = match tail {
        7 | 8 => [4, tail - 4],
        _ => [tail, 0],
    };
    let tail = pieces
        .into_iter()
        .filter(|&r| r > 0)
        .scan(full, |i0, rows| {
            *i0 += rows;
            Some((*i0 - rows, rows))
        });
    (0..full).step_by(MR).map(|i0| (i0, MR)).chain(tail)
}

/// `dst (m · k) = a (m, k)` in the layout of [`Packed`]; `dst` must hold `m · k` values and `a`
/// its matrix (checked: a short one panics).
pub fn pack_lhs(dst: &mut [f32], a: Strided<'_>, (m, k): (usize, usize)) {
    assert!(
        dst.len() >= m * k && fits(a.data.len(), m, a.ld, k),
        "pack_lhs: an operand is shorter than its dims"
    );
    for (i0, rows) in row_blocks(m) {
        let block = &mut dst[i0 * k..(i0 + rows) * k];
        for (p, col) in block.chunks_exact_mut(rows).enumerate() {
            for (r, v) in col.iter_mut().enumerate() {
                *v = a.data[(i0 + r) * a.ld + p];
            }
        }
    }
}

/// The values `a[i0 + r][p]` of one block at one p, by r.
pub trait Column {
    fn at(&self, r: usize) -> f32;
}

impl Column for &[f32] {
    #[inline(always)]
    fn at(&self, r: usize) -> f32 {
        self[r]
    }
}

impl<const RB: usize> Column for [f32; RB] {
    #[inline(always)]
    fn at(&self, r: usize) -> f32 {
        self[r]
    }
}

/// An `a` operand: its values `a[i0 + r][p]` for the `RB` rows of one block, p by p.
pub trait Lhs: Copy {
    /// Whether its data holds an `(m, k)` matrix.
    fn holds(&self, m: usize, k: usize) -> bool;
    /// The same matrix from column `p0` on.
    fn skip(self, p0: usize) -> Self;
    /// `a[i0 + r][0..k]` for r < RB, column by column (each indexed by r).
    fn columns<const RB: usize>(&self, i0: usize, k: usize) -> impl Iterator<Item = impl Column>;
}

impl Lhs for Strided<'_> {
    #[inline(always)]
    fn holds(&self, m: usize, k: usize) -> bool {
        fits(self.data.len(), m, self.ld, k)
    }
    #[inline(always)]
    fn skip(self, p0: usize) -> Self {
        Strided {
            data: &self.data[p0.min(self.data.len())..],
            ld: self.ld,
        }
    }
    #[inline(always)]
    fn columns<const RB: usize>(&self, i0: usize, k: usize) -> impl Iterator<Item = impl Column> {
        let mut rows: [&[f32]; RB] = [&[]; RB];
        for (r, row) in rows.iter_mut().enumerate() {
            let start = (i0 + r) * self.ld;
            *row = &self.data[start..start + k];
        }
        (0..k).map(move |p| -> [f32; RB] { core::array::from_fn(|r| rows[r][p]) })
    }
}

impl Lhs for Packed<'_> {
    #[inline(always)]
    fn holds(&self, m: usize, k: usize) -> bool {
        self.from + k <= self.k && self.data.len() >= m * self.k
    }
    #[inline(always)]
    fn skip(self, p0: usize) -> Self {
        Packed {
            from: self.from + p0,
            ..self
        }
    }
    #[inline(always)]
    fn columns<const RB: usize>(&self, i0: usize, k: usize) -> impl Iterator<Item = impl Column> {
        let start = i0 * self.k + self.from * RB;
        self.data[start..start + RB * k].chunks_exact(RB)
    }
}

/// Where row p of a `b` operand starts (its column 0, or the current output row's).
trait Rows {
    fn data(&self) -> &[f32];
    fn start(&self, p: usize) -> usize;
    /// `start(p)` for p < k, in order.
    fn starts(&self, k: usize) -> impl Iterator<Item = usize>;
    /// Row strides equal to `span` from column 0: the rows are consecutive vectors.
    fn packed(&self, span: usize) -> bool;
}

impl Rows for Strided<'_> {
    #[inline(always)]
    fn data(&self) -> &[f32] {
        self.data
    }
    #[inline(always)]
    fn start(&self, p: usize) -> usize {
        p * self.ld
    }
    #[inline(always)]
    fn starts(&self, k: usize) -> impl Iterator<Item = usize> {
        (0..k).map(|p| p * self.ld)
    }
    #[inline(always)]
    fn packed(&self, span: usize) -> bool {
        self.ld == span
    }
}

/// One output row of a [`Gathered`] operand: its taps shifted by the row's `base`.
#[derive(Clone, Copy)]
struct Tapped<'a> {
    data: &'a [f32],
    taps: &'a [u32],
    base: usize,
}

impl Rows for Tapped<'_> {
    #[inline(always)]
    fn data(&self) -> &[f32] {
        self.data
    }
    #[inline(always)]
    fn start(&self, p: usize) -> usize {
        self.taps[p] as usize + self.base
    }
    #[inline(always)]
    fn starts(&self, k: usize) -> impl Iterator<Item = usize> {
        self.taps[..k].iter().map(|&t| t as usize + self.base)
    }
    #[inline(always)]
    fn packed(&self, _: usize) -> bool {
        false
    }
}

/// The longest k-slice: 256 rows of a 16-column panel are 16 KiB, half an L1 data cache.
const KC: usize = 256;
/// Floats of the copy of one slice of a column panel (on the stack: 16 KiB).
const PACK: usize = 4096;
/// The copy for a product whose k-slice fits 1024 floats of panel (k <= 64 on AVX2): the
/// buffer is zeroed on every call, so a short k takes the short one.
const SMALL_PACK: usize = 1024;
/// Vectors of a register block across the columns: MR · NR accumulators, NR loads of `b` and
/// one broadcast of `a` fit the 16 registers of AVX2 (the 6 x 16 block of BLIS's kernels).
const NR: usize = 2;

/// A slice of `len` values holds a `(rows, cols)` matrix whose rows start `ld` apart.
fn fits(len: usize, rows: usize, ld: usize, cols: usize) -> bool {
    rows == 0 || cols == 0 || len >= (rows - 1) * ld + cols
}

/// `out (m, n) [Accum] a (m, k) @ b (k, n)`, all row-major with their row strides (`ld_out` for
/// `out`). Each slice must hold its matrix, `(rows - 1) · ld + cols` values at least (checked:
/// a short one panics, so callers size them from the same dims).
pub fn gemm<A: Lhs>(
    isa: Isa,
    out: &mut [f32],
    ld_out: usize,
    a: A,
    b: Strided<'_>,
    accum: Accum,
    (m, k, n): (usize, usize, usize),
) {
    if m == 0 || n == 0 {
        return;
    }
    assert!(
        fits(out.len(), m, ld_out, n) && a.holds(m, k) && fits(b.data.len(), k, b.ld, n),
        "gemm: an operand is shorter than its dims"
    );
    isa.run(Product {
        out,
        ld_out,
        a,
        b,
        accum,
        mkn: (m, k, n),
    })
}

/// `out (m, n) [Accum] a (m, k) @ b (k, n)` with `b` [`Gathered`]: the same chains as
/// [`gemm`] of the matrix `b` stands for, so the same bits. `n` is a whole number of rows of
/// `b.row_len` columns; each slice must hold its matrix (checked: a short one panics).
pub fn gemm_gathered<A: Lhs>(
    isa: Isa,
    out: &mut [f32],
    ld_out: usize,
    a: A,
    b: Gathered<'_>,
    accum: Accum,
    (m, k, n): (usize, usize, usize),
) {
    if m == 0 || n == 0 {
        return;
    }
    let rows = n / b.row_len.max(1);
    let reach = b.taps[..k].iter().map(|&t| t as usize).max().unwrap_or(0);
    assert!(
        b.row_len > 0
            && n == rows * b.row_len
            && fits(out.len(), m, ld_out, n)
            && a.holds(m, k)
            && (k == 0 || b.data.len() >= reach + (rows - 1) * b.pitch + b.row_len),
        "gemm_gathered: an operand is shorter than its dims"
    );
    isa.run(Product {
        out,
        ld_out,
        a,
        b,
        accum,
        mkn: (m, k, n),
    })
}

/// One product's operands, `a` [`Strided`] or [`Packed`], `b` [`Strided`] or [`Gathered`].
struct Product<'a, A, B> {
    out: &'a mut [f32],
    ld_out: usize,
    a: A,
    b: B,
    accum: Accum,
    mkn: (usize, usize, usize),
}

impl<A: Lhs> WithSimd for Product<'_, A, Strided<'_>> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: Simd>(self, s: S) {
        // b's panels are read by more than one row block: copied contiguous first
        let panel = self.mkn.1.min(KC) * NR * S::F32_LANES;
        if self.mkn.0 <= MR {
            self.slices(s, None);
        } else if panel <= SMALL_PACK {
            self.slices(s, Some(&mut [0.0f32; SMALL_PACK]));
        } else {
            self.slices(s, Some(&mut [0.0f32; PACK]));
        }
    }
}

impl<A: Lhs> Product<'_, A, Strided<'_>> {
    /// k in slices: a slice of a column panel of b stays in L1 across the row blocks. Each
    /// slice adds to what the one before stored (an f32 stored and reloaded is exact), so
    /// every chain keeps its order.
    #[inline(always)]
    fn slices<S: Simd>(self, s: S, mut pack: Option<&mut [f32]>) {
        let (m, k, n) = self.mkn;
        let Product { out, ld_out, .. } = self;
        let room = pack.as_deref().map_or(PACK, <[f32]>::len);
        let kc_max = KC.min(room / (NR * S::F32_LANES));
        let mut p0 = 0;
        loop {
            let kc = kc_max.min(k - p0);
            let op = Operands {
                ld_out,
                a: self.a.skip(p0),
                b: Strided {
                    data: &self.b.data[(p0 * self.b.ld).min(self.b.data.len())..],
                    ld: self.b.ld,
                },
                accum: if p0 == 0 { self.accum } else { Accum::Add },
                mkn: (m, kc, n),
            };
            op.columns(s, out, pack.as_deref_mut());
            p0 += kc;
            if p0 >= k {
                break;
            }
        }
    }
}

impl<A: Lhs> WithSimd for Product<'_, A, Gathered<'_>> {
    type Output = ();

    /// Output row by output row of `b`: its rows of taps are contiguous runs, read in place
    /// (no copy: each run is a few cache lines, and the runs of one panel fit L1).
    #[inline(always)]
    fn with_simd<S: Simd>(self, s: S) {
        let (m, k, n) = self.mkn;
        let g = self.b;
        for (r, j0) in (0..n).step_by(g.row_len).enumerate() {
            let op = Operands {
                ld_out: self.ld_out,
                a: self.a,
                b: Tapped {
                    data: g.data,
                    taps: &g.taps[..k],
                    base: r * g.pitch,
                },
                accum: self.accum,
                mkn: (m, k, g.row_len),
            };
            op.columns(s, &mut self.out[j0..], None);
        }
    }
}

/// How a block's columns meet its vectors: `C` whole vectors; one vector whose last `width`
/// lanes alone are stored; one vector zero-padded from `width` < lanes columns.
const WHOLE: u8 = 0;
const OVERLAP: u8 = 1;
const PADDED: u8 = 2;

/// What every block of one product reads.
struct Operands<A, B> {
    ld_out: usize,
    a: A,
    b: B,
    accum: Accum,
    mkn: (usize, usize, usize),
}

impl<A: Lhs, B: Rows> Operands<A, B> {
    /// Every column panel: NR vectors (from a contiguous copy in `pack`, when given), then
    /// single vectors, then the last columns: the vector that ends at n (its first lanes
    /// recompute columns already done, the same chains, and are not stored), or below one
    /// vector's width, a zero-padded copy.
    #[inline(always)]
    fn columns<S: Simd>(&self, s: S, out: &mut [f32], mut pack: Option<&mut [f32]>) {
        let (m, n, lanes) = (self.mkn.0, self.mkn.2, S::F32_LANES);
        let mut j = 0;
        // One or two rows (a layer on one vector): the chains run side by side only across
        // columns, and NR vectors of one row would wait on the multiply-add's latency. Eight
        // chains keep both units busy; the same chains, so the same bits.
        if m == 1 {
            while j + 8 * lanes <= n {
                self.block::<S, 1, 8, WHOLE, _>(s, out, 0, (j, &self.b, j), 8 * lanes);
                j += 8 * lanes;
            }
        } else if m == 2 {
            while j + 4 * lanes <= n {
                self.block::<S, 2, 4, WHOLE, _>(s, out, 0, (j, &self.b, j), 4 * lanes);
                j += 4 * lanes;
            }
        }
        while j + NR * lanes <= n {
            match pack.as_deref_mut() {
                Some(buf) => {
                    let packed = self.pack(buf, j, NR * lanes);
                    self.panel::<S, NR, WHOLE, _>(s, out, (j, &packed, 0), NR * lanes);
                }
                None => self.panel::<S, NR, WHOLE, _>(s, out, (j, &self.b, j), NR * lanes),
            }
            j += NR * lanes;
        }
        while j + lanes <= n {
            self.panel::<S, 1, WHOLE, _>(s, out, (j, &self.b, j), lanes);
            j += lanes;
        }
        if j < n && n >= lanes {
            let j0 = n - lanes;
            self.panel::<S, 1, OVERLAP, _>(s, out, (j0, &self.b, j0), n - j);
        } else if j < n {
            self.panel::<S, 1, PADDED, _>(s, out, (0, &self.b, 0), n);
        }
    }

    /// The slice's rows of b's columns `j0 .. j0 + span`, copied contiguous into `buf`: the
    /// rows of a wide b are a page apart, and the same cache set would hold them all.
    #[inline(always)]
    fn pack<'b>(&self, buf: &'b mut [f32], j0: usize, span: usize) -> Strided<'b> {
        let k = self.mkn.1;
        let data = self.b.data();
        for (p, dst) in buf[..k * span].chunks_exact_mut(span).enumerate() {
            let start = self.b.start(p) + j0;
            dst.copy_from_slice(&data[start..start + span]);
        }
        Strided {
            data: &buf[..k * span],
            ld: span,
        }
    }

    /// The columns of one panel (see the modes above) from `j0` of `out` and `bj0` of `b`,
    /// every row block.
    #[inline(always)]
    fn panel<S: Simd, const C: usize, const MODE: u8, R: Rows>(
        &self,
        s: S,
        out: &mut [f32],
        cols: (usize, &R, usize),
        width: usize,
    ) {
        // the loop over full blocks, then the tail: one block of each size, so each is
        // compiled once, its accumulators in registers (as `row_blocks` splits the rows)
        let m = self.mkn.0;
        let full = m - tail_rows(m);
        let mut i = 0;
        while i < full {
            self.block::<S, MR, C, MODE, R>(s, out, i, cols, width);
            i += MR;
        }
        match m - full {
            8 => {
                self.block::<S, 4, C, MODE, R>(s, out, i, cols, width);
                self.block::<S, 4, C, MODE, R>(s, out, i + 4, cols, width);
            }
            7 => {
                self.block::<S, 4, C, MODE, R>(s, out, i, cols, width);
                self.block::<S, 3, C, MODE, R>(s, out, i + 4, cols, width);
            }
            5 => self.block::<S, 5, C, MODE, R>(s, out, i, cols, width),
            4 => self.block::<S, 4, C, MODE, R>(s, out, i, cols, width),
            3 => self.block::<S, 3, C, MODE, R>(s, out, i, cols, width),
            2 => self.block::<S, 2, C, MODE, R>(s, out, i, cols, width),
            1 => self.block::<S, 1, C, MODE, R>(s, out, i, cols, width),
            _ => {}
        }
    }

    /// The block of `RB` rows from `i0` and the panel's columns from `j0`. Plain indexing over
    /// constant bounds, so that the accumulators stay in registers.
    #[inline(always)]
    fn block<S: Simd, const RB: usize, const C: usize, const MODE: u8, R: Rows>(
        &self,
        s: S,
        out: &mut [f32],
        i0: usize,
        (j0, b, bj0): (usize, &R, usize),
        width: usize,
    ) {
        let (k, ld_out, lanes) = (self.mkn.1, self.ld_out, S::F32_LANES);
        // the columns read: whole vectors, or the padded ones
        let span = if MODE == PADDED { width } else { C * lanes };
        let zero = s.splat_f32s(0.0);
        let mut acc = [[zero; C]; RB];
        if self.accum == Accum::Add {
            for (r, acc_r) in acc.iter_mut().enumerate() {
                let start = (i0 + r) * ld_out + j0;
                *acc_r = load::<S, C, MODE>(s, &out[start..start + span]);
            }
        }
        let a_columns = self.a.columns::<RB>(i0, k);
        let data = b.data();
        if MODE == WHOLE && bj0 == 0 && b.packed(span) {
            // a packed panel: its rows are consecutive vectors, read without index checks
            let (rows, _) = S::as_simd_f32s(&data[..k * span]);
            for (bv, a_p) in rows.chunks_exact(C).zip(a_columns) {
                for r in 0..RB {
                    let av = s.splat_f32s(a_p.at(r));
                    for c in 0..C {
                        acc[r][c] = s.mul_add_f32s(av, bv[c], acc[r][c]);
                    }
                }
            }
        } else {
            for (start, a_p) in b.starts(k).zip(a_columns) {
                let start = start + bj0;
                let bv = load::<S, C, MODE>(s, &data[start..start + span]);
                for r in 0..RB {
                    let av = s.splat_f32s(a_p.at(r));
                    for c in 0..C {
                        acc[r][c] = s.mul_add_f32s(av, bv[c], acc[r][c]);
                    }
                }
            }
        }
        for (r, acc_r) in acc.iter().enumerate() {
            let start = (i0 + r) * ld_out + j0;
            let row = &mut out[start..start + span];
            match MODE {
                WHOLE => {
                    let (vecs, _) = S::as_mut_simd_f32s(row);
                    for c in 0..C {
                        vecs[c] = acc_r[c];
                    }
                }
                OVERLAP => tail::store(s, &mut row[lanes - width..], acc_r[0], lanes - width),
                _ => tail::store(s, row, acc_r[0], 0),
            }
        }
    }
}

/// The first `C` vectors of `row`, or (`PADDED`) `row` zero-padded into one.
#[inline(always)]
fn load<S: Simd, const C: usize, const MODE: u8>(s: S, row: &[f32]) -> [S::f32s; C] {
    let mut v = [s.splat_f32s(0.0); C];
    if MODE == PADDED {
        v[0] = tail::load(s, row);
    } else {
        let (whole, _) = S::as_simd_f32s(row);
        for c in 0..C {
            v[c] = whole[c];
        }
    }
    v
}

#[cfg(test)]
mod tests {
    use super::{row_blocks, MR};

    #[test]
    fn row_blocks_cover_the_rows_in_order_with_no_block_under_three_after_a_full_one() {
        for m in 0..40 {
            let mut next = 0;
            for (i0, rows) in row_blocks(m) {
                assert_eq!(i0, next, "m = {m}");
                assert!((1..=MR).contains(&rows), "m = {m}: {rows} rows");
                assert!(m < MR || rows >= 3, "m = {m}: a block of {rows}");
                next += rows;
            }
            assert_eq!(next, m, "m = {m}");
        }
        let split = |m| {
            let mut rows = [0; 8];
            row_blocks(m).zip(&mut rows).for_each(|((_, r), v)| *v = r);
            rows
        };
        assert_eq!(split(32), [6, 6, 6, 6, 4, 4, 0, 0]);
        assert_eq!(split(16), [6, 6, 4, 0, 0, 0, 0, 0]);
        assert_eq!(split(13), [6, 4, 3, 0, 0, 0, 0, 0]);
    }
}
