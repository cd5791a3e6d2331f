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
//! settled. Without it, stopping at a small cycle-to-cycle change left the slow mode
//! ~10× that change away. Measured against 150 plain cycles of the same preset
//! (`cargo run --release -p cardiotwin --example periodic_study -- 30 quick 150`, prior
//! seed 0, samples 0–29): `quick` before — 9.8 cycles, 0.37 s, max |ΔCVP| 0.27 mmHg,
//! CO 2.8 %, PPG NRMS max 89 % (p90 29 %); `quick` now — 17.9 cycles, 0.57 s, |ΔCVP|
//! 0.047 mmHg, CO 1.1 %, PPG NRMS max 7.3 % (p90 6.0 %); a 0.3 % PPG tolerance would
//! give 4.8 % at 22 cycles. `fast` (an earlier revision without the 4-jump cap, seed
//! 2026 samples 0, 4, 6, 9, 10, 16, 18, 19): CVP error from up to 28 % to ≤ 4.6 %
//! (0.013 mmHg of 0.28), PPG NRMS from up to 27 % to ≤ 1.0 %, at 13–87 cycles.
//!
//! `fast`'s 0.05 mL test on the cycle-mean 0D volumes: the waveform tests pass while
//! CVP and PCWP (cycle means of the venous and pulmonary compartments) still creep.
//! Against 250–400 plain cycles of `fast` itself (`cardiotwin bench closed-loop
//! --samples 20 --reference-cycles 250`, seed 2026): without it CVP was off by up to
//! 6.1 %, PCWP 2.2 %, at 41 cycles and 1.16 s mean (40 prior samples, seed 0, one core
//! each); at 0.02 mL 19 of 20 samples were within 1 % / 2 % but at 70 cycles and
//! 1.96 s; 0.05 mL costs 51 cycles and 1.43 s, under the 1.5 s target.
//!
//! `fast`'s graded grid ([`Grid::WaveSpeed`]): on a uniform grid the CFL step is set by
//! the stiffest vessels, so the soft, large ones (the aorta: c₀ 300–560 cm/s against up
//! to 1,400 in small arteries over the prior) ran at Courant numbers of 0.2–0.5, where
//! Lax–Wendroff's dispersion error is largest. Grading dx by c₀ gives every vessel the
//! same Courant number at the same step. Against `paper` on the samples where uniform
//! dx 0.5 missed the 2 % bound (prior seed 2026; APW NRMS uniform 0.5 → graded 0.7):
//! 4.26 → 2.19 %, 3.20 → 2.10 %, 2.85 → 2.60 %, 2.83 → 1.94 %, at the same cost (user
//! CPU per simulation over prior samples 11–20 of `simulate --prior-sample`: 1.07 s
//! uniform 0.5, 1.06 s graded 0.7, 1.25 s graded 0.6, which gave 2.12, 1.91, 2.52 and
//! 1.64 %). Halving the Courant number instead made it worse (3.20 → 3.52 %).
//! Simulator version 2 (the calibrated heart) left one of 20 samples over the bound at
//! graded 0.7 (APW 2.11 % at HR 121, `bench closed-loop --samples 20`, prior seed
//! 2026); graded 0.6 brings all 20 within 1 % / 2 % (APW at most 1.95 %, biomarkers
//! 0.76 %) for 1.05 s instead of 0.90 s per simulation on average, so `fast` uses 0.6.
//!
//! Simulator version 3 (P0 = 10 kPa, terminal R1 = Zc, the ejection resistance):
//! `fast` agrees with `paper` on all 20 samples (`bench closed-loop --samples 20`, prior
//! seed 2026): biomarkers within 0.28 %, signals within 0.49 % NRMS (APW at HR 124). Its
//! cost fell to 0.54 s and 14.3 cycles per simulation, from version 2's 1.12 s and 33.9
//! (both versions' binaries at once, one core each, `bench robustness --preset fast
//! --no-corners --samples 20 --seed 2026 --jobs 1`): a stiffer working point means a
//! slightly smaller CFL step (679 against 674 steps per baseline cycle), but with matched
//! terminals the periodic state is reached in fewer than half the cycles.
//!
//! `paper` is itself not grid-converged to the 2 % the fast-vs-paper bound asks for on
//! the high-HR samples where `fast` misses it. Against a uniform dx 0.025 cm run (Courant
//! 0.9) of prior seed 2026 samples 4 (HR 144) and 12 (HR 121), the APW NRMS is: uniform
//! dx 0.05 1.35 / 1.73 %, dx 0.1 with the CFL step 1.76 / 2.50 %, `paper` (dx 0.1, dt
//! 1e-5 s) 1.78 / 2.63 %, `fast` 2.86 / 2.79 %. The APW converges slowly in dx there
//! (steep fronts at valve closure under Lax–Wendroff), so `fast` and `paper` are two
//! solutions with errors of the same size, and their 2.1–2.6 % difference is not `fast`'s
//! error alone. Neither a second-order characteristic foot at the vessel ends nor a
//! trapezoidal aortic valve changed the APW by more than 0.01 %.
//!
//! `paper` starts from `fast`'s periodic state, resampled onto its grid: its 30 cycles
//! are the paper's way to reach periodic steady state (Methods), and from the default
//! initial state they do not for long peripheral time constants — 30 plain cycles on
//! the `fast` grid left PPG NRMS up to 5.5 % and CVP 8 % from the 150-cycle state, and
//! 30 with extrapolation still 17 % PPG at seed 2026:6 (R2 × 1.85, C × 1.73).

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
