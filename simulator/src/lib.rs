//! cardiotwin's simulator, as a library with no inference stack: the contract every
//! layer shares ([`schema`]), the 1D arterial network solver ([`sim`]), the 55-artery
//! tree ([`anatomy`]), the 0D heart and circulation ([`circulation`]) and the
//! closed-loop 0D-1D whole-body simulator that makes the wearable signals and the 13
//! biomarkers ([`closedloop`]).
//!
//! The host crate (`cardiotwin`: datasets, training, evaluation, export, the CLI)
//! builds on it; nothing here can reach inference (`docs/design.md`, "Crates").

/// The 55-artery tree and its 3D geometry (data in `simulator/data/network55/`).
pub mod anatomy;
/// 0D heart, pulmonary and venous circulation (paper §II.B) for the closed loop.
pub mod circulation;
/// The closed-loop 0D-1D simulator: signals and biomarkers.
pub mod closedloop;
/// The contract every layer shares: θ and its prior, channels, biomarkers, the simulator
/// trait, failure kinds.
pub mod schema;
/// The 1D arterial network solver (openBF-format networks, Boileau 2015 benchmark).
pub mod sim;
/// Crash-safe writes, SHA-256, the bundled font, quantiles.
pub mod util;
