//! The training-only grounding heads, whose squared errors are auxiliary losses
//! (docs/training.md): `TargetHead` reads where the named object stands on the table from the
//! image + instruction point estimate (the latent that generation decodes; `[train]
//! target_position_weight`), `ObjectsHead` reads every object's place, bound to its kind, from
//! the image expert's mean alone (`[train] object_positions_weight`).
//!
//! Their variables live in a VarMap of their own (`train::Trainer::aux`), under `HEAD_PREFIX`
//! and `OBJECTS_PREFIX`, so the model file, which `export` writes from the model's VarMap
//! alone, never holds them.

use candle_core::{Result, Tensor};
use candle_nn::VarBuilder;

use mmvae_sim::scene::ObjectKind;

use crate::fused::Activation;
use crate::nn::{linear, Linear};

/// The VarBuilder path of the head (its variables' names start with it).
pub const HEAD_PREFIX: &str = "target_head";
/// The VarBuilder path of the objects head.
pub const OBJECTS_PREFIX: &str = "objects_head";
/// Values the objects head predicts: x, y of each object kind (apple, lemon, soap).
pub const OBJECT_VALUES: usize = 2 * ObjectKind::ALL.len();
/// Hidden width of the head.
pub const HEAD_HIDDEN: usize = 64;

/// latent (b, Z) -> relu(W1 z + b1) (b, HEAD_HIDDEN) -> W2 h + b2 (b, 2): the target's x, y in
/// the normalised units of the trajectory's first two values.
pub struct TargetHead {
    hidden: Linear, // (HEAD_HIDDEN, Z)
    out: Linear,    // (2, HEAD_HIDDEN)
}

impl TargetHead {
    /// The head for latents of `latent_dim` values at `vb` (variables `hidden.*`, `out.*`).
    pub fn load(latent_dim: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            hidden: linear(latent_dim, HEAD_HIDDEN, vb.pp("hidden"))?,
            out: linear(HEAD_HIDDEN, 2, vb.pp("out"))?,
        })
    }

    /// Predicted normalised x, y (b, 2) from latents (b, Z).
    pub fn forward(&self, z: &Tensor) -> Result<Tensor> {
        let h = self.hidden.forward_act(z, Activation::Relu)?;
        self.out.forward(&h)
    }
}

/// latent (b, Z) -> W z + b (b, OBJECT_VALUES): x, y of the apple, the lemon and the soap, in
/// the normalised units of the trajectory's first two values. Linear, so the image expert's
/// mean must hold the places as directions of its own.
pub struct ObjectsHead {
    out: Linear, // (OBJECT_VALUES, Z)
}

impl ObjectsHead {
    /// The head for latents of `latent_dim` values at `vb` (variables `out.*`).
    pub fn load(latent_dim: usize, vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            out: linear(latent_dim, OBJECT_VALUES, vb.pp("out"))?,
        })
    }

    /// Predicted normalised places (b, OBJECT_VALUES) from latents (b, Z).
    pub fn forward(&self, z: &Tensor) -> Result<Tensor> {
        self.out.forward(z)
    }
}

/// Batch mean over rows of the masked squared error: sum over values of
/// `mask (pred - target)^2`, all (b, OBJECT_VALUES); `mask` is 1 where the kind is present.
pub fn masked_position_loss(pred: &Tensor, target: &Tensor, mask: &Tensor) -> Result<Tensor> {
    ((pred - target)?.sqr()? * mask)?.sum(1)?.mean_all()
}

/// Batch mean over rows of the squared distance between `pred` (b, 2) and `target` (b, 2).
pub fn target_position_loss(pred: &Tensor, target: &Tensor) -> Result<Tensor> {
    (pred - target)?.sqr()?.sum(1)?.mean_all()
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    /// Rows (0.5, -1) vs (1, 1) and (2, 0) vs (0, 0): (0.25 + 4 + 4 + 0) / 2 = 4.125; the
    /// gradient of pred is 2 (pred - target) / rows.
    #[test]
    fn target_position_loss_is_the_mean_squared_distance() {
        let dev = Device::Cpu;
        let pred = Var::new(&[[0.5f32, -1.0], [2.0, 0.0]], &dev).unwrap();
        let target = Tensor::new(&[[1.0f32, 1.0], [0.0, 0.0]], &dev).unwrap();
        let loss = target_position_loss(pred.as_tensor(), &target).unwrap();
        assert!((loss.to_scalar::<f32>().unwrap() - 4.125).abs() < 1e-6);
        let g = loss.backward().unwrap();
        let g = g.get(pred.as_tensor()).unwrap().to_vec2::<f32>().unwrap();
        assert_eq!(g, vec![vec![-0.5, -2.0], vec![2.0, 0.0]]);
    }

    /// Two rows of two values, the second value of row 0 masked: ((1 - 0)^2 + (3 - 1)^2 +
    /// (0 - 2)^2) / 2 rows = 4.5; no gradient reaches the masked value.
    #[test]
    fn masked_position_loss_counts_only_present_kinds() {
        let dev = Device::Cpu;
        let pred = Var::new(&[[1.0f32, 5.0], [3.0, 0.0]], &dev).unwrap();
        let target = Tensor::new(&[[0.0f32, -5.0], [1.0, 2.0]], &dev).unwrap();
        let mask = Tensor::new(&[[1.0f32, 0.0], [1.0, 1.0]], &dev).unwrap();
        let loss = masked_position_loss(pred.as_tensor(), &target, &mask).unwrap();
        assert!((loss.to_scalar::<f32>().unwrap() - 4.5).abs() < 1e-6);
        let g = loss.backward().unwrap();
        let g = g.get(pred.as_tensor()).unwrap().to_vec2::<f32>().unwrap();
        assert_eq!(g, vec![vec![1.0, 0.0], vec![2.0, -2.0]]);
    }
}
