//! 1D arterial network solver (paper §II.A; `docs/design.md`, Simulator).
//!
//! openBF-like layout, one file per concern:
//! - [`vessel`]: one vessel's state (A, Q), with its tube law, Lax–Wendroff step and end
//!   characteristics in files of their own;
//! - [`junction`]: n-way junctions by Newton on mass and pressure continuity;
//! - [`boundary`]: prescribed/coupled inlet ([`boundary::InletCoupling`]) and Windkessel outlets;
//! - [`solver`]: the assembled [`solver::Network`] and its time step (fixed or CFL);
//! - [`network`]: the graph and the openBF YAML reader (SI → CGS);
//! - [`simulation`]: cycles to the periodic steady state, sampled records;
//! - [`output`]: CSV and JSON writers (the `sim-1d` and `bench sim` commands are in
//!   the host's `commands::sim`);
//! - [`bench`]: kernel and network throughput measurements.
//!
//! Units inside: CGS (cm, g, s; dyn/cm², cm³/s). Conversions happen only at the edges.

pub mod bench;
pub mod boundary;
pub mod error;
pub mod junction;
pub mod network;
pub mod output;
pub mod simulation;
pub mod solver;
pub mod vessel;

pub use error::{SimError, SimResult};

/// 1 mmHg in dyn/cm².
pub const MMHG: f64 = 1333.22;
/// 1 kPa in dyn/cm².
pub const KPA: f64 = 1.0e4;
