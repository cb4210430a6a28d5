//! LayerNorm over the last axis with weight and bias: the forward keeps each row's mean and
//! 1/std, the backward is the closed form (one pass for the input, weight and bias gradients).

use std::sync::OnceLock;

use candle_core::{CpuStorage, CustomOp3, Layout, Result, Shape, Tensor, WithDType, D};

use super::{dtype_dispatch, float_dispatch, input, output, with_data};

struct LayerNormOp {
    eps: f64,
    /// Per row: (mean, 1 / sqrt(var + eps)), written by the forward pass.
    stats: OnceLock<Vec<(f64, f64)>>,
}

/// `(x - mean) / sqrt(var + eps) * weight + bias` over the last axis of `x` (.., d).
pub fn layer_norm(x: &Tensor, weight: &Tensor, bias: &Tensor, eps: f64) -> Result<Tensor> {
    if !x.device().is_cpu() {
        return composed(x, weight, bias, eps);
    }
    let op = LayerNormOp {
        eps,
        stats: OnceLock::new(),
    };
    x.contiguous()?
        .apply_op3(&weight.contiguous()?, &bias.contiguous()?, op)
}

/// The elementary ops the fused pass replaces (what other devices run).
fn composed(x: &Tensor, weight: &Tensor, bias: &Tensor, eps: f64) -> Result<Tensor> {
    let c = x.broadcast_sub(&x.mean_keepdim(D::Minus1)?)?;
    let var = c.sqr()?.mean_keepdim(D::Minus1)?;
    c.broadcast_div(&(var + eps)?.sqrt()?)?
        .broadcast_mul(weight)?
        .broadcast_add(bias)
}

impl LayerNormOp {
    fn forward<T: WithDType>(&self, x: &[T], w: &[T], b: &[T]) -> Result<Vec<T>> {
        let d = w.len();
        let mut y = Vec::with_capacity(x.len());
        let mut stats = Vec::with_capacity(x.len() / d);
        for row in x.chunks_exact(d) {
            let mean = row.iter().map(|v| v.to_f64()).sum::<f64>() / d as f64;
            let var = row.iter().map(|v| (v.to_f64() - mean).powi(2)).sum::<f64>() / d as f64;
            let rstd = 1.0 / (var + self.eps).sqrt();
            y.extend((0..d).map(|j| {
                let xhat = (row[j].to_f64() - mean) * rstd;
                T::from_f64(xhat * w[j].to_f64() + b[j].to_f64())
            }));
            stats.push((mean, rstd));
        }
        self.stats
            .set(stats)
            .map_err(|_| candle_core::Error::Msg("layer_norm: forward ran twice".into()))?;
        Ok(y)
    }

    /// (dx, dw, db) from the saved statistics.
    fn backward<T: WithDType>(&self, x: &[T], w: &[T], dy: &[T]) -> Result<[Vec<T>; 3]> {
        let d = w.len();
        let stats = self
            .stats
            .get()
            .ok_or_else(|| candle_core::Error::Msg("layer_norm: backward before forward".into()))?;
        let mut dx = Vec::with_capacity(x.len());
        let (mut dw, mut db) = (vec![0f64; d], vec![0f64; d]);
        let mut xhat = vec![0f64; d];
        let mut dxhat = vec![0f64; d];
        for ((row, g), &(mean, rstd)) in x.chunks_exact(d).zip(dy.chunks_exact(d)).zip(stats) {
            let (mut m1, mut m2) = (0f64, 0f64);
            for j in 0..d {
                xhat[j] = (row[j].to_f64() - mean) * rstd;
                let gj = g[j].to_f64();
                dxhat[j] = gj * w[j].to_f64();
                m1 += dxhat[j];
                m2 += dxhat[j] * xhat[j];
                dw[j] += gj * xhat[j];
                db[j] += gj;
            }
            let (m1, m2) = (m1 / d as f64, m2 / d as f64);
            dx.extend((0..d).map(|j| T::from_f64(rstd * (dxhat[j] - m1 - xhat[j] * m2))));
        }
        let back = |v: Vec<f64>| v.into_iter().map(T::from_f64).collect();
        Ok([dx, back(dw), back(db)])
    }
}

impl CustomOp3 for LayerNormOp {
    fn name(&self) -> &'static str {
        "layer_norm"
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
        let d = lx.shape().dims().last().copied().unwrap_or(0);
        if d == 0 || lw.shape().elem_count() != d || lb.shape().elem_count() != d {
            candle_core::bail!(
                "layer_norm: input {:?} with weight {:?} and bias {:?}",
                lx.shape(),
                lw.shape(),
                lb.shape()
            );
        }
        float_dispatch!("layer_norm", sx, T => {
            let y = self.forward::<T>(
                input("layer_norm", sx, lx)?,
                input("layer_norm", sw, lw)?,
                input("layer_norm", sb, lb)?,
            )?;
            Ok((T::to_cpu_storage_owned(y), lx.shape().clone()))
        })
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _b: &Tensor,
        _res: &Tensor,
        dy: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let [dx, dw, db] =
            dtype_dispatch!("layer_norm", x.dtype(), T => self.grads::<T>(x, w, dy)?);
        Ok((Some(dx), Some(dw), Some(db)))
    }
}

impl LayerNormOp {
    fn grads<T: WithDType>(&self, x: &Tensor, w: &Tensor, dy: &Tensor) -> Result<[Tensor; 3]> {
        let [dx, dw, db] = with_data::<T, _>("layer_norm", x, |xs| {
            with_data::<T, _>("layer_norm", w, |ws| {
                with_data::<T, _>("layer_norm", dy, |g| self.backward(xs, ws, g))
            })
        })?;
        Ok([
            output(dx, x.dims())?,
            output(dw, w.dims())?,
            output(db, w.dims())?,
        ])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fused::testing::{check_against, check_gradients, random_f64, random_vars};
    use candle_core::DType;

    #[test]
    fn gradients_match_finite_differences() {
        let vars = [
            random_f64(&[2, 3, 5], 1),
            random_f64(&[5], 2),
            random_f64(&[5], 3),
        ];
        check_gradients(
            &vars,
            &|t| layer_norm(&t[0], &t[1], &t[2], 1e-5).unwrap(),
            1e-6,
        );
    }

    #[test]
    fn matches_the_composition_in_f32_and_f64() {
        for dtype in [DType::F64, DType::F32] {
            let vars = random_vars(&[(&[4, 7, 32], 4), (&[32], 5), (&[32], 6)], dtype);
            let tol = if dtype == DType::F64 { 1e-12 } else { 1e-5 };
            check_against(
                &vars,
                &|t| layer_norm(&t[0], &t[1], &t[2], 1e-5).unwrap(),
                &|t| composed(&t[0], &t[1], &t[2], 1e-5).unwrap(),
                tol,
            );
        }
    }

    #[test]
    fn a_weight_of_the_wrong_size_is_named() {
        let x = random_f64(&[2, 4], 1);
        let w = random_f64(&[3], 2);
        let err = layer_norm(&x, &w, &w, 1e-5).unwrap_err().to_string();
        assert!(err.contains("layer_norm"), "{err}");
    }
}
