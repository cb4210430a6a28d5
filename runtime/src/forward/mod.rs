//! Forward passes, one file per network: they read like the trainer's modules, a comment and a
//! kernel call per step, into buffers the session sized once. Every pass is single-threaded, on
//! the instruction set its buffers were made for.

pub mod image;
pub mod language;
pub mod trajectory;
pub mod transformer;
