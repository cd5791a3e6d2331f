//! Boundary conditions: the inlet (a prescribed periodic flow table, or any 0D model
//! behind [`InletCoupling`]) and three-element Windkessel outlets.
//!
//! Both are solved with the characteristic that leaves the 1D domain: its invariant is
//! traced back into the old state ([`Vessel::end_invariant`]), which fixes u as a
//! function of A at the end node, and the 0D relation closes the system (Newton on A).

use std::path::Path;

use super::error::{SimError, SimResult};
use super::vessel::{EndEval, Vessel};

const NEWTON_MAX: usize = 50;
const NEWTON_TOL: f64 = 1e-13;

/// The 1D side of the inlet at the new time level: the outgoing characteristic fixes
/// u = W− + Φ(A), so each inlet pressure implies one flow. A 0D model uses this to
/// solve its own implicit step consistently with the 1D tree.
#[derive(Debug)]
pub struct InletCharacteristic<'a> {
    vessel: &'a Vessel,
    w_minus: f64,
    a_guess: f64,
}

impl InletCharacteristic<'_> {
    /// Flow (cm³/s) entering the vessel if its inlet pressure is `p` (dyn/cm²), and
    /// dQ/dP; `None` if `p` is outside the tube law.
    pub fn flow_at_pressure(&self, p: f64) -> Option<(f64, f64)> {
        let a = self.vessel.area_at_pressure(0, p)?;
        let (u, du) = self.vessel.end_velocity(false, self.w_minus, a);
        let dq_da = u + a * du;
        Some((a * u, dq_da / self.vessel.dp_da(0, a)))
    }

    /// Area (cm²) and pressure (dyn/cm²) at the inlet node if the inlet flow is `q`.
    pub fn state_at_flow(&self, q: f64) -> Option<(f64, f64)> {
        let a = solve_area(
            self.vessel,
            false,
            self.w_minus,
            self.a_guess,
            |a, e, dq| (a * e.u - q, dq),
        )?;
        Some((a, self.vessel.pressure(0, a)))
    }

    /// The inlet pressure of the previous step, dyn/cm² (a good Newton start).
    pub fn previous_pressure(&self) -> f64 {
        self.vessel.pressure(0, self.a_guess)
    }
}

/// What a 0D inlet model imposes at the new time level.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum InletValue {
    /// Inlet flow, cm³/s.
    Flow(f64),
    /// Inlet pressure, dyn/cm².
    Pressure(f64),
}

/// A 0D model coupled at the network inlet (the closed-loop heart implements this).
/// Called once per time step, before the interior update, with the 1D characteristic
/// at `t_new`; the model advances itself from `t_new − dt` to `t_new` and returns what
/// it imposes.
pub trait InletCoupling: std::any::Any + Send {
    /// Advances the 0D model to `t_new` and returns the inlet value.
    fn couple(
        &mut self,
        t_new: f64,
        dt: f64,
        line: &InletCharacteristic<'_>,
    ) -> SimResult<InletValue>;
    /// Period of the forcing (cardiac cycle), s.
    fn period(&self) -> f64;
    /// Mean inlet flow over one period, cm³/s, if known (used for the initial state).
    fn mean_flow(&self) -> Option<f64> {
        None
    }
}

/// A periodic inlet flow table (openBF `.dat`), linearly interpolated like openBF's
/// `inputFromData`: t is taken modulo the period (the last time in the file).
#[derive(Clone, Debug, PartialEq)]
pub struct FlowTable {
    t: Vec<f64>,
    q: Vec<f64>,
    cursor: usize,
}

impl FlowTable {
    /// From times (s, strictly increasing, starting at 0) and flows (cm³/s).
    pub fn new(t: Vec<f64>, q: Vec<f64>) -> Result<Self, String> {
        if t.len() < 2 || t.len() != q.len() {
            return Err("need at least two (t, Q) rows".into());
        }
        if t[0].abs() > 1e-12 {
            return Err(format!("the first time must be 0, got {}", t[0]));
        }
        if let Some(k) = t.windows(2).position(|w| w[1] <= w[0] || w[1].is_nan()) {
            return Err(format!("times must increase strictly (row {})", k + 2));
        }
        if let Some(k) = q.iter().position(|v| !v.is_finite()) {
            return Err(format!("non-finite flow at row {}", k + 1));
        }
        Ok(Self { t, q, cursor: 0 })
    }

    /// Reads an openBF inlet file: two whitespace-separated columns, t [s] and Q [m³/s].
    pub fn from_dat_file(path: &Path) -> SimResult<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| SimError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let err = |line: usize, message: String| SimError::InletFile {
            path: path.to_path_buf(),
            line,
            message,
        };
        let (mut t, mut q) = (Vec::new(), Vec::new());
        for (k, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let cols: Vec<&str> = line.split_whitespace().collect();
            if cols.len() != 2 {
                return Err(err(
                    k + 1,
                    format!("expected 2 columns, found {}", cols.len()),
                ));
            }
            let parse = |s: &str| {
                s.parse::<f64>()
                    .map_err(|e| err(k + 1, format!("'{s}' is not a number: {e}")))
            };
            t.push(parse(cols[0])?);
            // m³/s → cm³/s
            q.push(parse(cols[1])? * 1e6);
        }
        Self::new(t, q).map_err(|m| err(0, m))
    }

    /// The period (last time in the table), s.
    pub fn period(&self) -> f64 {
        self.t[self.t.len() - 1]
    }

    /// Mean flow over one period (trapezoidal rule on the table), cm³/s.
    pub fn mean(&self) -> f64 {
        let s: f64 = (1..self.t.len())
            .map(|k| 0.5 * (self.q[k] + self.q[k - 1]) * (self.t[k] - self.t[k - 1]))
            .sum();
        s / self.period()
    }

    /// Flow at time `t` (any t ≥ 0; periodic), cm³/s.
    pub fn at(&mut self, t: f64) -> f64 {
        let period = self.period();
        let tc = t.rem_euclid(period);
        let n = self.t.len();
        // Monotone time steps move the cursor forward by at most a few rows.
        if !(self.t[self.cursor] <= tc && tc <= self.t[self.cursor + 1]) {
            if tc >= self.t[self.cursor] {
                while self.cursor + 2 < n && tc > self.t[self.cursor + 1] {
                    self.cursor += 1;
                }
            } else {
                self.cursor = self
                    .t
                    .partition_point(|&x| x <= tc)
                    .saturating_sub(1)
                    .min(n - 2);
            }
        }
        let k = self.cursor;
        let w = (tc - self.t[k]) / (self.t[k + 1] - self.t[k]);
        self.q[k] + w.clamp(0.0, 1.0) * (self.q[k + 1] - self.q[k])
    }
}

impl InletCoupling for FlowTable {
    fn couple(
        &mut self,
        t_new: f64,
        _dt: f64,
        _line: &InletCharacteristic<'_>,
    ) -> SimResult<InletValue> {
        Ok(InletValue::Flow(self.at(t_new)))
    }
    fn period(&self) -> f64 {
        FlowTable::period(self)
    }
    fn mean_flow(&self) -> Option<f64> {
        Some(self.mean())
    }
}

/// Newton on the end-node area given the incoming invariant `w`: `residual(a, state, dQ/dA)`
/// returns (f, df/dA). Returns `None` when it does not converge or leaves A > 0.
pub(crate) fn solve_area(
    v: &Vessel,
    right: bool,
    w: f64,
    a_start: f64,
    mut residual: impl FnMut(f64, &EndEval, f64) -> (f64, f64),
) -> Option<f64> {
    let mut a = a_start;
    for _ in 0..NEWTON_MAX {
        let e = v.end_eval(right, w, a);
        let dq = e.u + a * e.du;
        let (f, df) = residual(a, &e, dq);
        if !(f.is_finite() && df.is_finite()) || df == 0.0 {
            return None;
        }
        let mut step = -f / df;
        // Keep the area positive (halve the step instead of crossing zero).
        while a + step <= 0.0 {
            step *= 0.5;
        }
        a += step;
        if step.abs() <= NEWTON_TOL * a {
            return Some(a);
        }
    }
    None
}

/// Solves the inlet: the coupled model's value at `t_new` fixes (A, Q) at node 0.
pub(crate) fn apply_inlet(
    v: &mut Vessel,
    coupling: &mut dyn InletCoupling,
    t_new: f64,
    dt: f64,
) -> SimResult<()> {
    let w = v.end_invariant(false, dt);
    let a_old = v.a[0];
    let line = InletCharacteristic {
        vessel: v,
        w_minus: w,
        a_guess: a_old,
    };
    let value = coupling.couple(t_new, dt, &line)?;
    let fail = || SimError::Boundary {
        vessel: v.label.clone(),
        boundary: "inlet",
        time: t_new,
    };
    let (a, q) = match value {
        InletValue::Flow(q) => {
            if !q.is_finite() {
                return Err(SimError::Coupling {
                    time: t_new,
                    message: format!("non-finite inlet flow {q}"),
                });
            }
            let a =
                solve_area(v, false, w, a_old, |a, e, dq| (a * e.u - q, dq)).ok_or_else(fail)?;
            (a, q)
        }
        InletValue::Pressure(p) => {
            let a = v.area_at_pressure(0, p).ok_or_else(|| SimError::Coupling {
                time: t_new,
                message: format!("inlet pressure {p:.4e} dyn/cm^2 outside the tube law"),
            })?;
            let (u, _) = v.end_velocity(false, w, a);
            (a, a * u)
        }
    };
    v.new_left = (a, q);
    Ok(())
}

/// Three-element Windkessel (R1 in series with R2 ∥ C) at a terminal vessel, draining
/// into the outflow (venous) pressure `p_out`, which a closed loop may change at any time.
#[derive(Clone, Debug, PartialEq)]
pub struct Windkessel {
    /// Index of the terminal vessel in the network.
    pub vessel: usize,
    /// Proximal resistance R1, dyn·s/cm⁵ (may be 0).
    pub r1: f64,
    /// Peripheral resistance R2, dyn·s/cm⁵.
    pub r2: f64,
    /// Compliance C, cm⁵/dyn.
    pub c: f64,
    /// Outflow (venous) pressure, dyn/cm².
    pub p_out: f64,
    /// When set, R1 follows the characteristic impedance ρc/A of the outlet node every
    /// step and R2 = (configured R1 + R2) − R1, keeping the total resistance (openBF
    /// `inlet_impedance_matching`).
    pub impedance_matching: bool,
    total: f64,
    /// Pressure across the compliance, dyn/cm².
    pub pc: f64,
    /// Flow into the Windkessel at the last step (from the 1D vessel), cm³/s.
    pub q_in: f64,
}

impl Windkessel {
    /// A Windkessel with the compliance at pressure `p_out`.
    pub fn new(
        vessel: usize,
        r1: f64,
        r2: f64,
        c: f64,
        p_out: f64,
        impedance_matching: bool,
    ) -> Self {
        Self {
            vessel,
            r1,
            r2,
            c,
            p_out,
            impedance_matching,
            total: r1 + r2,
            pc: p_out,
            q_in: 0.0,
        }
    }

    /// Flow leaving the compliance through R2, cm³/s.
    pub fn q_out(&self) -> f64 {
        (self.pc - self.p_out) / self.r2
    }

    /// Blood volume stored in the compliance relative to the unloaded state, C·(Pc − Pout), cm³.
    pub fn stored_volume(&self) -> f64 {
        self.c * (self.pc - self.p_out)
    }

    /// Solves the outlet node at t + dt: trapezoidal rule for C dPc/dt = Q − (Pc − Pout)/R2
    /// together with P(A) − Pc = R1·Q and the incoming characteristic.
    pub(crate) fn apply(&mut self, v: &mut Vessel, time: f64, dt: f64) -> SimResult<()> {
        let n = v.nodes();
        let w = v.end_invariant(true, dt);
        if self.impedance_matching {
            let a = v.a[n - 1];
            self.r1 = v.rho() * v.wave_speed(n - 1, a) / a;
            self.r2 = self.total - self.r1;
        }
        let d = self.c / dt + 0.5 / self.r2;
        let alpha =
            (self.pc * (self.c / dt - 0.5 / self.r2) + 0.5 * self.q_in + self.p_out / self.r2) / d;
        let beta = 0.5 / d;
        let gain = beta + self.r1;
        let a = solve_area(v, true, w, v.a[n - 1], |a, e, dq| {
            (e.p - alpha - gain * a * e.u, e.dp_da - gain * dq)
        })
        .ok_or_else(|| SimError::Boundary {
            vessel: v.label.clone(),
            boundary: "windkessel outlet",
            time,
        })?;
        let (u, _) = v.end_velocity(true, w, a);
        let q = a * u;
        self.pc = alpha + beta * q;
        self.q_in = q;
        v.new_right = (a, q);
        Ok(())
    }
}
