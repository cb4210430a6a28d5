//! mmvae-sim: the Rapier tabletop, the scripted expert, the datasets, and closed-loop replay.
//!
//! - [`scene`]: what a scene is (task, objects, drawer, robot base), independent of physics.
//! - [`settings`]: the simulator settings recorded with every dataset.
//! - [`dataset`]: the on-disk dataset (`docs/dataset-format.md`): write, read, validate.
//! - [`atomic`]: whole-file-or-nothing writes.

pub mod atomic;
pub mod dataset;
pub mod scene;
pub mod settings;
