//! The 0D closed loop: state vector, right-hand side and the RK4 step (paper (a)–(d)).
//!
//! State (all CGS): the four valve flows, the six heart/pulmonary volumes of the paper
//! (LV, RV, LA, RA, PA, PV), the lumped arterial volume (stand-in mode only; 0 when
//! coupled to the 1D tree), per venous region four node volumes and four segment flows,
//! and ∫Q_av dt. Every volume moves by flows that leave one compartment and enter
//! another, so the sum of the volumes is an exact linear invariant of the ODE, which RK4
//! preserves to round-off.
//!
//! Two ways to advance:
//! - [`Circulation0d::step`]: the closed loop with [`LumpedArteries`](super::lumped) in
//!   place of the 1D tree (fully RK4, for tests and initial states);
//! - [`Circulation0d::step_coupled`]: the 1D tree downstream of the aortic valve. The
//!   caller supplies the terminal Windkessel outflows (held over the step) and the 1D
//!   inlet characteristic Q(P) at the new time level; everything is advanced by RK4 with
//!   the aortic-root pressure of the previous step, then the aortic-valve flow is
//!   re-solved implicitly (backward Euler on the valve ODE with the LV pressure at the
//!   new level and P_root from the characteristic) and the LV is charged exactly the
//!   trapezoidal volume (Q_n + Q_{n+1})·dt/2 that is handed to the tree.

use super::MMHG;
use super::activation::Activation;
use super::coupling::AorticInlet;
use super::error::{CircResult, CirculationError};
use super::extrapolate::SlowModeExtrapolator;
use super::params::{CirculationParams, PulmonaryParams, ValveParams};
use super::venous::STAGES;
use super::ventricle::Ventricles;

/// Indices into the state vector.
#[derive(Clone, Copy, Debug)]
pub struct StateIndex;

impl StateIndex {
    /// Mitral flow, cm³/s.
    pub const Q_MT: usize = 0;
    /// Aortic-valve flow, cm³/s.
    pub const Q_AV: usize = 1;
    /// Tricuspid flow, cm³/s.
    pub const Q_TC: usize = 2;
    /// Pulmonary-valve flow, cm³/s.
    pub const Q_PV: usize = 3;
    /// LV volume, cm³.
    pub const V_LV: usize = 4;
    /// RV volume, cm³.
    pub const V_RV: usize = 5;
    /// LA volume, cm³.
    pub const V_LA: usize = 6;
    /// RA volume, cm³.
    pub const V_RA: usize = 7;
    /// PA volume, cm³.
    pub const V_PA: usize = 8;
    /// Pulmonary venous volume, cm³.
    pub const V_PU: usize = 9;
    /// Lumped arterial (stressed) volume, cm³ (0 when coupled to the 1D tree).
    pub const V_ART: usize = 10;
    /// First superior venous node volume (4 nodes: capillaries, venules, veins, vena cava).
    pub const SUP_V: usize = 11;
    /// First superior venous segment flow (4 segments, the last into the RA).
    pub const SUP_Q: usize = 15;
    /// First inferior venous node volume.
    pub const INF_V: usize = 19;
    /// First inferior venous segment flow.
    pub const INF_Q: usize = 23;
    /// ∫Q_av dt since the start, cm³ (bookkeeping, not a volume).
    pub const AV_INT: usize = 27;
    /// State length.
    pub const N: usize = 28;

    /// Indices of every volume state (their sum is the conserved blood volume).
    pub const VOLUMES: [usize; 15] = [4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 19, 20, 21, 22];

    /// Name of a state component (errors, reports).
    pub fn name(k: usize) -> &'static str {
        const NAMES: [&str; StateIndex::N] = [
            "Q_mt",
            "Q_av",
            "Q_tc",
            "Q_pv",
            "V_lv",
            "V_rv",
            "V_la",
            "V_ra",
            "V_pa",
            "V_pu",
            "V_art",
            "V_sup_cap",
            "V_sup_venule",
            "V_sup_vein",
            "V_sup_vc",
            "Q_sup_cap",
            "Q_sup_venule",
            "Q_sup_vein",
            "Q_sup_vc",
            "V_inf_cap",
            "V_inf_venule",
            "V_inf_vein",
            "V_inf_vc",
            "Q_inf_cap",
            "Q_inf_venule",
            "Q_inf_vein",
            "Q_inf_vc",
            "int_Q_av",
        ];
        NAMES.get(k).copied().unwrap_or("?")
    }
}

const N: usize = StateIndex::N;
type State = [f64; N];

/// What is downstream of the aortic valve during one evaluation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ArterialSide {
    /// The lumped 3-element Windkessel stand-in (state V_art).
    Lumped,
    /// The 1D tree: a given aortic-root pressure and given terminal outflows into the
    /// superior and inferior capillary compartments (dyn/cm², cm³/s).
    External {
        /// Aortic-root (1D inlet) pressure, dyn/cm².
        p_root: f64,
        /// Total outflow of the upper-body terminal Windkessels, cm³/s.
        q_superior: f64,
        /// Total outflow of the lower-body terminal Windkessels, cm³/s.
        q_inferior: f64,
    },
}

/// Pressures, drivers and derived flows at one instant (CGS).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Pressures {
    /// LV pressure.
    pub p_lv: f64,
    /// RV pressure.
    pub p_rv: f64,
    /// LA pressure.
    pub p_la: f64,
    /// RA pressure (CVP).
    pub p_ra: f64,
    /// PA pressure.
    pub p_pa: f64,
    /// Pulmonary venous pressure (PCWP).
    pub p_pu: f64,
    /// Aortic-root pressure (lumped: P_art + Zc·Q_av; coupled: the last 1D inlet pressure).
    pub p_root: f64,
    /// Lumped arterial compliance pressure (0 when coupled).
    pub p_art: f64,
    /// Superior capillary pressure (the p_out of upper-body terminal Windkessels).
    pub p_cap_superior: f64,
    /// Inferior capillary pressure (the p_out of lower-body terminal Windkessels).
    pub p_cap_inferior: f64,
    /// Pericardial pressure incl. P_th.
    pub p_peri: f64,
    /// Septal volume, cm³.
    pub v_spt: f64,
    /// Ventricular driver.
    pub e_v: f64,
    /// Atrial driver.
    pub e_a: f64,
    /// Arterial outflow into the superior capillaries, cm³/s.
    pub q_superior: f64,
    /// Arterial outflow into the inferior capillaries, cm³/s.
    pub q_inferior: f64,
    /// Septum Newton iterations of this evaluation.
    pub septum_iterations: usize,
}

/// The 0D circulation with its state.
#[derive(Clone, Debug)]
pub struct Circulation0d {
    params: CirculationParams,
    ventricles: Ventricles,
    activation: Activation,
    coupled: bool,
    t: f64,
    y: State,
    /// Warm start of the septum solve (the last root).
    v_spt: f64,
    /// Coupled mode: the aortic-root pressure of the last step, dyn/cm².
    p_root: f64,
    /// Coupled mode: terminal outflows (superior, inferior) for the next step, cm³/s.
    terminal_q: (f64, f64),
    /// Largest septum iteration count seen.
    septum_max_iterations: usize,
}

impl Circulation0d {
    /// The loop closed by the lumped arterial stand-in, at rest at the initial filling.
    pub fn new(params: CirculationParams) -> CircResult<Self> {
        Self::build(params, false)
    }

    /// The 0D part for coupling to the 1D tree (no lumped arteries: V_art = 0).
    pub fn new_coupled(params: CirculationParams) -> CircResult<Self> {
        Self::build(params, true)
    }

    fn build(params: CirculationParams, coupled: bool) -> CircResult<Self> {
        use StateIndex as S;
        let activation = Activation::new(&params.timing, params.hr_bpm)?;
        let ventricles = Ventricles {
            lvf: params.lvf,
            rvf: params.rvf,
            spt: params.spt,
            pcd: params.pcd,
            p_th: params.p_th,
        };
        let p0 = params.initial.mean_filling_pressure;
        let mut y = [0.0; N];
        y[S::V_LV] = params.initial.v_lv;
        y[S::V_RV] = params.initial.v_rv;
        y[S::V_LA] = params.la.passive_volume(p0);
        y[S::V_RA] = params.ra.passive_volume(p0);
        y[S::V_PA] = PulmonaryParams::volume_at(params.pulmonary.e_pa, p0, params.p_th);
        y[S::V_PU] = PulmonaryParams::volume_at(params.pulmonary.e_pu, p0, params.p_th);
        y[S::V_ART] = if coupled {
            0.0
        } else {
            params.lumped.volume_at(p0)
        };
        for k in 0..STAGES {
            y[S::SUP_V + k] = params.superior.stages[k].c * p0;
            y[S::INF_V + k] = params.inferior.stages[k].c * p0;
        }
        if let Some(k) = y.iter().position(|v| !v.is_finite() || *v < 0.0) {
            return Err(CirculationError::Setting(format!(
                "initial {} = {} (check initial.mean_filling_pressure)",
                StateIndex::name(k),
                y[k]
            )));
        }
        let mut me = Self {
            params,
            ventricles,
            activation,
            coupled,
            t: 0.0,
            y,
            v_spt: 0.0,
            p_root: p0,
            terminal_q: (0.0, 0.0),
            septum_max_iterations: 0,
        };
        let p = me.pressures()?;
        me.v_spt = p.v_spt;
        if !coupled {
            me.p_root = p.p_root;
        }
        Ok(me)
    }

    /// The parameters.
    pub fn params(&self) -> &CirculationParams {
        &self.params
    }

    /// The drivers at the current heart rate.
    pub fn activation(&self) -> &Activation {
        &self.activation
    }

    /// Cardiac period, s.
    pub fn period(&self) -> f64 {
        self.activation.rr
    }

    /// Current time, s (ventricular contraction starts at every multiple of the period).
    pub fn time(&self) -> f64 {
        self.t
    }

    /// The state vector (see [`StateIndex`]).
    pub fn state(&self) -> &[f64; StateIndex::N] {
        &self.y
    }

    /// Replaces the state (e.g. a stored periodic state); time is kept.
    pub fn set_state(&mut self, y: [f64; StateIndex::N]) {
        self.y = y;
    }

    /// Sum of all compartment volumes (chambers, PA, PV, lumped arteries, venous nodes), cm³.
    /// In coupled mode the 1D tree and the terminal Windkessels hold the rest.
    pub fn total_volume(&self) -> f64 {
        StateIndex::VOLUMES.iter().map(|&k| self.y[k]).sum()
    }

    /// Largest septum Newton iteration count seen so far.
    pub fn septum_max_iterations(&self) -> usize {
        self.septum_max_iterations
    }

    /// Coupled mode: sets the total outflow of the upper-body and lower-body terminal
    /// Windkessels (cm³/s, their (P_c − p_out)/R2 summed), held over the next step.
    pub fn set_terminal_outflows(&mut self, q_superior: f64, q_inferior: f64) {
        self.terminal_q = (q_superior, q_inferior);
    }

    /// The venous pressures the terminal Windkessels drain into (their `p_out`),
    /// (superior, inferior), dyn/cm²: the capillary node pressures.
    pub fn venous_outlet_pressures(&self) -> (f64, f64) {
        use StateIndex as S;
        (
            self.y[S::SUP_V] / self.params.superior.stages[0].c,
            self.y[S::INF_V] / self.params.inferior.stages[0].c,
        )
    }

    /// The aortic-root pressure of the last step (coupled) or now (lumped), dyn/cm².
    pub fn aortic_root_pressure(&self) -> f64 {
        self.p_root
    }

    fn side(&self) -> ArterialSide {
        if self.coupled {
            ArterialSide::External {
                p_root: self.p_root,
                q_superior: self.terminal_q.0,
                q_inferior: self.terminal_q.1,
            }
        } else {
            ArterialSide::Lumped
        }
    }

    /// Pressures at the current state (one septum solve).
    pub fn pressures(&self) -> CircResult<Pressures> {
        let mut guess = self.v_spt;
        let mut dy = [0.0; N];
        self.eval(self.t, &self.y, self.side(), &mut guess, &mut dy)
    }

    /// Right-hand side dy/dt at (t, y); `guess` carries the septal volume between calls.
    #[inline]
    fn eval(
        &self,
        t: f64,
        y: &State,
        side: ArterialSide,
        guess: &mut f64,
        dy: &mut State,
    ) -> CircResult<Pressures> {
        use StateIndex as S;
        let p = &self.params;
        let e_v = self.activation.ventricular(t);
        let e_a = self.activation.atrial(t);
        let vs = self
            .ventricles
            .solve(y[S::V_LV], y[S::V_RV], e_v, *guess, t)?;
        *guess = vs.v_spt;
        let p_la = p.la.pressure(y[S::V_LA], e_a);
        let p_ra = p.ra.pressure(y[S::V_RA], e_a);
        let pul = p.pulmonary.state(y[S::V_PA], y[S::V_PU], p.p_th, p_la);
        let p_cap_sup = y[S::SUP_V] / p.superior.stages[0].c;
        let p_cap_inf = y[S::INF_V] / p.inferior.stages[0].c;

        let q_mt = ValveParams::flow(y[S::Q_MT]);
        let q_av = ValveParams::flow(y[S::Q_AV]);
        let q_tc = ValveParams::flow(y[S::Q_TC]);
        let q_pv = ValveParams::flow(y[S::Q_PV]);

        let (p_root, p_art, q_sup, q_inf) = match side {
            ArterialSide::Lumped => {
                let l = p.lumped.state(y[S::V_ART], q_av, p_cap_sup, p_cap_inf);
                dy[S::V_ART] = q_av - l.q_superior - l.q_inferior;
                (l.p_root, l.p_art, l.q_superior, l.q_inferior)
            }
            ArterialSide::External {
                p_root,
                q_superior,
                q_inferior,
            } => {
                // The tree holds the arterial blood; V_art stays 0.
                dy[S::V_ART] = 0.0;
                (p_root, 0.0, q_superior, q_inferior)
            }
        };

        dy[S::Q_MT] = p.valves.mitral.rate(y[S::Q_MT], p_la - vs.p_lv);
        dy[S::Q_AV] = p.valves.aortic.rate(y[S::Q_AV], vs.p_lv - p_root);
        dy[S::Q_TC] = p.valves.tricuspid.rate(y[S::Q_TC], p_ra - vs.p_rv);
        dy[S::Q_PV] = p.valves.pulmonary.rate(y[S::Q_PV], vs.p_rv - pul.p_pa);

        let (head, tail) = dy.split_at_mut(S::INF_V);
        let (sup_v, sup_q) = head[S::SUP_V..].split_at_mut(STAGES);
        let (inf_v, inf_q) = tail[..2 * STAGES].split_at_mut(STAGES);
        let to_ra_sup = p.superior.rhs(
            &y[S::SUP_V..S::SUP_V + STAGES],
            &y[S::SUP_Q..S::SUP_Q + STAGES],
            q_sup,
            p_ra,
            sup_v,
            sup_q,
        );
        let to_ra_inf = p.inferior.rhs(
            &y[S::INF_V..S::INF_V + STAGES],
            &y[S::INF_Q..S::INF_Q + STAGES],
            q_inf,
            p_ra,
            inf_v,
            inf_q,
        );

        dy[S::V_LV] = q_mt - q_av;
        dy[S::V_RV] = q_tc - q_pv;
        dy[S::V_LA] = pul.q_pu_la - q_mt;
        dy[S::V_RA] = to_ra_sup + to_ra_inf - q_tc;
        dy[S::V_PA] = q_pv - pul.q_pa_pu;
        dy[S::V_PU] = pul.q_pa_pu - pul.q_pu_la;
        dy[S::AV_INT] = q_av;

        Ok(Pressures {
            p_lv: vs.p_lv,
            p_rv: vs.p_rv,
            p_la,
            p_ra,
            p_pa: pul.p_pa,
            p_pu: pul.p_pu,
            p_root,
            p_art,
            p_cap_superior: p_cap_sup,
            p_cap_inferior: p_cap_inf,
            p_peri: vs.p_peri,
            v_spt: vs.v_spt,
            e_v,
            e_a,
            q_superior: q_sup,
            q_inferior: q_inf,
            septum_iterations: vs.iterations,
        })
    }

    /// One classical RK4 step with `side` held over the step. Allocation-free.
    fn rk4(&mut self, dt: f64, side: ArterialSide) -> CircResult<()> {
        let (t, y) = (self.t, self.y);
        let mut guess = self.v_spt;
        let (mut k1, mut k2, mut k3, mut k4) = ([0.0; N], [0.0; N], [0.0; N], [0.0; N]);
        let mut ys = [0.0; N];
        let mut iters = self
            .eval(t, &y, side, &mut guess, &mut k1)?
            .septum_iterations;
        for k in 0..N {
            ys[k] = y[k] + 0.5 * dt * k1[k];
        }
        iters = iters.max(
            self.eval(t + 0.5 * dt, &ys, side, &mut guess, &mut k2)?
                .septum_iterations,
        );
        for k in 0..N {
            ys[k] = y[k] + 0.5 * dt * k2[k];
        }
        iters = iters.max(
            self.eval(t + 0.5 * dt, &ys, side, &mut guess, &mut k3)?
                .septum_iterations,
        );
        for k in 0..N {
            ys[k] = y[k] + dt * k3[k];
        }
        iters = iters.max(
            self.eval(t + dt, &ys, side, &mut guess, &mut k4)?
                .septum_iterations,
        );
        let mut yn = [0.0; N];
        for k in 0..N {
            yn[k] = y[k] + dt / 6.0 * (k1[k] + 2.0 * (k2[k] + k3[k]) + k4[k]);
        }
        // Backflow clamp on the state (volumes already moved with the clamped flows).
        for k in [
            StateIndex::Q_MT,
            StateIndex::Q_AV,
            StateIndex::Q_TC,
            StateIndex::Q_PV,
        ] {
            yn[k] = yn[k].max(0.0);
        }
        if let Some(k) = yn.iter().position(|v| !v.is_finite()) {
            return Err(CirculationError::NonFinite {
                time: t + dt,
                component: StateIndex::name(k),
            });
        }
        self.y = yn;
        self.t = t + dt;
        self.v_spt = guess;
        self.septum_max_iterations = self.septum_max_iterations.max(iters);
        Ok(())
    }

    fn check_dt(dt: f64) -> CircResult<()> {
        if dt.is_finite() && dt > 0.0 && dt < 0.05 {
            Ok(())
        } else {
            Err(CirculationError::Setting(format!(
                "time step {dt} s must be in (0, 0.05)"
            )))
        }
    }

    /// Advances the lumped closed loop by `dt` (s) with RK4.
    pub fn step(&mut self, dt: f64) -> CircResult<()> {
        if self.coupled {
            return Err(CirculationError::Setting(
                "step() is the lumped-arteries loop; use step_coupled() in coupled mode".into(),
            ));
        }
        Self::check_dt(dt)?;
        self.rk4(dt, ArterialSide::Lumped)?;
        self.p_root = self.params.lumped.zc * self.y[StateIndex::Q_AV]
            + self.params.lumped.pressure_at(self.y[StateIndex::V_ART]);
        Ok(())
    }

    /// Coupled mode: advances the 0D system by `dt` to t + dt given the 1D inlet
    /// characteristic at t + dt, and returns the aortic-valve flow into the tree at
    /// t + dt (cm³/s; 0 while the valve is closed). The terminal outflows must have been
    /// set with [`set_terminal_outflows`](Self::set_terminal_outflows).
    pub fn step_coupled(&mut self, dt: f64, inlet: &impl AorticInlet) -> CircResult<f64> {
        use StateIndex as S;
        if !self.coupled {
            return Err(CirculationError::Setting(
                "step_coupled() needs a Circulation0d::new_coupled() model".into(),
            ));
        }
        Self::check_dt(dt)?;
        let t_new = self.t + dt;
        let (q_n, int_n) = (self.y[S::Q_AV], self.y[S::AV_INT]);
        // Predictor: RK4 of everything with the previous root pressure.
        self.rk4(dt, self.side())?;
        let p_lv = self.pressures()?.p_lv;
        let (q, p_root) =
            solve_aortic_valve(&self.params.valves.aortic, p_lv, q_n, dt, inlet, t_new)?;
        // Corrector: LV gives exactly the trapezoidal volume handed to the tree.
        let given = 0.5 * dt * (q_n + q);
        self.y[S::V_LV] += (self.y[S::AV_INT] - int_n) - given;
        self.y[S::AV_INT] = int_n + given;
        self.y[S::Q_AV] = q;
        self.p_root = p_root;
        Ok(q)
    }
}

/// Backward-Euler aortic valve against the 1D characteristic at the new time level:
/// L(Q − Q_n)/dt = P_lv − P − R·Q − B·|Q|·Q with Q = Q_1D(P), then Q ≥ 0. Returns (Q, P).
fn solve_aortic_valve(
    v: &ValveParams,
    p_lv: f64,
    q_n: f64,
    dt: f64,
    inlet: &impl AorticInlet,
    time: f64,
) -> CircResult<(f64, f64)> {
    let fail = |message: String| CirculationError::Coupling { time, message };
    let closed = || {
        inlet
            .pressure_at_flow(0.0)
            .map(|p| (0.0, p))
            .ok_or_else(|| fail("no inlet pressure for zero flow".into()))
    };
    // A closed valve stays closed unless the LV exceeds the root pressure at zero flow.
    if q_n <= 0.0 {
        let (_, p_closed) = closed()?;
        if p_lv <= p_closed {
            return Ok((0.0, p_closed));
        }
    }
    // The residual is strictly increasing in P (dQ/dP > 0 on the characteristic).
    let mut p = inlet.previous_pressure();
    for _ in 0..60 {
        let (q, dq) = inlet.flow_at_pressure(p).ok_or_else(|| {
            fail(format!(
                "inlet pressure {:.4} mmHg outside the tube law",
                p / MMHG
            ))
        })?;
        let qa = q.abs();
        let r = v.l / dt * (q - q_n) + v.r * q + v.b * qa * q - (p_lv - p);
        let dr = (v.l / dt + v.r + 2.0 * v.b * qa) * dq + 1.0;
        if !(r.is_finite() && dr.is_finite()) || dr <= 0.0 {
            return Err(fail(format!(
                "non-monotone valve residual at {:.4} mmHg",
                p / MMHG
            )));
        }
        let step = -r / dr;
        p += step;
        if step.abs() <= 1e-10 * (p.abs() + MMHG) {
            let (q, _) = inlet
                .flow_at_pressure(p)
                .ok_or_else(|| fail("inlet pressure outside the tube law".into()))?;
            // Flow would reverse: the valve closes within this step.
            return if q < 0.0 { closed() } else { Ok((q, p)) };
        }
    }
    Err(fail("aortic valve / inlet Newton did not converge".into()))
}

/// Result of [`Circulation0d::run_to_periodic_steady_state`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SteadyState {
    /// Cycles simulated.
    pub cycles: u64,
    /// Whether consecutive cycles agreed within the tolerance.
    pub converged: bool,
    /// The last cycle's summary.
    pub last: super::metrics::CycleSummary,
    /// Largest relative change of the key values over the last pair of cycles.
    pub last_change: f64,
}

impl Circulation0d {
    /// Lumped loop: runs whole cycles of fixed step `dt` until two consecutive cycle
    /// summaries agree to `tol` (relative) or `max_cycles` are done.
    pub fn run_to_periodic_steady_state(
        &mut self,
        dt: f64,
        max_cycles: u64,
        tol: f64,
    ) -> CircResult<SteadyState> {
        self.run_periodic(dt, max_cycles, tol, None)
    }

    /// As [`run_to_periodic_steady_state`](Self::run_to_periodic_steady_state), with the
    /// slow volume-redistribution mode extrapolated away whenever it dominates
    /// ([`SlowModeExtrapolator`] on the compartment volumes at every cycle start; the sum
    /// of the volumes is unchanged by each jump). The stop test only compares cycles that
    /// both follow the last jump. Returns the result and the number of jumps.
    pub fn run_to_periodic_steady_state_extrapolated(
        &mut self,
        dt: f64,
        max_cycles: u64,
        tol: f64,
    ) -> CircResult<(SteadyState, usize)> {
        let mut e = SlowModeExtrapolator::default();
        let r = self.run_periodic(dt, max_cycles, tol, Some(&mut e))?;
        Ok((r, e.jumps))
    }

    /// Adds `dv` to the volume states ([`StateIndex::VOLUMES`] order), e.g. an
    /// extrapolation jump; the total changes by exactly Σ dv.
    pub fn add_to_volumes(&mut self, dv: &[f64]) {
        for (&k, d) in StateIndex::VOLUMES.iter().zip(dv) {
            self.y[k] += d;
        }
    }

    /// The volume states ([`StateIndex::VOLUMES`] order), cm³.
    pub fn volumes(&self) -> [f64; 15] {
        StateIndex::VOLUMES.map(|k| self.y[k])
    }

    fn run_periodic(
        &mut self,
        dt: f64,
        max_cycles: u64,
        tol: f64,
        mut extrapolator: Option<&mut SlowModeExtrapolator>,
    ) -> CircResult<SteadyState> {
        use super::metrics::{CycleRecorder, Sample};
        let mut rec = CycleRecorder::new(self.period());
        let mut prev: Option<super::metrics::CycleSummary> = None;
        let mut change = f64::INFINITY;
        let mut cycles = 0;
        // Time-integrated volumes over the current cycle (the extrapolator's samples:
        // cycle means carry no jitter from where the fixed step meets the cycle end).
        let (mut v_sum, mut t_sum) = ([0.0; 15], 0.0);
        while cycles < max_cycles {
            self.step(dt)?;
            let p = self.pressures()?;
            let closed = rec.record(&Sample::of(self, &p), dt);
            for (a, v) in v_sum.iter_mut().zip(self.volumes()) {
                *a += v * dt;
            }
            t_sum += dt;
            if let Some(s) = closed {
                cycles += 1;
                let v_mean = v_sum.map(|a| a / t_sum);
                (v_sum, t_sum) = ([0.0; 15], 0.0);
                if let Some(q) = prev {
                    change = s.max_rel_change(&q);
                    if change < tol {
                        return Ok(SteadyState {
                            cycles,
                            converged: true,
                            last: s,
                            last_change: change,
                        });
                    }
                }
                prev = Some(s);
                if let Some(e) = extrapolator.as_deref_mut()
                    && let Some(c) = e.push(&v_mean)
                {
                    if self.apply_volume_jump(&c) > 0.0 {
                        prev = None;
                    } else {
                        e.reset();
                    }
                }
            }
        }
        Ok(SteadyState {
            cycles,
            converged: false,
            last: prev.unwrap_or_default(),
            last_change: change,
        })
    }

    /// Applies an extrapolation jump `c` ([`StateIndex::VOLUMES`] order, as proposed by
    /// [`SlowModeExtrapolator::push`]) so that the total volume stays exact (its round-off
    /// sum is taken from the largest compartment) and every chamber keeps at least half
    /// its volume; returns the fraction of the jump applied (0 = none).
    pub fn apply_volume_jump(&mut self, c: &[f64]) -> f64 {
        if c.len() != StateIndex::VOLUMES.len() {
            return 0.0;
        }
        let v = self.volumes();
        let mut dv = [0.0; 15];
        dv.copy_from_slice(c);
        let excess: f64 = dv.iter().sum();
        let big = (0..dv.len())
            .max_by(|&a, &b| v[a].total_cmp(&v[b]))
            .unwrap_or(0);
        dv[big] -= excess;
        let scale = self.safe_jump_fraction(&dv);
        if scale > 0.0 {
            self.add_to_volumes(&dv.map(|d| d * scale));
        }
        scale
    }

    /// The largest fraction (1, ½, ¼, …, down to 1/16, else 0) of the jump `dv` by
    /// which no chamber (LV, RV, LA, RA, PA, PV) changes by more than half its volume
    /// (or 5 mL, for a chamber near or below zero volume: with zero unstressed volume
    /// an almost empty atrium can sit slightly below 0 at a negative pressure; venous
    /// and lumped volumes are stressed volumes and may have either sign).
    fn safe_jump_fraction(&self, dv: &[f64; 15]) -> f64 {
        use StateIndex as S;
        const FLOOR_ML: f64 = 10.0;
        let chambers = [S::V_LV, S::V_RV, S::V_LA, S::V_RA, S::V_PA, S::V_PU];
        let mut f = 1.0;
        while f >= 1.0 / 16.0 {
            let ok = StateIndex::VOLUMES.iter().zip(dv).all(|(&k, d)| {
                let step = f * d;
                (self.y[k] + step).is_finite()
                    && (!chambers.contains(&k) || step.abs() <= 0.5 * self.y[k].abs().max(FLOOR_ML))
            });
            if ok {
                return f;
            }
            f *= 0.5;
        }
        0.0
    }
}
