//! Numeric kernels, one file per family: pure functions, output first, inputs next, dims last.
//!
//! Callers check slice lengths once (the session sizes every buffer from the config); kernels
//! only index within the dims they are given. Each kernel that needs workspace has a
//! `<op>_scratch(dims) -> usize` (f32 count) beside it. Transcendentals come from `libm` in every
//! build, so `std` and `no_std` builds agree on them bit for bit.

pub mod activations;
pub mod attention;
pub mod conv;
pub mod layer_norm;
pub mod matmul;
pub mod positional;
pub mod simd;
pub mod spatial;

pub use matmul::Par;
