//! Systemic venous return of one body region (paper (d)): the terminal Windkessels drain
//! into the capillary node, then venule → vein → vena cava → right atrium.
//!
//! Nodes hold volume V_k (pressure V_k / C_k, unstressed volume 0: the source is a
//! pressure-state model without unstressed volumes); segments k → k+1 (the last into the
//! RA) carry flow Q_k with L_k·dQ_k/dt = P_k − P_{k+1} − R_k·Q_k. Veins have no valves:
//! Q_k may reverse.

use super::params::VenousRegionParams;

/// Stages per region (capillaries, venules, veins, vena cava).
pub const STAGES: usize = 4;

impl VenousRegionParams {
    /// Node pressures (dyn/cm²) from node volumes (cm³).
    #[inline]
    pub fn pressures(&self, v: &[f64]) -> [f64; STAGES] {
        let mut p = [0.0; STAGES];
        for k in 0..STAGES {
            p[k] = v[k] / self.stages[k].c;
        }
        p
    }

    /// Time derivatives of node volumes (`dv`) and segment flows (`dq`) given node volumes
    /// `v`, flows `q`, the inflow from the arteries `q_in` (cm³/s) and the RA pressure.
    /// Returns the flow into the RA.
    #[inline]
    pub fn rhs(
        &self,
        v: &[f64],
        q: &[f64],
        q_in: f64,
        p_ra: f64,
        dv: &mut [f64],
        dq: &mut [f64],
    ) -> f64 {
        let p = self.pressures(v);
        for k in 0..STAGES {
            let inflow = if k == 0 { q_in } else { q[k - 1] };
            dv[k] = inflow - q[k];
            let p_next = if k + 1 < STAGES { p[k + 1] } else { p_ra };
            let s = &self.stages[k];
            dq[k] = (p[k] - p_next - s.r * q[k]) / s.l;
        }
        q[STAGES - 1]
    }

    /// Total compliance of the region, cm⁵/dyn.
    pub fn total_compliance(&self) -> f64 {
        self.stages.iter().map(|s| s.c).sum()
    }

    /// Total series resistance of the region, dyn·s/cm⁵.
    pub fn total_resistance(&self) -> f64 {
        self.stages.iter().map(|s| s.r).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::circulation::{MMHG, params::CirculationParams};

    #[test]
    fn steady_chain_is_a_resistor_ladder() {
        // At steady flow Q everywhere, dq = 0 requires P_k − P_{k+1} = R_k·Q.
        let r = CirculationParams::baseline().superior;
        let q_flow = 20.0;
        let p_ra = 4.0 * MMHG;
        let mut p = [0.0; STAGES];
        let mut down = p_ra;
        for k in (0..STAGES).rev() {
            down += r.stages[k].r * q_flow;
            p[k] = down;
        }
        let v: Vec<f64> = (0..STAGES).map(|k| p[k] * r.stages[k].c).collect();
        let q = [q_flow; STAGES];
        let (mut dv, mut dq) = ([0.0; STAGES], [0.0; STAGES]);
        let to_ra = r.rhs(&v, &q, q_flow, p_ra, &mut dv, &mut dq);
        assert_eq!(to_ra, q_flow);
        for k in 0..STAGES {
            assert!(
                dv[k].abs() < 1e-12 && dq[k].abs() < 1e-6,
                "k {k}: {dv:?} {dq:?}"
            );
        }
        assert!(((p[0] - p_ra) / (q_flow * r.total_resistance()) - 1.0).abs() < 1e-12);
    }
}
