//! cardiotwin host library: everything the `cardiotwin` binary does, as modules that
//! tests and benchmarks can call directly.
//!
//! Module map (see `docs/design.md`):
//! - [`signal_io`]: reading raw signal files (CSV, raw little-endian f32, .npy) at their own rates.
//! - [`preprocess_cmd`]: the `cardiotwin preprocess` command on top of the shared crate.
//! - [`export`]: `cardiotwin export-model` (trained run → `.ctm` + model card).
//! - [`infer_cmd`]: `cardiotwin infer` (raw recordings + `.ctm` → biomarker posteriors).

/// Ranges of the counts and durations given on the command line.
pub mod arg_limits;
/// The commands that only parse arguments and call the library: `sim-1d`, `bench`,
/// `simulate`.
pub mod commands;
/// Simulation datasets: generation, manifest, shards, info, merge, plots.
pub mod dataset;
/// Evaluation on the held-out test set: coverage/MACE, R², widths, SBC, TARP,
/// contraction; the paper's Tables 2–3 and Figures 3–5; `report.md`.
pub mod eval;
/// Export of trained models to the wearable: f32 conversion, calibration on training
/// windows, int8 quantisation (`.ctm`), fidelity on the test set, model card.
pub mod export;
/// `cardiotwin infer`: posterior biomarkers from raw recordings with an exported model,
/// through the shared preprocessing and the firmware library on the host.
pub mod infer_cmd;
/// Neural posterior estimation with burn: CNN embeddings + masked autoregressive flow.
pub mod npe;
pub mod preprocess_cmd;
pub mod quality_cmd;
/// `cardiotwin reproduce`: dataset → training → evaluation → report in one resumable
/// command.
pub mod reproduce;
pub mod signal_io;

// The simulator crate's modules, under the paths the rest of the host has always used
// (`crate::sim`, `crate::schema`, …): the crate boundary keeps burn out of them.
pub use cardiotwin_sim::{anatomy, circulation, closedloop, schema, sim, util};
