//! Training run configuration from TOML: `[model]` (the model's sizes that are not taken from
//! the dataset, `ModelSpec`) and `[train]` (optimiser, loss and objective options).

use std::path::Path;

use anyhow::{anyhow, bail, Context};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

mod model;

pub use model::{Conv, DatasetFacts, ImageSpec, ModelSpec, SequenceSpec};

use crate::loss::Recon;
use crate::objective::{MmvaeObjective, MvaeSubsets, ObjectiveConfig};

fn default_true() -> bool {
    true
}
fn default_val() -> f64 {
    0.1
}
fn default_beta() -> f64 {
    1.0
}
fn default_k() -> usize {
    1
}
fn default_film_dropout() -> f64 {
    0.5
}
fn default_workers() -> usize {
    1
}

/// A TOML file's text as a `T`; an error names the key it is about
/// (`model.image.enc_convs[0].strides`) beside TOML's own message (the line, what was expected).
pub fn from_toml<T: DeserializeOwned>(text: &str) -> anyhow::Result<T> {
    let de = toml::Deserializer::parse(text)?;
    serde_path_to_error::deserialize(de).map_err(|e| anyhow!("`{}`: {}", e.path(), e.inner()))
}

/// How the learning rate moves over the run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LrSchedule {
    /// `lr` throughout.
    #[default]
    Constant,
    /// Cosine annealing from `lr` to 0 over `epochs`, step by step (Loshchilov & Hutter 2017,
    /// without restarts): the last epochs take small steps, so the weights settle instead of
    /// ending wherever Adam's noise left them.
    Cosine,
}

/// `[train]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Seeds the split, the initial weights, the shuffles and every latent sample.
    pub seed: u64,
    pub epochs: usize,
    pub batch_size: usize,
    pub lr: f64,
    #[serde(default)]
    pub lr_schedule: LrSchedule,
    /// Epochs over which the learning rate ramps linearly from 0 to the schedule's value, step
    /// by step (0: none): Adam's first steps move every weight by about `lr` in the sign of
    /// its first gradients, which can silence most ReLU units of the image encoder at once
    /// (docs/training.md).
    #[serde(default)]
    pub lr_warmup_epochs: f64,
    /// Decoupled weight decay (AdamW); 0 = Adam.
    #[serde(default)]
    pub weight_decay: f64,
    /// AMSGrad: divide by the running maximum of the second moment (default true, as the paper).
    #[serde(default = "default_true")]
    pub amsgrad: bool,
    #[serde(default = "default_val")]
    pub val_fraction: f64,
    pub recon: Recon,
    #[serde(default = "default_beta")]
    pub beta: f64,
    /// Epochs over which the KL weight ramps linearly from 0 to `beta`, step by step (0: none).
    #[serde(default)]
    pub kl_warmup_epochs: f64,
    pub mvae_subsets: MvaeSubsets,
    /// MVAE: every subset ELBO reconstructs every modality (off: each its own, as Wu & Goodman).
    #[serde(default)]
    pub mvae_cross: bool,
    /// Weigh the image's log-likelihood by trajectory values / image values (all mixings).
    #[serde(default)]
    pub rescale_image: bool,
    /// Penalise every encoder log-variance above this value by the squared excess (off: none).
    /// An expert whose variance runs away stops contributing to the product and never gets
    /// a gradient again; the ceiling keeps it in the game (docs/training.md).
    #[serde(default)]
    pub logvar_ceiling: Option<f64>,
    /// Weight of the test-time path's own term: the trajectory decoded from the point estimate
    /// of image (+ instruction), no draw, no KL (0: none; docs/training.md).
    #[serde(default)]
    pub test_path_weight: f64,
    /// Weight of the captioning path's own term: the instruction decoded from the point
    /// estimate of image + trajectory, no draw, no KL (0: none; docs/training.md).
    #[serde(default)]
    pub caption_path_weight: f64,
    /// Weight of the grounding head's squared error: the named object's x, y predicted from the
    /// image + instruction point estimate by a training-only head (0: none; docs/training.md).
    #[serde(default)]
    pub target_position_weight: f64,
    /// Weight of the objects head's masked squared error: every object's x, y, bound to its
    /// kind, read linearly from the image expert's mean (0: none; docs/training.md).
    #[serde(default)]
    pub object_positions_weight: f64,
    /// Weight of the grasp's own term: the test-time path's squared distance in cm² from the
    /// demonstration at the steps where its fingers close on the object (0: none;
    /// docs/training.md).
    #[serde(default)]
    pub grasp_weight: f64,
    /// Weight of the end's own term: the test-time path's squared distance in cm² from the
    /// demonstration at the last step, where the executed trajectory ends (0: none;
    /// docs/training.md).
    #[serde(default)]
    pub end_weight: f64,
    /// Share of rows whose FiLM image expert (`[model.image] film`) is trained without the
    /// words, so the image-only path (captioning, image alone) stays a trained one.
    #[serde(default = "default_film_dropout")]
    pub film_dropout: f64,
    pub mmvae_objective: MmvaeObjective,
    /// Importance samples per expert for MMVAE.
    #[serde(default = "default_k")]
    pub k: usize,
    /// Threads of a data-parallel step, each on its share of the batch (`parallel`): the
    /// weights are bit-identical run to run for one worker count, not across counts.
    #[serde(default = "default_workers")]
    pub workers: usize,
}

impl TrainConfig {
    /// The KL weight after `progress` epochs (fractional): the warm-up ramp, then `beta`.
    pub fn beta_at(&self, progress: f64) -> f64 {
        match self.kl_warmup_epochs {
            w if w > 0.0 => self.beta * (progress / w).min(1.0),
            _ => self.beta,
        }
    }

    /// The learning rate after `progress` epochs (fractional) of `epochs`: the schedule's,
    /// times the warm-up ramp.
    pub fn lr_at(&self, progress: f64) -> f64 {
        let lr = match self.lr_schedule {
            LrSchedule::Constant => self.lr,
            LrSchedule::Cosine => {
                let f = (progress / self.epochs as f64).clamp(0.0, 1.0);
                0.5 * self.lr * (1.0 + (std::f64::consts::PI * f).cos())
            }
        };
        match self.lr_warmup_epochs {
            w if w > 0.0 => lr * (progress / w).min(1.0),
            _ => lr,
        }
    }

    pub fn objective(&self) -> ObjectiveConfig {
        ObjectiveConfig {
            recon: self.recon,
            beta: self.beta,
            mvae_subsets: self.mvae_subsets,
            mvae_cross: self.mvae_cross,
            rescale_image: self.rescale_image,
            logvar_ceiling: self.logvar_ceiling,
            test_path_weight: self.test_path_weight,
            caption_path_weight: self.caption_path_weight,
            target_position_weight: self.target_position_weight,
            object_positions_weight: self.object_positions_weight,
            grasp_weight: self.grasp_weight,
            end_weight: self.end_weight,
            film_dropout: self.film_dropout,
            mmvae_objective: self.mmvae_objective,
            k: self.k,
        }
    }

    pub fn validate(&self) -> anyhow::Result<()> {
        let checks = [
            (self.epochs > 0, "train.epochs must be positive"),
            (self.batch_size > 0, "train.batch_size must be positive"),
            (
                self.lr > 0.0 && self.lr.is_finite(),
                "train.lr must be positive",
            ),
            (
                self.weight_decay >= 0.0,
                "train.weight_decay must not be negative",
            ),
            (
                (0.0..1.0).contains(&self.val_fraction),
                "train.val_fraction must be in [0, 1)",
            ),
            (self.beta >= 0.0, "train.beta must not be negative"),
            (
                self.kl_warmup_epochs >= 0.0 && self.kl_warmup_epochs.is_finite(),
                "train.kl_warmup_epochs must not be negative",
            ),
            (
                self.lr_warmup_epochs >= 0.0 && self.lr_warmup_epochs.is_finite(),
                "train.lr_warmup_epochs must not be negative",
            ),
            (self.k > 0, "train.k must be positive"),
            (
                (0.0..=1.0).contains(&self.film_dropout),
                "train.film_dropout must be in [0, 1]",
            ),
            (self.workers > 0, "train.workers must be positive"),
            (
                self.logvar_ceiling.is_none_or(f64::is_finite),
                "train.logvar_ceiling must be finite",
            ),
            (
                self.test_path_weight >= 0.0 && self.test_path_weight.is_finite(),
                "train.test_path_weight must be finite and not negative",
            ),
            (
                self.caption_path_weight >= 0.0 && self.caption_path_weight.is_finite(),
                "train.caption_path_weight must be finite and not negative",
            ),
            (
                self.target_position_weight >= 0.0 && self.target_position_weight.is_finite(),
                "train.target_position_weight must be finite and not negative",
            ),
            (
                self.object_positions_weight >= 0.0 && self.object_positions_weight.is_finite(),
                "train.object_positions_weight must be finite and not negative",
            ),
            (
                self.grasp_weight >= 0.0 && self.grasp_weight.is_finite(),
                "train.grasp_weight must be finite and not negative",
            ),
            (
                self.end_weight >= 0.0 && self.end_weight.is_finite(),
                "train.end_weight must be finite and not negative",
            ),
        ];
        match checks.iter().find(|(ok, _)| !ok) {
            Some((_, msg)) => bail!("{msg}"),
            None => Ok(()),
        }
    }
}

/// `[train]` keys that replace a base config's (a grid's `[train]`): each one given replaces
/// that key, each one absent keeps the base's.
#[derive(Debug, Clone, Copy, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainOverrides {
    pub seed: Option<u64>,
    pub epochs: Option<usize>,
    pub batch_size: Option<usize>,
    pub lr: Option<f64>,
    pub lr_schedule: Option<LrSchedule>,
    pub lr_warmup_epochs: Option<f64>,
    pub weight_decay: Option<f64>,
    pub amsgrad: Option<bool>,
    pub val_fraction: Option<f64>,
    pub recon: Option<Recon>,
    pub beta: Option<f64>,
    pub kl_warmup_epochs: Option<f64>,
    pub mvae_subsets: Option<MvaeSubsets>,
    pub mvae_cross: Option<bool>,
    pub rescale_image: Option<bool>,
    /// A ceiling in place of the base's (or of none); a TOML file cannot name "none".
    pub logvar_ceiling: Option<f64>,
    pub test_path_weight: Option<f64>,
    pub caption_path_weight: Option<f64>,
    pub target_position_weight: Option<f64>,
    pub object_positions_weight: Option<f64>,
    pub grasp_weight: Option<f64>,
    pub end_weight: Option<f64>,
    pub film_dropout: Option<f64>,
    pub mmvae_objective: Option<MmvaeObjective>,
    pub k: Option<usize>,
    pub workers: Option<usize>,
}

impl TrainOverrides {
    /// `base` with the given keys replaced, checked as a config file's `[train]` is. Both
    /// structs are spelt out in full, so a key added to either without the other does not
    /// compile.
    pub fn apply(&self, base: &TrainConfig) -> anyhow::Result<TrainConfig> {
        let TrainOverrides {
            seed,
            epochs,
            batch_size,
            lr,
            lr_schedule,
            lr_warmup_epochs,
            weight_decay,
            amsgrad,
            val_fraction,
            recon,
            beta,
            kl_warmup_epochs,
            mvae_subsets,
            mvae_cross,
            rescale_image,
            logvar_ceiling,
            test_path_weight,
            caption_path_weight,
            target_position_weight,
            object_positions_weight,
            grasp_weight,
            end_weight,
            film_dropout,
            mmvae_objective,
            k,
            workers,
        } = *self;
        let train = TrainConfig {
            seed: seed.unwrap_or(base.seed),
            epochs: epochs.unwrap_or(base.epochs),
            batch_size: batch_size.unwrap_or(base.batch_size),
            lr: lr.unwrap_or(base.lr),
            lr_schedule: lr_schedule.unwrap_or(base.lr_schedule),
            lr_warmup_epochs: lr_warmup_epochs.unwrap_or(base.lr_warmup_epochs),
            weight_decay: weight_decay.unwrap_or(base.weight_decay),
            amsgrad: amsgrad.unwrap_or(base.amsgrad),
            val_fraction: val_fraction.unwrap_or(base.val_fraction),
            recon: recon.unwrap_or(base.recon),
            beta: beta.unwrap_or(base.beta),
            kl_warmup_epochs: kl_warmup_epochs.unwrap_or(base.kl_warmup_epochs),
            mvae_subsets: mvae_subsets.unwrap_or(base.mvae_subsets),
            mvae_cross: mvae_cross.unwrap_or(base.mvae_cross),
            rescale_image: rescale_image.unwrap_or(base.rescale_image),
            logvar_ceiling: logvar_ceiling.or(base.logvar_ceiling),
            test_path_weight: test_path_weight.unwrap_or(base.test_path_weight),
            caption_path_weight: caption_path_weight.unwrap_or(base.caption_path_weight),
            target_position_weight: target_position_weight.unwrap_or(base.target_position_weight),
            object_positions_weight: object_positions_weight
                .unwrap_or(base.object_positions_weight),
            grasp_weight: grasp_weight.unwrap_or(base.grasp_weight),
            end_weight: end_weight.unwrap_or(base.end_weight),
            film_dropout: film_dropout.unwrap_or(base.film_dropout),
            mmvae_objective: mmvae_objective.unwrap_or(base.mmvae_objective),
            k: k.unwrap_or(base.k),
            workers: workers.unwrap_or(base.workers),
        };
        train.validate().context("[train] overrides")?;
        Ok(train)
    }
}

/// A whole config file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    pub model: ModelSpec,
    pub train: TrainConfig,
}

impl RunConfig {
    pub fn from_file(path: &Path) -> anyhow::Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        Self::parse(&text).with_context(|| format!("config {}", path.display()))
    }

    /// A config file's text, its keys and types checked; whether `[model]`'s sizes fit the
    /// dataset is `ModelSpec::complete`'s.
    pub fn parse(text: &str) -> anyhow::Result<Self> {
        let run: RunConfig = from_toml(text)?;
        run.train.validate()?;
        Ok(run)
    }

    /// This config with `overrides` applied to `[train]`.
    pub fn with_train(&self, overrides: &TrainOverrides) -> anyhow::Result<Self> {
        Ok(Self {
            model: self.model.clone(),
            train: overrides.apply(&self.train)?,
        })
    }
}
