//! Pulmonary circulation (paper's PA and PV compartments; Set B values):
//! RV → pulmonary valve → PA [E_pa] → R_pul → PV [E_pu] → R_pv,la → LA.
//!
//! P_pa = E_pa·V_pa + P_th, P_pu = E_pu·V_pu + P_th (unstressed volumes 0, as in Set B);
//! both connections are resistive (Set B's R_pul has no inertance; R_pv,la is the
//! ADAN-86 pulmonary-vein resistance of `peripheral_parameters.toml`).

use super::params::PulmonaryParams;

/// Pulmonary pressures and flows at one instant.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PulmonaryState {
    /// PA pressure, dyn/cm².
    pub p_pa: f64,
    /// Pulmonary venous pressure (the model's PCWP), dyn/cm².
    pub p_pu: f64,
    /// PA → PV flow, cm³/s.
    pub q_pa_pu: f64,
    /// PV → LA flow, cm³/s.
    pub q_pu_la: f64,
}

impl PulmonaryParams {
    /// Pressures and flows from the PA and PV volumes (cm³), P_th and the LA pressure.
    #[inline]
    pub fn state(&self, v_pa: f64, v_pu: f64, p_th: f64, p_la: f64) -> PulmonaryState {
        let p_pa = self.e_pa * v_pa + p_th;
        let p_pu = self.e_pu * v_pu + p_th;
        PulmonaryState {
            p_pa,
            p_pu,
            q_pa_pu: (p_pa - p_pu) / self.r_pul,
            q_pu_la: (p_pu - p_la) / self.r_pu_la,
        }
    }

    /// Volume of a compartment with elastance `e` at absolute pressure `p`.
    pub fn volume_at(e: f64, p: f64, p_th: f64) -> f64 {
        (p - p_th) / e
    }
}
