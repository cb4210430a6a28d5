//! mmvae-runtime: the inference side of mmvae, `no_std` + `alloc`.
//!
//! Layout (one job per file):
//! - [`config`]: the model configuration stored in every model file, and its checks.
//! - [`format`]: the model file contract: tensor names and shapes as a function of the config
//!   (documented in `docs/model-format.md`, which a test keeps in step with this module).
//! - [`error`]: the one error enum, each variant naming its culprit.
#![no_std]

extern crate alloc;
#[cfg(feature = "std")]
extern crate std;

pub mod config;
pub mod error;
pub mod format;

pub use config::{
    ConvSpec, ImageConfig, ImageHead, LanguageConfig, Mixing, Modality, ModelConfig,
    TrajectoryConfig, FORMAT_VERSION,
};
pub use error::Error;
pub use format::{tensor_specs, TensorSpec, CONFIG_KEY};
