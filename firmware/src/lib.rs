//! cardiotwin firmware library (`no_std`, no allocation). Builds on the host too, so
//! the host runs the very code the wearable runs.
//!
//! - [`load`]: parses and validates a `.ctm` model ([`format`]) into a zero-copy
//!   [`Model`] whose weights stay where the bytes are (flash on the device).
//! - [`Model::posterior`]: preprocessed windows → CNN embedding (int8 weights, int16
//!   activations; [`embed`]) → one-pass MAF sampling ([`flow`]) → physical-unit samples and log densities;
//!   [`summarize`] gives per-biomarker mean, median, 5 %/95 % quantiles and the mode.
//! - [`kernels`]: int8 convolution, max-pool and dense kernels, portable and
//!   Cortex-M4 DSP (`SMLAD`; every kernel `asm!` block is in `kernels/m4.rs`), bit-identical.
//! - [`rng`]: the seeded PRNG and Gaussian draws (same bits on host and device).
//! - [`verdict`]: the out-of-distribution verdict (signal quality of every window,
//!   heart-rate agreement, the embedding guard), as `infer` gives it on the host.
//! - [`export`] (feature `export`, std; the firmware side of `export-model`): the f32
//!   model description, quantisation to `.ctm` bytes and the f32 reference posterior.
//! - [`demo`]: the built-in demo record and the constants the board demo uses, so
//!   host tests can recompute what the board prints.
//! - `board` (feature `board-qemu`, bare-metal targets only): QEMU `mps2-an386`
//!   support — semihosting I/O and exit codes, instruction counting with SysTick,
//!   stack watermark.
//!
//! The modules import bottom-up, with no circle: [`error`] → [`limits`] → [`le`] →
//! [`format`] → [`kernels`] (and [`rng`]) → [`model`] → [`embed`] / [`flow`] →
//! [`posterior`], with [`verdict`] on [`limits`] alone (`InferError` lives in
//! [`error`] so every stage can return it; the flow's context capacity is a limit
//! like the others).
#![no_std]

#[cfg(feature = "export")]
extern crate alloc;
#[cfg(any(test, feature = "export"))]
extern crate std;

pub mod demo;
pub mod demo_infer;
pub mod embed;
pub mod error;
pub mod flow;
pub mod format;
pub mod kernels;
pub mod le;
pub mod limits;
pub mod model;
pub mod posterior;
pub mod rng;
pub mod verdict;

#[cfg(feature = "export")]
pub mod export;

#[cfg(all(feature = "board-qemu", target_os = "none"))]
pub mod board;

pub use model::{LoadError, Model, load, load_into};
pub use posterior::{
    InferError, PosteriorStats, Scratch, Summaries, Summary, WindowStream, summarize,
};
