//! Pressure–volume laws of the heart chambers (CGS).
//!
//! Free walls and septum (paper (c); Smith et al. 2004, Grigorian 2024 App. A):
//! P = e·Ees·(V − Vd) + (1 − e)·P0·(exp(λ(V − V0)) − 1): a linear ESPVR blended by the
//! driver e ∈ [0, 1] with an exponential EDPVR. Atria (Liang-type, Set A):
//! P = (E_A·e_a + E_B)·(V − V0). Pericardium: P = P0·(exp(λ(V − V0)) − 1).

use super::params::{AtriumParams, PericardiumParams, WallParams};

/// Largest exponent allowed in an EDPVR (exp(600) ≈ 4e260): keeps far-off Newton trial
/// points finite; physiological arguments stay below ~10.
const MAX_EXPONENT: f64 = 600.0;

impl WallParams {
    /// Pressure (dyn/cm²) and dP/dV of the wall at volume `v` (cm³) and driver `e`.
    #[inline]
    pub fn pressure(&self, v: f64, e: f64) -> (f64, f64) {
        let x = (self.lambda * (v - self.v_0)).min(MAX_EXPONENT);
        let ex = x.exp();
        let p = e * self.e_es * (v - self.v_d) + (1.0 - e) * self.p_0 * (ex - 1.0);
        let dp = e * self.e_es + (1.0 - e) * self.p_0 * self.lambda * ex;
        (p, dp)
    }

    /// End-diastolic (passive, e = 0) pressure at `v`, dyn/cm².
    pub fn edpvr(&self, v: f64) -> f64 {
        self.pressure(v, 0.0).0
    }

    /// End-systolic (e = 1) pressure at `v`, dyn/cm².
    pub fn espvr(&self, v: f64) -> f64 {
        self.pressure(v, 1.0).0
    }
}

impl AtriumParams {
    /// Transmural pressure (dyn/cm²) at volume `v` and atrial driver `e_a`.
    #[inline]
    pub fn pressure(&self, v: f64, e_a: f64) -> f64 {
        (self.e_a * e_a + self.e_b) * (v - self.v_0)
    }

    /// Volume at which the passive pressure is `p` (dyn/cm²).
    pub fn passive_volume(&self, p: f64) -> f64 {
        self.v_0 + p / self.e_b
    }
}

impl PericardiumParams {
    /// Pericardial (transmural) pressure at the enclosed volume `v`, dyn/cm².
    #[inline]
    pub fn pressure(&self, v: f64) -> f64 {
        self.p_0 * ((self.lambda * (v - self.v_0)).min(MAX_EXPONENT).exp() - 1.0)
    }
}

#[cfg(test)]
mod tests {
    use crate::circulation::{MMHG, params::CirculationParams};

    #[test]
    fn wall_law_limits_and_derivative() {
        let w = CirculationParams::baseline().lvf;
        // e = 1: the ESPVR line with slope Ees through Vd.
        let (p1, dp1) = w.pressure(100.0, 1.0);
        assert!((p1 - w.e_es * (100.0 - w.v_d)).abs() < 1e-9 && (dp1 - w.e_es).abs() < 1e-9);
        // e = 0: the EDPVR, zero at V0.
        assert!(w.edpvr(w.v_0).abs() < 1e-12);
        // Analytic derivative against a central difference.
        for e in [0.0, 0.3, 1.0] {
            let (_, d) = w.pressure(120.0, e);
            let fd = (w.pressure(120.0 + 1e-4, e).0 - w.pressure(120.0 - 1e-4, e).0) / 2e-4;
            assert!((d - fd).abs() < 1e-6 * d.abs(), "e {e}: {d} vs {fd}");
        }
        // The LV EDPVR at 120 ml is a few mmHg (Set B: 0.1203*(exp(0.033*120)-1) = 6.2).
        let edp = w.edpvr(120.0) / MMHG;
        assert!((edp - 0.1203 * ((0.033f64 * 120.0).exp() - 1.0)).abs() < 1e-9);
    }

    #[test]
    fn atrium_and_pericardium() {
        let p = CirculationParams::baseline();
        let v = p.la.passive_volume(7.0 * MMHG);
        assert!((p.la.pressure(v, 0.0) - 7.0 * MMHG).abs() < 1e-9);
        assert!(p.la.pressure(v, 1.0) > p.la.pressure(v, 0.0));
        assert!(p.pcd.pressure(p.pcd.v_0).abs() < 1e-12);
        assert!(p.pcd.pressure(p.pcd.v_0 + 50.0) > 0.0);
    }
}
