//! The numeric kernels of mmvae, shared by training (`mmvae-trainer`'s fused ops) and inference
//! (`mmvae-runtime`), so that both compute every activation with the same function and index
//! every convolution by the same geometry.
//!
//! `no_std`, no allocation. Every kernel takes the instruction set it runs on ([`Isa`], one
//! dispatch built on pulp: AVX2 / AVX-512 on x86-64, NEON on AArch64, scalar anywhere) and gives
//! the same bits on each: the order of every value's operations is fixed by the kernel, not by
//! the vector width (docs/model-format.md, "Numerics").
#![no_std]
#![forbid(unsafe_code)]

pub mod activations;
pub mod conv;
pub mod gemm;
pub mod isa;
pub mod math;
pub mod reduce;
mod tail;

pub use isa::Isa;
pub use pulp::{Simd, WithSimd};
