//! Convolution and transposed convolution as unfold + one matrix product, for training on CPU.
//!
//! candle's CPU backward of `conv2d` runs `conv_transpose2d` (a direct loop of short dot
//! products) and a `conv2d` with the whole gradient map as its kernel; profiled on the
//! `cpu-small` image encoder and decoder, those took about 60 % of a training step. Here both
//! layers are an im2col / col2im pair around one large matrix product: the two unfold ops are
//! each other's adjoints (so each is the other's backward) and the products' gradients are
//! large GEMMs. On other devices the layers call candle's own kernels with the same weights.

use candle_core::{CpuStorage, CustomOp1, Layout, Result, Shape, Tensor};
use candle_nn::VarBuilder;
use mmvae_runtime::ConvSpec;
use rayon::prelude::*;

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
    fn patch(&self) -> usize {
        self.channels * self.kernel * self.kernel
    }

    /// Calls `f(column run, image run)` for every run of column entries of one sample that
    /// read consecutive pixels of one image row (taps in the padding read nothing): the one map
    /// both directions share. A run is (start, length) in each buffer.
    fn for_each_run(&self, mut f: impl FnMut(usize, usize, usize)) {
        let (k, plane, patch) = (self.kernel, self.size * self.size, self.patch());
        let (s, p, n) = (self.stride, self.padding, self.size);
        for oy in 0..self.out {
            for ox in 0..self.out {
                let row = (oy * self.out + ox) * patch;
                // Kernel columns kx in [kx0, kx1) land inside the image row.
                let x0 = ox * s;
                let kx0 = p.saturating_sub(x0);
                let kx1 = k.min((n + p).saturating_sub(x0));
                if kx0 >= kx1 {
                    continue;
                }
                for ky in 0..k {
                    let Some(y) = (oy * s + ky).checked_sub(p).filter(|&y| y < n) else {
                        continue;
                    };
                    for c in 0..self.channels {
                        let col = row + (c * k + ky) * k + kx0;
                        f(col, c * plane + y * n + x0 + kx0 - p, kx1 - kx0);
                    }
                }
            }
        }
    }

    /// One sample: image (channels, size, size) -> columns (out * out, channels * k * k).
    fn im2col(&self, img: &[f32], cols: &mut [f32]) {
        cols.fill(0.0);
        self.for_each_run(|col, at, len| {
            cols[col..col + len].copy_from_slice(&img[at..at + len]);
        });
    }

    /// One sample: columns -> image, summing every column entry into the pixel it reads.
    fn col2im(&self, cols: &[f32], img: &mut [f32]) {
        img.fill(0.0);
        self.for_each_run(|col, at, len| {
            for (d, v) in img[at..at + len].iter_mut().zip(&cols[col..col + len]) {
                *d += v;
            }
        });
    }
}

/// The input of a CPU unfold op as a contiguous f32 slice.
fn cpu_f32<'a>(op: &str, storage: &'a CpuStorage, layout: &Layout) -> Result<&'a [f32]> {
    let CpuStorage::F32(data) = storage else {
        candle_core::bail!("{op}: only f32 tensors are supported");
    };
    match layout.contiguous_offsets() {
        Some((start, end)) => Ok(&data[start..end]),
        None => candle_core::bail!("{op}: the input must be contiguous"),
    }
}

/// (b, channels, size, size) -> (b, out * out, channels * k * k).
struct Im2Col(Unfold);

/// (b, out * out, channels * k * k) -> (b, channels, size, size), the adjoint of [`Im2Col`].
struct Col2Im(Unfold);

impl CustomOp1 for Im2Col {
    fn name(&self) -> &'static str {
        "im2col"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let g = self.0;
        let (b, c, h, w) = layout.shape().dims4()?;
        if (c, h, w) != (g.channels, g.size, g.size) {
            candle_core::bail!("im2col: input {:?} does not match {g:?}", layout.shape());
        }
        let img = cpu_f32("im2col", storage, layout)?;
        let per = g.out * g.out * g.patch();
        let mut cols = vec![0f32; b * per];
        cols.par_chunks_exact_mut(per)
            .zip(img.par_chunks_exact(c * h * w))
            .for_each(|(dst, src)| g.im2col(src, dst));
        Ok((
            CpuStorage::F32(cols),
            Shape::from((b, g.out * g.out, g.patch())),
        ))
    }

    fn bwd(&self, _arg: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(grad.contiguous()?.apply_op1_no_bwd(&Col2Im(self.0))?))
    }
}

impl CustomOp1 for Col2Im {
    fn name(&self) -> &'static str {
        "col2im"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let g = self.0;
        let (b, cells, patch) = layout.shape().dims3()?;
        if (cells, patch) != (g.out * g.out, g.patch()) {
            candle_core::bail!("col2im: input {:?} does not match {g:?}", layout.shape());
        }
        let cols = cpu_f32("col2im", storage, layout)?;
        let per = g.channels * g.size * g.size;
        let mut img = vec![0f32; b * per];
        img.par_chunks_exact_mut(per)
            .zip(cols.par_chunks_exact(cells * patch))
            .for_each(|(dst, src)| g.col2im(src, dst));
        Ok((
            CpuStorage::F32(img),
            Shape::from((b, g.channels, g.size, g.size)),
        ))
    }

    fn bwd(&self, _arg: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(grad.contiguous()?.apply_op1_no_bwd(&Im2Col(self.0))?))
    }
}

/// `x` unfolded with a backward pass (the ops above take gradients through `apply_op1`).
fn im2col(x: &Tensor, g: Unfold) -> Result<Tensor> {
    x.contiguous()?.apply_op1(Im2Col(g))
}

fn col2im(x: &Tensor, g: Unfold) -> Result<Tensor> {
    x.contiguous()?.apply_op1(Col2Im(g))
}

/// A 2-D convolution, weight (out, in, k, k) and bias (out), named as candle-nn names them.
pub struct Conv {
    weight: Tensor,
    bias: Tensor,
    spec: ConvSpec,
}

impl Conv {
    pub fn load(inp: usize, spec: &ConvSpec, vb: VarBuilder) -> Result<Self> {
        let k = spec.kernel;
        Ok(Self {
            weight: vb.get((spec.out, inp, k, k), "weight")?,
            bias: vb.get(spec.out, "bias")?,
            spec: *spec,
        })
    }

    /// (b, in, s, s) -> (b, out, s', s').
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let s = &self.spec;
        if !x.device().is_cpu() {
            let y = x.conv2d(&self.weight, s.padding, s.stride, 1, 1)?;
            return y.broadcast_add(&self.bias.reshape((1, s.out, 1, 1))?);
        }
        let (b, c, size, _) = x.dims4()?;
        let out = (size + 2 * s.padding - s.kernel) / s.stride + 1;
        let g = Unfold {
            channels: c,
            size,
            kernel: s.kernel,
            stride: s.stride,
            padding: s.padding,
            out,
        };
        let cols = im2col(x, g)?.reshape((b * out * out, g.patch()))?;
        let w = self.weight.reshape((s.out, g.patch()))?;
        let y = cols.matmul(&w.t()?)?.broadcast_add(&self.bias)?;
        y.reshape((b, out * out, s.out))?
            .transpose(1, 2)?
            .reshape((b, s.out, out, out))
    }
}

/// A 2-D transposed convolution, weight (in, out, k, k) and bias (out), as candle-nn names them.
pub struct ConvTranspose {
    weight: Tensor,
    bias: Tensor,
    spec: ConvSpec,
}

impl ConvTranspose {
    pub fn load(inp: usize, spec: &ConvSpec, vb: VarBuilder) -> Result<Self> {
        let k = spec.kernel;
        Ok(Self {
            weight: vb.get((inp, spec.out, k, k), "weight")?,
            bias: vb.get(spec.out, "bias")?,
            spec: *spec,
        })
    }

    /// (b, in, h, h) -> (b, out, (h - 1) * stride - 2 * padding + k, same).
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let s = &self.spec;
        let bias = self.bias.reshape((1, s.out, 1, 1))?;
        if !x.device().is_cpu() {
            let y = x.conv_transpose2d(&self.weight, s.padding, 0, s.stride, 1)?;
            return y.broadcast_add(&bias);
        }
        let (b, inp, h, _) = x.dims4()?;
        let g = Unfold {
            channels: s.out,
            size: (h - 1) * s.stride + s.kernel - 2 * s.padding,
            kernel: s.kernel,
            stride: s.stride,
            padding: s.padding,
            out: h,
        };
        // Every input cell scatters its channel vector times the kernel into its output patch.
        let cells = x.permute((0, 2, 3, 1))?.reshape((b * h * h, inp))?;
        let cols = cells.matmul(&self.weight.reshape((inp, g.patch()))?)?;
        col2im(&cols.reshape((b, h * h, g.patch()))?, g)?.broadcast_add(&bias)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    use crate::noise::Noise;

    fn random(shape: &[usize], seed: u64) -> Var {
        let n = shape.iter().product();
        let v = Noise::new(seed, 0).normal_vec(n);
        Var::from_tensor(&Tensor::from_vec(v, shape, &Device::Cpu).unwrap()).unwrap()
    }

    fn max_diff(a: &Tensor, b: &Tensor) -> f32 {
        (a - b)
            .unwrap()
            .abs()
            .unwrap()
            .flatten_all()
            .unwrap()
            .max(0)
            .unwrap()
            .to_scalar()
            .unwrap()
    }

    /// Output, input gradient and weight gradient of `ours` against candle's own kernel, under
    /// a random linear functional of the output (so every output element matters).
    fn check(
        x: &Var,
        w: &Var,
        ours: &dyn Fn(&Tensor, &Tensor) -> Tensor,
        theirs: &dyn Fn(&Tensor, &Tensor) -> Tensor,
    ) {
        let (a, b) = (ours(x, w), theirs(x, w));
        assert_eq!(a.dims(), b.dims());
        assert!(
            max_diff(&a, &b) < 1e-4,
            "forward differs by {}",
            max_diff(&a, &b)
        );
        let probe = random(a.dims(), 99);
        let ga = (&a * probe.as_tensor()).unwrap().sum_all().unwrap();
        let gb = (&b * probe.as_tensor()).unwrap().sum_all().unwrap();
        let (ga, gb) = (ga.backward().unwrap(), gb.backward().unwrap());
        for v in [x, w] {
            let (da, db) = (ga.get(v).unwrap(), gb.get(v).unwrap());
            assert!(
                max_diff(da, db) < 1e-3,
                "gradient differs by {}",
                max_diff(da, db)
            );
        }
    }

    fn spec(out: usize, kernel: usize, stride: usize, padding: usize) -> ConvSpec {
        ConvSpec {
            out,
            kernel,
            stride,
            padding,
        }
    }

    #[test]
    fn conv_matches_candle_forward_and_backward() {
        for (s, size) in [
            (spec(4, 4, 2, 1), 8),
            (spec(3, 3, 1, 1), 6),
            (spec(2, 3, 2, 0), 7),
        ] {
            let x = random(&[2, 3, size, size], 1);
            let w = random(&[s.out, 3, s.kernel, s.kernel], 2);
            let zero = Tensor::zeros(s.out, candle_core::DType::F32, &Device::Cpu).unwrap();
            let ours = |x: &Tensor, w: &Tensor| {
                let conv = Conv {
                    weight: w.clone(),
                    bias: zero.clone(),
                    spec: s,
                };
                conv.forward(x).unwrap()
            };
            let theirs = |x: &Tensor, w: &Tensor| x.conv2d(w, s.padding, s.stride, 1, 1).unwrap();
            check(&x, &w, &ours, &theirs);
        }
    }

    #[test]
    fn conv_transpose_matches_candle_forward_and_backward() {
        for (s, size) in [
            (spec(3, 4, 2, 1), 4),
            (spec(2, 3, 1, 1), 5),
            (spec(2, 4, 2, 0), 3),
        ] {
            let x = random(&[2, 4, size, size], 3);
            let w = random(&[4, s.out, s.kernel, s.kernel], 4);
            let zero = Tensor::zeros(s.out, candle_core::DType::F32, &Device::Cpu).unwrap();
            let ours = |x: &Tensor, w: &Tensor| {
                let conv = ConvTranspose {
                    weight: w.clone(),
                    bias: zero.clone(),
                    spec: s,
                };
                conv.forward(x).unwrap()
            };
            let theirs =
                |x: &Tensor, w: &Tensor| x.conv_transpose2d(w, s.padding, 0, s.stride, 1).unwrap();
            check(&x, &w, &ours, &theirs);
        }
    }

    #[test]
    fn unfold_ops_are_adjoint() {
        // <im2col(x), c> = <x, col2im(c)> for random x and c: the property both backwards use.
        let g = Unfold {
            channels: 2,
            size: 7,
            kernel: 3,
            stride: 2,
            padding: 1,
            out: 4,
        };
        let x = random(&[1, 2, 7, 7], 5);
        let c = random(&[1, 16, 18], 6);
        let lhs = (im2col(&x, g).unwrap() * c.as_tensor()).unwrap();
        let rhs = (col2im(&c, g).unwrap() * x.as_tensor()).unwrap();
        let (l, r): (f32, f32) = (
            lhs.sum_all().unwrap().to_scalar().unwrap(),
            rhs.sum_all().unwrap().to_scalar().unwrap(),
        );
        assert!((l - r).abs() < 1e-4 * l.abs().max(1.0), "{l} vs {r}");
    }

    #[test]
    fn mismatched_input_is_an_error_not_a_panic() {
        let g = Unfold {
            channels: 3,
            size: 8,
            kernel: 4,
            stride: 2,
            padding: 1,
            out: 4,
        };
        let x = random(&[1, 2, 8, 8], 7);
        let err = im2col(&x, g).unwrap_err().to_string();
        assert!(err.contains("im2col"), "{err}");
    }
}
