//! Adam with optional AMSGrad and decoupled weight decay, with its state exposed so that a
//! checkpoint can hold it (candle-nn's AdamW keeps its moments private and has no AMSGrad).

use std::collections::HashMap;

use candle_core::backprop::GradStore;
use candle_core::{Result, Tensor, Var};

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
    pub state: HashMap<String, [Tensor; 3]>,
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
            state.insert(name.clone(), [z.clone(), z.clone(), z]);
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

    pub fn step(&mut self, grads: &GradStore) -> Result<()> {
        self.t += 1;
        let c1 = 1.0 - self.beta1.powi(self.t as i32);
        let c2 = 1.0 - self.beta2.powi(self.t as i32);
        for (name, var) in &self.params {
            let Some(g) = grads.get(var.as_tensor()) else {
                continue;
            };
            let [m, v, vmax] = &self.state[name];
            let m = ((m * self.beta1)? + (g * (1.0 - self.beta1))?)?;
            let v = ((v * self.beta2)? + (g.sqr()? * (1.0 - self.beta2))?)?;
            let vmax = if self.amsgrad {
                vmax.maximum(&v)?
            } else {
                v.clone()
            };
            let denom = ((&vmax / c2)?.sqrt()? + self.eps)?;
            let update = ((&m / c1)? / denom)?;
            let theta = (var.as_tensor() * (1.0 - self.lr * self.weight_decay))?;
            var.set(&(theta - (update * self.lr)?)?)?;
            self.state.insert(name.clone(), [m, v, vmax]);
        }
        Ok(())
    }
}
