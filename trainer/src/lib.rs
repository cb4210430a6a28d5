//! mmvae-trainer: the learning library. candle models, losses, the training loop, and the export
//! to mmvae model files. The command line and the experiment pipeline that drive it are in
//! `mmvae-lab`.
//! `spec §N` in comments is section N of docs/spec.md (the paper's facts).
//!
//! - [`nn`]: linear layers and transformer blocks; [`conv`]: convolution layers; [`image`],
//!   [`sequence`]: per-modality encoders and decoders; [`fused`]: the CPU kernels behind them,
//!   each one op with its own backward pass.
//! - [`model`]: the multimodal VAE and its inference API; [`mixing`]: PoE, mixtures, KL;
//!   [`grounding`]: the training-only head that predicts the named object's place.
//! - [`loss`]: MSE, sigma-VAE and masked cross-entropy; [`objective`]: the three methods'
//!   training objectives (MVAE subsets, MMVAE IWAE / DReG, MoPoE).
//! - [`data`], [`noise`], [`init`], [`optim`], [`train`]: the training loop;
//!   [`progress`]: progress bars on a terminal, lines in logs;
//!   [`parallel`]: data-parallel steps.
//! - [`config`]: TOML run configs; [`export`]: model files of docs/model-format.md.
//! - [`synthetic`]: a small synthetic dataset and a tiny model config for tests and benches.

pub mod config;
pub mod conv;
pub mod data;
pub mod export;
pub mod fused;
pub mod grounding;
pub mod image;
pub mod init;
pub mod loss;
pub mod mixing;
pub mod model;
pub mod nn;
pub mod noise;
pub mod objective;
pub mod optim;
pub mod parallel;
pub mod progress;
pub mod sequence;
pub mod synthetic;
pub mod train;
