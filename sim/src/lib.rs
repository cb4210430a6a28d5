//! mmvae-sim: the Rapier tabletop, the scripted expert, the datasets, and closed-loop replay.
//!
//! - [`scene`]: what a scene is (task, objects, drawer, robot base), independent of physics.
//! - [`settings`]: the simulator settings recorded with every dataset.
//! - [`dataset`]: the on-disk dataset (`docs/dataset-format.md`): write, read, validate.
//! - [`atomic`]: whole-file-or-nothing writes.
//! - [`kinematics`]: the Panda URDF's chain, forward kinematics and IK.
//! - [`world`]: the Rapier world of a scene (table, Panda, objects, cabinet) and its control step.

pub mod atomic;
pub mod dataset;
pub mod kinematics;
pub mod scene;
pub mod settings;
pub mod world;
