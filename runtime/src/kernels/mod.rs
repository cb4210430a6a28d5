//! Numeric kernels, one file per family: pure functions, the instruction set first, the output
//! next, inputs after, dims last. The element-wise maths, LayerNorm and the matrix product are
//! `mmvae-kernels`', the ones training runs too; what only inference needs lives here.
//!
//! Callers check slice lengths once (the session sizes every buffer from the config); kernels
//! only index within the dims they are given. Each kernel that needs workspace has a
//! `<op>_scratch(dims) -> usize` (f32 count) beside it.

pub mod attention;
pub mod conv;
pub mod linear;
pub mod positional;
pub mod spatial;

pub use mmvae_kernels::{activations, gemm, math, reduce, Isa};
