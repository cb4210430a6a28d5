//! The image encoder's convolution and the decoder's transposed convolution layers, bias and
//! activation included, with weights named as candle-nn names them. On the CPU each layer is
//! one fused op (`fused::conv`); on other devices, candle's own kernels with the same weights.

use candle_core::{Result, Tensor};
use candle_nn::VarBuilder;
use mmvae_runtime::ConvSpec;

use mmvae_kernels::conv::ConvDims;

use crate::fused::conv::{conv2d, conv_transpose2d};
pub use crate::fused::Activation;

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

    /// (b, in, s, s) -> act(conv + bias) (b, out, s', s').
    pub fn forward(&self, x: &Tensor, act: Activation) -> Result<Tensor> {
        let s = &self.spec;
        if !x.device().is_cpu() {
            let y = x.conv2d(&self.weight, s.padding, s.stride, 1, 1)?;
            return act.composed(y.broadcast_add(&self.bias.reshape((1, s.out, 1, 1))?)?);
        }
        let (_, c, size, _) = x.dims4()?;
        let dims = ConvDims {
            channels: c,
            side: size,
            out: s.out,
            kernel: s.kernel,
            stride: s.stride,
            padding: s.padding,
        };
        conv2d(x, &self.weight, &self.bias, dims, act)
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

    /// (b, in, h, h) -> act(deconv + bias) (b, out, (h - 1) * stride - 2 * padding + k, same).
    pub fn forward(&self, x: &Tensor, act: Activation) -> Result<Tensor> {
        let s = &self.spec;
        if !x.device().is_cpu() {
            let y = x.conv_transpose2d(&self.weight, s.padding, 0, s.stride, 1)?;
            return act.composed(y.broadcast_add(&self.bias.reshape((1, s.out, 1, 1))?)?);
        }
        let (_, c, h, _) = x.dims4()?;
        let dims = ConvDims::of_transposed(c, h, s.out, s.kernel, s.stride, s.padding);
        conv_transpose2d(x, &self.weight, &self.bias, dims, act)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    use crate::fused::testing::max_diff;
    use crate::noise::Noise;

    fn random(shape: &[usize], seed: u64) -> Var {
        let n = shape.iter().product();
        let v = Noise::new(seed, 0).normal_vec(n);
        Var::from_tensor(&Tensor::from_vec(v, shape, &Device::Cpu).unwrap()).unwrap()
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
                conv.forward(x, Activation::Identity).unwrap()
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
                conv.forward(x, Activation::Identity).unwrap()
            };
            let theirs =
                |x: &Tensor, w: &Tensor| x.conv_transpose2d(w, s.padding, 0, s.stride, 1).unwrap();
            check(&x, &w, &ours, &theirs);
        }
    }
}
