//! A linear layer with its bias and activation, `act(x W^T + b)` over the last axis, as one op:
//! candle's composition is a matmul, a broadcast add and the activation, each a node whose
//! backward pass allocates and accumulates its own gradient (the bias's a reduction).

use candle_core::{CpuStorage, CustomOp3, Layout, Result, Shape, Tensor, WithDType};
use mmvae_kernels::gemm::Accum;

use super::{
    dtype_dispatch, float_dispatch, input, layer_grads, matmul, matmul_vec, with_bias, Activation,
    Bias, Form, Real,
};

struct LinearOp {
    act: Activation,
}

/// `act(x W^T + b)`: x (.., in), weight (out, in), bias (out) -> (.., out).
pub fn linear(x: &Tensor, w: &Tensor, b: &Tensor, act: Activation) -> Result<Tensor> {
    if !x.device().is_cpu() {
        return act.composed(x.broadcast_matmul(&w.t()?)?.broadcast_add(b)?);
    }
    x.contiguous()?
        .apply_op3(&w.contiguous()?, &b.contiguous()?, LinearOp { act })
}

impl LinearOp {
    /// The product added onto the bias, then the activation.
    fn forward<T: Real>(&self, x: &[T], w: &[T], b: &[T]) -> Vec<T> {
        let (outs, inp) = (b.len(), w.len() / b.len());
        let rows = x.len() / inp;
        let mut y = Vec::with_capacity(rows * outs);
        let out = with_bias(&mut y.spare_capacity_mut()[..rows * outs], b, Bias::Rows);
        matmul(
            out,
            x,
            Form::AsIs,
            w,
            Form::Transposed,
            (rows, outs, inp),
            Accum::Add,
        );
        self.act.apply(out);
        // Left unfilled for speed (`fused::written` says what it saves).
        // SAFETY: `with_bias` wrote all rows * outs values.
        unsafe { y.set_len(rows * outs) };
        y
    }

    /// (dx if `need_dx`, dw, db) from the input, the weight, the output and its gradient;
    /// `outs` outputs.
    fn backward<T: WithDType>(
        &self,
        (x, w, y, dy): (&[T], &[T], &[T], &[T]),
        outs: usize,
        need_dx: bool,
    ) -> (Option<Vec<T>>, Vec<T>, Vec<T>) {
        let (rows, inp) = (y.len() / outs, w.len() / outs);
        let mut buffer = Vec::with_capacity(y.len());
        let mut db = vec![0f64; outs];
        let dpre =
            self.act
                .back_with_bias((y, dy), buffer.spare_capacity_mut(), &mut db, Bias::Rows);
        // dW (out, in) = dpre^T (out, rows) * x (rows, in); dx (rows, in) = dpre * W.
        let dw = matmul_vec((dpre, Form::Transposed), (x, Form::AsIs), (outs, inp, rows));
        let dx =
            need_dx.then(|| matmul_vec((dpre, Form::AsIs), (w, Form::AsIs), (rows, inp, outs)));
        (dx, dw, db.into_iter().map(T::from_f64).collect())
    }
}

impl CustomOp3 for LinearOp {
    fn name(&self) -> &'static str {
        "linear"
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
        let (outs, inp) = lw.shape().dims2()?;
        let dims = lx.shape().dims();
        if dims.last() != Some(&inp) || lb.shape().elem_count() != outs {
            candle_core::bail!(
                "linear: input {:?} with weight {:?} and bias {:?}",
                lx.shape(),
                lw.shape(),
                lb.shape()
            );
        }
        let mut out_dims = dims.to_vec();
        *out_dims.last_mut().unwrap_or(&mut 0) = outs;
        float_dispatch!("linear", sx, T => {
            let y = self.forward::<T>(
                input("linear", sx, lx)?,
                input("linear", sw, lw)?,
                input("linear", sb, lb)?,
            );
            Ok((T::to_cpu_storage_owned(y), Shape::from(out_dims)))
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
        let outs = w.dim(0)?;
        dtype_dispatch!("linear", x.dtype(), T => layer_grads::<T>(
            "linear",
            [x, w, y, dy],
            outs,
            |[xs, ws, ys, g], need_dx| self.backward((xs, ws, ys, g), outs, need_dx),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fused::testing::{
        check_against, check_gradients, check_untracked_input, random_f64, random_vars,
    };
    use candle_core::DType;

    #[test]
    fn gradients_match_finite_differences_for_every_activation() {
        let vars = [
            random_f64(&[2, 3, 4], 1),
            random_f64(&[5, 4], 2),
            random_f64(&[5], 3),
        ];
        for act in [Activation::Identity, Activation::Relu, Activation::Sigmoid] {
            check_gradients(&vars, &|t| linear(&t[0], &t[1], &t[2], act).unwrap(), 1e-6);
        }
    }

    #[test]
    fn matches_candle_nns_linear_in_f32_and_f64() {
        for dtype in [DType::F64, DType::F32] {
            let vars = random_vars(&[(&[4, 7, 32], 4), (&[64, 32], 5), (&[64], 6)], dtype);
            let tol = if dtype == DType::F64 { 1e-12 } else { 1e-4 };
            check_against(
                &vars,
                &|t| linear(&t[0], &t[1], &t[2], Activation::Relu).unwrap(),
                &|t| {
                    let l = candle_nn::Linear::new(t[1].clone(), Some(t[2].clone()));
                    candle_nn::Module::forward(&l, &t[0])
                        .unwrap()
                        .relu()
                        .unwrap()
                },
                tol,
            );
        }
    }

    #[test]
    fn an_input_nothing_trainable_feeds_gets_no_gradient() {
        let params = [random_f64(&[5, 4], 2), random_f64(&[5], 3)];
        check_untracked_input(&random_f64(&[2, 3, 4], 1), &params, &|x, p| {
            linear(x, &p[0], &p[1], Activation::Relu).unwrap()
        });
    }

    #[test]
    fn a_weight_of_the_wrong_width_is_named() {
        let x = random_f64(&[2, 4], 1);
        let w = random_f64(&[3, 5], 2);
        let b = random_f64(&[3], 3);
        let err = linear(&x, &w, &b, Activation::Identity)
            .unwrap_err()
            .to_string();
        assert!(err.contains("linear"), "{err}");
    }
}
