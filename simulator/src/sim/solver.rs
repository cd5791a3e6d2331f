//! The assembled network and its time step.
//!
//! One step (openBF order): (1) fluxes, sources and wave speeds of every vessel at t;
//! (2) dt (fixed, checked against CFL, or Courant × min dx/(max|u| + max c));
//! (3) inlet, Windkessel outlets and junctions at t + dt from the state at t;
//! (4) Lax–Wendroff update of every vessel's interior, then its end nodes take the
//! values from (3).

use super::boundary::{self, FlowTable, InletCoupling, Windkessel};
use super::error::{SimError, SimResult};
use super::junction::{Junction, JunctionPressure, Member};
use super::network::NetworkSpec;
use super::vessel::Vessel;

/// Velocities above this (cm/s, 100 m/s) mean the solution has blown up.
pub const UMAX_LIMIT: f64 = 1e4;

/// How the time step is chosen.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TimeStep {
    /// A fixed dt, s; a step that would violate CFL is an error.
    Fixed(f64),
    /// dt = courant · min over vessels of dx / (max|u| + max c), recomputed every step.
    /// (max|u| + max c ≥ max(|u| + c), so this never exceeds the Courant number.)
    Cfl {
        /// Courant number (≤ 1 for Lax–Wendroff).
        courant: f64,
    },
}

/// Grid spacing of the vessels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Grid {
    /// Every vessel at spacing ≤ dx, cm.
    Uniform(f64),
    /// The stiffest vessel (largest reference wave speed c₀) at spacing ≤ dx, cm, every
    /// other vessel at dx · c₀/c₀,max (at least [`GRID_MIN_FRACTION`] of dx). The CFL
    /// time step is set by the stiffest vessel either way; this gives the soft, large
    /// vessels the same Courant number instead of a lower one, where Lax–Wendroff's
    /// dispersion error (∝ (1 − C²)·(k·dx)²) is largest.
    WaveSpeed(f64),
}

/// Smallest spacing of a [`Grid::WaveSpeed`] vessel, as a fraction of its dx.
pub const GRID_MIN_FRACTION: f64 = 0.25;

/// A network ready to step.
pub struct Network {
    /// Name of the network.
    pub name: String,
    /// The vessels (in file order).
    pub vessels: Vec<Vessel>,
    /// The Windkessel of every terminal vessel.
    pub windkessels: Vec<Windkessel>,
    /// The junctions.
    pub junctions: Vec<Junction>,
    /// Index of the inlet vessel.
    pub inlet_vessel: usize,
    inlet: Box<dyn InletCoupling>,
    junction_pressure: JunctionPressure,
    /// Simulated time, s.
    pub time: f64,
    /// Steps taken.
    pub steps: u64,
    /// Last time step, s.
    pub last_dt: f64,
}

impl std::fmt::Debug for Network {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Network")
            .field("name", &self.name)
            .field("vessels", &self.vessels.len())
            .field("time", &self.time)
            .finish()
    }
}

impl Network {
    /// Builds the network with grid spacing ≤ `dx` cm, driven by the spec's inlet table.
    pub fn from_spec(spec: &NetworkSpec, dx: f64) -> SimResult<Self> {
        let table: FlowTable = spec.inlet.clone().ok_or_else(|| {
            SimError::Network("no inlet flow table; use Network::with_inlet".into())
        })?;
        Self::with_inlet(spec, dx, Box::new(table))
    }

    /// Builds the network with grid spacing ≤ `dx` cm and any 0D inlet model.
    pub fn with_inlet(
        spec: &NetworkSpec,
        dx: f64,
        inlet: Box<dyn InletCoupling>,
    ) -> SimResult<Self> {
        Self::with_grid(spec, Grid::Uniform(dx), inlet)
    }

    /// Builds the network on `grid` with any 0D inlet model.
    pub fn with_grid(
        spec: &NetworkSpec,
        grid: Grid,
        inlet: Box<dyn InletCoupling>,
    ) -> SimResult<Self> {
        let topo = spec.topology()?;
        let build = |dx: &dyn Fn(usize) -> f64| -> SimResult<Vec<Vessel>> {
            spec.vessels
                .iter()
                .enumerate()
                .map(|(k, nv)| {
                    Vessel::new(&nv.spec, spec.tube_law, spec.friction, spec.blood, dx(k))
                })
                .collect()
        };
        let vessels = match grid {
            Grid::Uniform(dx) => build(&|_| dx)?,
            Grid::WaveSpeed(dx) => {
                // The reference wave speed of every vessel on the uniform grid, then each
                // vessel's spacing in proportion to it.
                let uniform = build(&|_| dx)?;
                let c0: Vec<f64> = uniform
                    .iter()
                    .map(|v| {
                        (0..v.nodes())
                            .map(|i| v.wave_speed(i, v.a0(i)))
                            .fold(0.0, f64::max)
                    })
                    .collect();
                let c_max = c0.iter().copied().fold(0.0, f64::max);
                if !(c_max.is_finite() && c_max > 0.0) {
                    return Err(SimError::Network(format!(
                        "reference wave speeds must be positive and finite for a graded grid, got a maximum of {c_max}"
                    )));
                }
                build(&|k| dx * (c0[k] / c_max).max(GRID_MIN_FRACTION))?
            }
        };
        let mut windkessels = Vec::with_capacity(topo.outlets.len());
        for &k in &topo.outlets {
            let Some(wk) = spec.vessels[k].windkessel.as_ref() else {
                return Err(SimError::Network(format!(
                    "outlet '{}' lacks a Windkessel",
                    vessels[k].label
                )));
            };
            let v = &vessels[k];
            let last = v.nodes() - 1;
            let (r1, r2) = match wk.r2 {
                Some(r2) => (wk.r1, r2),
                None => {
                    // Two-element Windkessel: R1 in the file is the total resistance.
                    let z0 = v.rho() * v.wave_speed(last, v.a0(last)) / v.a0(last);
                    (z0, wk.r1 - z0)
                }
            };
            let cfg_err = |m: String| SimError::VesselConfig {
                path: Default::default(),
                vessel: v.label.clone(),
                message: m,
            };
            let valid = r1 >= 0.0 && r1.is_finite() && r2 > 0.0 && r2.is_finite();
            if !valid {
                return Err(cfg_err(format!(
                    "Windkessel needs R1 >= 0 and R2 > 0 (got R1 = {r1:.4e}, R2 = {r2:.4e} dyn s/cm^5)"
                )));
            }
            if !(wk.c > 0.0 && wk.c.is_finite()) {
                return Err(cfg_err(format!(
                    "Windkessel compliance must be > 0, got {:.4e}",
                    wk.c
                )));
            }
            windkessels.push(Windkessel::new(
                k,
                r1,
                r2,
                wk.c,
                wk.p_out,
                wk.impedance_matching,
            ));
        }
        let junctions = topo
            .junctions
            .iter()
            .map(|(node, inc, out)| Junction {
                node: *node,
                members: inc
                    .iter()
                    .map(|&v| Member {
                        vessel: v,
                        ends_here: true,
                    })
                    .chain(out.iter().map(|&v| Member {
                        vessel: v,
                        ends_here: false,
                    }))
                    .collect(),
                last_iterations: 0,
            })
            .collect();
        let mut net = Network {
            name: spec.name.clone(),
            vessels,
            windkessels,
            junctions,
            inlet_vessel: topo.inlet,
            inlet,
            junction_pressure: spec.junction_pressure,
            time: 0.0,
            steps: 0,
            last_dt: 0.0,
        };
        let p0 = match spec.initial_pressure {
            Some(p) => Some(p),
            None => net.estimated_mean_pressure(),
        };
        if let Some(p) = p0 {
            net.set_uniform_pressure(p)?;
        }
        Ok(net)
    }

    /// Mean pressure if the mean inflow met all terminal resistances in parallel:
    /// a good start that shortens the approach to the periodic state.
    fn estimated_mean_pressure(&self) -> Option<f64> {
        let q = self.inlet.mean_flow()?;
        let g: f64 = self.windkessels.iter().map(|w| 1.0 / (w.r1 + w.r2)).sum();
        let pout = self.windkessels.iter().map(|w| w.p_out).sum::<f64>()
            / self.windkessels.len().max(1) as f64;
        (q.is_finite() && g > 0.0).then(|| pout + q / g)
    }

    /// Sets every vessel to pressure `p` (dyn/cm²) at rest and every compliance to `p`.
    pub fn set_uniform_pressure(&mut self, p: f64) -> SimResult<()> {
        for v in &mut self.vessels {
            v.set_uniform(p, 0.0)?;
        }
        for w in &mut self.windkessels {
            w.pc = p;
            w.q_in = 0.0;
        }
        Ok(())
    }

    /// Total number of grid nodes.
    pub fn node_count(&self) -> usize {
        self.vessels.iter().map(Vessel::nodes).sum()
    }

    /// Period of the inlet forcing, s.
    pub fn period(&self) -> f64 {
        self.inlet.period()
    }

    /// Sets the outflow (venous) pressure of every Windkessel, dyn/cm².
    pub fn set_outflow_pressure(&mut self, p: f64) {
        for w in &mut self.windkessels {
            w.p_out = p;
        }
    }

    /// Index of the vessel with this label.
    pub fn vessel_index(&self, label: &str) -> Option<usize> {
        self.vessels.iter().position(|v| v.label == label)
    }

    /// Advances the network by one time step; returns dt.
    pub fn step(&mut self, ts: TimeStep) -> SimResult<f64> {
        let time = self.time;
        let mut limit = f64::INFINITY;
        let mut worst = 0;
        for (k, v) in self.vessels.iter_mut().enumerate() {
            let p = v.prepare();
            // `umax <= limit` is false for NaN too.
            let sane = p.finite_probe.is_finite() && p.umax <= UMAX_LIMIT;
            if !sane {
                return Err(v.diagnose(time, UMAX_LIMIT).unwrap_or(SimError::NonFinite {
                    vessel: v.label.clone(),
                    node: 0,
                    time,
                }));
            }
            let l = v.dx / (p.umax + p.c2max.sqrt());
            if l < limit {
                limit = l;
                worst = k;
            }
        }
        let dt = match ts {
            TimeStep::Fixed(dt) => {
                if dt > limit {
                    return Err(SimError::Cfl {
                        vessel: self.vessels[worst].label.clone(),
                        time,
                        dt,
                        limit,
                    });
                }
                dt
            }
            TimeStep::Cfl { courant } => courant * limit,
        };
        let t_new = time + dt;
        boundary::apply_inlet(
            &mut self.vessels[self.inlet_vessel],
            self.inlet.as_mut(),
            t_new,
            dt,
        )?;
        for w in &mut self.windkessels {
            w.apply(&mut self.vessels[w.vessel], t_new, dt)?;
        }
        for j in &mut self.junctions {
            j.apply(&mut self.vessels, self.junction_pressure, t_new, dt)?;
        }
        for v in &mut self.vessels {
            v.advance_interior(dt);
        }
        self.time = t_new;
        self.steps += 1;
        self.last_dt = dt;
        Ok(dt)
    }

    /// The inlet model, if it is a `T` (e.g. the closed loop reaching its heart between
    /// steps to exchange venous return and outflow pressures).
    pub fn inlet_mut<T: InletCoupling>(&mut self) -> Option<&mut T> {
        let any: &mut dyn std::any::Any = self.inlet.as_mut();
        any.downcast_mut::<T>()
    }

    /// The inlet model, if it is a `T`.
    pub fn inlet_ref<T: InletCoupling>(&self) -> Option<&T> {
        let any: &dyn std::any::Any = self.inlet.as_ref();
        any.downcast_ref::<T>()
    }

    /// Full check of the state (NaN, A ≤ 0, exploding), as a typed error.
    pub fn check_state(&self) -> SimResult<()> {
        for v in &self.vessels {
            if let Some(e) = v.diagnose(self.time, UMAX_LIMIT) {
                return Err(e);
            }
        }
        Ok(())
    }
}

/// Checks solver options shared by the CLI and the library.
pub fn validate_time_step(ts: TimeStep) -> SimResult<()> {
    match ts {
        TimeStep::Fixed(dt) if !(dt > 0.0 && dt.is_finite()) => {
            Err(SimError::Options(format!("dt must be positive, got {dt}")))
        }
        TimeStep::Cfl { courant } if !(courant > 0.0 && courant <= 1.0) => Err(SimError::Options(
            format!("Courant number must be in (0, 1], got {courant}"),
        )),
        _ => Ok(()),
    }
}
