//! Simulation presets (DESIGN.md): `paper` = fixed dt 1e-5 s, dx 0.1 cm, 30 cycles, then
//! record; `fast` = CFL-adaptive dt at dx 0.1 cm, stop at periodic convergence, record;
//! `quick` = `fast` at dx 0.5 cm, for demos and CI.

use crate::sim::solver::TimeStep;
use anyhow::{Result, bail};

/// How a closed-loop simulation is discretised and when it counts as periodic.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Preset {
    /// Name.
    pub name: &'static str,
    /// Grid spacing, cm.
    pub dx: f64,
    /// Time stepping.
    pub time_step: TimeStep,
    /// Cycles always run before convergence is checked.
    pub cycles_min: usize,
    /// Cycle cap (with `fixed_cycles`, the exact number run before recording).
    pub cycles_max: usize,
    /// Run exactly `cycles_max` cycles and record, without a convergence test.
    pub fixed_cycles: bool,
    /// Periodicity: RMS change of the APW between consecutive cycles, mmHg …
    pub tol_mmhg: f64,
    /// … and of the LV volume, mL.
    pub tol_ml: f64,
}

impl Preset {
    /// The preset called `name`.
    pub fn named(name: &str) -> Result<Self> {
        Ok(match name {
            "paper" => Self {
                name: "paper",
                dx: 0.1,
                time_step: TimeStep::Fixed(1e-5),
                cycles_min: 30,
                cycles_max: 30,
                fixed_cycles: true,
                tol_mmhg: 0.0,
                tol_ml: 0.0,
            },
            "fast" => Self {
                name: "fast",
                dx: 0.1,
                time_step: TimeStep::Cfl { courant: 0.9 },
                cycles_min: 4,
                cycles_max: 60,
                fixed_cycles: false,
                tol_mmhg: 0.05,
                tol_ml: 0.05,
            },
            "quick" => Self {
                name: "quick",
                dx: 0.5,
                time_step: TimeStep::Cfl { courant: 0.9 },
                cycles_min: 4,
                cycles_max: 60,
                fixed_cycles: false,
                tol_mmhg: 0.1,
                tol_ml: 0.1,
            },
            other => bail!("unknown simulation preset '{other}' (use quick, fast or paper)"),
        })
    }
}
