//! Fused CPU kernels with their own backward passes, as candle custom ops: each replaces a
//! chain of elementary ops (one pass and one allocation each, forward and back) with one pass
//! forward and one back. Profiled on `cpu-small`, those chains and the fresh buffers behind them
//! took about two thirds of a training step (docs/performance.md).
//!
//! Every op runs in f32 (training) and f64 (the finite-difference tests). On other devices the
//! callers use the elementary composition each op replaces, which the tests hold it to.

pub mod attention;
pub mod conv;
pub mod gaussian_nll;
pub mod gelu;
pub mod layer_norm;
pub mod linear;
pub mod softmax;

use std::mem::MaybeUninit;

use candle_core::{CpuStorage, Layout, Result, Storage, Tensor, WithDType};
use mmvae_kernels::gemm::Accum;
use mmvae_kernels::{Isa, Simd, WithSimd};

/// Runs `k` compiled for the widest vectors this CPU has (`mmvae_kernels::Isa`, the dispatch
/// inference uses too). `with_simd` must be `#[inline(always)]`, and so must everything it
/// calls, so that it is compiled inside the feature-enabled copy; a closure holding the loop was
/// not inlined there, and ran on the baseline instruction set. Each value takes the same
/// operations in the same order on every instruction set (Rust never fuses a multiply and an
/// add by itself), so the bits do not depend on it.
pub(crate) fn wide<K: WithSimd>(k: K) -> K::Output {
    Isa::detect().run(k)
}

/// `f(a[i], b[i])` for every i, on the widest vectors (`wide`).
pub(crate) fn map2_wide<T: WithDType, F: Fn(T, T) -> T>(a: &[T], b: &[T], f: F) -> Vec<T> {
    wide(Map2 { a, b, f })
}

struct Map2<'a, T, F> {
    a: &'a [T],
    b: &'a [T],
    f: F,
}

impl<T: WithDType, F: Fn(T, T) -> T> WithSimd for Map2<'_, T, F> {
    type Output = Vec<T>;

    /// Into a zeroed buffer: training's GELU (f32) is the kernels', so this runs in the f64
    /// tests only, where a fill costs nothing that matters.
    #[inline(always)]
    fn with_simd<S: Simd>(self, _: S) -> Vec<T> {
        let mut out = vec![T::zero(); self.a.len().min(self.b.len())];
        let pairs = self.a.iter().zip(self.b);
        for (o, (&x, &y)) in out.iter_mut().zip(pairs) {
            *o = (self.f)(x, y);
        }
        out
    }
}

/// `v` as the values written into it.
///
/// The layer ops write their fresh outputs and gradients (layer outputs, pre-activation and
/// input gradients, the NLL's gradient, the products that overwrite) into uninitialised
/// capacity, through this or `set_len`, each once every value is written: skipping those
/// zero-fills is about 5 % of a paper MMVAE training step's CPU time, and within the noise of
/// a cpu-small step (docs/performance.md, "Samples per second").
///
/// # Safety
/// Every value of `v` has been written.
unsafe fn written<T>(v: &mut [MaybeUninit<T>]) -> &mut [T] {
    // SAFETY: `MaybeUninit<T>` has `T`'s layout, and the caller initialised every value.
    unsafe { &mut *(v as *mut [MaybeUninit<T>] as *mut [T]) }
}

/// `v` holding `bias` laid out as `layout`: the start of a layer's
/// output, which its product then adds to (values past the last whole plane or row, or all of
/// them without a bias: zero).
fn with_bias<'a, T: WithDType>(
    v: &'a mut [MaybeUninit<T>],
    bias: &[T],
    layout: Bias,
) -> &'a mut [T] {
    let rest = match (bias.len(), layout) {
        (0, _) => &mut v[..],
        (n, Bias::Planes) => {
            let mut planes = v.chunks_exact_mut((v.len() / n).max(1));
            for (plane, &b) in (&mut planes).zip(bias.iter().cycle()) {
                plane.fill(MaybeUninit::new(b));
            }
            planes.into_remainder()
        }
        (n, Bias::Rows) => {
            let mut rows = v.chunks_exact_mut(n);
            for row in &mut rows {
                row.iter_mut().zip(bias).for_each(|(d, &b)| _ = d.write(b));
            }
            rows.into_remainder()
        }
    };
    rest.fill(MaybeUninit::new(T::zero()));
    // SAFETY: the loops wrote every whole plane or row, the fill the rest.
    unsafe { written(v) }
}

/// `v` filled with zeros.
fn zeroed<T: WithDType>(v: &mut [MaybeUninit<T>]) -> &mut [T] {
    v.fill(MaybeUninit::new(T::zero()));
    // SAFETY: the fill wrote every value.
    unsafe { written(v) }
}

/// The contiguous data of a CPU op's input.
pub(crate) fn input<'a, T: WithDType>(op: &str, s: &'a CpuStorage, l: &Layout) -> Result<&'a [T]> {
    let data = T::cpu_storage_as_slice(s)?;
    match l.contiguous_offsets() {
        Some((start, end)) => Ok(&data[start..end]),
        None => candle_core::bail!("{op}: the input must be contiguous"),
    }
}

/// Calls `f` with the contiguous CPU data of `t` (a backward pass reading a saved tensor).
fn with_data<T: WithDType, R>(
    op: &str,
    t: &Tensor,
    f: impl FnOnce(&[T]) -> Result<R>,
) -> Result<R> {
    let t = t.contiguous()?;
    let (storage, layout) = t.storage_and_layout();
    let Storage::Cpu(s) = &*storage else {
        candle_core::bail!("{op}: the backward pass runs on the CPU only");
    };
    f(input::<T>(op, s, layout)?)
}

/// The element types of the fused ops, with their transcendental functions at their own
/// precision: f32 takes `mmvae_kernels::math`'s, the functions inference computes with; f64
/// (the finite-difference tests) libm's.
pub(crate) trait Real: WithDType {
    fn exp(self) -> Self;
    /// Correctly rounded, as the inherent method.
    fn sqrt(self) -> Self;
    /// GELU of every value (`gelu::gelu_erf`).
    fn gelu(x: &[Self]) -> Vec<Self>;
    /// `dy · gelu'(x)` for every value.
    fn gelu_backward(x: &[Self], dy: &[Self]) -> Vec<Self>;
}

impl Real for f32 {
    #[inline(always)]
    fn exp(self) -> Self {
        mmvae_kernels::math::exp(self)
    }
    fn sqrt(self) -> Self {
        f32::sqrt(self)
    }
    fn gelu(x: &[f32]) -> Vec<f32> {
        let mut y = x.to_vec();
        mmvae_kernels::activations::bias_gelu_in_place(Isa::detect(), &mut y, &[]);
        y
    }
    fn gelu_backward(x: &[f32], dy: &[f32]) -> Vec<f32> {
        let mut dx = vec![0.0; x.len()];
        mmvae_kernels::activations::gelu_backward(Isa::detect(), &mut dx, x, dy);
        dx
    }
}

impl Real for f64 {
    fn exp(self) -> Self {
        f64::exp(self)
    }
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    fn gelu(x: &[f64]) -> Vec<f64> {
        map2_wide(x, x, |u, _| u * normal_cdf(u))
    }
    fn gelu_backward(x: &[f64], dy: &[f64]) -> Vec<f64> {
        const FRAC_1_SQRT_2PI: f64 = 0.398_942_280_401_432_7;
        map2_wide(x, dy, |u, g| {
            g * (normal_cdf(u) + u * FRAC_1_SQRT_2PI * (-0.5 * u * u).exp())
        })
    }
}

/// Φ(u) in f64.
fn normal_cdf(u: f64) -> f64 {
    0.5 * (1.0 + libm::erf(u * std::f64::consts::FRAC_1_SQRT_2))
}

/// What follows the bias.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Activation {
    Identity,
    Relu,
    Sigmoid,
}

impl Activation {
    /// The same by candle's ops (the non-CPU paths).
    pub(crate) fn composed(self, x: Tensor) -> Result<Tensor> {
        match self {
            Activation::Identity => Ok(x),
            Activation::Relu => x.relu(),
            Activation::Sigmoid => candle_nn::ops::sigmoid(&x),
        }
    }

    /// `v = act(v + bias)` over a layer's output (`wide`): `bias[c]` goes to the c-th of
    /// every `bias.len()` planes (a convolution's channels, `Bias::Planes`); no bias is
    /// `act(v)`. (The layers whose product can start from the bias do: `with_bias`.)
    fn apply_with_bias<T: Real>(self, v: &mut [T], bias: &[T]) {
        wide(BiasAct { v, bias, act: self })
    }

    /// `v = act(v)` (`wide`).
    fn apply<T: Real>(self, v: &mut [T]) {
        if self != Activation::Identity {
            self.apply_with_bias(v, &[])
        }
    }

    /// `dpre = dy * act'` from the activation's output y, with the bias's gradient (the sums
    /// of `dpre` over the values each bias value went to, as `layout` lays the bias out) added
    /// to `db` (`wide`). A plane's sum runs in 16 f64 lanes added pairwise at the end, so
    /// that it vectorises; a row layout adds each row into `db` in turn.
    fn back_with_bias<'a, T: WithDType>(
        self,
        (y, dy): (&'a [T], &'a [T]),
        dpre: &'a mut [MaybeUninit<T>],
        db: &mut [f64],
        layout: Bias,
    ) -> &'a [T] {
        wide(ActBack {
            y,
            dy,
            dpre,
            db,
            layout,
            act: self,
        })
    }
}

/// Adds the bias's gradient of the pre-activation gradient `d` to `db`
/// (`Activation::back_with_bias`).
#[inline(always)]
fn add_bias_grad<T: WithDType>(d: &[T], db: &mut [f64], layout: Bias) {
    let n = db.len();
    match layout {
        Bias::Planes => {
            let planes = d.chunks_exact(d.len() / n);
            for (plane, acc) in planes.zip((0..n).cycle()) {
                db[acc] += lane_sum(plane);
            }
        }
        Bias::Rows => {
            for row in d.chunks_exact(n) {
                db.iter_mut().zip(row).for_each(|(a, d)| *a += d.to_f64());
            }
        }
    }
}

struct ActBack<'a, 'b, T> {
    y: &'a [T],
    dy: &'a [T],
    dpre: &'a mut [MaybeUninit<T>],
    db: &'b mut [f64],
    layout: Bias,
    act: Activation,
}

impl<'a, T: WithDType> ActBack<'a, '_, T> {
    /// One loop per activation, so that none branches on it per value.
    #[inline(always)]
    fn each(self, f: impl Fn(T, T) -> T) -> &'a [T] {
        let dpre = &mut self.dpre[..self.y.len().min(self.dy.len())];
        for ((d, &y), &g) in dpre.iter_mut().zip(self.y).zip(self.dy) {
            d.write(f(y, g));
        }
        // SAFETY: the loop wrote every value of the slice.
        let dpre = unsafe { written(dpre) };
        add_bias_grad(dpre, self.db, self.layout);
        dpre
    }
}

impl<'a, T: WithDType> WithSimd for ActBack<'a, '_, T> {
    type Output = &'a [T];

    #[inline(always)]
    fn with_simd<S: Simd>(self, _: S) -> &'a [T] {
        let (zero, one) = (T::zero(), T::one());
        match self.act {
            Activation::Identity => {
                // `dpre` is `dy`: only the bias's gradient to add.
                add_bias_grad(self.dy, self.db, self.layout);
                self.dy
            }
            Activation::Relu => self.each(|y, g| if y > zero { g } else { zero }),
            Activation::Sigmoid => self.each(|y, g| g * y * (one - y)),
        }
    }
}

/// The sum of `v` in f64 (`mmvae_kernels::reduce::sum_of_f64`: 16 lanes added pairwise).
#[inline(always)]
fn lane_sum<T: WithDType>(v: &[T]) -> f64 {
    mmvae_kernels::reduce::sum_of_f64(v, v, |x, _| x.to_f64())
}

/// The sum of `f(a[i], b[i])` over two slices of one length, in f64 (as `lane_sum`).
#[inline(always)]
fn lane_sum_of<T: WithDType>(a: &[T], b: &[T], f: impl Fn(f64, f64) -> f64) -> f64 {
    mmvae_kernels::reduce::sum_of_f64(a, b, |x, y| f(x.to_f64(), y.to_f64()))
}

/// How a layer's bias lines up with its output (`with_bias`, `Activation::back_with_bias`).
#[derive(Clone, Copy)]
enum Bias {
    Planes,
    Rows,
}

struct BiasAct<'a, T> {
    v: &'a mut [T],
    bias: &'a [T],
    act: Activation,
}

/// One activation as a type, not a closure: a closure is compiled on its own, outside the
/// `wide` copy, and the fused multiply-adds of the kernels' exp then become library calls.
trait Act<T> {
    fn f(x: T) -> T;
}

struct IdentityAct;
impl<T> Act<T> for IdentityAct {
    #[inline(always)]
    fn f(x: T) -> T {
        x
    }
}

struct ReluAct;
impl<T: Real> Act<T> for ReluAct {
    #[inline(always)]
    fn f(x: T) -> T {
        if x < T::zero() {
            T::zero()
        } else {
            x
        }
    }
}

struct SigmoidAct;
impl<T: Real> Act<T> for SigmoidAct {
    #[inline(always)]
    fn f(x: T) -> T {
        T::one() / (T::one() + (T::zero() - x).exp())
    }
}

impl<T: Real> BiasAct<'_, T> {
    /// One loop per activation, so that none branches on it per value.
    #[inline(always)]
    fn each<A: Act<T>>(self) {
        let n = self.bias.len();
        if n == 0 {
            for x in self.v.iter_mut() {
                *x = A::f(*x);
            }
            return;
        }
        let cells = self.v.len() / n;
        for (plane, &b) in self.v.chunks_exact_mut(cells).zip(self.bias.iter().cycle()) {
            for x in plane.iter_mut() {
                *x = A::f(*x + b);
            }
        }
    }
}

impl<T: Real> WithSimd for BiasAct<'_, T> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: Simd>(self, _: S) {
        match self.act {
            Activation::Identity => self.each::<IdentityAct>(),
            Activation::Relu => self.each::<ReluAct>(),
            Activation::Sigmoid => self.each::<SigmoidAct>(),
        }
    }
}

/// Runs `$body` with `$t` bound to the element type of a CPU storage (f32 or f64).
macro_rules! float_dispatch {
    ($op:expr, $storage:expr, $t:ident => $body:expr) => {
        match $storage {
            candle_core::CpuStorage::F32(_) => {
                type $t = f32;
                $body
            }
            candle_core::CpuStorage::F64(_) => {
                type $t = f64;
                $body
            }
            other => candle_core::bail!(
                "{}: unsupported dtype {:?}",
                $op,
                candle_core::backend::BackendStorage::dtype(other)
            ),
        }
    };
}
pub(crate) use float_dispatch;

/// Runs `$body` with `$t` bound to the element type of a tensor's dtype (f32 or f64).
macro_rules! dtype_dispatch {
    ($op:expr, $dtype:expr, $t:ident => $body:expr) => {
        match $dtype {
            candle_core::DType::F32 => {
                type $t = f32;
                $body
            }
            candle_core::DType::F64 => {
                type $t = f64;
                $body
            }
            other => candle_core::bail!("{}: unsupported dtype {:?}", $op, other),
        }
    };
}
pub(crate) use dtype_dispatch;

/// The backward pass of a layer op (input x, weight w, output y, bias of `outs` values): `f`
/// gets the four tensors' data and whether x needs a gradient (it does not when nothing
/// trainable feeds it: an image straight from the batch), and returns (dx if needed, dw, db),
/// made tensors of their shapes.
fn layer_grads<T: WithDType>(
    op: &str,
    [x, w, y, dy]: [&Tensor; 4],
    outs: usize,
    f: impl FnOnce([&[T]; 4], bool) -> (Option<Vec<T>>, Vec<T>, Vec<T>),
) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
    let need_dx = x.track_op();
    let (dx, dw, db) = with_data::<T, _>(op, x, |xs| {
        with_data(op, w, |ws| {
            with_data(op, y, |ys| {
                with_data(op, dy, |g| Ok(f([xs, ws, ys, g], need_dx)))
            })
        })
    })?;
    Ok((
        dx.map(|dx| output(dx, x.dims())).transpose()?,
        Some(output(dw, w.dims())?),
        Some(output(db, &[outs])?),
    ))
}

/// Whether a matrix operand is stored as given or transposed.
#[derive(Clone, Copy, PartialEq, Eq)]
pub(crate) enum Form {
    /// (rows, cols) row-major.
    AsIs,
    /// The transpose stored row-major: (cols, rows).
    Transposed,
}

/// `dst (m, n) [+]= a (m, k) * b (k, n)`, all row-major, on this thread (the callers' workers
/// are the parallelism); `Accum::Add` adds to `dst` instead of overwriting it (the operand
/// vocabulary of `mmvae_kernels::gemm`, whose fixed-order product inference runs).
#[allow(clippy::too_many_arguments)]
pub(crate) fn matmul<T: WithDType>(
    dst: &mut [T],
    a: &[T],
    a_form: Form,
    b: &[T],
    b_form: Form,
    dims: (usize, usize, usize),
    accum: Accum,
) {
    // SAFETY: `dst` is initialised, so gemm may read it to accumulate.
    unsafe {
        product(
            dst.as_mut_ptr(),
            dst.len(),
            (a, a_form),
            (b, b_form),
            dims,
            accum,
        )
    }
}

/// `a (m, k) * b (k, n)` written into the first m x n values of `dst` and returned: a fresh
/// buffer needs no zero-fill first, since gemm writes every value without reading it.
pub(crate) fn matmul_fresh<'a, T: WithDType>(
    dst: &'a mut [MaybeUninit<T>],
    a: (&[T], Form),
    b: (&[T], Form),
    dims: (usize, usize, usize),
) -> &'a mut [T] {
    let (m, n, _) = dims;
    // SAFETY: with `Accum::Replace`, gemm's alpha is 0 and it writes each of the m x n values
    // (asserted to fit) without reading any; so they are then all written.
    unsafe {
        product(
            dst.as_mut_ptr().cast(),
            dst.len(),
            a,
            b,
            dims,
            Accum::Replace,
        );
        written(&mut dst[..m * n])
    }
}

/// `a (m, k) * b (k, n)` as a new vector of m x n values (`matmul_fresh`).
pub(crate) fn matmul_vec<T: WithDType>(
    a: (&[T], Form),
    b: (&[T], Form),
    dims: (usize, usize, usize),
) -> Vec<T> {
    let len = dims.0 * dims.1;
    let mut v = Vec::with_capacity(len);
    matmul_fresh(&mut v.spare_capacity_mut()[..len], a, b, dims);
    // Left unfilled for speed (`fused::written` says what it saves).
    // SAFETY: `matmul_fresh` wrote all m x n values.
    unsafe { v.set_len(len) };
    v
}

/// gemm on `dst`, `len` values from its pointer (`matmul`).
///
/// # Safety
/// `dst` addresses `len` writable values that alias neither input, initialised where
/// adding (`Accum::Add`).
unsafe fn product<T: WithDType>(
    dst: *mut T,
    len: usize,
    (a, a_form): (&[T], Form),
    (b, b_form): (&[T], Form),
    (m, n, k): (usize, usize, usize),
    accum: Accum,
) {
    let accumulate = accum == Accum::Add;
    assert!(
        len >= m * n && a.len() >= m * k && b.len() >= k * n,
        "matmul sizes"
    );
    let (a_rs, a_cs) = match a_form {
        Form::AsIs => (k, 1),
        Form::Transposed => (1, m),
    };
    let (b_rs, b_cs) = match b_form {
        Form::AsIs => (n, 1),
        Form::Transposed => (1, k),
    };
    // SAFETY: the slices hold the m x n, m x k and k x n elements those strides address
    // (asserted above), and the caller's `dst` aliases neither input.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst,
            1,
            n as isize,
            accumulate,
            a.as_ptr(),
            a_cs as isize,
            a_rs as isize,
            b.as_ptr(),
            b_cs as isize,
            b_rs as isize,
            if accumulate { T::one() } else { T::zero() },
            T::one(),
            false,
            false,
            false,
            gemm::Parallelism::None,
        )
    }
}

/// A tensor of `shape` from `data`, on the CPU.
fn output<T: WithDType>(data: Vec<T>, shape: &[usize]) -> Result<Tensor> {
    Tensor::from_vec(data, shape, &candle_core::Device::Cpu)
}

#[cfg(test)]
mod tests {
    use super::Real;
    use mmvae_kernels::Isa;

    /// Every instruction set this CPU has gives the scalar copy's bits, through the kernels'
    /// exp and erf (which hold to f64 in mmvae-kernels' own tests).
    #[test]
    fn the_wide_map_gives_the_scalar_loops_bits() {
        let a: Vec<f32> = (0..1000).map(|i| (i as f32 - 500.0) * 0.013).collect();
        let b: Vec<f32> = a.iter().map(|x| x.sin()).collect();
        let f = |x: f32, g: f32| g * mmvae_kernels::math::erf(x) + Real::exp(x) / (1.0 + x * x);
        let scalar = Isa::Scalar.run(super::Map2 { a: &a, b: &b, f });
        assert_eq!(scalar.len(), a.len());
        for isa in Isa::available().into_iter().flatten() {
            let wide = isa.run(super::Map2 { a: &a, b: &b, f });
            assert!(
                wide.iter()
                    .zip(&scalar)
                    .all(|(x, y)| x.to_bits() == y.to_bits()),
                "{}",
                isa.name()
            );
        }
    }

    /// The f32 GELU is the one inference computes, and its derivative is the slope.
    #[test]
    fn f32_gelu_is_the_kernels_and_its_backward_the_slope() {
        let x: Vec<f32> = (-400..400).map(|i| i as f32 * 0.02).collect();
        let y = <f32 as Real>::gelu(&x);
        for (&u, &g) in x.iter().zip(&y) {
            assert_eq!(g.to_bits(), mmvae_kernels::math::gelu(u).to_bits());
        }
        let dx = <f32 as Real>::gelu_backward(&x, &vec![1.0; x.len()]);
        for i in 1..x.len() - 1 {
            let slope = (y[i + 1] - y[i - 1]) / (x[i + 1] - x[i - 1]);
            assert!(
                (slope - dx[i]).abs() < 2e-3,
                "{}: {slope} against {}",
                x[i],
                dx[i]
            );
        }
    }
}

#[cfg(test)]
pub(crate) mod testing {
    //! Gradient checks shared by the op tests: central finite differences in f64.
    use candle_core::{DType, Device, Tensor, Var};

    use crate::noise::Noise;

    pub fn random_f64(shape: &[usize], seed: u64) -> Var {
        let n = shape.iter().product();
        let v: Vec<f64> = Noise::new(seed, 7)
            .normal_vec(n)
            .into_iter()
            .map(f64::from)
            .collect();
        Var::from_tensor(&Tensor::from_vec(v, shape, &Device::Cpu).unwrap()).unwrap()
    }

    /// Random variables of the given (shape, seed)s, in `dtype`.
    pub fn random_vars(specs: &[(&[usize], u64)], dtype: DType) -> Vec<Var> {
        specs
            .iter()
            .map(|(shape, seed)| {
                let t = random_f64(shape, *seed)
                    .as_tensor()
                    .to_dtype(dtype)
                    .unwrap();
                Var::from_tensor(&t).unwrap()
            })
            .collect()
    }

    /// `<f(inputs), probe>` for a fixed random probe of the output's shape.
    pub fn functional(out: &Tensor, seed: u64) -> Tensor {
        let probe = random_f64(out.dims(), seed);
        (out * probe.as_tensor()).unwrap().sum_all().unwrap()
    }

    /// Holds the analytic gradient of `<f(inputs), probe>` for every input to central
    /// differences (step 1e-6, f64) within `tol` of the gradient's largest entry.
    pub fn check_gradients(inputs: &[Var], f: &dyn Fn(&[Tensor]) -> Tensor, tol: f64) {
        let xs: Vec<Tensor> = inputs.iter().map(|v| v.as_tensor().clone()).collect();
        let grads = functional(&f(&xs), 11).backward().unwrap();
        for (i, v) in inputs.iter().enumerate() {
            let analytic: Vec<f64> = grads
                .get(v.as_tensor())
                .unwrap_or_else(|| panic!("no gradient for input {i}"))
                .flatten_all()
                .unwrap()
                .to_vec1()
                .unwrap();
            let base: Vec<f64> = v.as_tensor().flatten_all().unwrap().to_vec1().unwrap();
            let scale = analytic.iter().fold(1e-12f64, |m, g| m.max(g.abs()));
            for j in 0..base.len() {
                let at = |delta: f64| {
                    let mut p = base.clone();
                    p[j] += delta;
                    let mut moved = xs.clone();
                    moved[i] = Tensor::from_vec(p, v.as_tensor().dims(), &Device::Cpu).unwrap();
                    functional(&f(&moved), 11).to_scalar::<f64>().unwrap()
                };
                let h = 1e-6;
                let numeric = (at(h) - at(-h)) / (2.0 * h);
                assert!(
                    (numeric - analytic[j]).abs() <= tol * scale,
                    "input {i}[{j}]: analytic {} vs finite differences {numeric}",
                    analytic[j]
                );
            }
        }
    }

    /// `f(x, params)` with `x` tracked (a variable) and untracked (a plain tensor of the same
    /// values): the untracked input gets no gradient, and every parameter the same gradient.
    pub fn check_untracked_input(
        x: &Var,
        params: &[Var],
        f: &dyn Fn(&Tensor, &[Tensor]) -> Tensor,
    ) {
        let plain = Tensor::from_vec(
            x.as_tensor()
                .flatten_all()
                .unwrap()
                .to_vec1::<f64>()
                .unwrap(),
            x.dims(),
            &Device::Cpu,
        )
        .unwrap();
        let ps: Vec<Tensor> = params.iter().map(|v| v.as_tensor().clone()).collect();
        let tracked = functional(&f(x.as_tensor(), &ps), 11).backward().unwrap();
        let untracked = functional(&f(&plain, &ps), 11).backward().unwrap();
        assert!(tracked.get(x.as_tensor()).is_some());
        assert!(untracked.get(&plain).is_none());
        for p in &ps {
            let (a, b) = (tracked.get(p).unwrap(), untracked.get(p).unwrap());
            assert_eq!(max_diff(a, b), 0.0);
        }
    }

    /// Largest absolute difference of two tensors of one shape, as f64.
    pub fn max_diff(a: &Tensor, b: &Tensor) -> f64 {
        assert_eq!(a.dims(), b.dims());
        let d = (a.to_dtype(DType::F64).unwrap() - b.to_dtype(DType::F64).unwrap()).unwrap();
        d.abs()
            .unwrap()
            .flatten_all()
            .unwrap()
            .max(0)
            .unwrap()
            .to_scalar()
            .unwrap()
    }

    /// Output and every input's gradient of `fused` against `composed` (the elementary ops it
    /// replaces), in the inputs' dtype, within `tol` absolute.
    pub fn check_against(
        inputs: &[Var],
        fused: &dyn Fn(&[Tensor]) -> Tensor,
        composed: &dyn Fn(&[Tensor]) -> Tensor,
        tol: f64,
    ) {
        let xs: Vec<Tensor> = inputs.iter().map(|v| v.as_tensor().clone()).collect();
        let (a, b) = (fused(&xs), composed(&xs));
        assert!(
            max_diff(&a, &b) <= tol,
            "forward differs by {}",
            max_diff(&a, &b)
        );
        let to_probe = |t: &Tensor| t.to_dtype(DType::F64).unwrap();
        let ga = functional(&to_probe(&a), 5).backward().unwrap();
        let gb = functional(&to_probe(&b), 5).backward().unwrap();
        for (i, v) in inputs.iter().enumerate() {
            let (da, db) = (
                ga.get(v.as_tensor()).unwrap(),
                gb.get(v.as_tensor()).unwrap(),
            );
            assert!(
                max_diff(da, db) <= tol,
                "input {i}: gradient differs by {}",
                max_diff(da, db)
            );
        }
    }
}
