//! Convolution and transposed convolution layers (bias and activation included) as single ops:
//! per sample, an im2col / col2im unfold into one scratch buffer around one matrix product
//! (the columns laid out (channels * k * k, cells), so every unfold run is an output row long,
//! and a strided layer's image split into polyphase components, so every run is contiguous),
//! forward and back, so neither the unfolded columns nor the pre-activation map ever become
//! tensors (the columns of the last decoder layer are 4x its output).
//!
//! candle's own CPU backward of `conv2d` runs a direct loop of short dot products; profiled on
//! `cpu-small`, that was about 60 % of a training step. The two unfolds are each other's
//! adjoints, so each is the other's backward.

use std::mem::MaybeUninit;

use candle_core::{CpuStorage, CustomOp3, Layout, Result, Shape, Tensor, WithDType};
use mmvae_kernels::gemm::Accum;

use super::{
    dtype_dispatch, float_dispatch, input, layer_grads, matmul, matmul_fresh, wide, with_bias,
    written, zeroed, Activation, Bias, Form, Real,
};
use mmvae_kernels::{Simd, WithSimd};

/// Column entries inside one run that read no pixel: `count` stretches of `len` values,
/// `every` apart, from `first` (`Unfold::for_each_run`).
#[derive(Debug, Clone, Copy)]
struct Junk {
    first: usize,
    len: usize,
    count: usize,
    every: usize,
}

impl Junk {
    const NONE: Junk = Junk {
        first: 0,
        len: 0,
        count: 0,
        every: 0,
    };

    #[inline(always)]
    fn each(self, mut f: impl FnMut(usize, usize)) {
        if self.len > 0 {
            (0..self.count).for_each(|i| f(self.first + i * self.every, self.len));
        }
    }
}

/// The geometry shared by a convolution from a `size` x `size` map with `channels` channels
/// down to `out` x `out` cells, and by its adjoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Unfold {
    pub channels: usize,
    pub size: usize,
    pub kernel: usize,
    pub stride: usize,
    pub padding: usize,
    pub out: usize,
}

impl Unfold {
    /// Values of one column (one output cell's receptive field).
    pub fn patch(&self) -> usize {
        self.channels * self.kernel * self.kernel
    }

    fn cells(&self) -> usize {
        self.out * self.out
    }

    fn plane(&self) -> usize {
        self.channels * self.size * self.size
    }

    /// Side of one polyphase component of the image (its pixels `stride` apart).
    fn phase_side(&self) -> usize {
        self.size.div_ceil(self.stride)
    }

    /// Scratch values that `im2col` and `col2im` need: the image as `stride` x `stride`
    /// polyphase components (none at stride 1, where the image itself serves; the layout is
    /// `for_each_run`'s).
    pub fn scratch(&self) -> usize {
        match self.stride {
            1 => 0,
            s => s * s * self.channels * self.phase_side().pow(2),
        }
    }

    /// The output cells o with 0 <= o * stride + tap - padding < size: one axis of the cells
    /// whose tap `tap` reads the image, not the padding.
    fn inside(&self, tap: usize) -> (usize, usize) {
        let (s, p, n, o) = (self.stride, self.padding, self.size, self.out);
        let first = p.saturating_sub(tap).div_ceil(s).min(o);
        let end = if n + p > tap {
            ((n + p - tap - 1) / s + 1).min(o)
        } else {
            0
        };
        (first, end.max(first))
    }

    /// Calls `f(column run, source start, length, junk)` for every run of the columns (one
    /// channel and tap, its output rows as one run where their sources lie as far apart as
    /// the rows, else one run a row) over pixels inside the image, which are contiguous in the
    /// polyphase layout (in the image itself at stride 1), and `gap(column run, length)` for
    /// the taps that land in the padding outside the runs: the one map both directions share.
    /// A run over several rows also spans the padding taps between them, its `junk`, which
    /// read neighbouring pixels; the callers zero those entries. Each channel and tap takes one
    /// index computation; its rows follow by a fixed stride.
    #[inline(always)]
    fn for_each_run(
        &self,
        mut f: impl FnMut(usize, usize, usize, Junk),
        mut gap: impl FnMut(usize, usize),
    ) {
        let (k, s, p, n, o) = (self.kernel, self.stride, self.padding, self.size, self.out);
        // Consecutive output rows read source rows this far apart.
        let row_stride = if s == 1 { n } else { self.phase_side() };
        // Per tap: the cells inside the image, and where the first one's pixel lies (its
        // phase and its place in the phase row at stride > 1; its coordinate at stride 1).
        let taps: Vec<((usize, usize), (usize, usize))> = (0..k)
            .map(|t| {
                let (first, end) = self.inside(t);
                let at = (first * s + t).saturating_sub(p);
                ((first, end), (at % s, at / s))
            })
            .collect();
        let m = self.phase_side();
        for c in 0..self.channels {
            for (ky, &((oy0, oy1), (py, jy))) in taps.iter().enumerate() {
                for (kx, &((ox0, ox1), (px, jx))) in taps.iter().enumerate() {
                    let row = ((c * k + ky) * k + kx) * self.cells();
                    gap(row, oy0 * o);
                    gap(row + oy1 * o, (o - oy1) * o);
                    if oy1 == oy0 || ox1 == ox0 {
                        gap(row + oy0 * o, (oy1 - oy0) * o);
                        continue;
                    }
                    // The first cell's pixel (c, y, x): at stride > 1, in the polyphase layout,
                    // component (y % s, x % s), then channel, row y / s, column x / s (a row
                    // of taps `stride` apart is contiguous there).
                    let start = match s {
                        1 => (c * n + jy) * n + jx,
                        _ => ((((py * s + px) * self.channels + c) * m + jy) * m) + jx,
                    };
                    if row_stride == o {
                        let (first, end) = (row + oy0 * o, row + (oy1 - 1) * o + ox1);
                        let junk = Junk {
                            first: first + ox1,
                            len: o - ox1 + ox0,
                            count: oy1 - oy0 - 1,
                            every: o,
                        };
                        gap(first, ox0);
                        f(first + ox0, start, end - first - ox0, junk);
                        gap(end, o - ox1);
                        continue;
                    }
                    for (i, oy) in (oy0..oy1).enumerate() {
                        let col = row + oy * o;
                        gap(col, ox0);
                        f(col + ox0, start + i * row_stride, ox1 - ox0, Junk::NONE);
                        gap(col + ox1, o - ox1);
                    }
                }
            }
        }
    }

    /// Calls `f(image row, phase row)` for every image row: the row's pixels x = j * stride + px
    /// pair with the entries j of the phase rows `phase row + px * component`
    /// (`self.component()`), all its column phases px. No division: the rows go by phase row
    /// j and row phase py (y = j * stride + py).
    #[inline(always)]
    fn for_each_phase_row(&self, mut f: impl FnMut(usize, usize)) {
        let (s, n, m) = (self.stride, self.size, self.phase_side());
        let component = self.component();
        for c in 0..self.channels {
            for j in 0..m {
                for py in 0..s {
                    let y = j * s + py;
                    if y < n {
                        f((c * n + y) * n, py * s * component + (c * m + j) * m);
                    }
                }
            }
        }
    }

    /// Values between one polyphase component and the next (column phase px to px + 1).
    fn component(&self) -> usize {
        self.channels * self.phase_side().pow(2)
    }

    /// One sample: image (channels, size, size) -> columns (channels * k * k, out * out), every
    /// entry written; `scratch` holds `self.scratch()` values. Compiled for the widest vectors
    /// (`wide`): the polyphase split and merge are strided loops, the adds short ones.
    pub fn im2col<T: WithDType>(&self, img: &[T], cols: &mut [T], scratch: &mut [T]) {
        wide(Im2col {
            g: self,
            img,
            cols,
            scratch,
        })
    }

    /// `im2col`'s body (`#[inline(always)]`, with its closures, for `wide`).
    #[inline(always)]
    fn im2col_here<T: WithDType>(&self, img: &[T], cols: &mut [T], scratch: &mut [T]) {
        let (s, n) = (self.stride, self.size);
        let src: &[T] = if s == 1 {
            img
        } else {
            let component = self.component();
            self.for_each_phase_row(
                #[inline(always)]
                |row, phase| {
                    let img = &img[row..row + n];
                    if s == 2 && n % 2 == 0 {
                        // Both column phases in one pass (a loop the compiler vectorises).
                        let (even, odd) = scratch[phase..].split_at_mut(component);
                        let pairs = even.iter_mut().zip(odd.iter_mut());
                        for (pixels, (e, o)) in img.chunks_exact(2).zip(pairs) {
                            (*e, *o) = (pixels[0], pixels[1]);
                        }
                        return;
                    }
                    for px in 0..s.min(n) {
                        let to = scratch[phase + px * component..].iter_mut();
                        for (d, v) in to.zip(img[px..].iter().step_by(s)) {
                            *d = *v;
                        }
                    }
                },
            );
            scratch
        };
        let cols = std::cell::RefCell::new(cols);
        self.for_each_run(
            #[inline(always)]
            |col, at, len, junk| {
                let mut cols = cols.borrow_mut();
                cols[col..col + len].copy_from_slice(&src[at..at + len]);
                junk.each(
                    #[inline(always)]
                    |c, l| zero(&mut cols, c, l),
                );
            },
            #[inline(always)]
            |col, len| zero(&mut cols.borrow_mut(), col, len),
        );
    }

    /// One sample: the image whose pixels are the sums of the column entries that read them,
    /// written into `img` and returned (the column entries that read the padding are zeroed);
    /// `scratch` holds `self.scratch()` values (`wide`, as `im2col`).
    pub fn col2im<'a, T: WithDType>(
        &self,
        cols: &mut [T],
        img: &'a mut [MaybeUninit<T>],
        scratch: &mut [T],
    ) -> &'a mut [T] {
        wide(Col2im {
            g: self,
            cols,
            img,
            scratch,
        })
    }

    /// `col2im`'s body (as `im2col_here`).
    #[inline(always)]
    fn col2im_here<'a, T: WithDType>(
        &self,
        cols: &mut [T],
        img: &'a mut [MaybeUninit<T>],
        scratch: &mut [T],
    ) -> &'a mut [T] {
        let (s, n) = (self.stride, self.size);
        if s == 1 {
            let img = zeroed(img);
            self.for_each_run(
                #[inline(always)]
                |c, at, len, junk| add_run(cols, img, (c, at, len), junk),
                |_, _| {},
            );
            return img;
        }
        scratch.fill(T::zero());
        self.for_each_run(
            #[inline(always)]
            |c, at, len, junk| add_run(cols, scratch, (c, at, len), junk),
            |_, _| {},
        );
        // Every pixel lies in one component: the components' sums are the image.
        let component = self.component();
        self.for_each_phase_row(
            #[inline(always)]
            |row, phase| {
                let img = &mut img[row..row + n];
                if s == 2 && n % 2 == 0 {
                    let (even, odd) = scratch[phase..].split_at(component);
                    for (pixels, (e, o)) in img.chunks_exact_mut(2).zip(even.iter().zip(odd)) {
                        pixels[0].write(*e);
                        pixels[1].write(*o);
                    }
                    return;
                }
                for px in 0..s.min(n) {
                    let to = img[px..].iter_mut().step_by(s);
                    for (d, v) in to.zip(&scratch[phase + px * component..]) {
                        d.write(*v);
                    }
                }
            },
        );
        // SAFETY: the rows above are every row of every channel, and their column phases
        // every pixel of a row.
        unsafe { written(img) }
    }
}

/// Zeroes `len` column entries from `col`. One value (a padding tap between two rows) is the
/// common case: a store, not a call.
#[inline(always)]
fn zero<T: WithDType>(cols: &mut [T], col: usize, len: usize) {
    match len {
        1 => cols[col] = T::zero(),
        _ => cols[col..col + len].fill(T::zero()),
    }
}

/// `col2im`'s run: the `len` column entries from `col` added onto `dst` from `at`, once the
/// run's junk (`Junk`) is zeroed.
#[inline(always)]
fn add_run<T: WithDType>(
    cols: &mut [T],
    dst: &mut [T],
    (col, at, len): (usize, usize, usize),
    junk: Junk,
) {
    junk.each(
        #[inline(always)]
        |c, l| zero(cols, c, l),
    );
    for (d, v) in dst[at..at + len].iter_mut().zip(&cols[col..col + len]) {
        *d += *v;
    }
}

/// `Unfold::im2col` as a `wide` kernel.
struct Im2col<'a, T> {
    g: &'a Unfold,
    img: &'a [T],
    cols: &'a mut [T],
    scratch: &'a mut [T],
}

impl<T: WithDType> WithSimd for Im2col<'_, T> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: Simd>(self, _: S) {
        self.g.im2col_here(self.img, self.cols, self.scratch)
    }
}

/// `Unfold::col2im` as a `wide` kernel.
struct Col2im<'a, 'b, T> {
    g: &'b Unfold,
    cols: &'b mut [T],
    img: &'a mut [MaybeUninit<T>],
    scratch: &'b mut [T],
}

impl<'a, T: WithDType> WithSimd for Col2im<'a, '_, T> {
    type Output = &'a mut [T];

    #[inline(always)]
    fn with_simd<S: Simd>(self, _: S) -> &'a mut [T] {
        self.g.col2im_here(self.cols, self.img, self.scratch)
    }
}

/// `act(conv2d(x, weight) + bias)`: x (b, channels, size, size), weight (out, channels, k, k),
/// bias (out) -> (b, out, g.out, g.out).
pub fn conv2d(x: &Tensor, w: &Tensor, b: &Tensor, g: Unfold, act: Activation) -> Result<Tensor> {
    let op = LayerOp {
        g,
        act,
        transposed: false,
    };
    x.contiguous()?
        .apply_op3(&w.contiguous()?, &b.contiguous()?, op)
}

/// `act(conv_transpose2d(x, weight) + bias)`: x (b, in, g.out, g.out), weight (in, g.channels,
/// k, k), bias (g.channels) -> (b, g.channels, g.size, g.size); `g` is the geometry of the
/// convolution this layer is the adjoint of.
pub fn conv_transpose2d(
    x: &Tensor,
    w: &Tensor,
    b: &Tensor,
    g: Unfold,
    act: Activation,
) -> Result<Tensor> {
    let op = LayerOp {
        g,
        act,
        transposed: true,
    };
    x.contiguous()?
        .apply_op3(&w.contiguous()?, &b.contiguous()?, op)
}

struct LayerOp {
    g: Unfold,
    act: Activation,
    transposed: bool,
}

impl LayerOp {
    /// (input channels, output channels, input values, output values) per sample.
    fn sizes(&self, w: &Shape) -> Result<(usize, usize, usize, usize)> {
        let g = self.g;
        // Both weights are (.., g.channels, k, k): the unfolded side's channels come second.
        let (w0, w1, k1, k2) = w.dims4()?;
        if (w1, k1, k2) != (g.channels, g.kernel, g.kernel) {
            candle_core::bail!("{}: weight {w:?} does not match {g:?}", self.name());
        }
        Ok(if self.transposed {
            (w0, w1, w0 * g.cells(), g.plane())
        } else {
            (w1, w0, g.plane(), w0 * g.cells())
        })
    }

    fn name(&self) -> &'static str {
        if self.transposed {
            "conv_transpose2d"
        } else {
            "conv2d"
        }
    }

    fn forward<T: Real>(&self, x: &[T], w: &[T], bias: &[T], per_in: usize) -> Vec<T> {
        let g = self.g;
        let (cells, patch) = (g.cells(), g.patch());
        let mut cols = vec![T::zero(); cells * patch];
        let mut scratch = vec![T::zero(); g.scratch()];
        let per_out = if self.transposed {
            g.plane()
        } else {
            bias.len() * cells
        };
        // Each sample's map is written before it is read: col2im writes every pixel; the
        // product adds onto the bias.
        let total = x.len() / per_in * per_out;
        let mut y = Vec::with_capacity(total);
        let maps = y.spare_capacity_mut()[..total].chunks_exact_mut(per_out);
        for (xs, ys) in x.chunks_exact(per_in).zip(maps) {
            if self.transposed {
                // cols (patch, cells) = W^T (patch, in) * x_s (in, cells), folded into the map.
                let inp = per_in / cells;
                let dims = (patch, cells, inp);
                matmul(
                    &mut cols,
                    w,
                    Form::Transposed,
                    xs,
                    Form::AsIs,
                    dims,
                    Accum::Replace,
                );
                let ys = g.col2im(&mut cols, ys, &mut scratch);
                self.act.apply_with_bias(ys, bias);
            } else {
                // y_s (out, cells) = bias + W (out, patch) * cols (patch, cells).
                g.im2col(xs, &mut cols, &mut scratch);
                let (ys, dims) = (
                    with_bias(ys, bias, Bias::Planes),
                    (bias.len(), cells, patch),
                );
                matmul(ys, w, Form::AsIs, &cols, Form::AsIs, dims, Accum::Add);
                self.act.apply(ys);
            }
        }
        // SAFETY: the loop wrote every sample's map.
        unsafe { y.set_len(total) };
        y
    }

    /// (dx if `need_dx`, dw, db) from the input, the weight, the output and its gradient.
    fn backward<T: WithDType>(
        &self,
        (x, w, y, dy): (&[T], &[T], &[T], &[T]),
        (per_in, outs): (usize, usize),
        need_dx: bool,
    ) -> (Option<Vec<T>>, Vec<T>, Vec<T>) {
        let g = self.g;
        let (cells, patch) = (g.cells(), g.patch());
        let per_out = y.len() / (x.len() / per_in);
        let mut cols = vec![T::zero(); cells * patch];
        let mut dcols = vec![T::zero(); cells * patch];
        let mut scratch = vec![T::zero(); g.scratch()];
        let mut dpre = Vec::with_capacity(per_out);
        let mut db = vec![0f64; outs];
        // The weight gradient is summed transposed, (patch, rows of W), and turned once at the
        // end: as (rows, patch) gemm would gather the columns' patch-long rows value by value
        // for every sample, which cost as much as the product itself.
        let mut dwt = vec![T::zero(); w.len()];
        // Written sample by sample, as the forward pass's output.
        let mut dx = need_dx.then(|| Vec::with_capacity(x.len()));
        let samples = x
            .chunks_exact(per_in)
            .zip(y.chunks_exact(per_out).zip(dy.chunks_exact(per_out)));
        for (i, (xs, (ys, dys))) in samples.enumerate() {
            let dpre = self.act.back_with_bias(
                (ys, dys),
                dpre.spare_capacity_mut(),
                &mut db,
                Bias::Planes,
            );
            let dxs = dx
                .as_mut()
                .map(|dx| &mut dx.spare_capacity_mut()[i * per_in..(i + 1) * per_in]);
            if self.transposed {
                let inp = per_in / cells;
                g.im2col(dpre, &mut dcols, &mut scratch);
                // dW^T (patch, in) += dcols (patch, cells) * x_s^T (cells, in)
                let dims = (patch, inp, cells);
                matmul(
                    &mut dwt,
                    &dcols,
                    Form::AsIs,
                    xs,
                    Form::Transposed,
                    dims,
                    Accum::Add,
                );
                if let Some(dxs) = dxs {
                    // dx_s (in, cells) = W (in, patch) * dcols (patch, cells)
                    let dims = (inp, cells, patch);
                    matmul_fresh(dxs, (w, Form::AsIs), (&dcols, Form::AsIs), dims);
                }
            } else {
                g.im2col(xs, &mut cols, &mut scratch);
                // dW^T (patch, out) += cols (patch, cells) * dpre^T (cells, out)
                let dims = (patch, outs, cells);
                matmul(
                    &mut dwt,
                    &cols,
                    Form::AsIs,
                    dpre,
                    Form::Transposed,
                    dims,
                    Accum::Add,
                );
                if let Some(dxs) = dxs {
                    // dcols (patch, cells) = W^T (patch, out) * dpre (out, cells)
                    let dims = (patch, cells, outs);
                    matmul(
                        &mut dcols,
                        w,
                        Form::Transposed,
                        dpre,
                        Form::AsIs,
                        dims,
                        Accum::Replace,
                    );
                    g.col2im(&mut dcols, dxs, &mut scratch);
                }
            }
        }
        if let Some(dx) = dx.as_mut() {
            // SAFETY: the loop wrote every sample's gradient.
            unsafe { dx.set_len(x.len()) };
        }
        let rows = w.len() / patch;
        let dw = (0..w.len())
            .map(|i| dwt[(i % patch) * rows + i / patch])
            .collect();
        (dx, dw, db.into_iter().map(T::from_f64).collect())
    }
}

impl CustomOp3 for LayerOp {
    fn name(&self) -> &'static str {
        LayerOp::name(self)
    }

    fn cpu_fwd(
        &self,
        sx: &CpuStorage,
        lx: &Layout,
        sw: &CpuStorage,
        lw: &Layout,
        sb: &CpuStorage,
        lb: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let g = self.g;
        let (inp, outs, per_in, _) = self.sizes(lw.shape())?;
        let (b, c, h, w) = lx.shape().dims4()?;
        let side = if self.transposed { g.out } else { g.size };
        if (c, h, w) != (inp, side, side) || lb.shape().elem_count() != outs {
            candle_core::bail!(
                "{}: input {:?}, bias {:?} do not match {g:?}",
                self.name(),
                lx.shape(),
                lb.shape()
            );
        }
        let out_side = if self.transposed { g.size } else { g.out };
        float_dispatch!(self.name(), sx, T => {
            let y = self.forward::<T>(
                input(self.name(), sx, lx)?,
                input(self.name(), sw, lw)?,
                input(self.name(), sb, lb)?,
                per_in,
            );
            Ok((T::to_cpu_storage_owned(y), Shape::from((b, outs, out_side, out_side))))
        })
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _b: &Tensor,
        y: &Tensor,
        dy: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (_, outs, per_in, _) = self.sizes(w.shape())?;
        dtype_dispatch!(self.name(), x.dtype(), T => layer_grads::<T>(
            self.name(),
            [x, w, y, dy],
            outs,
            |[xs, ws, ys, g], need_dx| self.backward((xs, ws, ys, g), (per_in, outs), need_dx),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fused::testing::{check_gradients, check_untracked_input, random_f64};

    #[test]
    fn unfold_directions_are_adjoint() {
        // <im2col(x), c> = <x, col2im(c)> for random x and c: the property both backwards use.
        let g = Unfold {
            channels: 2,
            size: 7,
            kernel: 3,
            stride: 2,
            padding: 1,
            out: 4,
        };
        let x: Vec<f64> = random_f64(&[g.plane()], 5).as_tensor().to_vec1().unwrap();
        let c: Vec<f64> = random_f64(&[g.cells() * g.patch()], 6)
            .as_tensor()
            .to_vec1()
            .unwrap();
        let (mut cols, mut img) = (
            vec![f64::NAN; c.len()],
            vec![MaybeUninit::uninit(); x.len()],
        );
        let mut scratch = vec![f64::NAN; g.scratch()];
        g.im2col(&x, &mut cols, &mut scratch);
        let img = g.col2im(&mut c.clone(), &mut img, &mut scratch);
        let lhs: f64 = cols.iter().zip(&c).map(|(a, b)| a * b).sum();
        let rhs: f64 = img.iter().zip(&x).map(|(a, b)| a * b).sum();
        assert!(
            (lhs - rhs).abs() < 1e-12 * lhs.abs().max(1.0),
            "{lhs} vs {rhs}"
        );
    }

    /// A strided 3x3 layer from a 5x5 map: padding taps on every side.
    const SMALL: Unfold = Unfold {
        channels: 2,
        size: 5,
        kernel: 3,
        stride: 2,
        padding: 1,
        out: 3,
    };

    #[test]
    fn gradients_match_finite_differences_for_every_activation() {
        let g = SMALL;
        for act in [Activation::Identity, Activation::Relu, Activation::Sigmoid] {
            let conv = [
                random_f64(&[2, 2, 5, 5], 1),
                random_f64(&[3, 2, 3, 3], 2),
                random_f64(&[3], 3),
            ];
            check_gradients(
                &conv,
                &|t| conv2d(&t[0], &t[1], &t[2], g, act).unwrap(),
                1e-6,
            );
            let deconv = [
                random_f64(&[2, 3, 3, 3], 4),
                random_f64(&[3, 2, 3, 3], 5),
                random_f64(&[2], 6),
            ];
            check_gradients(
                &deconv,
                &|t| conv_transpose2d(&t[0], &t[1], &t[2], g, act).unwrap(),
                1e-6,
            );
        }
    }

    #[test]
    fn an_input_nothing_trainable_feeds_gets_no_gradient() {
        let g = SMALL;
        let params = [random_f64(&[3, 2, 3, 3], 2), random_f64(&[3], 3)];
        let conv = |x: &Tensor, p: &[Tensor]| conv2d(x, &p[0], &p[1], g, Activation::Relu).unwrap();
        check_untracked_input(&random_f64(&[2, 2, 5, 5], 1), &params, &conv);
        let params = [random_f64(&[3, 2, 3, 3], 5), random_f64(&[2], 6)];
        let deconv = |x: &Tensor, p: &[Tensor]| {
            conv_transpose2d(x, &p[0], &p[1], g, Activation::Sigmoid).unwrap()
        };
        check_untracked_input(&random_f64(&[2, 3, 3, 3], 4), &params, &deconv);
    }

    #[test]
    fn inputs_that_do_not_match_the_geometry_are_named() {
        let g = Unfold {
            channels: 3,
            size: 8,
            kernel: 4,
            stride: 2,
            padding: 1,
            out: 4,
        };
        let x = random_f64(&[1, 2, 8, 8], 7);
        let w = random_f64(&[4, 3, 4, 4], 8);
        let b = random_f64(&[4], 9);
        let err = conv2d(&x, &w, &b, g, Activation::Relu)
            .unwrap_err()
            .to_string();
        assert!(err.contains("conv2d"), "{err}");
        let err = conv_transpose2d(&x, &w, &b, g, Activation::Relu)
            .unwrap_err()
            .to_string();
        assert!(err.contains("conv_transpose2d"), "{err}");
    }
}
