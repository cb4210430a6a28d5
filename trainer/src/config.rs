//! Training run configuration from TOML: `[model]` (the fields of `mmvae_runtime::ModelConfig`
//! that are not taken from the dataset) and `[train]` (optimiser, loss and objective options).

use std::path::Path;

use anyhow::{bail, Context};
use mmvae_runtime::{ModelConfig, FORMAT_VERSION};
use mmvae_sim::dataset::{DatasetMeta, STEP_DIM};
use serde::{Deserialize, Serialize};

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
        ];
        match checks.iter().find(|(ok, _)| !ok) {
            Some((_, msg)) => bail!("{msg}"),
            None => Ok(()),
        }
    }
}

/// What a dataset decides of a model config.
struct DatasetFacts<'a> {
    steps: usize,
    mean: &'a [f32],
    std: &'a [f32],
    /// Empty for a dataset without language.
    vocab: &'a [String],
    max_sentence_len: usize,
    image_size: usize,
}

/// A whole config file.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    pub model: toml::Table,
    pub train: TrainConfig,
}

impl RunConfig {
    pub fn from_file(path: &Path) -> anyhow::Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        Self::parse(&text).with_context(|| format!("config {}", path.display()))
    }

    pub fn parse(text: &str) -> anyhow::Result<Self> {
        let run: RunConfig = toml::from_str(text)?;
        run.train.validate()?;
        // `[model]` is completed by the dataset at training time; its own keys and types are
        // checked now, with placeholders for what the dataset decides.
        let placeholder = DatasetFacts {
            steps: 1,
            mean: &[0.0; STEP_DIM],
            std: &[1.0; STEP_DIM],
            vocab: &["<pad>".to_string()],
            max_sentence_len: 1,
            image_size: 64,
        };
        run.model_json(&placeholder)?;
        Ok(run)
    }

    /// This config with the given `[train]` keys replaced, checked as a config file's are
    /// (an unknown key or a bad value is named).
    pub fn with_train(&self, overrides: &toml::Table) -> anyhow::Result<Self> {
        let mut train = toml::Table::try_from(&self.train)?;
        train.extend(overrides.clone());
        let train: TrainConfig = train.try_into().context("[train] overrides")?;
        train.validate().context("[train] overrides")?;
        Ok(Self {
            model: self.model.clone(),
            train,
        })
    }

    /// The model config: `[model]` plus what the dataset decides (sequence lengths, the
    /// vocabulary, the trajectory statistics). Language is dropped for a dataset without it.
    /// `steps` is the longest demonstration: the decoder generates that many steps, not the
    /// dataset's storage cap `meta.max_traj_len` (reach demonstrations take 8 of its 100).
    pub fn model_config(
        &self,
        meta: &DatasetMeta,
        steps: usize,
        mean: &[f32],
        std: &[f32],
    ) -> anyhow::Result<ModelConfig> {
        self.completed_model(&DatasetFacts {
            steps: steps.min(meta.max_traj_len),
            mean,
            std,
            vocab: &meta.vocab,
            max_sentence_len: meta.max_sentence_len,
            image_size: meta.image_size,
        })
    }

    /// `[model]` completed with `facts`, parsed and validated.
    fn completed_model(&self, facts: &DatasetFacts) -> anyhow::Result<ModelConfig> {
        let json = self.model_json(facts)?;
        ModelConfig::from_json(&json).map_err(|e| anyhow::anyhow!("[model]: {e}"))
    }

    /// `[model]` completed with `facts`, as the model file's JSON, with its keys and types
    /// checked: a key the model config does not know (`memory_token` for `memory_tokens`,
    /// say) is an error naming it. Whether the sizes fit the dataset is `completed_model`'s.
    fn model_json(&self, facts: &DatasetFacts) -> anyhow::Result<String> {
        let mut m = self.model.clone();
        m.insert("format_version".into(), FORMAT_VERSION.into());
        if let Some(toml::Value::Table(t)) = m.get_mut("trajectory") {
            t.insert("max_len".into(), (facts.steps as i64).into());
            t.insert("dim".into(), (STEP_DIM as i64).into());
            let floats = |v: &[f32]| v.iter().map(|&v| v as f64).collect::<Vec<_>>();
            t.insert("mean".into(), floats(facts.mean).into());
            t.insert("std".into(), floats(facts.std).into());
        }
        if facts.vocab.is_empty() {
            m.remove("language");
        } else if let Some(toml::Value::Table(t)) = m.get_mut("language") {
            t.insert("vocab".into(), facts.vocab.to_vec().into());
            t.insert("max_len".into(), (facts.max_sentence_len as i64).into());
        }
        if let Some(toml::Value::Table(t)) = m.get_mut("image") {
            t.insert("size".into(), (facts.image_size as i64).into());
        }
        let input = serde_json::to_value(&m)?;
        let parsed =
            ModelConfig::deserialize(&input).map_err(|e| anyhow::anyhow!("[model]: {e}"))?;
        let mut unknown = Vec::new();
        unknown_keys(&input, &serde_json::to_value(&parsed)?, "", &mut unknown);
        if !unknown.is_empty() {
            bail!("[model]: unknown key {}", unknown.join(", "));
        }
        Ok(input.to_string())
    }
}

/// The keys of `input` that `output`, the parsed config written back, does not have: the keys
/// no field took, as `` `a.b` `` paths. (The sequence modalities' transformer sizes are
/// flattened into their objects, which hides leftover keys from serde itself.)
fn unknown_keys(
    input: &serde_json::Value,
    output: &serde_json::Value,
    path: &str,
    out: &mut Vec<String>,
) {
    use serde_json::Value;
    let at = |key: &str| {
        if path.is_empty() {
            key.to_string()
        } else {
            format!("{path}.{key}")
        }
    };
    match (input, output) {
        (Value::Object(i), Value::Object(o)) => {
            for (key, value) in i {
                match o.get(key) {
                    Some(written) => unknown_keys(value, written, &at(key), out),
                    None => out.push(format!("`{}`", at(key))),
                }
            }
        }
        (Value::Array(i), Value::Array(o)) => {
            for (k, (value, written)) in i.iter().zip(o).enumerate() {
                unknown_keys(value, written, &at(&k.to_string()), out);
            }
        }
        _ => {}
    }
}
