//! Convolution and transposed convolution layers (bias and activation included) as single ops:
//! per sample, an im2col / col2im unfold into one scratch buffer around one matrix product
//! (the columns laid out (channels * k * k, cells), so every unfold run is an output row long,
//! and a strided layer's image split into polyphase components, so every run is contiguous),
//! forward and back, so neither the unfolded columns nor the pre-activation map ever become
//! tensors (the columns of the last decoder layer are 4x its output).
//!
//! candle's own CPU backward of `conv2d` runs a direct loop of short dot products; profiled on
//! `cpu-small`, that was about 60 % of a training step. The two unfolds are each other's
//! adjoints, so each is the other's backward: [`Conv2d`] and [`ConvTranspose2d`] are each a
//! forward and a backward pass over one [`Unfold`], the runs of their geometry made once when the
//! op is made.

use std::mem::MaybeUninit;

use candle_core::{CpuStorage, CustomOp3, Layout, Result, Shape, Tensor, WithDType};
use mmvae_kernels::conv::ConvDims;
use mmvae_kernels::gemm::Accum;

use super::{
    dtype_dispatch, float_dispatch, input, layer_grads, matmul, matmul_fresh, wide, with_bias,
    written, zeroed, Activation, Bias, Form, Real,
};
use mmvae_kernels::{Simd, WithSimd};

/// One copy of the unfold: the `len` column entries from `col` and the `len` source values
/// from `src` (the image at stride 1, else its polyphase split), which are contiguous.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Run {
    col: usize,
    src: usize,
    len: usize,
}

/// `len` column entries from `start`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Span {
    start: usize,
    len: usize,
}

/// The im2col and col2im of one convolution, planned once: the geometry's runs, in the order
/// col2im adds them (channel, tap, output row), so its sums keep one order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Unfold {
    dims: ConvDims,
    /// Every column entry over a pixel of the image lies in one run. One channel and tap's
    /// output rows are one run where their sources lie as far apart as the rows, else one run
    /// a row.
    runs: Vec<Run>,
    /// The column entries inside the runs that read no pixel: a run over several rows also
    /// spans the padding taps between them, which read neighbouring pixels. Zeroed after
    /// im2col's copies and before col2im's adds.
    junk: Vec<Span>,
    /// The column entries outside every run (taps that land in the padding): zeroed by
    /// im2col, skipped by col2im.
    gaps: Vec<Span>,
    /// Per image row at stride > 1: (its start in the image, its start in the polyphase
    /// split); its pixels x = j * stride + px pair with the entries j of the phase rows
    /// `phase + px * self.component()`.
    phase_rows: Vec<(usize, usize)>,
}

impl Unfold {
    /// The runs of `dims`'s unfold.
    pub fn new(dims: ConvDims) -> Unfold {
        let mut u = Unfold {
            dims,
            runs: Vec::new(),
            junk: Vec::new(),
            gaps: Vec::new(),
            phase_rows: Vec::new(),
        };
        u.plan_runs();
        if dims.stride > 1 {
            u.plan_phase_rows();
        }
        u
    }

    pub fn dims(&self) -> &ConvDims {
        &self.dims
    }

    /// Scratch values that `im2col` and `col2im` need: the image as `stride` x `stride`
    /// polyphase components (none at stride 1, where the image itself serves).
    pub fn scratch(&self) -> usize {
        match self.dims.stride {
            1 => 0,
            s => s * s * self.component(),
        }
    }

    /// Values between one polyphase component and the next (column phase px to px + 1).
    fn component(&self) -> usize {
        self.dims.channels * self.dims.phase_side().pow(2)
    }

    /// A gap of `len` entries from `start`, joined to the previous one where they touch.
    fn gap(&mut self, start: usize, len: usize) {
        match self.gaps.last_mut() {
            _ if len == 0 => {}
            Some(last) if last.start + last.len == start => last.len += len,
            _ => self.gaps.push(Span { start, len }),
        }
    }

    /// `runs`, `junk` and `gaps`: per channel and tap, one index computation; its rows follow
    /// by a fixed stride.
    fn plan_runs(&mut self) {
        let d = self.dims;
        let (k, s, p, n, o) = (d.kernel, d.stride, d.padding, d.side, d.out_side());
        let (cells, m) = (d.cells(), d.phase_side());
        // Consecutive output rows read source rows this far apart.
        let row_stride = if s == 1 { n } else { m };
        // Per tap: the cells inside the image, and where the first one's pixel lies (its
        // phase and its place in the phase row at stride > 1; its coordinate at stride 1).
        let taps: Vec<((usize, usize), (usize, usize))> = (0..k)
            .map(|t| {
                let (first, end) = d.inside(t);
                let at = (first * s + t).saturating_sub(p);
                ((first, end), (at % s, at / s))
            })
            .collect();
        for c in 0..d.channels {
            for (ky, &((oy0, oy1), (py, jy))) in taps.iter().enumerate() {
                for (kx, &((ox0, ox1), (px, jx))) in taps.iter().enumerate() {
                    let row = ((c * k + ky) * k + kx) * cells;
                    if oy1 == oy0 || ox1 == ox0 {
                        self.gap(row, cells);
                        continue;
                    }
                    self.gap(row, oy0 * o);
                    // The first cell's pixel (c, y, x): at stride > 1, in the polyphase layout,
                    // component (y % s, x % s), then channel, row y / s, column x / s (a row
                    // of taps `stride` apart is contiguous there).
                    let src = match s {
                        1 => (c * n + jy) * n + jx,
                        _ => ((((py * s + px) * d.channels + c) * m + jy) * m) + jx,
                    };
                    if row_stride == o {
                        let (first, end) = (row + oy0 * o, row + (oy1 - 1) * o + ox1);
                        self.gap(first, ox0);
                        let col = first + ox0;
                        self.runs.push(Run {
                            col,
                            src,
                            len: end - col,
                        });
                        let between = o - ox1 + ox0;
                        let junk = (0..oy1 - oy0 - 1).map(|i| Span {
                            start: first + ox1 + i * o,
                            len: between,
                        });
                        self.junk.extend(junk.filter(|j| j.len > 0));
                        self.gap(end, o - ox1);
                    } else {
                        for (i, oy) in (oy0..oy1).enumerate() {
                            let col = row + oy * o;
                            self.gap(col, ox0);
                            self.runs.push(Run {
                                col: col + ox0,
                                src: src + i * row_stride,
                                len: ox1 - ox0,
                            });
                            self.gap(col + ox1, o - ox1);
                        }
                    }
                    self.gap(row + oy1 * o, (o - oy1) * o);
                }
            }
        }
    }

    /// `phase_rows`: the rows go by phase row j and row phase py (y = j * stride + py), so
    /// no division.
    fn plan_phase_rows(&mut self) {
        let (s, n, m) = (self.dims.stride, self.dims.side, self.dims.phase_side());
        let component = self.component();
        for c in 0..self.dims.channels {
            for j in 0..m {
                for py in 0..s {
                    let y = j * s + py;
                    if y < n {
                        let at = ((c * n + y) * n, py * s * component + (c * m + j) * m);
                        self.phase_rows.push(at);
                    }
                }
            }
        }
    }

    /// The image (channels, side, side) as `stride` x `stride` polyphase components.
    #[inline(always)]
    fn split<T: WithDType>(&self, img: &[T], phases: &mut [T]) {
        let (s, n, component) = (self.dims.stride, self.dims.side, self.component());
        for &(row, phase) in &self.phase_rows {
            let img = &img[row..row + n];
            if s == 2 && n % 2 == 0 {
                // Both column phases in one pass (a loop the compiler vectorises).
                let (even, odd) = phases[phase..].split_at_mut(component);
                let pairs = even.iter_mut().zip(odd.iter_mut());
                for (pixels, (e, o)) in img.chunks_exact(2).zip(pairs) {
                    (*e, *o) = (pixels[0], pixels[1]);
                }
                continue;
            }
            for px in 0..s.min(n) {
                let to = phases[phase + px * component..].iter_mut();
                for (d, v) in to.zip(img[px..].iter().step_by(s)) {
                    *d = *v;
                }
            }
        }
    }

    /// The image whose pixels are the polyphase components' values, every pixel written
    /// (each lies in one component).
    #[inline(always)]
    fn merge<'a, T: WithDType>(&self, phases: &[T], img: &'a mut [MaybeUninit<T>]) -> &'a mut [T] {
        let (s, n, component) = (self.dims.stride, self.dims.side, self.component());
        for &(row, phase) in &self.phase_rows {
            let img = &mut img[row..row + n];
            if s == 2 && n % 2 == 0 {
                let (even, odd) = phases[phase..].split_at(component);
                for (pixels, (e, o)) in img.chunks_exact_mut(2).zip(even.iter().zip(odd)) {
                    pixels[0].write(*e);
                    pixels[1].write(*o);
                }
                continue;
            }
            for px in 0..s.min(n) {
                let to = img[px..].iter_mut().step_by(s);
                for (d, v) in to.zip(&phases[phase + px * component..]) {
                    d.write(*v);
                }
            }
        }
        // SAFETY: `phase_rows` holds every row of every channel, and the column phases of a
        // row are every pixel of it.
        unsafe { written(&mut img[..self.dims.plane()]) }
    }

    /// One sample: image (channels, side, side) -> columns (channels * k * k, cells), every
    /// entry written; `scratch` holds `self.scratch()` values. Compiled for the widest vectors
    /// (`wide`): the polyphase split and merge are strided loops, the adds short ones.
    pub fn im2col<T: WithDType>(&self, img: &[T], cols: &mut [T], scratch: &mut [T]) {
        wide(Im2col {
            u: self,
            img,
            cols,
            scratch,
        })
    }

    /// `im2col`'s body (`#[inline(always)]`, for `wide`).
    #[inline(always)]
    fn im2col_here<T: WithDType>(&self, img: &[T], cols: &mut [T], scratch: &mut [T]) {
        let src: &[T] = if self.dims.stride == 1 {
            img
        } else {
            self.split(img, scratch);
            scratch
        };
        for r in &self.runs {
            cols[r.col..r.col + r.len].copy_from_slice(&src[r.src..r.src + r.len]);
        }
        for z in self.junk.iter().chain(&self.gaps) {
            zero(cols, *z);
        }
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
            u: self,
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
        for z in &self.junk {
            zero(cols, *z);
        }
        if self.dims.stride == 1 {
            let img = zeroed(&mut img[..self.dims.plane()]);
            self.add_runs(cols, img);
            return img;
        }
        scratch.fill(T::zero());
        self.add_runs(cols, scratch);
        self.merge(scratch, img)
    }

    /// Adds every run's column entries onto `dst`, run by run.
    #[inline(always)]
    fn add_runs<T: WithDType>(&self, cols: &[T], dst: &mut [T]) {
        for r in &self.runs {
            let from = &cols[r.col..r.col + r.len];
            for (d, v) in dst[r.src..r.src + r.len].iter_mut().zip(from) {
                *d += *v;
            }
        }
    }
    /// `dW^T (patch, out) += im2col(unfolded) (patch, cells) * flat^T (cells, out)`: the weight
    /// gradient of both layers, `unfolded` the sample on the unfolded side (a convolution's
    /// input, a transposed convolution's output gradient), `flat` the one on the other side
    /// (out, cells). The columns stay in `work.cols`.
    fn add_weight_grad<T: WithDType>(
        &self,
        dwt: &mut [T],
        (unfolded, flat): (&[T], &[T]),
        work: &mut Work<T>,
    ) {
        let (d, cols) = (self.dims, &mut work.cols);
        self.im2col(unfolded, cols, &mut work.scratch);
        let dims = (d.patch(), d.out, d.cells());
        matmul(
            dwt,
            cols,
            Form::AsIs,
            flat,
            Form::Transposed,
            dims,
            Accum::Add,
        );
    }
}

/// Zeroes the column entries of `span`. One value (a padding tap between two rows) is the
/// common case: a store, not a call.
#[inline(always)]
fn zero<T: WithDType>(cols: &mut [T], span: Span) {
    match span.len {
        1 => cols[span.start] = T::zero(),
        n => cols[span.start..span.start + n].fill(T::zero()),
    }
}

/// `Unfold::im2col` as a `wide` kernel.
struct Im2col<'a, T> {
    u: &'a Unfold,
    img: &'a [T],
    cols: &'a mut [T],
    scratch: &'a mut [T],
}

impl<T: WithDType> WithSimd for Im2col<'_, T> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: Simd>(self, _: S) {
        self.u.im2col_here(self.img, self.cols, self.scratch)
    }
}

/// `Unfold::col2im` as a `wide` kernel.
struct Col2im<'a, 'b, T> {
    u: &'b Unfold,
    cols: &'b mut [T],
    img: &'a mut [MaybeUninit<T>],
    scratch: &'b mut [T],
}

impl<'a, T: WithDType> WithSimd for Col2im<'a, '_, T> {
    type Output = &'a mut [T];

    #[inline(always)]
    fn with_simd<S: Simd>(self, _: S) -> &'a mut [T] {
        self.u.col2im_here(self.cols, self.img, self.scratch)
    }
}

/// `act(conv2d(x, weight) + bias)`: x (b, channels, side, side), weight (out, channels, k, k),
/// bias (out) -> (b, out, out_side, out_side).
pub fn conv2d(
    x: &Tensor,
    w: &Tensor,
    b: &Tensor,
    dims: ConvDims,
    act: Activation,
) -> Result<Tensor> {
    let op = LayerOp {
        layer: Conv2d(Unfold::new(dims)),
        act,
    };
    x.contiguous()?
        .apply_op3(&w.contiguous()?, &b.contiguous()?, op)
}

/// `act(conv_transpose2d(x, weight) + bias)`: x (b, out, out_side, out_side), weight (out,
/// channels, k, k), bias (channels) -> (b, channels, side, side); `dims` is the geometry of the
/// convolution this layer is the adjoint of (`ConvDims::of_transposed`).
pub fn conv_transpose2d(
    x: &Tensor,
    w: &Tensor,
    b: &Tensor,
    dims: ConvDims,
    act: Activation,
) -> Result<Tensor> {
    let op = LayerOp {
        layer: ConvTranspose2d(Unfold::new(dims)),
        act,
    };
    x.contiguous()?
        .apply_op3(&w.contiguous()?, &b.contiguous()?, op)
}

/// One sample's unfold buffers: the columns (patch, cells) and the unfold's scratch.
struct Work<T> {
    cols: Vec<T>,
    scratch: Vec<T>,
}

impl<T: WithDType> Work<T> {
    fn new(u: &Unfold) -> Self {
        let d = u.dims();
        Work {
            cols: vec![T::zero(); d.cells() * d.patch()],
            scratch: vec![T::zero(); u.scratch()],
        }
    }
}

/// A layer over one unfold, sample by sample: what `LayerOp` runs over a batch.
trait Layer: Send + Sync + 'static {
    const NAME: &'static str;

    fn unfold(&self) -> &Unfold;

    /// (channels, side) of one sample's input and of its output.
    fn maps(&self) -> [(usize, usize); 2];

    /// `ys = act(layer(xs) + bias)` from `(xs, w, bias)`, every value written.
    fn forward<T: Real>(
        &self,
        ys: &mut [MaybeUninit<T>],
        inputs: (&[T], &[T], &[T]),
        act: Activation,
        work: &mut Work<T>,
    );

    /// From `(xs, w, dpre)`, dpre the pre-activation gradient: adds the sample's weight
    /// gradient, transposed (patch, rows of W), to `dwt`, and writes its input gradient into
    /// `dxs` (every value) when asked, `(dwt, dxs)` the outputs.
    fn backward<T: WithDType>(
        &self,
        grads: (&mut [T], Option<&mut [MaybeUninit<T>]>),
        inputs: (&[T], &[T], &[T]),
        work: &mut Work<T>,
    );
}

/// A convolution: im2col, then the product onto the bias.
struct Conv2d(Unfold);

impl Layer for Conv2d {
    const NAME: &'static str = "conv2d";

    fn unfold(&self) -> &Unfold {
        &self.0
    }

    fn maps(&self) -> [(usize, usize); 2] {
        let d = self.0.dims();
        [(d.channels, d.side), (d.out, d.out_side())]
    }

    fn forward<T: Real>(
        &self,
        ys: &mut [MaybeUninit<T>],
        (xs, w, bias): (&[T], &[T], &[T]),
        act: Activation,
        work: &mut Work<T>,
    ) {
        let d = self.0.dims();
        // y_s (out, cells) = bias + W (out, patch) * cols (patch, cells).
        self.0.im2col(xs, &mut work.cols, &mut work.scratch);
        let ys = with_bias(ys, bias, Bias::Planes);
        let dims = (d.out, d.cells(), d.patch());
        matmul(ys, w, Form::AsIs, &work.cols, Form::AsIs, dims, Accum::Add);
        act.apply(ys);
    }

    fn backward<T: WithDType>(
        &self,
        (dwt, dxs): (&mut [T], Option<&mut [MaybeUninit<T>]>),
        (xs, w, dpre): (&[T], &[T], &[T]),
        work: &mut Work<T>,
    ) {
        let d = self.0.dims();
        self.0.add_weight_grad(dwt, (xs, dpre), work);
        let cols = &mut work.cols;
        if let Some(dxs) = dxs {
            // dcols (patch, cells) = W^T (patch, out) * dpre (out, cells), folded into dx
            let dims = (d.patch(), d.cells(), d.out);
            matmul(
                cols,
                w,
                Form::Transposed,
                dpre,
                Form::AsIs,
                dims,
                Accum::Replace,
            );
            self.0.col2im(cols, dxs, &mut work.scratch);
        }
    }
}

/// A transposed convolution: the product, then col2im, then the bias.
struct ConvTranspose2d(Unfold);

impl Layer for ConvTranspose2d {
    const NAME: &'static str = "conv_transpose2d";

    fn unfold(&self) -> &Unfold {
        &self.0
    }

    fn maps(&self) -> [(usize, usize); 2] {
        let d = self.0.dims();
        [(d.out, d.out_side()), (d.channels, d.side)]
    }

    fn forward<T: Real>(
        &self,
        ys: &mut [MaybeUninit<T>],
        (xs, w, bias): (&[T], &[T], &[T]),
        act: Activation,
        work: &mut Work<T>,
    ) {
        let d = self.0.dims();
        // cols (patch, cells) = W^T (patch, in) * x_s (in, cells), folded into the map.
        let dims = (d.patch(), d.cells(), d.out);
        let cols = &mut work.cols;
        matmul(
            cols,
            w,
            Form::Transposed,
            xs,
            Form::AsIs,
            dims,
            Accum::Replace,
        );
        let ys = self.0.col2im(cols, ys, &mut work.scratch);
        act.apply_with_bias(ys, bias);
    }

    fn backward<T: WithDType>(
        &self,
        (dwt, dxs): (&mut [T], Option<&mut [MaybeUninit<T>]>),
        (xs, w, dpre): (&[T], &[T], &[T]),
        work: &mut Work<T>,
    ) {
        let d = self.0.dims();
        self.0.add_weight_grad(dwt, (dpre, xs), work);
        let dcols: &[T] = &work.cols;
        if let Some(dxs) = dxs {
            // dx_s (in, cells) = W (in, patch) * dcols (patch, cells)
            let dims = (d.out, d.cells(), d.patch());
            matmul_fresh(dxs, (w, Form::AsIs), (dcols, Form::AsIs), dims);
        }
    }
}

/// A layer with its bias and activation as one candle op.
struct LayerOp<L> {
    layer: L,
    act: Activation,
}

impl<L: Layer> LayerOp<L> {
    /// Values of one sample's input and output.
    fn per_sample(&self) -> (usize, usize) {
        let [(ci, si), (co, so)] = self.layer.maps();
        (ci * si * si, co * so * so)
    }

    fn forward<T: Real>(&self, x: &[T], w: &[T], bias: &[T]) -> Vec<T> {
        let (per_in, per_out) = self.per_sample();
        let mut work = Work::new(self.layer.unfold());
        // Each sample's map is written before it is read (`Layer::forward`).
        let total = x.len() / per_in * per_out;
        let mut y = Vec::with_capacity(total);
        let maps = y.spare_capacity_mut()[..total].chunks_exact_mut(per_out);
        for (xs, ys) in x.chunks_exact(per_in).zip(maps) {
            self.layer.forward(ys, (xs, w, bias), self.act, &mut work);
        }
        // Left unfilled for speed (`fused::written` says what it saves).
        // SAFETY: the loop wrote every sample's map.
        unsafe { y.set_len(total) };
        y
    }

    /// (dx if `need_dx`, dw, db) from the input, the weight, the output and its gradient.
    fn backward<T: WithDType>(
        &self,
        (x, w, y, dy): (&[T], &[T], &[T], &[T]),
        need_dx: bool,
    ) -> (Option<Vec<T>>, Vec<T>, Vec<T>) {
        let (per_in, per_out) = self.per_sample();
        let [_, (outs, _)] = self.layer.maps();
        let mut work = Work::new(self.layer.unfold());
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
            self.layer
                .backward((&mut dwt, dxs), (xs, w, dpre), &mut work);
        }
        if let Some(dx) = dx.as_mut() {
            // Left unfilled for speed (`fused::written` says what it saves).
            // SAFETY: the loop wrote every sample's gradient.
            unsafe { dx.set_len(x.len()) };
        }
        let patch = self.layer.unfold().dims().patch();
        let rows = w.len() / patch;
        let dw = (0..w.len())
            .map(|i| dwt[(i % patch) * rows + i / patch])
            .collect();
        (dx, dw, db.into_iter().map(T::from_f64).collect())
    }
}

impl<L: Layer> CustomOp3 for LayerOp<L> {
    fn name(&self) -> &'static str {
        L::NAME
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
        let d = *self.layer.unfold().dims();
        let [(inp, side), (outs, out_side)] = self.layer.maps();
        // Both weights are (d.out, d.channels, k, k): the unfolded side's channels come second.
        let weight = (d.out, d.channels, d.kernel, d.kernel);
        let (b, c, h, w) = lx.shape().dims4()?;
        if lw.shape().dims4()? != weight
            || (c, h, w) != (inp, side, side)
            || lb.shape().elem_count() != outs
        {
            candle_core::bail!(
                "{}: input {:?}, weight {:?}, bias {:?} do not match {d:?}",
                L::NAME,
                lx.shape(),
                lw.shape(),
                lb.shape()
            );
        }
        float_dispatch!(L::NAME, sx, T => {
            let y = self.forward::<T>(
                input(L::NAME, sx, lx)?,
                input(L::NAME, sw, lw)?,
                input(L::NAME, sb, lb)?,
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
        let [_, (outs, _)] = self.layer.maps();
        dtype_dispatch!(L::NAME, x.dtype(), T => layer_grads::<T>(
            L::NAME,
            [x, w, y, dy],
            outs,
            |[xs, ws, ys, g], need_dx| self.backward((xs, ws, ys, g), need_dx),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fused::testing::{check_gradients, check_untracked_input, random_f64};

    /// (channels, side, kernel, stride, padding): stride 1 with "same" padding (rows merged into
    /// one run), stride 1 and 2 with other sides (a run a row), stride 2 with even sides (the
    /// paired phase split), stride 3.
    const SHAPES: [(usize, usize, usize, usize, usize); 5] = [
        (2, 6, 3, 1, 1),
        (3, 7, 3, 1, 0),
        (2, 5, 3, 2, 1),
        (2, 8, 4, 2, 1),
        (1, 9, 4, 3, 2),
    ];

    fn shapes() -> impl Iterator<Item = ConvDims> {
        SHAPES
            .map(|(channels, side, kernel, stride, padding)| ConvDims {
                channels,
                side,
                out: 1,
                kernel,
                stride,
                padding,
            })
            .into_iter()
    }

    #[test]
    fn unfold_directions_are_adjoint() {
        // <im2col(x), c> = <x, col2im(c)> for random x and c: the property both backwards use.
        for d in shapes() {
            unfold_is_adjoint(&Unfold::new(d));
        }
    }

    fn unfold_is_adjoint(g: &Unfold) {
        let d = *g.dims();
        let x: Vec<f64> = random_f64(&[d.plane()], 5).as_tensor().to_vec1().unwrap();
        let c: Vec<f64> = random_f64(&[d.cells() * d.patch()], 6)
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

    /// A strided 3x3 layer from a 5x5 map to a 3x3 one: padding taps on every side.
    const SMALL: ConvDims = ConvDims {
        channels: 2,
        side: 5,
        out: 3,
        kernel: 3,
        stride: 2,
        padding: 1,
    };

    /// The column entry of (channel, tap row, tap column, output row, output column): the
    /// pixel it reads, or 0 in the padding.
    fn naive_im2col(d: &ConvDims, img: &[f64]) -> Vec<f64> {
        let (k, o, n) = (d.kernel, d.out_side(), d.side as isize);
        let mut cols = Vec::with_capacity(d.patch() * d.cells());
        for c in 0..d.channels {
            for ky in 0..k {
                for kx in 0..k {
                    for oy in 0..o {
                        for ox in 0..o {
                            let at = |o: usize, t: usize| {
                                (o * d.stride + t) as isize - d.padding as isize
                            };
                            let (y, x) = (at(oy, ky), at(ox, kx));
                            let inside = (0..n).contains(&y) && (0..n).contains(&x);
                            let pixel = (c as isize * n + y) * n + x;
                            cols.push(if inside { img[pixel as usize] } else { 0.0 });
                        }
                    }
                }
            }
        }
        cols
    }

    #[test]
    fn the_planned_runs_give_the_naive_columns() {
        for d in shapes() {
            let u = Unfold::new(d);
            let img: Vec<f64> = (0..d.plane()).map(|i| i as f64 + 1.0).collect();
            let mut cols = vec![f64::NAN; d.patch() * d.cells()];
            u.im2col(&img, &mut cols, &mut vec![f64::NAN; u.scratch()]);
            assert_eq!(cols, naive_im2col(&d, &img), "{d:?}");
        }
    }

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
        let g = ConvDims {
            channels: 3,
            side: 8,
            out: 4,
            kernel: 4,
            stride: 2,
            padding: 1,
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
