//! The core of multi-head attention as one op: `softmax(scale * q_h k_h^T, key mask) v_h` for
//! every head h (heads are contiguous slices of `d`), from the projected q, k, v (b, t, d) to
//! (b, tq, d). As candle ops that is a dozen nodes (the head split and merge copies, the keys'
//! transpose, two batched products, the softmax), each with a fresh buffer forward and back; the
//! paper's 14 layers made those a large share of a `paper` step. The backward pass recomputes
//! the attention weights (a sequence is a few dozen steps at most) instead of keeping them.

use candle_core::{CpuStorage, CustomOp3, Layout, Result, Shape, Tensor, WithDType};

use super::{dtype_dispatch, float_dispatch, input, output, softmax::masked_softmax, with_data};

/// `q` (b, tq, d) attends to `k`, `v` (b, tk, d) with `heads` heads of `d / heads` values and
/// the usual `1 / sqrt(d / heads)` scale; with `lengths` (one per sample, each at least 1),
/// sample i to its first `lengths[i]` keys only.
pub fn attention(
    q: &Tensor,
    k: &Tensor,
    v: &Tensor,
    heads: usize,
    lengths: Option<&[usize]>,
) -> Result<Tensor> {
    let (b, _, d) = q.dims3()?;
    let (kb, tk, kd) = k.dims3()?;
    if heads == 0 || d % heads != 0 || (kb, kd) != (b, d) || v.dims() != k.dims() {
        candle_core::bail!(
            "attention: q {:?}, k {:?}, v {:?} do not split into {heads} heads",
            q.dims(),
            k.dims(),
            v.dims()
        );
    }
    if let Some(l) = lengths {
        if l.len() != b {
            candle_core::bail!("attention: {} lengths for a batch of {b}", l.len());
        }
        if l.contains(&0) {
            candle_core::bail!("attention: a sequence of length 0 has no key to attend to");
        }
    }
    if tk == 0 {
        candle_core::bail!("attention: no keys in {:?}", k.dims());
    }
    if !q.device().is_cpu() {
        return composed(q, k, v, heads, lengths);
    }
    let op = AttentionOp {
        heads,
        lengths: lengths.map(<[usize]>::to_vec),
    };
    q.contiguous()?
        .apply_op3(&k.contiguous()?, &v.contiguous()?, op)
}

/// The candle ops the fused pass replaces (what other devices run).
fn composed(
    q: &Tensor,
    k: &Tensor,
    v: &Tensor,
    heads: usize,
    lengths: Option<&[usize]>,
) -> Result<Tensor> {
    let (b, tq, d) = q.dims3()?;
    let split = |x: &Tensor| -> Result<Tensor> {
        let (b, t, d) = x.dims3()?;
        x.reshape((b, t, heads, d / heads))?
            .transpose(1, 2)?
            .contiguous()
    };
    let (q, k, v) = (split(q)?, split(k)?, split(v)?);
    let scale = 1.0 / ((d / heads) as f64).sqrt();
    let scores = q.matmul(&k.t()?.contiguous()?)?;
    let out = masked_softmax(&scores, scale, lengths)?.matmul(&v)?;
    out.transpose(1, 2)?.contiguous()?.reshape((b, tq, d))
}

struct AttentionOp {
    heads: usize,
    lengths: Option<Vec<usize>>,
}

/// One sample's sizes: query steps, key steps, model width, head width.
#[derive(Clone, Copy)]
struct Dims {
    tq: usize,
    tk: usize,
    d: usize,
    dh: usize,
}

impl Dims {
    fn scale(&self) -> f64 {
        1.0 / (self.dh as f64).sqrt()
    }
}

/// `<a[..dh], b[..dh]>` in f64.
fn dot<T: WithDType>(a: &[T], b: &[T]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x.to_f64() * y.to_f64()).sum()
}

/// `dst[..dh] += w * src[..dh]`.
fn axpy<T: WithDType>(dst: &mut [T], w: f64, src: &[T]) {
    dst.iter_mut()
        .zip(src)
        .for_each(|(d, s)| *d = T::from_f64(d.to_f64() + w * s.to_f64()));
}

impl AttentionOp {
    /// Sample i's valid keys.
    fn valid(&self, i: usize, tk: usize) -> usize {
        self.lengths.as_ref().map_or(tk, |l| l[i].min(tk))
    }

    /// Head h's attention weights of one sample into `p` (tq, n), n the valid keys: the
    /// softmax of each query's scaled scores.
    fn weights<T: WithDType>(q: &[T], k: &[T], h: usize, n: usize, g: Dims, p: &mut [f64]) {
        let (d, dh, scale) = (g.d, g.dh, g.scale());
        for (i, row) in p.chunks_exact_mut(n).enumerate() {
            let qi = &q[i * d + h * dh..][..dh];
            for (j, s) in row.iter_mut().enumerate() {
                *s = scale * dot(qi, &k[j * d + h * dh..][..dh]);
            }
            let max = row.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            row.iter_mut().for_each(|s| *s = (*s - max).exp());
            let sum: f64 = row.iter().sum();
            row.iter_mut().for_each(|s| *s /= sum);
        }
    }

    fn forward<T: WithDType>(&self, (q, k, v): (&[T], &[T], &[T]), g: Dims) -> Vec<T> {
        let mut out = vec![T::zero(); q.len()];
        let mut p = vec![0f64; g.tq * g.tk];
        let samples = q.len() / (g.tq * g.d);
        for i in 0..samples {
            let (qs, ks, vs) = (
                &q[i * g.tq * g.d..][..g.tq * g.d],
                &k[i * g.tk * g.d..][..g.tk * g.d],
                &v[i * g.tk * g.d..][..g.tk * g.d],
            );
            let os = &mut out[i * g.tq * g.d..][..g.tq * g.d];
            let n = self.valid(i, g.tk);
            for h in 0..self.heads {
                let p = &mut p[..g.tq * n];
                Self::weights(qs, ks, h, n, g, p);
                for (r, row) in p.chunks_exact(n).enumerate() {
                    let o = &mut os[r * g.d + h * g.dh..][..g.dh];
                    for (j, &w) in row.iter().enumerate() {
                        axpy(o, w, &vs[j * g.d + h * g.dh..][..g.dh]);
                    }
                }
            }
        }
        out
    }

    /// (dq, dk, dv) from the inputs and the output's gradient, the weights recomputed:
    /// dv = P^T dO, dP = dO v^T, dS = P (dP - rowsum(P dP)), dq = scale dS k, dk = scale dS^T q.
    fn backward<T: WithDType>(
        &self,
        (q, k, v, dout): (&[T], &[T], &[T], &[T]),
        g: Dims,
    ) -> [Vec<T>; 3] {
        let (mut dq, mut dk, mut dv) = (
            vec![T::zero(); q.len()],
            vec![T::zero(); k.len()],
            vec![T::zero(); v.len()],
        );
        let (mut p, mut ds) = (vec![0f64; g.tq * g.tk], vec![0f64; g.tk]);
        let (d, dh, scale) = (g.d, g.dh, g.scale());
        let samples = q.len() / (g.tq * d);
        for i in 0..samples {
            let (qr, kr) = (
                i * g.tq * d..(i + 1) * g.tq * d,
                i * g.tk * d..(i + 1) * g.tk * d,
            );
            let (qs, ks, vs, dos) = (
                &q[qr.clone()],
                &k[kr.clone()],
                &v[kr.clone()],
                &dout[qr.clone()],
            );
            let n = self.valid(i, g.tk);
            for h in 0..self.heads {
                let p = &mut p[..g.tq * n];
                Self::weights(qs, ks, h, n, g, p);
                let at = |t: usize| t * d + h * dh;
                // dS of one query row at a time: nothing else needs it.
                let drow = &mut ds[..n];
                for (r, prow) in p.chunks_exact(n).enumerate() {
                    let dor = &dos[at(r)..][..dh];
                    for (j, (&w, dsj)) in prow.iter().zip(drow.iter_mut()).enumerate() {
                        axpy(&mut dv[kr.start + at(j)..][..dh], w, dor);
                        *dsj = dot(dor, &vs[at(j)..][..dh]);
                    }
                    let mean: f64 = prow.iter().zip(drow.iter()).map(|(a, b)| a * b).sum();
                    for (dsj, &w) in drow.iter_mut().zip(prow) {
                        *dsj = scale * w * (*dsj - mean);
                    }
                    for (j, &s) in drow.iter().enumerate() {
                        axpy(&mut dq[qr.start + at(r)..][..dh], s, &ks[at(j)..][..dh]);
                        axpy(&mut dk[kr.start + at(j)..][..dh], s, &qs[at(r)..][..dh]);
                    }
                }
            }
        }
        [dq, dk, dv]
    }

    fn dims(&self, q: &Shape, k: &Shape) -> Result<Dims> {
        let (_, tq, d) = q.dims3()?;
        let (_, tk, _) = k.dims3()?;
        Ok(Dims {
            tq,
            tk,
            d,
            dh: d / self.heads,
        })
    }
}

impl CustomOp3 for AttentionOp {
    fn name(&self) -> &'static str {
        "attention"
    }

    fn cpu_fwd(
        &self,
        sq: &CpuStorage,
        lq: &Layout,
        sk: &CpuStorage,
        lk: &Layout,
        sv: &CpuStorage,
        lv: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let g = self.dims(lq.shape(), lk.shape())?;
        float_dispatch!("attention", sq, T => {
            let out = self.forward::<T>(
                (input("attention", sq, lq)?, input("attention", sk, lk)?, input("attention", sv, lv)?),
                g,
            );
            Ok((T::to_cpu_storage_owned(out), lq.shape().clone()))
        })
    }

    fn bwd(
        &self,
        q: &Tensor,
        k: &Tensor,
        v: &Tensor,
        _out: &Tensor,
        dout: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let g = self.dims(q.shape(), k.shape())?;
        let [dq, dk, dv] = dtype_dispatch!("attention", q.dtype(), T => {
            let [dq, dk, dv] = with_data::<T, _>("attention", q, |qs| {
                with_data("attention", k, |ks| {
                    with_data("attention", v, |vs| {
                        with_data("attention", dout, |g_| Ok(self.backward((qs, ks, vs, g_), g)))
                    })
                })
            })?;
            [output(dq, q.dims())?, output(dk, k.dims())?, output(dv, v.dims())?]
        });
        Ok((Some(dq), Some(dk), Some(dv)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fused::testing::{check_against, check_gradients, random_f64, random_vars};
    use candle_core::DType;

    #[test]
    fn gradients_match_finite_differences_with_and_without_a_mask() {
        let qkv = [
            random_f64(&[2, 3, 4], 1),
            random_f64(&[2, 5, 4], 2),
            random_f64(&[2, 5, 4], 3),
        ];
        for lengths in [None, Some(&[5usize, 2][..])] {
            check_gradients(
                &qkv,
                &|t| attention(&t[0], &t[1], &t[2], 2, lengths).unwrap(),
                1e-6,
            );
        }
    }

    #[test]
    fn matches_the_composition_in_f32_and_f64() {
        for dtype in [DType::F64, DType::F32] {
            let qkv = random_vars(&[(&[3, 4, 8], 4), (&[3, 6, 8], 5), (&[3, 6, 8], 6)], dtype);
            let lengths = [6, 1, 4];
            let tol = if dtype == DType::F64 { 1e-12 } else { 1e-5 };
            for (heads, lengths) in [(2, Some(&lengths[..])), (4, None), (1, Some(&lengths[..]))] {
                check_against(
                    &qkv,
                    &|t| attention(&t[0], &t[1], &t[2], heads, lengths).unwrap(),
                    &|t| composed(&t[0], &t[1], &t[2], heads, lengths).unwrap(),
                    tol,
                );
            }
        }
    }

    #[test]
    fn padded_keys_do_not_reach_the_output_and_bad_inputs_are_named() {
        let (q, k, v) = (
            random_f64(&[1, 2, 4], 7),
            random_f64(&[1, 3, 4], 8),
            random_f64(&[1, 3, 4], 9),
        );
        let out = attention(&q, &k, &v, 2, Some(&[2])).unwrap();
        // Changing the padded key and value leaves the output as it was.
        let k2 = k
            .as_tensor()
            .slice_assign(
                &[0..1, 2..3, 0..4],
                &Tensor::ones((1, 1, 4), DType::F64, &candle_core::Device::Cpu).unwrap(),
            )
            .unwrap();
        let v2 = v
            .as_tensor()
            .slice_assign(
                &[0..1, 2..3, 0..4],
                &Tensor::ones((1, 1, 4), DType::F64, &candle_core::Device::Cpu).unwrap(),
            )
            .unwrap();
        let out2 = attention(&q, &k2, &v2, 2, Some(&[2])).unwrap();
        assert_eq!(crate::fused::testing::max_diff(&out, &out2), 0.0);
        for (heads, lengths, what) in [
            (3, None, "3 heads"),
            (2, Some(&[1usize, 1][..]), "2 lengths"),
            (2, Some(&[0][..]), "length 0"),
        ] {
            let err = attention(&q, &k, &v, heads, lengths)
                .unwrap_err()
                .to_string();
            assert!(err.contains(what), "{err}");
        }
    }
}
