//! cardiotwin firmware library (`no_std`, no allocation). Builds on the host too, so
//! the host runs the very code the wearable runs.
//!
//! - [`demo`]: the built-in demo record and the constants the board demo uses, so
//!   host tests can recompute what the board prints.
//! - `board` (feature `board-qemu`, bare-metal targets only): QEMU `mps2-an386`
//!   support — semihosting I/O and exit codes, instruction counting with SysTick,
//!   stack watermark.
#![no_std]

pub mod demo;

#[cfg(all(feature = "board-qemu", target_os = "none"))]
pub mod board;
