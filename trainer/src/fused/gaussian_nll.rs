//! The reconstruction NLL of `loss::gaussian_recon` (MSE, or the sigma-VAE's Gaussian with one
//! shared, analytically optimal sigma) as one pass forward and one back over the values.
//!
//! The predictions may hold several copies of the batch (`reps * b` rows against `b` target
//! rows, so the target is never repeated) and several sigma groups (consecutive blocks of rows,
//! each its own sigma-VAE batch). Under data parallelism ([`Shard`]) a group's sigma is that of
//! the whole batch: its squared-error sum is all-reduced in the forward pass and the sum that its
//! gradient needs in the backward, so each worker's rows get exactly the single-batch gradient.

use std::sync::OnceLock;

use candle_core::{CpuStorage, CustomOp2, Layout, Result, Shape, Tensor, WithDType};

use super::{dtype_dispatch, float_dispatch, input, lane_sum_of, output, wide, with_data};
use crate::loss::{gaussian_recon, log_sigma, log_sigma_slope, sigma_nll, Recon};
use crate::parallel::Shard;
use mmvae_kernels::{Simd, WithSimd};

/// Per-row NLL (reps * b,) of predictions `mean` (reps * b, ..) against `target` (b, ..): row r
/// is scored against target row r % b; with `Recon::Sigma`, the rows form `groups` consecutive
/// blocks of equal size, each with its own sigma. `shard`: this worker's part of a batch split
/// across workers (the sums that sigma needs are reduced over the whole batch).
pub fn gaussian_nll(
    target: &Tensor,
    mean: &Tensor,
    kind: Recon,
    groups: usize,
    shard: Option<&Shard>,
) -> Result<Tensor> {
    let (b, rows) = (target.dim(0)?, mean.dim(0)?);
    let values = target.elem_count() / b.max(1);
    if b == 0 || rows % b != 0 || groups == 0 || (rows / b) % groups != 0 {
        candle_core::bail!(
            "gaussian_nll: {rows} prediction rows for {b} targets in {groups} groups"
        );
    }
    if mean.elem_count() != rows * values {
        candle_core::bail!(
            "gaussian_nll: predictions {:?} against targets {:?}",
            mean.shape(),
            target.shape()
        );
    }
    if !mean.device().is_cpu() {
        return composed(target, mean, kind, groups);
    }
    let op = NllOp {
        kind,
        b,
        groups,
        shard: shard.cloned(),
        target_grad: target.track_op(),
        saved: OnceLock::new(),
    };
    let flat = |t: &Tensor| t.flatten_from(1)?.contiguous();
    flat(mean)?.apply_op2(&flat(target)?, op)
}

/// The elementary ops the fused pass replaces (what other devices run).
fn composed(target: &Tensor, mean: &Tensor, kind: Recon, groups: usize) -> Result<Tensor> {
    let (b, rows) = (target.dim(0)?, mean.dim(0)?);
    let reps = rows / b;
    let mut dims = vec![reps];
    dims.extend(std::iter::repeat_n(1, target.rank() - 1));
    let target = target.unsqueeze(0)?.repeat(dims)?.flatten_to(1)?;
    let per = rows / groups;
    let parts = (0..groups)
        .map(|g| {
            gaussian_recon(
                &target.narrow(0, g * per, per)?,
                &mean.narrow(0, g * per, per)?,
                kind,
            )
        })
        .collect::<Result<Vec<_>>>()?;
    Tensor::cat(&parts, 0)
}

struct NllOp {
    kind: Recon,
    b: usize,
    groups: usize,
    shard: Option<Shard>,
    target_grad: bool,
    saved: OnceLock<Saved>,
}

/// What the backward pass needs from the forward one.
struct Saved {
    /// Per row: the sum of squared errors.
    row_sq: Vec<f64>,
    /// Per group (sigma only): log sigma, d log sigma / d MSE and the value count of the whole
    /// batch.
    sigma: Vec<(f64, f64, f64)>,
}

impl NllOp {
    /// Rows per sigma group in this worker.
    fn per_group(&self, rows: usize) -> usize {
        rows / self.groups
    }

    /// Sums over the whole batch of the per-group values `local` (the identity alone).
    fn reduce(&self, local: Vec<f64>) -> Result<Vec<f64>> {
        match &self.shard {
            Some(s) => s.all_reduce(&local),
            None => Ok(local),
        }
    }

    /// The predictions' rows against their target rows.
    fn rows<'a, T>(&self, mean: &'a [T], target: &'a [T]) -> Rows<'a, T> {
        Rows {
            mean,
            target,
            d: target.len() / self.b,
            b: self.b,
        }
    }

    fn forward<T: WithDType>(&self, mean: &[T], target: &[T]) -> Result<Vec<T>> {
        let rows = self.rows(mean, target);
        let d = rows.d;
        let row_sq = wide(RowSquares(rows));
        let (out, sigma) = match self.kind {
            Recon::Mse => (row_sq.iter().map(|&q| T::from_f64(q)).collect(), Vec::new()),
            Recon::Sigma => {
                let per = self.per_group(row_sq.len());
                let mut local = Vec::with_capacity(2 * self.groups);
                for g in row_sq.chunks_exact(per) {
                    local.push(g.iter().sum::<f64>());
                    local.push((g.len() * d) as f64);
                }
                let total = self.reduce(local)?;
                let sigma = total
                    .chunks_exact(2)
                    .map(|s| {
                        let mse = s[0] / s[1];
                        Ok((log_sigma(&mse)?, log_sigma_slope(mse)?, s[1]))
                    })
                    .collect::<Result<Vec<(f64, f64, f64)>>>()?;
                let out = row_sq
                    .iter()
                    .enumerate()
                    .map(|(r, q)| Ok(T::from_f64(sigma_nll(q, d as f64, &sigma[r / per].0)?)))
                    .collect::<Result<_>>()?;
                (out, sigma)
            }
        };
        self.saved
            .set(Saved { row_sq, sigma })
            .map_err(|_| candle_core::Error::Msg("gaussian_nll: forward ran twice".into()))?;
        Ok(out)
    }

    /// d loss / d mean (and / d target, its negation) from the row gradients `g`.
    fn backward<T: WithDType>(&self, mean: &[T], target: &[T], g: &[T]) -> Result<Vec<T>> {
        let saved = self.saved.get().ok_or_else(|| {
            candle_core::Error::Msg("gaussian_nll: backward before forward".into())
        })?;
        let rows = self.rows(mean, target);
        let d = rows.d;
        // dL/d(squared error) of each row: the same for every value of the row.
        let coeff: Vec<f64> = match self.kind {
            Recon::Mse => g.iter().map(|g| g.to_f64()).collect(),
            Recon::Sigma => {
                let per = self.per_group(g.len());
                // dL/d log sigma per group: sum_r g_r (d - q_r / sigma^2).
                let local: Vec<f64> = g
                    .chunks_exact(per)
                    .zip(saved.row_sq.chunks_exact(per))
                    .zip(&saved.sigma)
                    .map(|((gs, qs), &(ls, _, _))| {
                        let inv = (-2.0 * ls).exp();
                        gs.iter()
                            .zip(qs)
                            .map(|(g, q)| g.to_f64() * (d as f64 - q * inv))
                            .sum()
                    })
                    .collect();
                let dls = self.reduce(local)?;
                g.iter()
                    .enumerate()
                    .map(|(r, g)| {
                        let k = r / per;
                        let (ls, dls_dmse, n) = saved.sigma[k];
                        0.5 * g.to_f64() * (-2.0 * ls).exp() + dls[k] * dls_dmse / n
                    })
                    .collect()
            }
        };
        Ok(wide(ScaledErrors {
            rows,
            coeff: &coeff,
        }))
    }

    /// The target's gradient: minus the predictions', summed over the copies of each row.
    fn target_grad<T: WithDType>(&self, dmean: &[T], d: usize) -> Vec<T> {
        let mut dt = vec![0f64; self.b * d];
        for (r, row) in dmean.chunks_exact(d).enumerate() {
            for (a, v) in dt[(r % self.b) * d..][..d].iter_mut().zip(row) {
                *a -= v.to_f64();
            }
        }
        dt.into_iter().map(T::from_f64).collect()
    }

    fn grads<T: WithDType>(
        &self,
        mean: &Tensor,
        target: &Tensor,
        g: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let dmean = with_data::<T, _>("gaussian_nll", mean, |m| {
            with_data("gaussian_nll", target, |t| {
                with_data("gaussian_nll", g, |g| self.backward(m, t, g))
            })
        })?;
        let dtarget = self
            .target_grad
            .then(|| output(self.target_grad(&dmean, target.dim(1)?), target.dims()))
            .transpose()?;
        Ok((Some(output(dmean, mean.dims())?), dtarget))
    }
}

/// The rows of predictions `mean` (`d` values each), row r against target row r % `b`.
#[derive(Clone, Copy)]
struct Rows<'a, T> {
    mean: &'a [T],
    target: &'a [T],
    d: usize,
    b: usize,
}

impl<'a, T> Rows<'a, T> {
    /// (prediction row, its target row), in order.
    #[inline(always)]
    fn pairs(self) -> impl Iterator<Item = (&'a [T], &'a [T])> {
        let (d, b, target) = (self.d, self.b, self.target);
        let rows = self.mean.chunks_exact(d).enumerate();
        rows.map(move |(r, m)| (m, &target[(r % b) * d..][..d]))
    }
}

/// Each row's sum of squared errors, in f64 (`wide`).
struct RowSquares<'a, T>(Rows<'a, T>);

impl<T: WithDType> WithSimd for RowSquares<'_, T> {
    type Output = Vec<f64>;

    /// A loop, not `collect`: core's `fold` behind it is not inlined into the `wide` copy, so
    /// the sums would run on the baseline instruction set.
    #[inline(always)]
    fn with_simd<S: Simd>(self, _: S) -> Vec<f64> {
        let mut sums = Vec::with_capacity(self.0.mean.len() / self.0.d);
        for (m, t) in self.0.pairs() {
            sums.push(lane_sum_of(m, t, |m, t| (t - m) * (t - m)));
        }
        sums
    }
}

/// The gradient of the squared errors: `-2 coeff[r] (target - mean)` for every value of row
/// r, in f64 (`wide`).
struct ScaledErrors<'a, T> {
    rows: Rows<'a, T>,
    coeff: &'a [f64],
}

impl<T: WithDType> WithSimd for ScaledErrors<'_, T> {
    type Output = Vec<T>;

    /// Into a buffer it fills without zeroing it first.
    #[inline(always)]
    fn with_simd<S: Simd>(self, _: S) -> Vec<T> {
        let (mean, d) = (self.rows.mean, self.rows.d);
        let mut out = Vec::with_capacity(mean.len());
        let dst = out.spare_capacity_mut().chunks_exact_mut(d);
        for (((m, t), o), &c) in self.rows.pairs().zip(dst).zip(self.coeff) {
            let c = -2.0 * c;
            for ((o, m), t) in o.iter_mut().zip(m).zip(t) {
                o.write(T::from_f64(c * (t.to_f64() - m.to_f64())));
            }
        }
        // Left unfilled for speed (`fused::written` says what it saves).
        // SAFETY: the loop wrote every whole row of `mean` in full.
        unsafe { out.set_len(mean.len() / d * d) };
        out
    }
}

impl CustomOp2 for NllOp {
    fn name(&self) -> &'static str {
        "gaussian_nll"
    }

    fn cpu_fwd(
        &self,
        sm: &CpuStorage,
        lm: &Layout,
        st: &CpuStorage,
        lt: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let rows = lm.shape().dims()[0];
        float_dispatch!("gaussian_nll", sm, T => {
            let out = self.forward::<T>(
                input("gaussian_nll", sm, lm)?,
                input("gaussian_nll", st, lt)?,
            )?;
            Ok((T::to_cpu_storage_owned(out), Shape::from(rows)))
        })
    }

    fn bwd(
        &self,
        mean: &Tensor,
        target: &Tensor,
        _res: &Tensor,
        g: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        dtype_dispatch!("gaussian_nll", mean.dtype(), T => self.grads::<T>(mean, target, g))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fused::testing::{
        check_against, check_gradients, max_diff, random_f64, random_vars,
    };
    use candle_core::{DType, Var};
    use mmvae_kernels::Isa;

    #[test]
    fn gradients_match_finite_differences_for_both_losses() {
        // 2 targets of 2x3 values, 3 copies in 3 sigma groups; then one group of all copies.
        let vars = [random_f64(&[2, 2, 3], 1), random_f64(&[6, 2, 3], 2)];
        for (kind, groups) in [(Recon::Sigma, 3), (Recon::Sigma, 1), (Recon::Mse, 1)] {
            check_gradients(
                &vars,
                &|t| gaussian_nll(&t[0], &t[1], kind, groups, None).unwrap(),
                1e-6,
            );
        }
    }

    #[test]
    fn a_sigma_at_the_floor_has_the_right_gradient() {
        // Errors of 1e-4: log sigma = 0.5 ln(1e-8) = -9.2, under the soft floor of -6.
        let target = random_f64(&[3, 4], 3);
        let mean = Var::from_tensor(&(target.as_tensor() + 1e-4).unwrap()).unwrap();
        check_gradients(
            &[target, mean],
            &|t| gaussian_nll(&t[0], &t[1], Recon::Sigma, 1, None).unwrap(),
            1e-5,
        );
    }

    #[test]
    fn matches_the_composition_in_f32_and_f64() {
        for dtype in [DType::F64, DType::F32] {
            let vars = random_vars(&[(&[4, 3, 8, 8], 4), (&[8, 3, 8, 8], 5)], dtype);
            for (kind, groups) in [(Recon::Sigma, 2), (Recon::Sigma, 1), (Recon::Mse, 1)] {
                // f32: the composition's reductions run in f32 over 192 values per row.
                let tol = if dtype == DType::F64 { 1e-9 } else { 2e-3 };
                check_against(
                    &vars,
                    &|t| gaussian_nll(&t[0], &t[1], kind, groups, None).unwrap(),
                    &|t| composed(&t[0], &t[1], kind, groups).unwrap(),
                    tol,
                );
            }
        }
    }

    /// A batch of 4 targets, 2 copies in 2 sigma groups, split over two workers of 2 rows
    /// each: every worker's loss and gradient equal the whole batch's rows.
    #[test]
    fn sharded_workers_get_the_whole_batchs_values_and_gradients() {
        let target = random_f64(&[4, 6], 1);
        let mean = random_f64(&[8, 6], 2);
        let weights = random_f64(&[8], 3); // d loss / d row, different per row
        let loss_of = |t: &Tensor, m: &Tensor, w: &Tensor, shard: Option<&Shard>| {
            let rows = gaussian_nll(t, m, Recon::Sigma, 2, shard).unwrap();
            let grads = (&rows * w).unwrap().sum_all().unwrap().backward().unwrap();
            (rows, grads)
        };
        let (rows, grads) = loss_of(
            target.as_tensor(),
            mean.as_tensor(),
            weights.as_tensor(),
            None,
        );
        let full_grad = grads.get(mean.as_tensor()).unwrap();
        // Worker w holds targets 2w, 2w + 1 and, of each copy c, prediction rows 4c + 2w + (0, 1).
        let mine = |t: &Tensor, w: usize| {
            let parts = [
                t.narrow(0, 2 * w, 2).unwrap(),
                t.narrow(0, 4 + 2 * w, 2).unwrap(),
            ];
            Tensor::cat(&parts, 0).unwrap()
        };
        let shards = Shard::group(2);
        let results: Vec<_> = std::thread::scope(|s| {
            let handles: Vec<_> = (0..2)
                .map(|w| {
                    let (shard, target, mean, weights) = (&shards[w], &target, &mean, &weights);
                    s.spawn(move || {
                        let m = Var::from_tensor(&mine(mean.as_tensor(), w)).unwrap();
                        let t = target.as_tensor().narrow(0, 2 * w, 2).unwrap();
                        let wt = mine(weights.as_tensor(), w);
                        let (rows, grads) = loss_of(&t, m.as_tensor(), &wt, Some(shard));
                        (rows, grads.get(m.as_tensor()).unwrap().clone())
                    })
                })
                .collect();
            handles.into_iter().map(|h| h.join().unwrap()).collect()
        });
        for (w, (worker_rows, worker_grad)) in results.iter().enumerate() {
            assert!(
                max_diff(worker_rows, &mine(&rows, w)) < 1e-9,
                "worker {w} loss"
            );
            assert!(
                max_diff(worker_grad, &mine(full_grad, w)) < 1e-9,
                "worker {w} gradient"
            );
        }
        // Without the reduction each worker would use its own sigma: the test can tell.
        let t0 = target.as_tensor().narrow(0, 0, 2).unwrap();
        let alone = gaussian_nll(&t0, &mine(mean.as_tensor(), 0), Recon::Sigma, 2, None).unwrap();
        assert!(max_diff(&alone, &mine(&rows, 0)) > 1e-3);
    }

    #[test]
    fn mismatched_rows_and_groups_are_named() {
        let t = random_f64(&[2, 3], 1);
        let m = random_f64(&[6, 3], 2);
        for (mean, groups) in [(random_f64(&[5, 3], 3), 1), (m.clone(), 2), (m, 0)] {
            let err = gaussian_nll(&t, &mean, Recon::Sigma, groups, None)
                .unwrap_err()
                .to_string();
            assert!(err.contains("gaussian_nll"), "{err}");
        }
        let wide = random_f64(&[2, 4], 4);
        let err = gaussian_nll(&t, &wide, Recon::Mse, 1, None)
            .unwrap_err()
            .to_string();
        assert!(err.contains("against targets"), "{err}");
    }

    #[test]
    fn the_wide_passes_give_the_scalar_loops_bits_and_the_exact_sums() {
        // Three copies of two target rows of 1,001 values (not a multiple of the 16 lanes).
        let (b, d) = (2, 1001);
        let target: Vec<f32> = (0..b * d).map(|i| (i as f32 * 0.7).sin()).collect();
        let mean: Vec<f32> = (0..3 * b * d)
            .map(|i| ((i * 37 % 101) as f32 - 50.0) * 0.021)
            .collect();
        let coeff = [0.5, -1.25, 2.0, 0.0, 3.5, -0.75];
        let rows = Rows {
            mean: &mean,
            target: &target,
            d,
            b,
        };
        let (widest, scalar) = (wide(RowSquares(rows)), Isa::Scalar.run(RowSquares(rows)));
        assert_eq!(widest.len(), 6);
        assert!(widest
            .iter()
            .zip(&scalar)
            .all(|(x, y)| x.to_bits() == y.to_bits()));
        for (r, q) in widest.iter().enumerate() {
            let t = &target[(r % b) * d..][..d];
            let m = &mean[r * d..][..d];
            let exact: f64 = m
                .iter()
                .zip(t)
                .map(|(&m, &t)| (t as f64 - m as f64).powi(2))
                .sum();
            assert!(
                (q - exact).abs() <= 1e-12 * exact,
                "row {r}: {q} against {exact}"
            );
        }
        let errors = || ScaledErrors {
            rows,
            coeff: &coeff,
        };
        let (widest, scalar) = (wide(errors()), Isa::Scalar.run(errors()));
        assert_eq!(widest.len(), mean.len());
        assert!(widest
            .iter()
            .zip(&scalar)
            .all(|(x, y)| x.to_bits() == y.to_bits()));
        // Row 4 is scored against target row 0.
        let i = 4 * d + 17;
        let want = -2.0 * coeff[4] * (target[17] as f64 - mean[i] as f64);
        assert_eq!(widest[i], want as f32);
    }
}
