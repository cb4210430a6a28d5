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
//! - `synth` (feature `testing`, off by default): random-weight model files for tests, benches
//!   and the C examples.
//!
//! Guarantees and limits:
//! - After [`Session::new`], `generate`, `caption`, `encode` and [`Model::tokenize`] allocate
//!   nothing and never panic; bad input is an [`Error`] naming the argument.
//! - Same inputs, the same bits: across calls and sessions, `std` and `no_std` builds, and the
//!   instruction sets a session can run on ([`kernels::Isa`]: scalar, AVX2, AVX-512, NEON).
//!   The kernels (`mmvae-kernels`) fix every value's order of operations, fused multiply-adds
//!   included; exp and erf are their own, sin, cos and sqrt libm's (correctly rounded or
//!   deterministic in every build).
//! - Loops are bounded by the config's maximum lengths; shorter inputs do less work.
//! - The image decoder's weights are validated but unused: inference never decodes images.
#![no_std]
#![forbid(unsafe_code)]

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
#[cfg(any(test, feature = "testing"))]
pub mod synth;

pub use config::{
    ConvSpec, ImageConfig, ImageHead, LanguageConfig, Mixing, Modality, ModelConfig,
    TrajectoryConfig, TransformerSize, FORMAT_VERSION,
};
pub use error::{Error, WordBuf};
pub use format::{tensor_specs, TensorSpec, CONFIG_KEY};
pub use model::Model;
pub use session::{GenerateOptions, Inputs, ScoredDraws, Session};
