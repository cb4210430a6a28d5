//! The exact (erf) GELU, `x * Phi(x)`, with its derivative `Phi(x) + x * phi(x)` in one pass:
//! in f32 the kernels inference runs (`mmvae_kernels::activations`).

use candle_core::{CpuStorage, CustomOp1, Layout, Result, Shape, Tensor, WithDType};

use super::{dtype_dispatch, float_dispatch, input, output, with_data, Real};

struct GeluOp;

/// `0.5 * x * (1 + erf(x / sqrt 2))` element-wise.
pub fn gelu_erf(x: &Tensor) -> Result<Tensor> {
    if !x.device().is_cpu() {
        return x.gelu_erf();
    }
    x.contiguous()?.apply_op1(GeluOp)
}

impl CustomOp1 for GeluOp {
    fn name(&self) -> &'static str {
        "gelu_erf"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        float_dispatch!("gelu_erf", s, T => {
            let x = input::<T>("gelu_erf", s, l)?;
            let y = T::gelu(x);
            Ok((T::to_cpu_storage_owned(y), l.shape().clone()))
        })
    }

    fn bwd(&self, x: &Tensor, _y: &Tensor, dy: &Tensor) -> Result<Option<Tensor>> {
        let dx = dtype_dispatch!("gelu_erf", x.dtype(), T => output(
            with_data::<T, _>("gelu_erf", x, |xs| with_data("gelu_erf", dy, |g| Ok(T::gelu_backward(xs, g))))?,
            x.dims(),
        )?);
        Ok(Some(dx))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fused::testing::{check_against, check_gradients, random_f64};
    use candle_core::{DType, Var};

    #[test]
    fn gradient_matches_finite_differences() {
        let x = [random_f64(&[3, 7], 1)];
        check_gradients(&x, &|t| gelu_erf(&t[0]).unwrap(), 1e-7);
    }

    #[test]
    fn matches_candles_gelu_erf_in_f32_and_f64() {
        for dtype in [DType::F64, DType::F32] {
            let t = (random_f64(&[4, 50], 2).as_tensor() * 3.0)
                .unwrap()
                .to_dtype(dtype)
                .unwrap();
            // candle's own f64 backward is 4e-7 off (ours holds to finite differences at 1e-7).
            let tol = 1e-6;
            check_against(
                &[Var::from_tensor(&t).unwrap()],
                &|t| gelu_erf(&t[0]).unwrap(),
                &|t| t[0].gelu_erf().unwrap(),
                tol,
            );
        }
    }
}
