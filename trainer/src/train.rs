//! The training loop: seeded initialisation, epochs of shuffled mini-batches, validation,
//! metrics CSV and loss-curve PNG, and an atomic checkpoint per epoch that `--resume` continues.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;

use anyhow::{bail, Context};
use candle_core::{DType, Device, Var};
use candle_nn::{VarBuilder, VarMap};
use mmvae_runtime::{ModelConfig, CONFIG_KEY};
use serde::{Deserialize, Serialize};

use crate::config::TrainConfig;
use crate::data::{trajectory_error, Tensors};
use crate::export::write_tensors;
use crate::grounding::{ObjectsHead, TargetHead, HEAD_PREFIX, OBJECTS_PREFIX};
use crate::model::MultimodalVae;
use crate::noise::Noise;
use crate::objective::evaluate;
use crate::optim::Adam;
use crate::parallel::{self, Pool};
use crate::progress::Progress;

/// Checkpoint and metrics file names inside a run folder.
pub const CHECKPOINT: &str = "checkpoint.safetensors";
pub const METRICS: &str = "metrics.csv";
/// The model file of the epoch with the lowest validation trajectory error so far.
pub const BEST: &str = "best.safetensors";
/// Metadata key of the trainer state inside a checkpoint.
const STATE_KEY: &str = "mmvae.trainer";
/// Noise stream of validation (the same draws every epoch, so epochs compare).
const VAL_STREAM: u64 = 1 << 40;
/// Validation rows used for the trajectory error.
const TRAJ_ERR_ROWS: usize = 256;

/// One epoch's numbers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochMetrics {
    pub epoch: usize,
    pub train_loss: f64,
    pub val_loss: f64,
    /// Mean per-batch parts of the training objective (per-modality reconstruction, kl / iwae).
    pub parts: Vec<(String, f64)>,
    /// Mean x, y, z error (m) of image (+ instruction) -> trajectory on validation rows.
    pub val_traj_err_m: Option<f64>,
    pub samples_per_s: f64,
}

#[derive(Serialize, Deserialize)]
struct State {
    train: TrainConfig,
    adam_t: u64,
    history: Vec<EpochMetrics>,
}

pub struct Trainer {
    pub model: MultimodalVae,
    /// The model's variables: exactly the tensors of the model file (`export`).
    pub varmap: VarMap,
    /// Training-only variables (the grounding heads, `grounding::HEAD_PREFIX`,
    /// `OBJECTS_PREFIX`): optimised and checkpointed with the model's, never exported. Empty
    /// unless `target_position_weight` or `object_positions_weight` is positive.
    pub aux: VarMap,
    pub train: TrainConfig,
    pub opt: Adam,
    /// The data-parallel workers' threads (`train.workers`).
    pub pool: Pool,
    pub history: Vec<EpochMetrics>,
}

fn sorted_vars(varmap: &VarMap) -> Vec<(String, Var)> {
    let data = varmap.data().lock().expect("VarMap lock");
    let mut v: Vec<_> = data.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

impl Trainer {
    /// A fresh model with seeded weights.
    pub fn new(cfg: &ModelConfig, train: &TrainConfig, device: &Device) -> anyhow::Result<Self> {
        let varmap = VarMap::new();
        let mut model =
            MultimodalVae::new(cfg, VarBuilder::from_varmap(&varmap, DType::F32, device))?;
        crate::init::seeded_init(&varmap, train.seed)?;
        let aux = VarMap::new();
        let vb = VarBuilder::from_varmap(&aux, DType::F32, device);
        if train.target_position_weight > 0.0 {
            model.target_head = Some(TargetHead::load(cfg.latent_dim, vb.pp(HEAD_PREFIX))?);
        }
        if train.object_positions_weight > 0.0 {
            model.objects_head = Some(ObjectsHead::load(cfg.latent_dim, vb.pp(OBJECTS_PREFIX))?);
        }
        crate::init::seeded_init(&aux, train.seed)?;
        let mut named = sorted_vars(&varmap);
        named.extend(sorted_vars(&aux));
        let opt = Adam::new(named, train.lr, train.weight_decay, train.amsgrad)?;
        Ok(Self {
            model,
            varmap,
            aux,
            train: train.clone(),
            opt,
            pool: Pool::new(train.workers)?,
            history: Vec::new(),
        })
    }

    /// The trained variables: the model's in name order, then the training-only ones.
    pub fn named_vars(&self) -> Vec<(String, Var)> {
        let mut v = sorted_vars(&self.varmap);
        v.extend(sorted_vars(&self.aux));
        v
    }

    /// The trained variables, in `named_vars` order.
    pub fn vars(&self) -> Vec<Var> {
        self.named_vars().into_iter().map(|(_, v)| v).collect()
    }

    /// One pass over `train_idx` in a seeded order; returns (mean loss, mean parts).
    pub fn train_epoch(
        &mut self,
        data: &Tensors,
        train_idx: &[usize],
        pb: &Progress,
    ) -> anyhow::Result<(f64, Vec<(String, f64)>)> {
        let epoch = self.history.len();
        let stream = epoch as u64 + 1;
        let mut noise = Noise::new(self.train.seed, stream);
        let mut order = train_idx.to_vec();
        noise.shuffle(&mut order);
        let mut obj = self.train.objective();
        let mut noises: Vec<Noise> = std::iter::once(noise)
            .chain(
                (1..self.train.workers)
                    .map(|w| Noise::new(self.train.seed, parallel::worker_stream(stream, w))),
            )
            .collect();
        let (mut loss_sum, mut parts_sum, mut batches) =
            (0f64, Vec::<(String, f64)>::new(), 0usize);
        let per_epoch = order.len().div_ceil(self.train.batch_size).max(1);
        for (i, chunk) in order.chunks(self.train.batch_size).enumerate() {
            let progress = epoch as f64 + i as f64 / per_epoch as f64;
            obj.beta = self.train.beta_at(progress);
            self.opt.lr = self.train.lr_at(progress);
            let step = parallel::step(&self.pool, &self.model, data, chunk, &obj, &mut noises)?;
            self.opt.step(&step.grads, &self.pool)?;
            let loss = step.loss;
            if !loss.is_finite() {
                bail!("epoch {epoch}: the loss became {loss}");
            }
            let parts = step.parts;
            if parts_sum.is_empty() {
                parts_sum = parts.iter().map(|(n, _)| (n.to_string(), 0.0)).collect();
            }
            let mut msg = format!("loss {loss:.3}");
            for ((_, s), (n, v)) in parts_sum.iter_mut().zip(&parts) {
                *s += *v as f64;
                let _ = write!(msg, " {n} {v:.3}");
            }
            loss_sum += loss;
            batches += 1;
            pb.message(msg);
            pb.inc(chunk.len() as u64);
        }
        let n = batches.max(1) as f64;
        Ok((
            loss_sum / n,
            parts_sum.into_iter().map(|(k, v)| (k, v / n)).collect(),
        ))
    }

    /// Validation loss (fixed noise) and, where the model maps images to trajectories, the
    /// trajectory error of `generate` on up to `TRAJ_ERR_ROWS` rows.
    pub fn validate(
        &self,
        data: &Tensors,
        val_idx: &[usize],
    ) -> anyhow::Result<(f64, Option<f64>)> {
        if val_idx.is_empty() {
            return Ok((f64::NAN, None));
        }
        let mut noise = Noise::new(self.train.seed, VAL_STREAM);
        let obj = self.train.objective();
        let (mut sum, mut batches) = (0f64, 0usize);
        for chunk in val_idx.chunks(self.train.batch_size) {
            let e = evaluate(&self.model, &data.batch(chunk)?, &obj, &mut noise)?;
            sum += e.loss.to_scalar::<f32>()? as f64;
            batches += 1;
        }
        let rows = &val_idx[..val_idx.len().min(TRAJ_ERR_ROWS)];
        Ok((sum / batches as f64, self.trajectory_error(data, rows)?))
    }

    /// Mean x, y, z error (m) of image (+ instruction) -> trajectory on `rows`.
    pub fn trajectory_error(&self, data: &Tensors, rows: &[usize]) -> anyhow::Result<Option<f64>> {
        let b = data.batch(rows)?;
        let (Some(images), Some(truth)) = (&b.images, &b.traj_raw) else {
            return Ok(None);
        };
        let pred = self.model.generate(images, b.tokens.as_ref(), &b.tok_len)?;
        Ok(Some(trajectory_error(&pred, truth, &b.traj_len)?))
    }

    /// Write the model, the optimiser state and the history to `path` atomically.
    pub fn save_checkpoint(&self, path: &Path) -> anyhow::Result<()> {
        let mut tensors = Vec::new();
        for (name, var) in self.named_vars() {
            let [m, v, vmax] = self.opt.moments(&name)?;
            tensors.push((format!("model.{name}"), var.as_tensor().clone()));
            tensors.push((format!("adam.m.{name}"), m));
            tensors.push((format!("adam.v.{name}"), v));
            tensors.push((format!("adam.vmax.{name}"), vmax));
        }
        let state = State {
            train: self.train.clone(),
            adam_t: self.opt.t,
            history: self.history.clone(),
        };
        let meta = HashMap::from([
            (CONFIG_KEY.to_string(), self.model.cfg.to_json()),
            (STATE_KEY.to_string(), serde_json::to_string(&state)?),
        ]);
        write_tensors(path, &tensors, meta)
    }

    /// Rebuild a trainer from a checkpoint written by `save_checkpoint`.
    pub fn load_checkpoint(path: &Path, device: &Device) -> anyhow::Result<Self> {
        let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
        let (cfg, state) = checkpoint_meta(&bytes)?;
        let mut t = Self::new(&cfg, &state.train, device)?;
        let mut stored = candle_core::safetensors::load_buffer(&bytes, device)?;
        let mut take = |k: String| {
            stored
                .remove(&k)
                .with_context(|| format!("checkpoint lacks `{k}`"))
        };
        for (name, var) in t.named_vars() {
            var.set(&take(format!("model.{name}"))?)?;
            let s = [
                take(format!("adam.m.{name}"))?,
                take(format!("adam.v.{name}"))?,
                take(format!("adam.vmax.{name}"))?,
            ];
            t.opt.set_moments(&name, s)?;
        }
        t.opt.t = state.adam_t;
        t.history = state.history;
        Ok(t)
    }
}

/// The model config and training state a checkpoint's metadata holds.
fn checkpoint_meta(bytes: &[u8]) -> anyhow::Result<(ModelConfig, State)> {
    let (_, header) = safetensors::SafeTensors::read_metadata(bytes)?;
    let meta = header
        .metadata()
        .clone()
        .context("checkpoint has no metadata")?;
    let get = |k: &str| {
        meta.get(k)
            .with_context(|| format!("checkpoint has no `{k}`"))
    };
    let cfg = ModelConfig::from_json(get(CONFIG_KEY)?).map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok((cfg, serde_json::from_str(get(STATE_KEY)?)?))
}

/// How many epochs the checkpoint at `path` has trained.
pub fn checkpoint_epochs(path: &Path) -> anyhow::Result<usize> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    Ok(checkpoint_meta(&bytes)?.1.history.len())
}

/// Write the metrics CSV from the whole history (so a resumed run keeps one consistent file).
pub fn write_metrics(path: &Path, history: &[EpochMetrics]) -> anyhow::Result<()> {
    let mut out = String::from("epoch,train_loss,val_loss,val_traj_err_m,samples_per_s");
    if let Some(first) = history.first() {
        for (n, _) in &first.parts {
            let _ = write!(out, ",train_{n}");
        }
    }
    out.push('\n');
    for h in history {
        let err = h
            .val_traj_err_m
            .map_or(String::new(), |e| format!("{e:.6}"));
        let _ = write!(
            out,
            "{},{:.6},{:.6},{err},{:.1}",
            h.epoch, h.train_loss, h.val_loss, h.samples_per_s
        );
        for (_, v) in &h.parts {
            let _ = write!(out, ",{v:.6}");
        }
        out.push('\n');
    }
    mmvae_sim::atomic::write_atomic(path, out.as_bytes())
        .with_context(|| format!("writing {}", path.display()))
}

/// Train for the configured epochs (continuing a resumed trainer), writing the checkpoint and
/// metrics into `out` after every epoch, and the model file `BEST` whenever the validation
/// trajectory error (image + instruction -> trajectory) is the lowest so far: the total loss
/// keeps falling after that error has turned up (the image term dominates it). After each
/// epoch's files, `after_epoch` gets the history so far (the lab draws the training curve).
pub fn fit(
    t: &mut Trainer,
    data: &Tensors,
    train_idx: &[usize],
    val_idx: &[usize],
    out: &Path,
    mut after_epoch: impl FnMut(&[EpochMetrics]) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    while t.history.len() < t.train.epochs {
        let epoch = t.history.len();
        let pb = Progress::new(
            format!("epoch {}/{}", epoch + 1, t.train.epochs),
            train_idx.len() as u64,
            "samples",
        )
        .lines_every(train_idx.len() as u64);
        let start = Instant::now();
        let (train_loss, parts) = t.train_epoch(data, train_idx, &pb)?;
        let samples_per_s = train_idx.len() as f64 / start.elapsed().as_secs_f64();
        let (val_loss, val_traj_err_m) = t.validate(data, val_idx)?;
        pb.finish(&format!(
            "train {train_loss:.3} val {val_loss:.3} traj err {} ({samples_per_s:.0} samples/s)",
            val_traj_err_m.map_or("-".into(), |e| format!("{:.2} cm", e * 100.0))
        ));
        let best = t
            .history
            .iter()
            .filter_map(|h| h.val_traj_err_m)
            .fold(f64::INFINITY, f64::min);
        if val_traj_err_m.is_some_and(|e| e < best) {
            crate::export::export(&t.varmap, &t.model.cfg, &out.join(BEST))?;
        }
        t.history.push(EpochMetrics {
            epoch,
            train_loss,
            val_loss,
            parts,
            val_traj_err_m,
            samples_per_s,
        });
        t.save_checkpoint(&out.join(CHECKPOINT))?;
        write_metrics(&out.join(METRICS), &t.history)?;
        after_epoch(&t.history)?;
    }
    Ok(())
}

/// A fresh trainer for `run` on a dataset: the seeded split, the trajectory statistics of the
/// training rows, the model config they complete (trajectories as long as the longest
/// demonstration), and the stacked tensors.
pub fn start(
    run: &crate::config::RunConfig,
    meta: &mmvae_sim::dataset::DatasetMeta,
    samples: &[mmvae_sim::dataset::Sample],
    device: &Device,
) -> anyhow::Result<(Trainer, Tensors, Vec<usize>, Vec<usize>)> {
    if samples.is_empty() {
        bail!("the dataset has no samples");
    }
    let (train_idx, val_idx) =
        crate::data::split(samples.len(), run.train.val_fraction, run.train.seed);
    let (mean, std) = crate::data::trajectory_stats(samples, &train_idx);
    let steps = samples
        .iter()
        .map(|s| s.trajectory.len())
        .max()
        .unwrap_or(1);
    let facts = crate::config::DatasetFacts::of(meta, steps.max(1), &mean, &std);
    let cfg = run.model.complete(&facts)?;
    let trainer = Trainer::new(&cfg, &run.train, device)?;
    let data = Tensors::new(samples, &trainer.model, device)?;
    Ok((trainer, data, train_idx, val_idx))
}
