//! The command groups of the `mmvae` binary, one module each.
pub mod catalog;
pub mod data;
pub mod eval;
pub mod experiment;
pub mod export;
pub mod infer;
pub mod replay;
pub mod report;
pub mod scene;
pub mod train;
