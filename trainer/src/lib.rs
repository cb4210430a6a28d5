//! mmvae-trainer: candle models, losses and the training loop that export mmvae model files.
//! `spec §N` in comments is section N of docs/spec.md (the paper's facts).
//!
//! - [`nn`]: linear layers and transformer blocks; [`conv`]: convolution layers; [`image`],
//!   [`sequence`]: per-modality encoders and decoders; [`fused`]: the CPU kernels behind them,
//!   each one op with its own backward pass.
//! - [`model`]: the multimodal VAE and its inference API; [`mixing`]: PoE, mixtures, KL;
//!   [`grounding`]: the training-only head that predicts the named object's place.
//! - [`loss`]: MSE, sigma-VAE and masked cross-entropy; [`objective`]: the three methods'
//!   training objectives (MVAE subsets, MMVAE IWAE / DReG, MoPoE).
//! - [`data`], [`noise`], [`init`], [`optim`], [`train`], [`plot`]: the training pipeline;
//!   [`progress`]: progress bars on a terminal, lines in logs;
//!   [`parallel`]: data-parallel steps; [`alloc`]: the binaries' allocator settings.
//! - [`config`]: TOML run configs; [`export`]: model files of docs/model-format.md.
//! - [`eval`]: closed-loop evaluation of a model file in the simulator; [`pictures`]: what
//!   the robot did in a scene (PNG and GIF); [`experiment`]: the
//!   grid of runs and the paper-layout tables; [`summary`]: a finished cell's summary file;
//!   [`report`]: docs/results.md from the committed summaries.
//! - [`synthetic`]: a small synthetic dataset for tests and benches.

pub mod alloc;
pub mod config;
pub mod conv;
pub mod data;
pub mod eval;
pub mod experiment;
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
pub mod pictures;
pub mod pipeline;
pub mod plot;
pub mod progress;
pub mod report;
pub mod sequence;
pub mod summary;
pub mod synthetic;
pub mod train;
