//! mmvae: multimodal VAEs that map a table image and an instruction to a robot trajectory.
//!
//! This crate is the user-facing entry point; it re-exports the inference runtime
//! (`mmvae-runtime`). Training lives in `mmvae-trainer`, the simulator in `mmvae-sim`, the
//! experiment pipeline and the `mmvae` command line in `mmvae-lab`, the C ABI in `mmvae-ffi`.
//! See `docs/ARCHITECTURE.md`.
#![forbid(unsafe_code)]

pub use mmvae_runtime::*;
