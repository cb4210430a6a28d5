//! Dataset samples as device tensors, the seeded train / validation split, trajectory
//! statistics, and batches cut from them by index.

use anyhow::{bail, Context};
use candle_core::{Device, Tensor};
use mmvae_sim::dataset::{Sample, STEP_DIM};
use mmvae_sim::expert::{CLOSE, GRIP_STEPS, OPEN};
use mmvae_sim::scene::ObjectKind;

use crate::grounding::OBJECT_VALUES;
use crate::model::{Inputs, MultimodalVae};
use crate::noise::Noise;
use crate::parallel::Shard;

/// Every sample of a dataset, stacked (N rows), trajectories normalised by the model's stats.
pub struct Tensors {
    pub images: Option<Tensor>,   // (N, S, S, 3) u8
    pub traj: Option<Tensor>,     // (N, T, dim) f32, normalised
    pub traj_raw: Option<Tensor>, // (N, T, dim) f32, metres
    pub traj_len: Vec<usize>,     // (N,)
    pub tokens: Option<Tensor>,   // (N, L) u32
    pub tok_len: Vec<usize>,      // (N,)
    /// The named object's table x, y (`scene.objects[scene.target]`), in the normalised units
    /// of the trajectory's first two values (the grounding head's target).
    pub target_xy: Option<Tensor>, // (N, 2) f32
    /// Every object's x, y by kind (apple, lemon, soap), same units, and 1 where the kind is
    /// in the scene, 0 where not (the objects head's target).
    pub objects_xy: Option<(Tensor, Tensor)>, // (N, OBJECT_VALUES) f32 each
    /// 1 at the grasp steps of each demonstration (`grasp_steps`), else 0.
    pub grasp: Option<Tensor>, // (N, T) f32
}

/// One mini-batch: the same fields for `len()` rows.
pub struct Batch {
    pub images: Option<Tensor>,
    pub traj: Option<Tensor>,
    pub traj_raw: Option<Tensor>,
    pub traj_len: Vec<usize>,
    pub tokens: Option<Tensor>,
    pub tok_len: Vec<usize>,
    pub target_xy: Option<Tensor>,
    pub objects_xy: Option<(Tensor, Tensor)>,
    pub grasp: Option<Tensor>,
    /// This batch's place in a data-parallel step (None: the whole batch).
    pub shard: Option<Shard>,
}

impl Batch {
    pub fn len(&self) -> usize {
        self.traj_len.len().max(self.tok_len.len())
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Every modality of the batch as encoder inputs.
    pub fn inputs(&self) -> Inputs<'_> {
        Inputs {
            images: self.images.as_ref(),
            traj: self.traj.as_ref().map(|t| (t, self.traj_len.as_slice())),
            tokens: self.tokens.as_ref().map(|t| (t, self.tok_len.as_slice())),
            film_rows: None,
        }
    }
}

/// A trajectory padded to `t` steps by holding its last step (as the shards store it).
fn padded(traj: &[[f32; STEP_DIM]], t: usize) -> impl Iterator<Item = f32> + '_ {
    let last = traj.last().copied().unwrap_or([0.0; STEP_DIM]);
    traj.iter()
        .copied()
        .chain(std::iter::repeat(last))
        .take(t)
        .flatten()
}

impl Tensors {
    /// Stack `samples` for `model`; a sample that does not fit the config is named.
    pub fn new(samples: &[Sample], model: &MultimodalVae, device: &Device) -> anyhow::Result<Self> {
        let cfg = &model.cfg;
        let n = samples.len();
        let images = cfg
            .image
            .as_ref()
            .map(|c| {
                let bytes = c.size * c.size * c.channels;
                if let Some(i) = samples.iter().position(|s| s.image.len() != bytes) {
                    bail!(
                        "sample {i}: image is not {0}x{0}x{1} (image.size x image.size x \
                         image.channels)",
                        c.size,
                        c.channels
                    );
                }
                let flat: Vec<u8> = samples
                    .iter()
                    .flat_map(|s| s.image.iter().copied())
                    .collect();
                Ok(Tensor::from_vec(
                    flat,
                    (n, c.size, c.size, c.channels),
                    device,
                )?)
            })
            .transpose()?;
        let mut traj_len = Vec::new();
        let traj_raw = cfg
            .trajectory
            .as_ref()
            .map(|c| {
                if let Some(i) = samples
                    .iter()
                    .position(|s| s.trajectory.is_empty() || s.trajectory.len() > c.max_len)
                {
                    bail!("sample {i}: trajectory length not in 1..={}", c.max_len);
                }
                traj_len = samples.iter().map(|s| s.trajectory.len()).collect();
                let flat: Vec<f32> = samples
                    .iter()
                    .flat_map(|s| padded(&s.trajectory, c.max_len))
                    .collect();
                Ok(Tensor::from_vec(flat, (n, c.max_len, STEP_DIM), device)?)
            })
            .transpose()?;
        let mut tok_len = Vec::new();
        let tokens = cfg
            .language
            .as_ref()
            .map(|c| {
                let v = c.vocab.len() as u32;
                if let Some(i) = samples.iter().position(|s| {
                    s.tokens.is_empty()
                        || s.tokens.len() > c.max_len
                        || s.tokens.iter().any(|&t| t == 0 || t >= v)
                }) {
                    bail!("sample {i}: tokens must be 1..={} ids in 1..{v}", c.max_len);
                }
                tok_len = samples.iter().map(|s| s.tokens.len()).collect();
                let flat: Vec<u32> = samples
                    .iter()
                    .flat_map(|s| {
                        s.tokens
                            .iter()
                            .copied()
                            .chain(std::iter::repeat(0))
                            .take(c.max_len)
                    })
                    .collect();
                Ok(Tensor::from_vec(flat, (n, c.max_len), device)?)
            })
            .transpose()?;
        let traj = traj_raw.as_ref().map(|t| model.normalise(t)).transpose()?;
        let target_xy = cfg
            .trajectory
            .as_ref()
            .map(|c| target_positions(samples, &c.mean, &c.std, device))
            .transpose()?;
        let objects_xy = cfg
            .trajectory
            .as_ref()
            .map(|c| object_positions(samples, &c.mean, &c.std, device))
            .transpose()?;
        let grasp = cfg
            .trajectory
            .as_ref()
            .map(|c| grasp_steps(samples, c.max_len, device))
            .transpose()?;
        Ok(Self {
            images,
            traj,
            traj_raw,
            traj_len,
            tokens,
            tok_len,
            target_xy,
            objects_xy,
            grasp,
        })
    }

    /// The rows `idx`, in that order.
    pub fn batch(&self, idx: &[usize]) -> anyhow::Result<Batch> {
        let dev = self
            .images
            .as_ref()
            .or(self.traj.as_ref())
            .or(self.tokens.as_ref())
            .context("no modality")?
            .device();
        let ids = Tensor::from_vec(
            idx.iter().map(|&i| i as u32).collect::<Vec<_>>(),
            idx.len(),
            dev,
        )?;
        let sel = |t: &Option<Tensor>| t.as_ref().map(|t| t.index_select(&ids, 0)).transpose();
        let lens = |l: &[usize]| {
            if l.is_empty() {
                Vec::new()
            } else {
                idx.iter().map(|&i| l[i]).collect()
            }
        };
        Ok(Batch {
            images: sel(&self.images)?,
            traj: sel(&self.traj)?,
            traj_raw: sel(&self.traj_raw)?,
            traj_len: lens(&self.traj_len),
            tokens: sel(&self.tokens)?,
            tok_len: lens(&self.tok_len),
            target_xy: sel(&self.target_xy)?,
            objects_xy: match &self.objects_xy {
                Some((v, m)) => Some((v.index_select(&ids, 0)?, m.index_select(&ids, 0)?)),
                None => None,
            },
            grasp: sel(&self.grasp)?,
            shard: None,
        })
    }
}

/// The named object's x, y per sample (N, 2), as `(value - mean) / std` with the trajectory's
/// statistics of x and y; a scene whose `target` names no object is an error naming the sample.
fn target_positions(
    samples: &[Sample],
    mean: &[f32],
    std: &[f32],
    device: &Device,
) -> anyhow::Result<Tensor> {
    let mut flat = Vec::with_capacity(samples.len() * 2);
    for (i, s) in samples.iter().enumerate() {
        let Some(target) = s.scene.objects.get(s.scene.target) else {
            bail!(
                "sample {i}: scene target {} of {} objects",
                s.scene.target,
                s.scene.objects.len()
            );
        };
        flat.extend((0..2).map(|k| (target.pose[k] - mean[k]) / std[k]));
    }
    Ok(Tensor::from_vec(flat, (samples.len(), 2), device)?)
}

/// Every object's x, y by kind (N, OBJECT_VALUES), normalised as `target_positions`, and the
/// mask of the kinds present (a kind twice in a scene: its last placement).
fn object_positions(
    samples: &[Sample],
    mean: &[f32],
    std: &[f32],
    device: &Device,
) -> anyhow::Result<(Tensor, Tensor)> {
    let width = OBJECT_VALUES;
    let mut values = vec![0f32; samples.len() * width];
    let mut mask = vec![0f32; samples.len() * width];
    for (row, s) in samples.iter().enumerate() {
        for o in &s.scene.objects {
            let k = ObjectKind::ALL.iter().position(|&kind| kind == o.kind);
            let k = k.context("an object kind outside ObjectKind::ALL")?;
            for a in 0..2 {
                values[row * width + 2 * k + a] = (o.pose[a] - mean[a]) / std[a];
                mask[row * width + 2 * k + a] = 1.0;
            }
        }
    }
    let shape = (samples.len(), width);
    Ok((
        Tensor::from_vec(values, shape, device)?,
        Tensor::from_vec(mask, shape, device)?,
    ))
}

/// Per sample (N, `t`), 1 at its grasp steps: the first `GRIP_STEPS` steps whose gripper
/// command is closed (below the midpoint of `OPEN` and `CLOSE`), where the expert holds still
/// at the object's centre while its fingers close; a demonstration that never closes (reach)
/// has none.
fn grasp_steps(samples: &[Sample], t: usize, device: &Device) -> anyhow::Result<Tensor> {
    let midpoint = 0.5 * (OPEN + CLOSE);
    let mut mask = vec![0f32; samples.len() * t];
    for (row, s) in samples.iter().enumerate() {
        let closed = s.trajectory.iter().take(t).enumerate();
        let closed = closed.filter(|(_, step)| step[STEP_DIM - 1] < midpoint);
        for (i, _) in closed.take(GRIP_STEPS) {
            mask[row * t + i] = 1.0;
        }
    }
    Ok(Tensor::from_vec(mask, (samples.len(), t), device)?)
}

/// Seeded shuffle of `0..n`; the first `val_fraction` is validation (at least one row when the
/// fraction is positive, never all of them).
pub fn split(n: usize, val_fraction: f64, seed: u64) -> (Vec<usize>, Vec<usize>) {
    let mut idx: Vec<usize> = (0..n).collect();
    Noise::new(seed, 0).shuffle(&mut idx);
    let wanted = (n as f64 * val_fraction).round() as usize;
    let n_val = wanted
        .max(usize::from(val_fraction > 0.0 && n > 1))
        .min(n.saturating_sub(1));
    let train = idx.split_off(n_val);
    (train, idx)
}

/// Per-value mean and standard deviation over the true steps of the `indices` samples.
/// A constant value gets std 1, so normalising never divides by zero.
pub fn trajectory_stats(samples: &[Sample], indices: &[usize]) -> (Vec<f32>, Vec<f32>) {
    let mut sum = [0f64; STEP_DIM];
    let mut sq = [0f64; STEP_DIM];
    let mut count = 0f64;
    for step in indices.iter().flat_map(|&i| samples[i].trajectory.iter()) {
        for k in 0..STEP_DIM {
            sum[k] += step[k] as f64;
            sq[k] += (step[k] as f64).powi(2);
        }
        count += 1.0;
    }
    let count = count.max(1.0);
    let mean: Vec<f32> = sum.iter().map(|s| (s / count) as f32).collect();
    let std = (0..STEP_DIM)
        .map(|k| {
            let var = sq[k] / count - (sum[k] / count).powi(2);
            if var > 1e-12 {
                var.sqrt() as f32
            } else {
                1.0
            }
        })
        .collect();
    (mean, std)
}

/// Mean Euclidean error (metres) of x, y, z over the true steps: predicted vs recorded.
pub fn trajectory_error(pred: &Tensor, truth: &Tensor, lengths: &[usize]) -> anyhow::Result<f64> {
    let p = pred.to_vec3::<f32>()?;
    let t = truth.to_vec3::<f32>()?;
    let (mut sum, mut count) = (0f64, 0usize);
    for (i, &n) in lengths.iter().enumerate() {
        for s in 0..n {
            let d2: f32 = (0..3).map(|k| (p[i][s][k] - t[i][s][k]).powi(2)).sum();
            sum += d2.sqrt() as f64;
            count += 1;
        }
    }
    Ok(sum / count.max(1) as f64)
}
