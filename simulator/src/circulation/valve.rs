//! Heart valves (paper (b)): L·dQ/dt = ΔP − R·Q − B·|Q|·Q, ΔP = P_up − P_down.
//!
//! Backflow is clamped: the flow used anywhere is max(Q, 0); a closed valve (Q ≤ 0) stays
//! closed with dQ/dt = 0 while ΔP ≤ 0 (Smith/Grigorian's rule), and opens as soon as
//! ΔP > 0. After each full step the state itself is clamped to Q ≥ 0; volumes are moved
//! with the same clamped flow on both sides, so the clamp never creates or destroys blood.

use super::params::ValveParams;

impl ValveParams {
    /// The flow the valve passes for state `q` (never negative).
    #[inline]
    pub fn flow(q: f64) -> f64 {
        q.max(0.0)
    }

    /// dQ/dt for state `q` and pressure difference `dp` = P_up − P_down (dyn/cm²).
    #[inline]
    pub fn rate(&self, q: f64, dp: f64) -> f64 {
        let qe = q.max(0.0);
        if qe <= 0.0 && dp <= 0.0 {
            0.0
        } else {
            (dp - self.r * qe - self.b * qe * qe) / self.l
        }
    }

    /// Open (passing forward flow) for state `q`?
    #[inline]
    pub fn is_open(q: f64) -> bool {
        q > 0.0
    }

    /// Steady forward flow at a constant ΔP > 0 (the root of ΔP = R·Q + B·Q²), cm³/s.
    pub fn steady_flow(&self, dp: f64) -> f64 {
        if dp <= 0.0 {
            0.0
        } else if self.b > 0.0 {
            // Stable form of (−R + sqrt(R² + 4BΔP)) / 2B.
            2.0 * dp / (self.r + (self.r * self.r + 4.0 * self.b * dp).sqrt())
        } else if self.r > 0.0 {
            dp / self.r
        } else {
            f64::INFINITY
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::circulation::{MMHG, params::CirculationParams};

    #[test]
    fn closed_valve_holds_and_opens() {
        let v = CirculationParams::baseline().valves.aortic;
        assert_eq!(v.rate(0.0, -10.0 * MMHG), 0.0);
        assert_eq!(v.rate(-1e-3, -10.0 * MMHG), 0.0);
        assert!(v.rate(0.0, 1.0 * MMHG) > 0.0);
        // An open valve with adverse ΔP decelerates.
        assert!(v.rate(100.0, -MMHG) < 0.0);
    }

    #[test]
    fn steady_flow_balances() {
        let v = CirculationParams::baseline().valves.aortic;
        let dp = 5.0 * MMHG;
        let q = v.steady_flow(dp);
        assert!(v.rate(q, dp).abs() < 1e-9 * dp / v.l);
    }
}
