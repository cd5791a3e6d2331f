//! Signal preprocessing shared by training (host) and inference (wearable).
//!
//! The contract (`docs/design.md`, "Preprocessing contract"): a raw signal at any integer
//! rate in [`MIN_RATE_HZ`]..=[`MAX_RATE_HZ`] → anti-aliased rational resampling to
//! [`MODEL_RATE_HZ`] ([`resample`]) → per-signal band limiting with causal biquads
//! ([`biquad`]) → a window of [`WINDOW_LEN`] samples at a given offset → baseline removal
//! the model's conditioning (centring or RMS normalisation, [`Conditioning`]) and affine
//! scaling ([`window`]) → optional int8 quantisation ([`quantize`]).
//!
//! Two forms produce the same bits: [`preprocess_window`] on a whole record, and
//! [`Stream`], which takes samples one at a time in fixed-size state, as a device
//! receives them. Both reject bad input with a [`PreprocessError`] ([`checks`]).
//!
//! Everything is `f32`; transcendental functions come from `libm` only, so x86-64 and
//! Cortex-M4F compute identical bits (checked by the golden vectors in [`golden`]).
#![no_std]

pub mod biquad;
pub mod checks;
pub mod config;
pub mod digest;
pub mod error;
pub mod features;
pub mod golden;
pub mod pipeline;
pub mod quality;
pub mod quantize;
pub mod resample;
pub mod window;

pub use config::{Affine, Band, Baseline, Corner, SignalConfig, SignalKind, WindowChecks};
pub use error::PreprocessError;
pub use pipeline::{Stream, WindowReport, preprocess_window};
pub use quantize::{QuantReport, Quantizer};
pub use resample::Resampler;
pub use window::{Condition, Conditioning};

/// Rate of every model input, Hz.
pub const MODEL_RATE_HZ: u32 = 125;
/// Samples in one model input window (8.192 s at [`MODEL_RATE_HZ`]).
pub const WINDOW_LEN: usize = 1024;
/// Lowest supported raw input rate, Hz.
pub const MIN_RATE_HZ: u32 = 25;
/// Highest supported raw input rate, Hz.
pub const MAX_RATE_HZ: u32 = 2000;
