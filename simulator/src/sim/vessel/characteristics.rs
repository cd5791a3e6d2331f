//! The end characteristics: what a boundary or junction needs from a vessel end — the
//! outgoing Riemann invariant traced back over one step, and the velocity, pressure and
//! their derivatives for a trial area — so those updates, computed from the previous
//! step before the interior (openBF's order), stay outside the vessel.

use super::Vessel;
use super::tube_law::{BenchmarkKernel, LawKernel, LawKind, OlufsenKernel};

/// State functions at a vessel end for a trial area (see [`Vessel::end_eval`]).
#[derive(Clone, Copy, Debug)]
pub(crate) struct EndEval {
    /// Velocity from the incoming characteristic, cm/s.
    pub u: f64,
    /// du/dA.
    pub du: f64,
    /// Pressure, dyn/cm².
    pub p: f64,
    /// ∂P/∂A.
    pub dp_da: f64,
    /// Wave speed, cm/s.
    #[allow(dead_code)]
    pub c: f64,
}

impl Vessel {
    /// The characteristic variable reaching the vessel end at t + dt, traced back along
    /// the outgoing characteristic to the old state (linear interpolation between the
    /// end node and its neighbour) and advanced by the friction source.
    /// `right` selects the outlet end (W+ = u + Φ) or the inlet end (W− = u − Φ).
    pub(crate) fn end_invariant(&self, right: bool, dt: f64) -> f64 {
        let n = self.nodes();
        let (i0, i1, sign) = if right {
            (n - 1, n - 2, 1.0)
        } else {
            (0, 1, -1.0)
        };
        let (a0, q0) = (self.a[i0], self.q[i0]);
        let (a1, q1) = (self.a[i1], self.q[i1]);
        let (u0, u1) = (q0 / a0, q1 / a1);
        let (c0, c1) = (self.wave_speed(i0, a0), self.wave_speed(i1, a1));
        let w0 = u0 + sign * self.phi_from_c(i0, c0);
        let w1 = u1 + sign * self.phi_from_c(i1, c1);
        // Characteristic speed u ± c pointing into the vessel end.
        let lambda = u0 + sign * c0;
        let xi = (sign * lambda * dt / self.dx).clamp(0.0, 1.0);
        let (af, uf) = (a0 + xi * (a1 - a0), u0 + xi * (u1 - u0));
        // Along dx/dt = u ± c: dW±/dt = S_f/A − (1/ρ)∂P/∂x|_A ± ∂Φ/∂x|_A·(u ± c).
        let mut source = self.friction_u(af, uf);
        if self.tapered {
            let h = if right { -self.dx } else { self.dx }; // x(i1) − x(i0)
            let px = (self.pressure(i1, af) - self.pressure(i0, af)) / h;
            let phix = (self.phi(i1, af) - self.phi(i0, af)) / h;
            source += -px / self.rho + sign * phix * lambda;
        }
        w0 + xi * (w1 - w0) + dt * source
    }

    /// Velocity at an end node from the incoming invariant `w` and area `a`; `right` as
    /// in [`Self::end_invariant`]. Returns (u, du/dA).
    #[inline]
    pub(crate) fn end_velocity(&self, right: bool, w: f64, a: f64) -> (f64, f64) {
        let e = self.end_eval(right, w, a);
        (e.u, e.du)
    }

    /// Everything a boundary/junction Newton step needs at an end node, with one
    /// square root for √A and one for c.
    #[inline]
    pub(crate) fn end_eval(&self, right: bool, w: f64, a: f64) -> EndEval {
        let i = if right { self.nodes() - 1 } else { 0 };
        let s = a.sqrt();
        let (c2, p) = match self.law {
            LawKind::Benchmark => (
                BenchmarkKernel::c2(s, self.cw[i]),
                self.p_ref + self.stiffness[i] * (s / self.sqrt_a0[i] - 1.0),
            ),
            LawKind::Olufsen => (
                OlufsenKernel::c2(s, self.cw[i]),
                self.p_ref + self.stiffness[i] * (1.0 - self.sqrt_a0[i] / s),
            ),
        };
        let c = c2.sqrt();
        let phi = self.phi_from_c(i, c);
        let (u, du) = if right {
            (w - phi, -c / a)
        } else {
            (w + phi, c / a)
        };
        EndEval {
            u,
            du,
            p,
            dp_da: self.rho * c2 / a,
            c,
        }
    }
}
