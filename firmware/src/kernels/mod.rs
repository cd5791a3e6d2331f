//! Integer kernels, one file per operation:
//! - [`requant`]: fixed-point requantisation;
//! - [`conv`]: the int8 convolution layer (portable, and the DSP layout built on
//!   [`conv_dsp`]'s patch operations);
//! - [`made`]: the MADE layers' dot products, single rows and the sampler's lanes;
//! - [`dense`], [`pool`], [`fastmath`]: dense dot products, int8 max-pool, `exp`/`ln`;
//! - `m4` (Cortex-M4 builds only): every `asm!` block, in one file to audit.
//!
//! Both paths compute the exact same int32 accumulators (integer sums are exact and
//! the loader proved they never overflow), then share one requantisation, so their
//! outputs are bit-identical by construction; tests and `qemu-kernels` check it.

pub mod conv;
pub mod conv_dsp;
pub mod dense;
pub mod fastmath;
#[cfg(cardiotwin_dsp)]
mod m4;
pub mod made;
pub mod pool;
pub mod requant;

/// The target has the DSP extension (ARMv7E-M: Cortex-M4/M7; set by `build.rs`
/// from the target name, since `target_feature = "dsp"` is unstable).
pub const HAS_DSP: bool = cfg!(cardiotwin_dsp);

/// Which kernel implementation runs the convolutions and dot products.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Path {
    /// Plain Rust, any target.
    Portable,
    /// The DSP layout (int16 weights in groups of 4 channels, `SMLAD`); on targets
    /// without the DSP extension the same layout runs in plain Rust.
    Dsp,
}

impl Path {
    /// `Dsp` on a Cortex-M with the DSP extension, `Portable` elsewhere.
    pub const DEFAULT: Path = if HAS_DSP { Path::Dsp } else { Path::Portable };
}
