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
//! - Same build, same inputs: the same bits, across calls and sessions. The `std` build (faer's
//!   SIMD products) and the `no_std` build (a plain loop product) agree to rounding only.
//!   Element-wise maths (exp, erf, sin, cos, sqrt) is our own or libm's in both builds; with
//!   `std` on x86-64, element-wise kernels run as AVX-512 or AVX2 copies of the same code
//!   (`kernels::simd`), which give the same bits as the plain one.
//! - Loops are bounded by the config's maximum lengths; shorter inputs do less work.
//! - faer's per-thread packing buffer is created by `Session::new` for the calling thread only.
//! - The image decoder's weights are validated but unused: inference never decodes images.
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
