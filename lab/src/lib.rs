//! mmvae-lab: the experiment pipeline over the trainer and the simulator, and the `mmvae`
//! command line on top of it. `spec §N` in comments is section N of docs/spec.md.
//!
//! - [`pipeline`]: the main job's steps as typed functions: generate data, train (fresh or
//!   resumed), export, pick the best model, evaluate. Each `mmvae` command is argument parsing
//!   plus one of these.
//! - [`inspect`]: what a dataset holds, and what the candle model makes of its samples.
//! - [`eval`]: closed-loop evaluation of a model file in the simulator, through the runtime;
//!   [`pictures`]: what the robot did in a scene (PNG and GIF).
//! - [`experiment`]: grids of presets x mixings x losses, their cells and folders, the
//!   paper-layout tables and the Slurm script; [`runner`]: runs a grid's cells under locks
//!   and gathers the tables; [`paper`]: the paper's numbers.
//! - [`catalog`]: `models/models.json`, the shipped models with their measured figures.
//! - [`summary`]: a finished cell's summary file; [`report`]: docs/results.md from the
//!   committed summaries; [`charts`]: reach curves (the paper's Fig. 4) and bars beside the
//!   paper.
//! - [`plot`]: PNG charts with the embedded font (line charts; the training curve that
//!   [`pipeline::train`] draws every epoch).
//! - [`alloc`]: the process allocator's settings for the binaries that train (`mmvae`, the
//!   training benches).

pub mod alloc;
pub mod catalog;
pub mod charts;
pub mod eval;
pub mod experiment;
pub mod inspect;
pub mod paper;
pub mod pictures;
pub mod pipeline;
pub mod plot;
pub mod report;
pub mod runner;
pub mod summary;
