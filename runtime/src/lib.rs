//! mmvae-runtime: the inference side of mmvae, `no_std` + `alloc`.
//!
//! Layout (one job per file):
//! - [`config`]: the model configuration stored in every model file, and its checks.
//! - [`format`]: the model file contract: tensor names and shapes as a function of the config
//!   (documented in `docs/model-format.md`, which a test keeps in step with this module).
//! - [`error`]: the one error enum, each variant naming its culprit.
//! - [`model`]: [`Model`], a file parsed and validated once; [`layers`]: its weight tree.
//! - [`session`]: [`Session`], every buffer, and `generate` / `caption` / `encode`, which
//!   allocate nothing after [`Session::new`].
//! - [`kernels`]: the numeric kernels; [`forward`]: the forward passes built on them;
//!   [`mixing`]: PoE / MoE / MoPoE; [`rng`]: the seeded generator.
//! - [`synth`]: random-weight model files; [`tolerance`]: named tolerance levels for tests.
#![no_std]

extern crate alloc;
#[cfg(feature = "std")]
extern crate std;

pub mod config;
pub mod error;
pub mod format;
pub mod forward;
pub mod kernels;
pub mod layers;
pub mod mixing;
pub mod model;
pub mod rng;
pub mod session;
pub mod synth;
pub mod tolerance;

pub use config::{
    ConvSpec, ImageConfig, ImageHead, LanguageConfig, Mixing, Modality, ModelConfig,
    TrajectoryConfig, FORMAT_VERSION,
};
pub use error::{Error, WordBuf};
pub use format::{tensor_specs, TensorSpec, CONFIG_KEY};
pub use model::Model;
pub use session::{GenerateOptions, Inputs, Session};
