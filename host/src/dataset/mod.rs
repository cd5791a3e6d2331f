//! Simulation datasets (`docs/design.md`, File formats): a directory with
//! `manifest.json` and shards of `.npy` arrays that NumPy and the trainer both read.
//!
//! - [`prior`]: the uniform prior, sampled from (seed, index).
//! - [`simulator`]: the simulator interface, channel and biomarker order, the toy model.
//! - `.npy` reader/writer: [`crate::util::npy`].
//! - [`manifest`], [`store`]: the manifest, shard files, atomic writes, checksums.
//! - [`generate`]: parallel, resumable generation; [`info`], [`merge`], [`plot`].
//! - [`lock`]: one writer per dataset directory.
//! - [`sensitivity`]: which prior parameters each biomarker and signal feature depends on.
//! - the command (`cardiotwin dataset …`) is `crate::commands::dataset`.

pub mod generate;
pub mod info;
pub mod lock;
pub mod manifest;
pub mod merge;
pub mod plot;
pub use crate::schema::prior;
pub mod sensitivity;
pub mod simulator;
pub mod store;
