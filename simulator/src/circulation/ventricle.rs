//! Ventricular interaction: LV and RV free walls, septum and pericardium (paper (c), (d);
//! Smith et al. 2004; Grigorian 2024 App. A).
//!
//! V_lvf = V_lv − V_spt, V_rvf = V_rv + V_spt (septal displacement towards the RV
//! enlarges the LV; the paper's "V_rvf = V_rv − V_spt" is read as this sign, which is the
//! one the Smith/Grigorian code and parameters use), and V_spt solves
//! f(V_spt) = P_spt(V_spt) − P_lvf(V_lv − V_spt) + P_rvf(V_rv + V_spt) = 0.
//! f is strictly increasing (every term's derivative is positive), so the root is unique;
//! it is found by Newton from the previous root, safeguarded by bisection on a bracket.
//! P_lv = P_lvf + P_peri, P_rv = P_rvf + P_peri, P_peri = P_pcd(V_lv + V_rv) + P_th.

use super::MMHG;
use super::error::{CircResult, CirculationError};
use super::params::{PericardiumParams, WallParams};

/// Iteration cap of the septum Newton solve (typically 2–4 from a warm start).
pub const SEPTUM_MAX_ITER: usize = 60;
/// Convergence on the septal volume step, cm³.
const SEPTUM_VOL_TOL: f64 = 1e-11;

/// The two ventricles and their coupling.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ventricles {
    /// LV free wall.
    pub lvf: WallParams,
    /// RV free wall.
    pub rvf: WallParams,
    /// Septum.
    pub spt: WallParams,
    /// Pericardium (enclosing both ventricles).
    pub pcd: PericardiumParams,
    /// Intrathoracic pressure, dyn/cm².
    pub p_th: f64,
}

/// Ventricular pressures at one instant.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct VentricularState {
    /// LV pressure, dyn/cm².
    pub p_lv: f64,
    /// RV pressure, dyn/cm².
    pub p_rv: f64,
    /// Septal volume, cm³.
    pub v_spt: f64,
    /// Pericardial pressure incl. P_th, dyn/cm².
    pub p_peri: f64,
    /// Newton iterations used.
    pub iterations: usize,
}

impl Ventricles {
    #[inline]
    fn residual(&self, v_lv: f64, v_rv: f64, v_spt: f64, e: f64) -> (f64, f64, f64, f64) {
        let (ps, dps) = self.spt.pressure(v_spt, e);
        let (pl, dpl) = self.lvf.pressure(v_lv - v_spt, e);
        let (pr, dpr) = self.rvf.pressure(v_rv + v_spt, e);
        (ps - pl + pr, dps + dpl + dpr, pl, pr)
    }

    /// Solves the septum equilibrium at LV/RV volumes (cm³) and driver `e`, starting from
    /// `guess` (the previous septal volume), at time `time` (for the error only).
    pub fn solve(
        &self,
        v_lv: f64,
        v_rv: f64,
        e: f64,
        guess: f64,
        time: f64,
    ) -> CircResult<VentricularState> {
        let mut x = if guess.is_finite() { guess } else { 0.0 };
        // Bracket [lo, hi] with f(lo) < 0 < f(hi), grown only when Newton misbehaves.
        let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
        let mut last = f64::NAN;
        for it in 1..=SEPTUM_MAX_ITER {
            let (f, df, pl, pr) = self.residual(v_lv, v_rv, x, e);
            last = f;
            if !f.is_finite() || !df.is_finite() {
                // Overflowed far from the root: pull back towards the other side.
                hi = hi.min(x);
                x = if lo.is_finite() {
                    0.5 * (lo + x)
                } else {
                    x - 10.0
                };
                continue;
            }
            if f < 0.0 {
                lo = lo.max(x);
            } else {
                hi = hi.min(x);
            }
            let mut next = x - f / df;
            if !(next > lo && next < hi) {
                next = if lo.is_finite() && hi.is_finite() {
                    0.5 * (lo + hi)
                } else if lo.is_finite() {
                    lo + 2.0 * (x - lo).abs().max(1.0)
                } else {
                    hi - 2.0 * (hi - x).abs().max(1.0)
                };
            }
            let step = next - x;
            // The residual's round-off floor: pressures ~1e5 dyn/cm² carry ~1e-11 of noise.
            let scale = pl.abs() + pr.abs() + MMHG;
            if step.abs() <= SEPTUM_VOL_TOL || f.abs() <= 1e-13 * scale {
                // x is within one (tiny) Newton step of the root; its pressures are used
                // as they are, saving a re-evaluation.
                let p_peri = self.pcd.pressure(v_lv + v_rv) + self.p_th;
                return Ok(VentricularState {
                    p_lv: pl + p_peri,
                    p_rv: pr + p_peri,
                    v_spt: x,
                    p_peri,
                    iterations: it,
                });
            }
            x = next;
        }
        Err(CirculationError::Septum {
            time,
            iterations: SEPTUM_MAX_ITER,
            v_lv,
            v_rv,
            residual: last,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::circulation::params::CirculationParams;

    fn vent() -> Ventricles {
        let p = CirculationParams::baseline();
        Ventricles {
            lvf: p.lvf,
            rvf: p.rvf,
            spt: p.spt,
            pcd: p.pcd,
            p_th: p.p_th,
        }
    }

    #[test]
    fn converges_and_satisfies_equilibrium() {
        let v = vent();
        for &(vl, vr, e) in &[
            (120.0, 110.0, 0.0),
            (120.0, 110.0, 1.0),
            (50.0, 150.0, 0.5),
            (150.0, 40.0, 0.2),
            (10.0, 10.0, 1.0),
        ] {
            // Cold start far from the root, then warm start.
            for guess in [-50.0, 0.0, 80.0] {
                let s = v.solve(vl, vr, e, guess, 0.0).expect("converges");
                let (f, _, pl, pr) = v.residual(vl, vr, s.v_spt, e);
                assert!(f.abs() <= 1e-9 * (pl.abs() + pr.abs() + MMHG), "f = {f}");
                assert!(s.iterations < SEPTUM_MAX_ITER);
            }
        }
    }

    #[test]
    fn warm_start_is_cheap() {
        let v = vent();
        let s0 = v.solve(120.0, 110.0, 0.3, 0.0, 0.0).expect("converges");
        let s1 = v
            .solve(120.01, 110.0, 0.3001, s0.v_spt, 0.0)
            .expect("converges");
        assert!(s1.iterations <= 4, "{} iterations", s1.iterations);
    }

    #[test]
    fn septum_shifts_towards_the_lower_pressure_side() {
        // A full LV and an empty RV push the septum into the RV: V_spt > its rest.
        let v = vent();
        let a = v.solve(150.0, 50.0, 0.0, 0.0, 0.0).expect("converges");
        let b = v.solve(50.0, 150.0, 0.0, 0.0, 0.0).expect("converges");
        assert!(a.v_spt > b.v_spt);
    }
}
