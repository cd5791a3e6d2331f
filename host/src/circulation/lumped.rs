//! Lumped stand-in for the 1D arterial tree (tests and initial states only): a 3-element
//! Windkessel from the aortic valve to the two capillary compartments,
//! P_root = P_art + Zc·Q_av, P_art = V_art / C, outflows (P_art − P_cap)/R per region.
//! Its values are derived from the project's 55-artery tree (`circulation_0d.toml`).

use super::params::LumpedArteriesParams;

/// Arterial pressures and outflows of the lumped tree at one instant.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LumpedState {
    /// Aortic-root pressure, dyn/cm².
    pub p_root: f64,
    /// Pressure on the arterial compliance, dyn/cm².
    pub p_art: f64,
    /// Outflow to the superior capillaries, cm³/s.
    pub q_superior: f64,
    /// Outflow to the inferior capillaries, cm³/s.
    pub q_inferior: f64,
}

impl LumpedArteriesParams {
    /// State from the stored (stressed) volume, aortic-valve flow and capillary pressures.
    #[inline]
    pub fn state(&self, v_art: f64, q_av: f64, p_cap_sup: f64, p_cap_inf: f64) -> LumpedState {
        let p_art = v_art / self.c;
        LumpedState {
            p_root: p_art + self.zc * q_av,
            p_art,
            q_superior: (p_art - p_cap_sup) / self.r_superior,
            q_inferior: (p_art - p_cap_inf) / self.r_inferior,
        }
    }

    /// Total resistance seen by the aortic valve at steady flow (Zc + parallel R), dyn·s/cm⁵.
    pub fn total_resistance(&self) -> f64 {
        self.zc + 1.0 / (1.0 / self.r_superior + 1.0 / self.r_inferior)
    }
}
