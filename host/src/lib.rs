//! cardiotwin host library: everything the `cardiotwin` binary does, as modules that
//! tests and benchmarks can call directly.
//!
//! Module map (see `docs/design.md`):
//! - [`signal_io`]: reading raw signal files (CSV, raw little-endian f32, .npy) at their own rates.
//! - [`commands`]: every command's arguments and the thin function that runs it.
//! - [`export`]: `cardiotwin export-model` (trained run → `.ctm` + model card).
//! - [`infer`]: `cardiotwin infer` (raw recordings + `.ctm` → biomarker posteriors).
//! - the simulator's modules (`schema`, `sim`, `anatomy`, `circulation`,
//!   `closedloop`, `util`) are the `cardiotwin-sim` crate's, re-exported.

/// Ranges of the counts and durations given on the command line.
pub mod arg_limits;
/// The command layer: clap arguments and thin `run` functions.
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
pub mod infer;
/// Neural posterior estimation with burn: CNN embeddings + masked autoregressive flow.
pub mod npe;
/// `cardiotwin reproduce`: dataset → training → evaluation → report in one resumable
/// command.
pub mod reproduce;
pub mod signal_io;

// The simulator crate's modules, under the paths the rest of the host has always used
// (`crate::sim`, `crate::schema`, …): the crate boundary keeps burn out of them.
pub use cardiotwin_sim::{anatomy, circulation, closedloop, schema, sim, util};
