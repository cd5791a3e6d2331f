//! Simulation presets (`docs/design.md`): `paper` = fixed dt 1e-5 s, dx 0.1 cm, 30 cycles, then
//! record 10.24 s; `fast` = CFL-adaptive dt (Courant 0.9) on a grid graded by wave
//! speed (the stiffest vessel at dx 0.6 cm, softer ones finer), stop when the
//! APW and LV volume change by less than 0.05 mmHg / 0.05 mL RMS and the PPG by less
//! than 0.1 % of its range from one cycle to the next (or have stopped falling below 5×
//! that) and no cycle-mean 0D volume by more than 0.05 mL (at most 100 cycles), then
//! record one cycle and repeat it; `fast` approaches the
//! periodic state on the 1 cm grid first (at twice the tolerances) and finishes on its
//! own grid (at least 3 cycles there); `quick` = `fast` at dx 1 cm, 0.1 tolerances, PPG
//! 0.6 %, for the demo dataset and CI.
//!
//! Every preset extrapolates the loop's slowest mode away (blood moving between the
//! systemic veins and Set B's very compliant pulmonary veins, ≈ 0.9× per cycle; vector
//! Aitken on the cycle-mean 0D volumes, at most 4 jumps, see
//! [`crate::circulation::extrapolate`]) and declares periodicity only once that mode is
//! settled; `fast` also tests the cycle-mean 0D volumes (CVP and PCWP creep after the
//! waveforms settle) and grades its grid by wave speed so that every vessel runs at the
//! same Courant number; `paper` starts from `fast`'s periodic state. The measurements
//! behind each of these choices (against long plain runs, against `paper`, and
//! `paper`'s own grid convergence) are in `docs/notes/simulator-presets.md`.

use crate::sim::solver::{Grid, TimeStep};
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
    /// … and of the LV volume, mL …
    pub tol_ml: f64,
    /// … and of the PPG, as a fraction of its range over the cycle (its mean settles
    /// with the peripheral Windkessels, slower than APW and LV volume at high HR;
    /// `f64::INFINITY` = not tested).
    pub tol_ppg: f64,
    /// … and of the cycle-mean 0D volumes, largest change of any compartment, mL
    /// (`f64::INFINITY` = not tested). The slow venous–pulmonary mode shows up in the
    /// cycle means (CVP, PCWP) long after the waveforms look periodic.
    pub tol_slow_ml: f64,
    /// Record one more periodic cycle and repeat it over the 10.24 s, instead of
    /// simulating the whole record.
    pub replicate_cycle: bool,
    /// Approach the periodic state first on a grid of this spacing (cm) at twice the
    /// tolerances, then resample that state onto this preset's grid and continue to its
    /// own periodicity test (the result is this preset's periodic state; the coarse
    /// cycles only replace part of the approach).
    pub coarse_start_dx: Option<f64>,
    /// Start from the periodic state of this preset (reached with its own start),
    /// resampled onto this preset's grid; takes precedence over `coarse_start_dx`.
    pub start_from: Option<&'static str>,
    /// Extrapolate the slow volume-redistribution mode away whenever it dominates
    /// ([`SlowModeExtrapolator`](crate::circulation::extrapolate::SlowModeExtrapolator)
    /// on the cycle-mean 0D volumes).
    pub extrapolate: bool,
    /// Grade the 1D grid by wave speed ([`Grid::WaveSpeed`]): `dx` is the stiffest
    /// vessel's spacing and softer vessels get proportionally finer ones.
    pub graded_grid: bool,
}

impl Preset {
    /// The 1D grid of this preset.
    pub fn grid(&self) -> Grid {
        if self.graded_grid {
            Grid::WaveSpeed(self.dx)
        } else {
            Grid::Uniform(self.dx)
        }
    }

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
                tol_ppg: 0.0,
                tol_slow_ml: 0.0,
                replicate_cycle: false,
                coarse_start_dx: None,
                start_from: Some("fast"),
                extrapolate: true,
                graded_grid: false,
            },
            "fast" => Self {
                name: "fast",
                dx: 0.6,
                time_step: TimeStep::Cfl { courant: 0.9 },
                cycles_min: 4,
                cycles_max: 100,
                fixed_cycles: false,
                tol_mmhg: 0.05,
                tol_ml: 0.05,
                tol_ppg: 0.001,
                tol_slow_ml: 0.05,
                replicate_cycle: true,
                coarse_start_dx: Some(1.0),
                start_from: None,
                extrapolate: true,
                graded_grid: true,
            },
            "quick" => Self {
                name: "quick",
                dx: 1.0,
                time_step: TimeStep::Cfl { courant: 0.9 },
                cycles_min: 4,
                cycles_max: 100,
                fixed_cycles: false,
                tol_mmhg: 0.1,
                tol_ml: 0.1,
                tol_ppg: 0.006,
                tol_slow_ml: f64::INFINITY,
                replicate_cycle: true,
                coarse_start_dx: None,
                start_from: None,
                extrapolate: true,
                graded_grid: false,
            },
            other => bail!("unknown simulation preset '{other}' (use quick, fast or paper)"),
        })
    }
}
