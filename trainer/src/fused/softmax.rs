//! Softmax over the last axis of `scale * x`, optionally with a key-padding mask: the keys past
//! a sequence's length get weight 0. One pass forward; the backward needs only the output.

use candle_core::{CpuStorage, CustomOp1, Layout, Result, Shape, Tensor, WithDType, D};

use mmvae_kernels::{Simd, WithSimd};

use super::{dtype_dispatch, float_dispatch, input, output, wide, with_data, Real};

struct SoftmaxOp {
    scale: f64,
    /// Valid keys per leading index (the batch): rows are split evenly over these.
    lengths: Option<Vec<usize>>,
}

/// `softmax(scale * x)` over the last axis of `x` (b, .., keys); with `lengths` (one per b),
/// only the first `lengths[i]` keys of sample i count (at least one must).
pub fn masked_softmax(x: &Tensor, scale: f64, lengths: Option<&[usize]>) -> Result<Tensor> {
    if let Some(l) = lengths {
        if l.len() != x.dim(0)? {
            candle_core::bail!(
                "masked_softmax: {} lengths for a batch of {}",
                l.len(),
                x.dim(0)?
            );
        }
        if l.contains(&0) {
            candle_core::bail!("masked_softmax: a sequence of length 0 has no key to attend to");
        }
    }
    if !x.device().is_cpu() {
        return composed(x, scale, lengths);
    }
    let op = SoftmaxOp {
        scale,
        lengths: lengths.map(<[usize]>::to_vec),
    };
    x.contiguous()?.apply_op1(op)
}

/// Softmax over the last axis.
pub fn softmax_last(x: &Tensor) -> Result<Tensor> {
    masked_softmax(x, 1.0, None)
}

/// Additive value of a padded key in the composition: finite, as the runtime's.
const MASKED: f64 = -1e9;

/// The elementary ops the fused pass replaces (what other devices run): scale, add 0 or a
/// large negative per key, candle's softmax.
fn composed(x: &Tensor, scale: f64, lengths: Option<&[usize]>) -> Result<Tensor> {
    let s = (x * scale)?;
    let s = match lengths {
        None => s,
        Some(l) => {
            let t = x.dim(D::Minus1)?;
            let mut shape = vec![l.len()];
            shape.extend(std::iter::repeat_n(1, x.rank() - 2));
            shape.push(t);
            let m: Vec<f32> = l
                .iter()
                .flat_map(|&n| (0..t).map(move |j| if j < n { 0.0 } else { MASKED as f32 }))
                .collect();
            let mask = Tensor::from_vec(m, shape, x.device())?.to_dtype(x.dtype())?;
            s.broadcast_add(&mask)?
        }
    };
    candle_nn::ops::softmax(&s, D::Minus1)
}

impl SoftmaxOp {
    /// The valid keys of each row of `keys` entries, out of `rows` rows.
    fn valid(&self, rows: usize, keys: usize) -> impl Fn(usize) -> usize + '_ {
        let per = self.lengths.as_ref().map_or(1, |l| rows / l.len().max(1));
        move |r| match &self.lengths {
            Some(l) => l[r / per].min(keys),
            None => keys,
        }
    }

    /// `forward_here` compiled for the widest vectors (`wide`): its exp's fused multiply-adds
    /// are instructions there, calls on the baseline instruction set.
    fn forward<T: Real>(&self, x: &[T], keys: usize) -> Vec<T> {
        struct K<'a, T>(&'a SoftmaxOp, &'a [T], usize);
        impl<T: Real> WithSimd for K<'_, T> {
            type Output = Vec<T>;
            #[inline(always)]
            fn with_simd<S: Simd>(self, _: S) -> Vec<T> {
                self.0.forward_here(self.1, self.2)
            }
        }
        wide(K(self, x, keys))
    }

    #[inline(always)]
    fn forward_here<T: Real>(&self, x: &[T], keys: usize) -> Vec<T> {
        let valid = self.valid(x.len() / keys, keys);
        let mut y = Vec::with_capacity(x.len());
        for (r, row) in x.chunks_exact(keys).enumerate() {
            let n = valid(r);
            let max = row[..n]
                .iter()
                .map(|v| v.to_f64() * self.scale)
                .fold(f64::NEG_INFINITY, f64::max);
            let start = y.len();
            let mut sum = 0f64;
            for v in &row[..n] {
                let e = T::from_f64(v.to_f64() * self.scale - max).exp();
                sum += e.to_f64();
                y.push(e);
            }
            for v in &mut y[start..] {
                *v = T::from_f64(v.to_f64() / sum);
            }
            y.extend(std::iter::repeat_n(T::zero(), keys - n));
        }
        y
    }

    /// dx = scale * y * (dy - sum(y * dy)) per row.
    fn backward<T: WithDType>(&self, y: &[T], dy: &[T], keys: usize) -> Vec<T> {
        let mut dx = Vec::with_capacity(y.len());
        for (yr, gr) in y.chunks_exact(keys).zip(dy.chunks_exact(keys)) {
            let dot: f64 = yr
                .iter()
                .zip(gr)
                .map(|(a, b)| a.to_f64() * b.to_f64())
                .sum();
            dx.extend(
                yr.iter()
                    .zip(gr)
                    .map(|(a, b)| T::from_f64(self.scale * a.to_f64() * (b.to_f64() - dot))),
            );
        }
        dx
    }
}

impl CustomOp1 for SoftmaxOp {
    fn name(&self) -> &'static str {
        "masked_softmax"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let keys = l.shape().dims().last().copied().unwrap_or(0);
        if keys == 0 {
            candle_core::bail!("masked_softmax: no keys in {:?}", l.shape());
        }
        float_dispatch!("masked_softmax", s, T => {
            let y = self.forward::<T>(input("masked_softmax", s, l)?, keys);
            Ok((T::to_cpu_storage_owned(y), l.shape().clone()))
        })
    }

    fn bwd(&self, _x: &Tensor, y: &Tensor, dy: &Tensor) -> Result<Option<Tensor>> {
        let keys = y.dims().last().copied().unwrap_or(1);
        let dx = dtype_dispatch!("masked_softmax", y.dtype(), T => {
            let v = with_data::<T, _>("masked_softmax", y, |ys| {
                with_data("masked_softmax", dy, |g| Ok(self.backward(ys, g, keys)))
            })?;
            output(v, y.dims())?
        });
        Ok(Some(dx))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fused::testing::{check_against, check_gradients, random_f64};
    use candle_core::{DType, Var};

    #[test]
    fn gradients_match_finite_differences_with_and_without_a_mask() {
        let x = [random_f64(&[2, 2, 3, 5], 1)];
        check_gradients(
            &x,
            &|t| masked_softmax(&t[0], 0.7, Some(&[5, 2])).unwrap(),
            1e-6,
        );
        check_gradients(&x, &|t| softmax_last(&t[0]).unwrap(), 1e-6);
    }

    #[test]
    fn matches_the_masked_composition_in_f32_and_f64() {
        for dtype in [DType::F64, DType::F32] {
            let t = random_f64(&[3, 2, 4, 6], 2)
                .as_tensor()
                .to_dtype(dtype)
                .unwrap();
            let x = [Var::from_tensor(&t).unwrap()];
            let lengths = [6, 1, 4];
            let tol = if dtype == DType::F64 { 1e-12 } else { 1e-6 };
            check_against(
                &x,
                &|t| masked_softmax(&t[0], 0.5, Some(&lengths)).unwrap(),
                &|t| composed(&t[0], 0.5, Some(&lengths)).unwrap(),
                tol,
            );
        }
    }

    #[test]
    fn padded_keys_get_exactly_zero_and_bad_lengths_are_named() {
        let x = random_f64(&[2, 1, 4], 3);
        let y: Vec<Vec<Vec<f64>>> = masked_softmax(&x, 1.0, Some(&[4, 2]))
            .unwrap()
            .to_vec3()
            .unwrap();
        assert_eq!(&y[1][0][2..], &[0.0, 0.0]);
        assert!((y[1][0][0] + y[1][0][1] - 1.0).abs() < 1e-12);
        for (lengths, what) in [(&[4usize][..], "1 lengths"), (&[4, 0][..], "length 0")] {
            let err = masked_softmax(&x, 1.0, Some(lengths))
                .unwrap_err()
                .to_string();
            assert!(err.contains(what), "{err}");
        }
    }
}
