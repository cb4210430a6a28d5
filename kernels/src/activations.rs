//! Element-wise activations, the row softmax and LayerNorm over f32 slices, in place where they
//! can be: the one definition that training's fused ops and inference both run.

use pulp::{Simd, WithSimd};

use crate::math::{exp_n, gelu_grad_n, gelu_n};
use crate::reduce::{max_v, sum_v};
use crate::tail;
use crate::Isa;

/// A function of vectors, applied to `N` at once: a long function runs them step by step
/// (`math::exp_n`), N independent chains side by side. A trait, not a closure: a closure is
/// compiled on its own, outside the instruction set's copy, and its vector operations become
/// calls.
trait Unary {
    fn apply<S: Simd, const N: usize>(&self, s: S, v: [S::f32s; N]) -> [S::f32s; N];
}

/// A function of two vectors (as [`Unary`]).
trait Binary {
    fn apply<S: Simd, const N: usize>(
        &self,
        s: S,
        a: [S::f32s; N],
        b: [S::f32s; N],
    ) -> [S::f32s; N];
}

/// Vectors that the slice loops hand a function at once: four chains of GELU or exp side by
/// side keep both multiply-add units busy (paper generate's GELU pass 14 % of the call, one
/// vector at a time).
const GROUP: usize = 4;

/// Rows that the row kernels (LayerNorm, softmax) take at once, each step across all of them:
/// a row of a few dozen values is one chain of dependent sums and a division, too short to
/// keep the units busy on its own.
const ROWS: usize = 4;

/// The first [`GROUP`] vectors of `v`.
#[inline(always)]
fn group<S: Simd>(v: &[S::f32s]) -> [S::f32s; GROUP] {
    [v[0], v[1], v[2], v[3]]
}

/// `x = f(x)` over groups of whole vectors, whole vectors and a zero-padded last one.
#[inline(always)]
fn map_in_place<S: Simd>(s: S, x: &mut [f32], f: &impl Unary) {
    let (head, tail) = S::as_mut_simd_f32s(x);
    let mut groups = head.chunks_exact_mut(GROUP);
    for g in &mut groups {
        let out = f.apply(s, group::<S>(g));
        g.copy_from_slice(&out);
    }
    for v in groups.into_remainder() {
        *v = f.apply(s, [*v])[0];
    }
    if !tail.is_empty() {
        let [t] = f.apply(s, [tail::load(s, tail)]);
        tail::store(s, tail, t, 0);
    }
}

/// `x = f(x, b)` over the first `min(x.len(), b.len())` values, by groups of whole vectors,
/// whole vectors and a last partial one.
#[inline(always)]
fn zip_map_in_place<S: Simd>(s: S, x: &mut [f32], b: &[f32], f: &impl Binary) {
    let n = x.len().min(b.len());
    let (xh, xt) = S::as_mut_simd_f32s(&mut x[..n]);
    let (bh, bt) = S::as_simd_f32s(&b[..n]);
    let mut groups = xh.chunks_exact_mut(GROUP);
    let mut bg = bh.chunks_exact(GROUP);
    for (g, y) in (&mut groups).zip(&mut bg) {
        let out = f.apply(s, group::<S>(g), group::<S>(y));
        g.copy_from_slice(&out);
    }
    for (v, &y) in groups.into_remainder().iter_mut().zip(bg.remainder()) {
        *v = f.apply(s, [*v], [y])[0];
    }
    if !xt.is_empty() {
        let [t] = f.apply(s, [tail::load(s, xt)], [tail::load(s, bt)]);
        tail::store(s, xt, t, 0);
    }
}

struct Relu;
impl Unary for Relu {
    /// select, not max: the same value for NaN on every instruction set
    #[inline(always)]
    fn apply<S: Simd, const N: usize>(&self, s: S, v: [S::f32s; N]) -> [S::f32s; N] {
        let zero = s.splat_f32s(0.0);
        let mut out = v;
        for o in &mut out {
            *o = s.select_f32s(s.less_than_f32s(*o, zero), zero, *o);
        }
        out
    }
}

struct Gelu;
impl Unary for Gelu {
    #[inline(always)]
    fn apply<S: Simd, const N: usize>(&self, s: S, v: [S::f32s; N]) -> [S::f32s; N] {
        gelu_n(s, v)
    }
}

/// `scale · v`.
struct Scaled(f32);
impl Unary for Scaled {
    #[inline(always)]
    fn apply<S: Simd, const N: usize>(&self, s: S, v: [S::f32s; N]) -> [S::f32s; N] {
        let mut out = v;
        for o in &mut out {
            *o = s.mul_f32s(*o, s.splat_f32s(self.0));
        }
        out
    }
}

/// `e^(scale · v - top)`, the product rounded first (no fused multiply-add).
struct ExpScaledBelow(f32, f32);
impl Unary for ExpScaledBelow {
    #[inline(always)]
    fn apply<S: Simd, const N: usize>(&self, s: S, v: [S::f32s; N]) -> [S::f32s; N] {
        let mut below = v;
        for b in &mut below {
            let scaled = s.mul_f32s(*b, s.splat_f32s(self.0));
            *b = s.sub_f32s(scaled, s.splat_f32s(self.1));
        }
        exp_n(s, below)
    }
}

/// `dy · gelu'(x)`.
struct GeluGrad;
impl Binary for GeluGrad {
    #[inline(always)]
    fn apply<S: Simd, const N: usize>(
        &self,
        s: S,
        x: [S::f32s; N],
        dy: [S::f32s; N],
    ) -> [S::f32s; N] {
        let mut out = gelu_grad_n(s, x);
        for (o, &d) in out.iter_mut().zip(&dy) {
            *o = s.mul_f32s(d, *o);
        }
        out
    }
}

/// `gelu(x + bias)`.
struct BiasGelu;
impl Binary for BiasGelu {
    #[inline(always)]
    fn apply<S: Simd, const N: usize>(
        &self,
        s: S,
        x: [S::f32s; N],
        bias: [S::f32s; N],
    ) -> [S::f32s; N] {
        let mut u = x;
        for (u, &b) in u.iter_mut().zip(&bias) {
            *u = s.add_f32s(*u, b);
        }
        gelu_n(s, u)
    }
}

/// `x = max(x, 0)` element-wise.
pub fn relu_in_place(isa: Isa, x: &mut [f32]) {
    struct K<'a>(&'a mut [f32]);
    impl WithSimd for K<'_> {
        type Output = ();
        #[inline(always)]
        fn with_simd<S: Simd>(self, s: S) {
            map_in_place(s, self.0, &Relu);
        }
    }
    isa.run(K(x))
}

/// `x (rows, n) = gelu(x + bias (n,))` ([`crate::math::gelu`]); no bias is `gelu(x)`.
pub fn bias_gelu_in_place(isa: Isa, x: &mut [f32], bias: &[f32]) {
    struct K<'a>(&'a mut [f32], &'a [f32]);
    impl WithSimd for K<'_> {
        type Output = ();
        #[inline(always)]
        fn with_simd<S: Simd>(self, s: S) {
            let (x, bias) = (self.0, self.1);
            if bias.is_empty() {
                return map_in_place(s, x, &Gelu);
            }
            for row in x.chunks_exact_mut(bias.len()) {
                zip_map_in_place(s, row, bias, &BiasGelu);
            }
        }
    }
    isa.run(K(x, bias))
}

/// `dx = dy · gelu'(x)` ([`crate::math::gelu_grad`]) over slices of one length.
pub fn gelu_backward(isa: Isa, dx: &mut [f32], x: &[f32], dy: &[f32]) {
    struct K<'a>(&'a mut [f32], &'a [f32], &'a [f32]);
    impl WithSimd for K<'_> {
        type Output = ();
        #[inline(always)]
        fn with_simd<S: Simd>(self, s: S) {
            let K(dx, x, dy) = self;
            let n = dx.len().min(x.len());
            dx[..n].copy_from_slice(&x[..n]);
            zip_map_in_place(s, &mut dx[..n], dy, &GeluGrad);
        }
    }
    isa.run(K(dx, x, dy))
}

/// Each row of `cols` values: `x = softmax(scale · x)`, max-subtracted, so a row of one value
/// gives exactly 1. `scale · x` is rounded before the subtraction, as when scaled in a pass of
/// its own; the max is taken before scaling, the same value for `scale > 0` (rounding is
/// monotonic), and any other scale gets that pass.
pub fn softmax_rows(isa: Isa, x: &mut [f32], cols: usize, scale: f32) {
    struct K<'a>(&'a mut [f32], usize, f32);
    impl WithSimd for K<'_> {
        type Output = ();
        #[inline(always)]
        fn with_simd<S: Simd>(self, s: S) {
            let K(x, cols, scale) = self;
            let grouped = x.len() / (ROWS * cols) * (ROWS * cols);
            let (x, rest) = x.split_at_mut(grouped);
            for rows in x.chunks_exact_mut(ROWS * cols) {
                softmax_group::<S, ROWS>(s, rows, cols, scale);
            }
            for row in rest.chunks_exact_mut(cols) {
                softmax_group::<S, 1>(s, row, cols, scale);
            }
        }
    }
    if cols > 0 {
        isa.run(K(x, cols, scale))
    }
}

/// [`softmax_rows`] of `R` rows of `cols` values, each step across the rows before the next
/// (as [`normalize_rows`]): the same operations on each row as alone.
#[inline(always)]
fn softmax_group<S: Simd, const R: usize>(s: S, x: &mut [f32], cols: usize, scale: f32) {
    let scale = if scale > 0.0 {
        scale
    } else {
        map_in_place(s, &mut x[..R * cols], &Scaled(scale));
        1.0
    };
    let mut top = [0.0f32; R];
    for (r, t) in top.iter_mut().enumerate() {
        *t = max_v(s, &x[r * cols..][..cols]) * scale;
    }
    for (r, &t) in top.iter().enumerate() {
        map_in_place(s, &mut x[r * cols..][..cols], &ExpScaledBelow(scale, t));
    }
    let mut inv = [0.0f32; R];
    for (r, i) in inv.iter_mut().enumerate() {
        *i = 1.0 / sum_v(s, &x[r * cols..][..cols]);
    }
    for (r, &i) in inv.iter().enumerate() {
        for v in &mut x[r * cols..][..cols] {
            *v *= i;
        }
    }
}

/// LayerNorm eps of every transformer layer (torch's default).
pub const LAYER_NORM_EPS: f32 = 1e-5;

/// `out (rows, d) = (x - mean) / sqrt(var + eps) · weight + bias`, each row on its own (biased
/// variance, eps inside the square root, as torch).
pub fn layer_norm(
    isa: Isa,
    out: &mut [f32],
    x: &[f32],
    weight: &[f32],
    bias: &[f32],
    rows: usize,
    d: usize,
) {
    struct K<'a> {
        out: &'a mut [f32],
        x: &'a [f32],
        weight: &'a [f32],
        bias: &'a [f32],
        d: usize,
    }
    impl WithSimd for K<'_> {
        type Output = ();
        #[inline(always)]
        fn with_simd<S: Simd>(self, s: S) {
            let d = self.d;
            let (weight, bias) = (&self.weight[..d], &self.bias[..d]);
            let grouped = self.x.len() / (ROWS * d) * (ROWS * d);
            let (out, out_rest) = self.out.split_at_mut(grouped);
            let (x, x_rest) = self.x.split_at(grouped);
            for (o, x) in out.chunks_exact_mut(ROWS * d).zip(x.chunks_exact(ROWS * d)) {
                normalize_rows::<S, ROWS>(s, o, x, weight, bias, d);
            }
            for (o, x) in out_rest.chunks_exact_mut(d).zip(x_rest.chunks_exact(d)) {
                normalize_rows::<S, 1>(s, o, x, weight, bias, d);
            }
        }
    }
    if d == 0 {
        return;
    }
    isa.run(K {
        out: &mut out[..rows * d],
        x: &x[..rows * d],
        weight,
        bias,
        d,
    })
}

/// LayerNorm of `R` rows of `d` values (`x`, `out` each `R · d`), each step across the rows
/// before the next: the rows' chains (sum, deviations, sum, square root) run side by side
/// where one row's would keep the units waiting. The same operations on each row as alone.
#[inline(always)]
fn normalize_rows<S: Simd, const R: usize>(
    s: S,
    out: &mut [f32],
    x: &[f32],
    weight: &[f32],
    bias: &[f32],
    d: usize,
) {
    let mut mean = [0.0f32; R];
    for (r, m) in mean.iter_mut().enumerate() {
        *m = sum_v(s, &x[r * d..][..d]) / d as f32;
    }
    // the squared deviations go through `out` first, so their sum vectorises
    for (r, &m) in mean.iter().enumerate() {
        for (oi, &xi) in out[r * d..][..d].iter_mut().zip(&x[r * d..][..d]) {
            *oi = (xi - m) * (xi - m);
        }
    }
    let mut inv = [s.splat_f32s(0.0); R];
    for (r, inv) in inv.iter_mut().enumerate() {
        let var = sum_v(s, &out[r * d..][..d]) / d as f32;
        // on the vector unit: correctly rounded as the scalar ones, and no library call
        // (libm's sqrtf without std)
        let root = s.sqrt_f32s(s.splat_f32s(var + LAYER_NORM_EPS));
        *inv = s.div_f32s(s.splat_f32s(1.0), root);
    }
    for r in 0..R {
        let (mean, inv) = (s.splat_f32s(mean[r]), inv[r]);
        let (oh, ot) = S::as_mut_simd_f32s(&mut out[r * d..][..d]);
        let (xh, xt) = S::as_simd_f32s(&x[r * d..][..d]);
        let (wh, wt) = S::as_simd_f32s(weight);
        let (bh, bt) = S::as_simd_f32s(bias);
        for (((oi, &xi), &w), &b) in oh.iter_mut().zip(xh).zip(wh).zip(bh) {
            *oi = s.mul_add_f32s(s.mul_f32s(s.sub_f32s(xi, mean), inv), w, b);
        }
        if !ot.is_empty() {
            let (xi, w, b) = (tail::load(s, xt), tail::load(s, wt), tail::load(s, bt));
            let t = s.mul_add_f32s(s.mul_f32s(s.sub_f32s(xi, mean), inv), w, b);
            tail::store(s, ot, t, 0);
        }
    }
}
