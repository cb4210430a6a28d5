//! Forward passes, one file per network: they read like the trainer's modules, a comment and a
//! kernel call per step, into buffers the session sized once.

pub mod image;
pub mod language;
pub mod trajectory;
pub mod transformer;

/// Every forward pass is single-threaded: `Par::Seq` is the runtime's only setting.
pub(crate) const PAR: crate::kernels::Par = crate::kernels::Par::Seq;
