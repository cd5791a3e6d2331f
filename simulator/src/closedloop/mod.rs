//! The paper's whole-body simulator: 0D heart, pulmonary and venous circulation
//! (`crate::circulation`) closed around the 55-artery 1D tree (`crate::sim`,
//! `crate::anatomy`), with the wearable signals and the 13 biomarkers.
//!
//! - [`preset`]: `quick`, `fast`, `paper`.
//! - [`model`]: the coupled model, one step, the observables (APW, PPG, BCG).
//! - [`run`]: periodic steady state, recording, biomarkers.
//! - [`haemodynamics`]: pressures, amplification and systolic time intervals of a run.
//! - [`physiology`]: the resting-adult acceptance ranges the prior's circulation is judged by.
//! - [`robustness`]: every prior corner and seeded samples, failure rate by kind, the
//!   haemodynamic spread and its acceptance table.
//! - [`simulator`]: the dataset [`Simulator`](crate::schema::Simulator).

pub mod bench;
pub mod haemodynamics;
pub mod model;
pub mod physiology;
pub mod preset;
pub mod robustness;
pub mod run;
pub mod simulator;
