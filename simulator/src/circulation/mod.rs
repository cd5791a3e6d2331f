//! 0D closed-loop circulation: heart (paper §II.B (a)–(d)), pulmonary circulation and
//! systemic venous return, to be coupled to the 1D arterial tree (`crate::sim`).
//!
//! One concern per file:
//! - [`params`]: parameter sets loaded from `simulator/data/cardiovascular/*.toml` (mmHg at the
//!   file, CGS inside);
//! - [`activation`]: Liang cosine drivers e_v(t), e_a(t), durations scaled with RR;
//! - [`chamber`]: pressure–volume laws (free walls with exponential EDPVR, atria, pericardium);
//! - [`ventricle`]: LV/RV free walls + septum, the septum equilibrium by safeguarded Newton;
//! - [`valve`]: L·dQ/dt = ΔP − R·Q − B·|Q|·Q with the backflow clamp;
//! - [`venous`]: capillary → venule → vein → vena cava chains (superior/inferior) → RA;
//! - [`pulmonary`]: PA → R → PV → R → LA;
//! - [`lumped`]: a 3-element Windkessel stand-in for the 1D tree (tests, initial states);
//! - [`extrapolate`]: vector Aitken extrapolation of the slow volume-redistribution mode;
//! - [`loop0d`]: the state vector, right-hand side, RK4 step, lumped and 1D-coupled steps;
//! - [`coupling`]: the adapter to `sim::boundary::InletCharacteristic` / `InletCoupling`;
//! - [`metrics`]: per-cycle hemodynamic summaries (EDV, ESV, CO, MAP, CVP, mPAP, PCWP);
//! - [`error`]: typed errors.
//!
//! Units inside: CGS (dyn/cm², cm³ = ml, cm³/s, s); mmHg only at the boundary ([`MMHG`]).

pub mod activation;
pub mod chamber;
pub mod coupling;
pub mod error;
pub mod extrapolate;
pub mod loop0d;
pub mod lumped;
pub mod metrics;
pub mod params;
pub mod pulmonary;
pub mod valve;
pub mod venous;
pub mod ventricle;

pub use error::{CircResult, CirculationError};
pub use loop0d::{ArterialSide, Circulation0d, Pressures, StateIndex};
pub use metrics::{CycleRecorder, CycleSummary};
pub use params::CirculationParams;

/// 1 mmHg in dyn/cm² (the project's conversion, `docs/design.md` Units).
pub const MMHG: f64 = 1333.22;
