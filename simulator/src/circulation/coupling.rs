//! Coupling of the 0D heart to the 1D tree's inlet (`crate::sim::boundary`).
//!
//! [`AorticInlet`] is what [`Circulation0d::step_coupled`] needs from the 1D side: the
//! relation between inlet pressure and inlet flow that the outgoing characteristic fixes
//! at the new time level. `sim::boundary::InletCharacteristic` provides it; tests use a
//! linear stand-in. [`Circulation0d`] also implements `sim::boundary::InletCoupling`
//! (returning the aortic-valve flow), so the 1D solver can drive it directly; per step
//! the caller sets the terminal outflows first and hands the venous pressures
//! ([`Circulation0d::venous_outlet_pressures`]) to the Windkessels' `p_out` afterwards.

use super::loop0d::Circulation0d;
use crate::sim::boundary::{InletCharacteristic, InletCoupling, InletValue};
use crate::sim::{SimError, SimResult};

/// The 1D inlet as seen from the aortic valve (CGS).
pub trait AorticInlet {
    /// Flow into the tree (cm³/s) and dQ/dP if the inlet pressure is `p` (dyn/cm²);
    /// `None` outside the tube law.
    fn flow_at_pressure(&self, p: f64) -> Option<(f64, f64)>;
    /// Inlet pressure (dyn/cm²) if the inlet flow is `q` (cm³/s).
    fn pressure_at_flow(&self, q: f64) -> Option<f64>;
    /// The inlet pressure of the previous step (Newton start), dyn/cm².
    fn previous_pressure(&self) -> f64;
}

impl AorticInlet for InletCharacteristic<'_> {
    fn flow_at_pressure(&self, p: f64) -> Option<(f64, f64)> {
        InletCharacteristic::flow_at_pressure(self, p)
    }
    fn pressure_at_flow(&self, q: f64) -> Option<f64> {
        self.state_at_flow(q).map(|(_, p)| p)
    }
    fn previous_pressure(&self) -> f64 {
        InletCharacteristic::previous_pressure(self)
    }
}

/// A linear inlet Q = Q0 + (P − P0)/Z (a resistive load; tests and checks).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinearInlet {
    /// Pressure at which the inflow is `q0`, dyn/cm².
    pub p0: f64,
    /// Flow at `p0`, cm³/s.
    pub q0: f64,
    /// Impedance dP/dQ, dyn·s/cm⁵ (> 0).
    pub z: f64,
    /// Newton start, dyn/cm².
    pub p_prev: f64,
}

impl AorticInlet for LinearInlet {
    fn flow_at_pressure(&self, p: f64) -> Option<(f64, f64)> {
        Some((self.q0 + (p - self.p0) / self.z, 1.0 / self.z))
    }
    fn pressure_at_flow(&self, q: f64) -> Option<f64> {
        Some(self.p0 + (q - self.q0) * self.z)
    }
    fn previous_pressure(&self) -> f64 {
        self.p_prev
    }
}

impl InletCoupling for Circulation0d {
    fn couple(
        &mut self,
        t_new: f64,
        dt: f64,
        line: &InletCharacteristic<'_>,
    ) -> SimResult<InletValue> {
        let q = self
            .step_coupled(dt, line)
            .map_err(|e| SimError::Coupling {
                time: t_new,
                message: e.to_string(),
            })?;
        Ok(InletValue::Flow(q))
    }

    fn period(&self) -> f64 {
        Circulation0d::period(self)
    }
}
