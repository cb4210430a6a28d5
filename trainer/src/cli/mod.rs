//! The command groups of the `mmvae` binary, one module each.
pub mod data;
