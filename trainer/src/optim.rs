//! Adam with optional AMSGrad and decoupled weight decay, with its state exposed so that a
//! checkpoint can hold it (candle-nn's AdamW keeps its moments private and has no AMSGrad).
//!
//! On the CPU a step is one pass per parameter over plain buffers, updating the weights in
//! place, split over the caller's threads (as llm.c's AdamW kernel): composed of candle's ops it
//! takes 16 passes, each into a fresh buffer, on one thread while the data-parallel workers
//! wait. The pass takes each value through the same f32 / f64 operations in the same order as
//! that composition, so both give the same bits (tested); other devices run the composition.

use std::collections::HashMap;
use std::sync::Mutex;

use candle_core::backprop::GradStore;
use candle_core::{CpuStorage, InplaceOp2, InplaceOp3, Layout, Result, Tensor, Var, WithDType};

use crate::fused::{input, wide, Real};
use crate::parallel::Pool;
use mmvae_kernels::{Simd, WithSimd};

/// Parameters below this size are updated on the calling thread: handing them to the pool's
/// threads costs more than the pass.
const SPLIT_MIN: usize = 1 << 15;

pub struct Adam {
    pub lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    pub weight_decay: f64,
    pub amsgrad: bool,
    /// Steps taken (for the bias correction).
    pub t: u64,
    params: Vec<(String, Var)>,
    /// Per parameter name: first moment, second moment, running max of the second moment.
    state: HashMap<String, Moments>,
}

/// One parameter's first moment, second moment and running max of the second moment.
enum Moments {
    /// Plain buffers of the parameter's element type, updated in place (CPU parameters).
    F32([Vec<f32>; 3]),
    F64([Vec<f64>; 3]),
    /// Tensors that candle's ops replace each step (other devices).
    Tensors([Tensor; 3]),
}

impl Moments {
    /// Moments holding `values` (three tensors of the parameter's shape) as `var` needs them:
    /// buffers for an f32 or f64 parameter on the CPU, tensors for any other.
    fn of(var: &Var, values: [Tensor; 3]) -> Result<Self> {
        use candle_core::DType;
        let dtype = var.dtype();
        if !var.device().is_cpu() || !matches!(dtype, DType::F32 | DType::F64) {
            return Ok(Moments::Tensors(values));
        }
        let flat = |t: &Tensor| t.flatten_all()?.to_dtype(dtype);
        let [m, v, vmax] = values.each_ref().map(flat);
        Ok(if dtype == DType::F64 {
            Moments::F64([m?.to_vec1()?, v?.to_vec1()?, vmax?.to_vec1()?])
        } else {
            Moments::F32([m?.to_vec1()?, v?.to_vec1()?, vmax?.to_vec1()?])
        })
    }

    /// The moments as tensors of `var`'s shape.
    fn tensors(&self, var: &Var) -> Result<[Tensor; 3]> {
        fn shaped<T: WithDType>(b: &[T], var: &Var) -> Result<Tensor> {
            Tensor::from_slice(b, var.shape(), var.device())
        }
        Ok(match self {
            Moments::F32([m, v, vmax]) => [shaped(m, var)?, shaped(v, var)?, shaped(vmax, var)?],
            Moments::F64([m, v, vmax]) => [shaped(m, var)?, shaped(v, var)?, shaped(vmax, var)?],
            Moments::Tensors(t) => t.clone(),
        })
    }
}

/// The scalars of one step, as candle's scalar ops would convert them to the element type.
#[derive(Clone, Copy)]
struct Coefficients {
    beta1: f64,
    beta2: f64,
    /// 1 / the bias corrections 1 - beta^t.
    inv_c1: f64,
    inv_c2: f64,
    eps: f64,
    /// 1 - lr * weight_decay.
    decay: f64,
    lr: f64,
    amsgrad: bool,
}

impl Adam {
    /// `params` in a fixed (name) order.
    pub fn new(
        params: Vec<(String, Var)>,
        lr: f64,
        weight_decay: f64,
        amsgrad: bool,
    ) -> Result<Self> {
        let mut state = HashMap::with_capacity(params.len());
        for (name, v) in &params {
            let z = v.as_tensor().zeros_like()?;
            state.insert(name.clone(), Moments::of(v, [z.clone(), z.clone(), z])?);
        }
        Ok(Self {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay,
            amsgrad,
            t: 0,
            params,
            state,
        })
    }

    /// The moments of parameter `name` (first, second, running max of the second), as tensors
    /// of its shape: what a checkpoint stores.
    pub fn moments(&self, name: &str) -> anyhow::Result<[Tensor; 3]> {
        let (_, var) = self.param(name)?;
        Ok(self.state[name].tensors(var)?)
    }

    /// Replace the moments of parameter `name` (a checkpoint's); a shape other than the
    /// parameter's is an error naming it.
    pub fn set_moments(&mut self, name: &str, values: [Tensor; 3]) -> anyhow::Result<()> {
        let (_, var) = self.param(name)?;
        for (t, which) in values.iter().zip(["m", "v", "vmax"]) {
            anyhow::ensure!(
                t.shape() == var.shape(),
                "adam.{which}.{name}: shape {:?}, the parameter's is {:?}",
                t.dims(),
                var.dims()
            );
        }
        let moments = Moments::of(var, values)?;
        self.state.insert(name.to_string(), moments);
        Ok(())
    }

    fn param(&self, name: &str) -> anyhow::Result<&(String, Var)> {
        self.params
            .iter()
            .find(|(n, _)| n == name)
            .ok_or_else(|| anyhow::anyhow!("the optimiser has no parameter `{name}`"))
    }

    /// One step on every parameter that `grads` (one store per data-parallel worker) holds a
    /// gradient for, the workers' gradients summed in worker order; the threads of `pool`
    /// share each large parameter's pass (any count gives the same bits).
    pub fn step(&mut self, grads: &[GradStore], pool: &Pool) -> Result<()> {
        self.t += 1;
        let k = Coefficients {
            beta1: self.beta1,
            beta2: self.beta2,
            inv_c1: 1.0 / (1.0 - self.beta1.powi(self.t as i32)),
            inv_c2: 1.0 / (1.0 - self.beta2.powi(self.t as i32)),
            eps: self.eps,
            decay: 1.0 - self.lr * self.weight_decay,
            lr: self.lr,
            amsgrad: self.amsgrad,
        };
        for (name, var) in &self.params {
            let gs: Vec<&Tensor> = grads
                .iter()
                .filter_map(|s| s.get(var.as_tensor()))
                .collect();
            let Some((last, head)) = gs.split_last() else {
                continue;
            };
            // The sum but for the last worker's, as the composition adds them (left to right).
            let head = match head.split_first() {
                Some((first, rest)) => Some(rest.iter().try_fold((*first).clone(), |a, g| a + *g)?),
                None => None,
            };
            let Some(moments) = self.state.get_mut(name) else {
                candle_core::bail!("adam: `{name}` has no moments");
            };
            if let Moments::Tensors(t) = moments {
                let g = match &head {
                    Some(h) => (h + *last)?,
                    None => (*last).clone(),
                };
                *t = composed(var, &g, t, &k)?;
                continue;
            }
            let op = Update {
                k,
                moments: Mutex::new(moments),
                pool,
            };
            let last = last.contiguous()?;
            match head {
                Some(h) => var.as_tensor().inplace_op3(&h.contiguous()?, &last, &op)?,
                None => var.as_tensor().inplace_op2(&last, &op)?,
            }
        }
        Ok(())
    }
}

/// The step by candle's ops: the new moments, and the weights set to their update.
fn composed(
    var: &Var,
    g: &Tensor,
    [m, v, vmax]: &[Tensor; 3],
    k: &Coefficients,
) -> Result<[Tensor; 3]> {
    let m = ((m * k.beta1)? + (g * (1.0 - k.beta1))?)?;
    let v = ((v * k.beta2)? + (g.sqr()? * (1.0 - k.beta2))?)?;
    let vmax = if k.amsgrad {
        vmax.maximum(&v)?
    } else {
        v.clone()
    };
    let denom = ((&vmax * k.inv_c2)?.sqrt()? + k.eps)?;
    let update = ((&m * k.inv_c1)? / denom)?;
    let theta = (var.as_tensor() * k.decay)?;
    var.set(&(theta - (update * k.lr)?)?)?;
    Ok([m, v, vmax])
}

/// The in-place step of one CPU parameter (its weights are the op's mutable storage, the
/// gradient the other input).
struct Update<'a> {
    k: Coefficients,
    moments: Mutex<&'a mut Moments>,
    pool: &'a Pool,
}

impl Update<'_> {
    /// The step of the weights `w` with the gradient `a` (+ `b`: the workers' sum).
    fn run(
        &self,
        w: &mut CpuStorage,
        lw: &Layout,
        a: (&CpuStorage, &Layout),
        b: Option<(&CpuStorage, &Layout)>,
    ) -> Result<()> {
        let mut moments = self
            .moments
            .lock()
            .map_err(|_| candle_core::Error::Msg("adam: a step panicked".into()))?;
        match (w, &mut **moments) {
            (CpuStorage::F32(w), Moments::F32(s)) => {
                update(slice_mut(w, lw)?, grads(a, b)?, s, &self.k, self.pool)
            }
            (CpuStorage::F64(w), Moments::F64(s)) => {
                update(slice_mut(w, lw)?, grads(a, b)?, s, &self.k, self.pool)
            }
            _ => candle_core::bail!("adam: the weights and their moments differ in dtype"),
        }
    }
}

impl InplaceOp2 for Update<'_> {
    fn name(&self) -> &'static str {
        "adam"
    }

    fn cpu_fwd(&self, w: &mut CpuStorage, lw: &Layout, g: &CpuStorage, lg: &Layout) -> Result<()> {
        self.run(w, lw, (g, lg), None)
    }
}

impl InplaceOp3 for Update<'_> {
    fn name(&self) -> &'static str {
        "adam"
    }

    fn cpu_fwd(
        &self,
        w: &mut CpuStorage,
        lw: &Layout,
        a: &CpuStorage,
        la: &Layout,
        b: &CpuStorage,
        lb: &Layout,
    ) -> Result<()> {
        self.run(w, lw, (a, la), Some((b, lb)))
    }
}

fn slice_mut<'a, T>(data: &'a mut [T], l: &Layout) -> Result<&'a mut [T]> {
    match l.contiguous_offsets() {
        Some((start, end)) => Ok(&mut data[start..end]),
        None => candle_core::bail!("adam: the weights must be contiguous"),
    }
}

/// The gradient's values, and the second worker's to add to them.
fn grads<'a, T: WithDType>(
    (a, la): (&'a CpuStorage, &Layout),
    b: Option<(&'a CpuStorage, &Layout)>,
) -> Result<(&'a [T], Option<&'a [T]>)> {
    let b = b.map(|(s, l)| input("adam", s, l)).transpose()?;
    Ok((input("adam", a, la)?, b))
}

/// The step over one parameter's values, split into one range a thread of `pool` for a large
/// one.
fn update<T: Real>(
    w: &mut [T],
    (g, g2): (&[T], Option<&[T]>),
    [m, v, vmax]: &mut [Vec<T>; 3],
    k: &Coefficients,
    pool: &Pool,
) -> Result<()> {
    let n = w.len();
    if g.len() != n
        || g2.is_some_and(|b| b.len() != n)
        || m.len() != n
        || v.len() != n
        || vmax.len() != n
    {
        candle_core::bail!(
            "adam: {n} weights, {} gradient values and moments of {}",
            g.len(),
            m.len()
        );
    }
    if n < SPLIT_MIN || pool.workers() == 1 {
        update_range(w, (g, g2), [m, v, vmax], k);
        return Ok(());
    }
    let per = n.div_ceil(pool.workers());
    let mut g2 = g2.map(|b| b.chunks(per));
    let ranges = w.chunks_mut(per).zip(g.chunks(per)).zip(
        m.chunks_mut(per)
            .zip(v.chunks_mut(per))
            .zip(vmax.chunks_mut(per)),
    );
    // Thread t takes range t: each behind a lock only so that the broadcast's shared closure
    // can hand it out.
    let ranges: Vec<_> = ranges
        .map(|((w, g), ((m, v), vmax))| {
            let g2 = g2.as_mut().and_then(Iterator::next);
            Mutex::new(Some((w, (g, g2), [m, v, vmax])))
        })
        .collect();
    pool.broadcast(|t| {
        let range = ranges.get(t).and_then(|r| r.lock().ok()?.take());
        if let Some((w, g, moments)) = range {
            update_range(w, g, moments, k);
        }
    });
    Ok(())
}

/// Each value through the composition's operations in its order: a scalar op of candle's is
/// `x * mul + add` with both converted to the element type (`t * s`: add 0; `t / s`: mul 1 / s;
/// `t + s`: mul 1), a tensor op is the plain operation, and `maximum(a, b)` is `b` where
/// `a < b`.
fn update_range<T: Real>(
    w: &mut [T],
    g: (&[T], Option<&[T]>),
    [m, v, vmax]: [&mut [T]; 3],
    k: &Coefficients,
) {
    wide(Range {
        w,
        g,
        moments: [m, v, vmax],
        k,
    })
}

/// `update_range`'s loop: zipped slices and selects, which vectorise (`wide`).
struct Range<'a, T> {
    w: &'a mut [T],
    g: (&'a [T], Option<&'a [T]>),
    moments: [&'a mut [T]; 3],
    k: &'a Coefficients,
}

impl<T: Real> WithSimd for Range<'_, T> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: Simd>(self, _: S) {
        let (k, (g, g2), [m, v, vmax]) = (self.k, self.g, self.moments);
        let c = T::from_f64;
        let (zero, one) = (c(0.0), c(1.0));
        let (b1, ob1, b2, ob2) = (c(k.beta1), c(1.0 - k.beta1), c(k.beta2), c(1.0 - k.beta2));
        let (inv_c1, inv_c2, eps, decay, lr) =
            (c(k.inv_c1), c(k.inv_c2), c(k.eps), c(k.decay), c(k.lr));
        let amsgrad = k.amsgrad;
        let value = |w: &mut T, gi: T, ((m, v), vmax): ((&mut T, &mut T), &mut T)| {
            let mi = (*m * b1 + zero) + (gi * ob1 + zero);
            let vi = (*v * b2 + zero) + ((gi * gi) * ob2 + zero);
            let top = if !amsgrad || *vmax < vi { vi } else { *vmax };
            let denom = (top * inv_c2 + zero).sqrt() * one + eps;
            let step = (mi * inv_c1 + zero) / denom;
            *w = (*w * decay + zero) - (step * lr + zero);
            (*m, *v, *vmax) = (mi, vi, top);
        };
        let moments = m.iter_mut().zip(v.iter_mut()).zip(vmax.iter_mut());
        match g2 {
            Some(g2) => {
                let sums = g.iter().zip(g2).map(|(a, b)| *a + *b);
                for ((w, gi), mo) in self.w.iter_mut().zip(sums).zip(moments) {
                    value(w, gi, mo);
                }
            }
            None => {
                for ((w, &gi), mo) in self.w.iter_mut().zip(g).zip(moments) {
                    value(w, gi, mo);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device};

    /// Parameters (one past `SPLIT_MIN`, so it is split over threads) and gradients of `dtype`
    /// from a fixed formula: `salt` gives another set.
    fn values(n: usize, salt: f64, dtype: DType) -> Tensor {
        let v: Vec<f64> = (0..n)
            .map(|i| ((i as f64 + salt) * 0.7).sin() * 0.1)
            .collect();
        Tensor::from_vec(v, n, &Device::Cpu)
            .unwrap()
            .to_dtype(dtype)
            .unwrap()
    }

    fn adam(dtype: DType, amsgrad: bool) -> Adam {
        let params = [("big", SPLIT_MIN + 7), ("small", 5)].map(|(name, n)| {
            (
                name.to_string(),
                Var::from_tensor(&values(n, 0.0, dtype)).unwrap(),
            )
        });
        Adam::new(params.to_vec(), 1e-3, 0.01, amsgrad).unwrap()
    }

    fn bits(t: &Tensor) -> Vec<u64> {
        let t = t.to_dtype(DType::F64).unwrap();
        t.to_vec1::<f64>()
            .unwrap()
            .iter()
            .map(|v| v.to_bits())
            .collect()
    }

    #[test]
    fn the_fused_step_gives_the_composed_steps_bits_for_any_workers_and_threads() {
        for dtype in [DType::F32, DType::F64] {
            for (amsgrad, workers) in [(true, 1), (true, 2), (false, 3)] {
                let mut reference = adam(dtype, amsgrad);
                for (name, var) in &reference.params {
                    let t = reference.state[name].tensors(var).unwrap();
                    reference.state.insert(name.clone(), Moments::Tensors(t));
                }
                let mut fused = [1, 2, 3].map(|_| adam(dtype, amsgrad));
                for step in 0..3 {
                    // One store per worker; the gradient of sum(w * g) is g exactly.
                    let grads = |a: &Adam| -> Vec<GradStore> {
                        (0..workers)
                            .map(|w| {
                                let mut loss = Tensor::zeros((), dtype, &Device::Cpu).unwrap();
                                for (i, (_, var)) in a.params.iter().enumerate() {
                                    let salt = (step * 100 + w * 10 + i) as f64;
                                    let g = values(var.elem_count(), salt, dtype);
                                    let term = (var.as_tensor() * g).unwrap().sum_all().unwrap();
                                    loss = (loss + term).unwrap();
                                }
                                loss.backward().unwrap()
                            })
                            .collect()
                    };
                    reference.step(&grads(&reference), &Pool::single()).unwrap();
                    for (threads, a) in (1..).zip(fused.iter_mut()) {
                        a.step(&grads(a), &Pool::new(threads).unwrap()).unwrap();
                    }
                }
                for a in &fused {
                    for ((name, want), (_, got)) in reference.params.iter().zip(&a.params) {
                        let what = format!("{dtype:?} amsgrad {amsgrad} workers {workers} {name}");
                        assert_eq!(bits(want.as_tensor()), bits(got.as_tensor()), "{what}");
                        let (want, got) =
                            (reference.moments(name).unwrap(), a.moments(name).unwrap());
                        for (w, g) in want.iter().zip(&got) {
                            assert_eq!(bits(w), bits(g), "{what} moments");
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn moments_of_another_shape_are_named() {
        let mut a = adam(DType::F32, true);
        let z = Tensor::zeros(4, DType::F32, &Device::Cpu).unwrap();
        let e = a
            .set_moments("small", [z.clone(), z.clone(), z.clone()])
            .unwrap_err();
        assert!(e.to_string().contains("adam.m.small"), "{e}");
        let e = a
            .set_moments("absent", [z.clone(), z.clone(), z])
            .unwrap_err();
        assert!(e.to_string().contains("absent"), "{e}");
    }
}
