//! cardiotwin host library: everything the `cardiotwin` binary does, as modules that
//! tests and benchmarks can call directly.
//!
//! Module map (see `../shared/DESIGN.md` beside the repository):
//! - [`signal_io`]: reading raw signal files (CSV, raw little-endian f32) at their own rates.
//! - [`preprocess_cmd`]: the `cardiotwin preprocess` command on top of the shared crate.

pub mod preprocess_cmd;
pub mod signal_io;
