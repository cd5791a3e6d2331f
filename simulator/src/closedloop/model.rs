//! The closed loop: the 0D circulation drives the 55-artery 1D tree through the aortic
//! valve (Riemann invariants at the inlet, `crate::circulation::coupling`), every
//! terminal Windkessel drains into the upper- or lower-body venous chain, and the
//! venous pressures are the Windkessels' outflow pressures.
//!
//! Exchange per step (explicit, on the 1D time step): the Windkessel outflows at t are
//! handed to the 0D model, the network steps (advancing the heart inside the inlet
//! coupling), then the new capillary pressures become the Windkessels' `p_out`.

use super::preset::Preset;
use crate::anatomy::tree::{NetworkSettings, REFERENCE_PRESSURE_DYN_CM2, WallLaw};
use crate::anatomy::{ArterialTree, BodyRegion, Geometry};
use crate::circulation::loop0d::{Circulation0d, Pressures, StateIndex};
use crate::circulation::params::CirculationParams;
use crate::sim::solver::Network;
use crate::sim::vessel::Blood;
use anyhow::{Context, Result, bail};

/// dyn/cm² per mmHg.
pub const MMHG: f64 = 1333.22;
/// Body mass in the BCG formula, g (a 70 kg adult).
pub const BODY_MASS_G: f64 = 70_000.0;
/// Vessel whose midpoint pressure is the APW.
pub const APW_VESSEL: &str = "R. radius";
/// Terminal whose Windkessel volume is the PPG.
pub const PPG_TERMINAL: &str = "R. ulnar II";
/// The last aortic segment: its distal end is the aortic bifurcation, the far site of
/// the aortic foot-to-foot pulse wave velocity.
pub const AORTIC_BIFURCATION_VESSEL: &str = "Abdominal aorta V";

/// The 7 sampled parameters (`docs/design.md` Prior order).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Theta {
    /// Heart rate, bpm.
    pub hr: f64,
    /// Wall law k1, g·s⁻²·cm⁻¹.
    pub k1: f64,
    /// Wall law k2, 1/cm.
    pub k2: f64,
    /// Wall law k3, g·s⁻²·cm⁻¹.
    pub k3: f64,
    /// LV free-wall end-systolic elastance, mmHg/mL.
    pub lv_ees: f64,
    /// Factor on every terminal R2.
    pub r2_scale: f64,
    /// Factor on every terminal C.
    pub c_scale: f64,
}

/// Why a parameter set cannot be simulated at all (values outside the prior but
/// physical still run; these are not physical).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ThetaError {
    /// A parameter is NaN or infinite.
    #[error("parameter {name} = {value} is not finite")]
    NotFinite {
        /// Parameter name (prior order: hr, k1, k2, k3, lv_ees, r2_scale, c_scale).
        name: &'static str,
        /// Its value.
        value: f64,
    },
    /// A rate, elastance, resistance or compliance factor that must be positive is not.
    #[error("parameter {name} = {value} must be > 0 ({what})")]
    NotPositive {
        /// Parameter name.
        name: &'static str,
        /// Its value.
        value: f64,
        /// What it is.
        what: &'static str,
    },
    /// The wall law gives a non-positive stiffness somewhere in the tree.
    #[error(
        "wall law k1 = {k1}, k2 = {k2}, k3 = {k3} gives Eh/r0 = k1*exp(k2*r0) + k3 = {stiffness:.4e} dyn/cm^2 <= 0 at r0 = {r0} cm (artery '{artery}'): a vessel wall must be stiff"
    )]
    WallStiffness {
        /// k1, dyn/cm².
        k1: f64,
        /// k2, 1/cm.
        k2: f64,
        /// k3, dyn/cm².
        k3: f64,
        /// The smallest Eh/r0 over the tree's radii, dyn/cm².
        stiffness: f64,
        /// The radius where it is smallest, cm.
        r0: f64,
        /// The artery with that radius.
        artery: String,
    },
    /// The wall law is so stiff somewhere that no artery could be that stiff, and the
    /// CFL time step would shrink without bound (`k1 = 1e308` never finished).
    #[error(
        "wall law k1 = {k1}, k2 = {k2}, k3 = {k3} gives a wave speed of {c0_m_s:.4e} m/s at r0 = {r0} cm (artery '{artery}'), more than {MAX_WAVE_SPEED_M_S} m/s (the prior's stiffest wall gives 19 m/s)"
    )]
    WaveSpeed {
        /// k1, dyn/cm².
        k1: f64,
        /// k2, 1/cm.
        k2: f64,
        /// k3, dyn/cm².
        k3: f64,
        /// The largest c0 = sqrt(2/3 · Eh/r0 / ρ) over the tree's radii, m/s.
        c0_m_s: f64,
        /// The radius where it is largest, cm.
        r0: f64,
        /// The artery with that radius.
        artery: String,
    },
}

/// Blood density, g/cm³.
pub const BLOOD_DENSITY_G_CM3: f64 = 1.06;

/// Highest wave speed c0 a parameter set may give anywhere in the tree, m/s: five times
/// the prior's stiffest wall (k1 + k3 at its maxima, 19 m/s) and above any measured
/// arterial pulse wave velocity; beyond it the explicit solver's step would shrink
/// in proportion with nothing physiological to show for it.
pub const MAX_WAVE_SPEED_M_S: f64 = 100.0;

impl Theta {
    /// Parameter names in prior order.
    pub const NAMES: [&'static str; 7] = crate::schema::THETA_NAMES;

    /// The parameters in prior order.
    pub fn to_array(&self) -> [f64; 7] {
        [
            self.hr,
            self.k1,
            self.k2,
            self.k3,
            self.lv_ees,
            self.r2_scale,
            self.c_scale,
        ]
    }

    /// Checks that the parameters describe a physical circulation on `tree`: all finite,
    /// heart rate, LV elastance and both scale factors positive, and the wall law's
    /// Eh/r0 positive at every artery's radius.
    pub fn check_physical(&self, tree: &ArterialTree) -> Result<(), ThetaError> {
        for (name, value) in Self::NAMES.into_iter().zip(self.to_array()) {
            if !value.is_finite() {
                return Err(ThetaError::NotFinite { name, value });
            }
        }
        for (name, value, what) in [
            ("hr", self.hr, "heart rate, bpm"),
            ("lv_ees", self.lv_ees, "LV end-systolic elastance, mmHg/mL"),
            (
                "r2_scale",
                self.r2_scale,
                "factor on every terminal resistance R2",
            ),
            (
                "c_scale",
                self.c_scale,
                "factor on every terminal compliance C",
            ),
        ] {
            if value <= 0.0 {
                return Err(ThetaError::NotPositive { name, value, what });
            }
        }
        let stiffness = |r0: f64| self.k1 * (self.k2 * r0).exp() + self.k3;
        if let Some(a) = tree
            .arteries()
            .iter()
            .min_by(|a, b| stiffness(a.radius).total_cmp(&stiffness(b.radius)))
            && stiffness(a.radius) <= 0.0
        {
            return Err(ThetaError::WallStiffness {
                k1: self.k1,
                k2: self.k2,
                k3: self.k3,
                stiffness: stiffness(a.radius),
                r0: a.radius,
                artery: a.name.clone(),
            });
        }
        // The tube law's c0² = (2/3)(Eh/r0)/ρ, largest where the wall is stiffest.
        let c0_m_s = |r0: f64| (2.0 / 3.0 * stiffness(r0) / BLOOD_DENSITY_G_CM3).sqrt() / 100.0;
        if let Some(a) = tree
            .arteries()
            .iter()
            .max_by(|a, b| stiffness(a.radius).total_cmp(&stiffness(b.radius)))
            && (c0_m_s(a.radius).is_nan() || c0_m_s(a.radius) > MAX_WAVE_SPEED_M_S)
        {
            return Err(ThetaError::WaveSpeed {
                k1: self.k1,
                k2: self.k2,
                k3: self.k3,
                c0_m_s: c0_m_s(a.radius),
                r0: a.radius,
                artery: a.name.clone(),
            });
        }
        Ok(())
    }

    /// From a prior-ordered slice.
    pub fn from_slice(v: &[f64]) -> Result<Self> {
        match v {
            &[hr, k1, k2, k3, lv_ees, r2_scale, c_scale] => Ok(Self {
                hr,
                k1,
                k2,
                k3,
                lv_ees,
                r2_scale,
                c_scale,
            }),
            _ => bail!(
                "expected 7 parameters (hr, k1, k2, k3, lv_ees, r2_scale, c_scale), got {}",
                v.len()
            ),
        }
    }

    /// `docs/design.md`'s `--baseline`: hr 75, Olufsen's wall law, the heart set's nominal LV
    /// Ees, both scales 1.
    pub fn baseline() -> Self {
        let p = CirculationParams::baseline();
        Self {
            hr: 75.0,
            k1: WallLaw::OLUFSEN.k1,
            k2: WallLaw::OLUFSEN.k2,
            k3: WallLaw::OLUFSEN.k3,
            lv_ees: p.lvf.e_es / MMHG,
            r2_scale: 1.0,
            c_scale: 1.0,
        }
    }
}

/// What the loop looks like at one instant (boundary units).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Observation {
    /// Simulated time, s.
    pub t: f64,
    /// APW: right radial midpoint pressure, mmHg.
    pub apw: f64,
    /// PPG: blood volume in the right ulnar (II) terminal Windkessel, C·Pc, mL.
    pub ppg: f64,
    /// Velocity BCG (head–foot, lateral, dorso-ventral), cm/s.
    pub bcg: [f64; 3],
    /// Aortic-root (inlet) pressure, mmHg.
    pub p_root: f64,
    /// Aortic-valve flow, mL/s.
    pub q_av: f64,
    /// LV volume, mL.
    pub v_lv: f64,
    /// RV volume, mL.
    pub v_rv: f64,
    /// LV pressure, mmHg.
    pub p_lv: f64,
    /// RA pressure, mmHg.
    pub p_ra: f64,
    /// PA pressure, mmHg.
    pub p_pa: f64,
    /// Pulmonary venous pressure, mmHg.
    pub p_pu: f64,
    /// Pressure at the aortic bifurcation (distal end of [`AORTIC_BIFURCATION_VESSEL`]),
    /// mmHg.
    pub p_bif: f64,
}

/// The aortic path from the root to the bifurcation: its length and the time a wave
/// travelling at the wall law's c0 (the speed at the reference area, P = P0) takes along
/// it, the reference an aortic pulse wave velocity is compared with.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct AorticPath {
    /// Centre-line length, cm.
    pub length_cm: f64,
    /// ∫ dx / c0 along the path, s.
    pub c0_transit_s: f64,
}

/// The coupled model, ready to step.
pub struct ClosedLoop {
    net: Network,
    preset: Preset,
    upper: Vec<usize>,
    lower: Vec<usize>,
    apw_vessel: usize,
    ppg_wk: usize,
    bif_vessel: usize,
    aortic_path: AorticPath,
    // Per vessel: (midpoint x, lever G_j − G_up(j)).
    levers: Vec<(f64, [f64; 3])>,
    heart_levers: HeartLevers,
    bcg_scale: f64,
    rr: f64,
    /// The blood volume of the initial state, cm³ (see [`Self::restore_blood_volume`]).
    v_blood: f64,
}

#[derive(Debug, Clone, Copy)]
struct HeartLevers {
    mitral: [f64; 3],
    tricuspid: [f64; 3],
    pulmonary_valve: [f64; 3],
    pulmonary: [f64; 3],
    pulmonary_veins: [f64; 3],
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

impl ClosedLoop {
    /// Builds the loop for `theta` with the bundled anatomy and heart parameters.
    pub fn new(theta: &Theta, preset: &Preset) -> Result<Self> {
        let tree = ArterialTree::bundled()?;
        theta.check_physical(&tree)?;
        let geometry = Geometry::bundled(&tree)?;
        let heart_params = CirculationParams::baseline()
            .with_hr(theta.hr)
            .with_lv_ees_mmhg_per_ml(theta.lv_ees);
        let p_fill = heart_params.initial.mean_filling_pressure;
        let heart_params_copy = heart_params.clone();
        let heart = Circulation0d::new_coupled(heart_params).context("0D circulation")?;
        let (p_sup, p_inf) = heart.venous_outlet_pressures();
        let blood = Blood {
            rho: BLOOD_DENSITY_G_CM3,
            mu: BLOOD_DENSITY_G_CM3 * NU_CM2_S,
        };
        let settings = NetworkSettings {
            wall: WallLaw {
                k1: theta.k1,
                k2: theta.k2,
                k3: theta.k3,
            },
            blood,
            delta: boundary_layer_cm(theta.hr),
            r2_scale: theta.r2_scale,
            c_scale: theta.c_scale,
            p0: REFERENCE_PRESSURE_DYN_CM2,
            p_venous: 0.5 * (p_sup + p_inf),
        };
        let spec = tree.network(&settings);
        let mut net =
            Network::with_grid(&spec, preset.grid(), Box::new(heart)).context("1D network")?;
        // The whole circulation starts at rest at the mean circulatory filling pressure,
        // so the stressed blood volume is the one the 0D parameters define; the heart
        // then pumps it into the arteries.
        net.set_uniform_pressure(p_fill)?;
        let (mut upper, mut lower) = (Vec::new(), Vec::new());
        for (k, w) in net.windkessels.iter().enumerate() {
            let a = &tree.arteries()[w.vessel];
            match a.region {
                BodyRegion::Upper => upper.push(k),
                _ => lower.push(k),
            }
        }
        let apw_vessel = net.vessel_index(APW_VESSEL).context("APW vessel missing")?;
        let ppg_vessel = net
            .vessel_index(PPG_TERMINAL)
            .context("PPG terminal missing")?;
        let ppg_wk = net
            .windkessels
            .iter()
            .position(|w| w.vessel == ppg_vessel)
            .context("PPG terminal has no Windkessel")?;
        let bif_vessel = net
            .vessel_index(AORTIC_BIFURCATION_VESSEL)
            .context("aortic bifurcation vessel missing")?;
        let aortic_path = aortic_path(&tree, &net, AORTIC_BIFURCATION_VESSEL)?;
        let lv = geometry.compartment("lv").context("lv")?;
        let levers = tree
            .arteries()
            .iter()
            .map(|a| {
                let g = geometry.vessel(a.index).map_or([0.0; 3], |v| v.centre);
                let up = match a.parent {
                    Some(p) => geometry.vessel(p).map_or([0.0; 3], |v| v.centre),
                    None => lv,
                };
                (0.5 * a.length, sub(g, up))
            })
            .collect();
        let c = |k: &str| geometry.compartment(k).unwrap_or([0.0; 3]);
        let heart_levers = HeartLevers {
            mitral: sub(c("lv"), c("la")),
            tricuspid: sub(c("rv"), c("ra")),
            pulmonary_valve: sub(c("pa"), c("rv")),
            pulmonary: sub(c("pv"), c("pa")),
            pulmonary_veins: sub(c("la"), c("pv")),
        };
        let mut s = Self {
            net,
            preset: *preset,
            upper,
            lower,
            apw_vessel,
            ppg_wk,
            bif_vessel,
            aortic_path,
            levers,
            heart_levers,
            bcg_scale: -blood.rho / BODY_MASS_G,
            rr: 60.0 / theta.hr,
            v_blood: 0.0,
        };
        s.exchange_pressures();
        s.warm_start(&heart_params_copy)?;
        s.v_blood = s.total_volume()?;
        Ok(s)
    }

    /// The good initial state (every preset uses it, so presets differ only in their
    /// numerics): the blood volume is that of the whole circulation at rest at the mean
    /// filling pressure; it is distributed as in the periodic state of the same 0D loop
    /// closed by a lumped equivalent of the tree (its parallel terminal resistances to
    /// the upper and lower body, its inlet impedance, and the tree's own nonlinear
    /// pressure–volume relation at rest, tabulated from every node's tube law). The
    /// lumped loop's slow volume-redistribution mode is extrapolated away
    /// ([`Circulation0d::run_to_periodic_steady_state_extrapolated`]). The tree starts at
    /// rest at that loop's arterial pressure (never above its lowest tube-law ceiling);
    /// the venous nodes absorb the (small) volume difference in proportion to their
    /// compliance. This removes most of the slow venous/pulmonary redistribution the 1D
    /// loop would otherwise simulate.
    fn warm_start(&mut self, heart_params: &CirculationParams) -> Result<()> {
        use crate::circulation::lumped::PressureVolumeCurve;
        use crate::circulation::params::LumpedArteriesParams;
        use StateIndex as S;
        let v_target = self.total_volume()?;
        let g = |ks: &[usize]| {
            ks.iter()
                .map(|&k| {
                    let w = &self.net.windkessels[k];
                    1.0 / (w.r1 + w.r2)
                })
                .sum::<f64>()
        };
        let (g_sup, g_inf) = (g(&self.upper), g(&self.lower));
        // The tree's own (nonlinear) pressure–volume relation at rest: soft walls near
        // their tube law's ceiling hold far more blood than the compliance at the filling
        // pressure says, and no pressure above the lowest ceiling exists in the tree.
        let ceiling = self
            .net
            .vessels
            .iter()
            .flat_map(|v| (0..v.nodes()).map(move |i| v.pressure_ceiling(i)))
            .fold(f64::INFINITY, f64::min);
        let p_max = (WARM_CEILING_FRACTION * ceiling).min(WARM_P_MAX_MMHG * MMHG);
        let c_wk: f64 = self.net.windkessels.iter().map(|w| w.c).sum();
        let tree_volume = |p: f64| -> f64 {
            self.net
                .vessels
                .iter()
                .map(|v| {
                    let n = v.nodes();
                    (0..n)
                        .map(|i| {
                            let end = if i == 0 || i == n - 1 { 0.5 } else { 1.0 };
                            let a = v.area_at_pressure(i, p).unwrap_or(f64::INFINITY);
                            end * v.dx * a
                        })
                        .sum::<f64>()
                })
                .sum::<f64>()
                + c_wk * p
        };
        let v_rest = tree_volume(0.0);
        let curve = PressureVolumeCurve::tabulate(p_max, |p| tree_volume(p) - v_rest)
            .context("the tree's pressure-volume relation is not increasing")?;
        let c_tree = curve.volume(p_max) / p_max;
        let inlet = &self.net.vessels[self.net.inlet_vessel];
        let a0 = inlet.a0(0);
        let zc = inlet.rho() * inlet.wave_speed(0, a0) / a0;
        let mut lp = heart_params.clone();
        lp.lumped = LumpedArteriesParams {
            zc,
            c: c_tree,
            r_superior: 1.0 / g_sup,
            r_inferior: 1.0 / g_inf,
            curve: Some(curve),
        };
        let mut lumped = Circulation0d::new(lp).context("lumped pre-run")?;
        lumped
            .run_to_periodic_steady_state_extrapolated(WARM_DT, WARM_MAX_CYCLES, WARM_TOL)
            .context("lumped pre-run")?;
        let mut y = *lumped.state();
        // Inside the tube laws whatever the pre-run did (the venous nodes take the rest).
        let p_art = curve.pressure(y[S::V_ART]).clamp(0.0, p_max);
        y[S::V_ART] = 0.0;
        y[S::AV_INT] = 0.0;
        self.net.set_uniform_pressure(p_art)?;
        let heart = self
            .net
            .inlet_mut::<Circulation0d>()
            .context("the inlet is not the 0D circulation")?;
        heart.set_state(y);
        self.exchange_pressures();
        // The venous nodes take whatever the tree's start volume leaves over.
        let dv = v_target - self.total_volume()?;
        self.add_venous_volume(dv)
    }

    /// Puts back into the venous nodes (in proportion to their compliance) whatever blood
    /// the 1D discretisation has lost since the start, and returns that volume, cm³. The
    /// two-step Lax–Wendroff update conserves volume in the interior, but the end nodes
    /// set by characteristics at the inlet, junctions and Windkessels are not
    /// flux-matched: measured over 100 cycles (quick), the baseline loses 0.036 mL per
    /// cycle and seed 0:2 0.53 mL per cycle, a secular drift that keeps a long run from
    /// ever becoming periodic. The periodic approach calls this once per cycle.
    pub fn restore_blood_volume(&mut self) -> Result<f64> {
        let dv = self.v_blood - self.total_volume()?;
        self.add_venous_volume(dv)?;
        Ok(dv)
    }

    fn add_venous_volume(&mut self, dv: f64) -> Result<()> {
        use StateIndex as S;
        let heart = self
            .net
            .inlet_mut::<Circulation0d>()
            .context("the inlet is not the 0D circulation")?;
        let p = heart.params().clone();
        let c_ven: f64 = p
            .superior
            .stages
            .iter()
            .chain(p.inferior.stages.iter())
            .map(|st| st.c)
            .sum();
        let mut y = *heart.state();
        for (k, st) in p.superior.stages.iter().enumerate() {
            y[S::SUP_V + k] += dv * st.c / c_ven;
        }
        for (k, st) in p.inferior.stages.iter().enumerate() {
            y[S::INF_V + k] += dv * st.c / c_ven;
        }
        heart.set_state(y);
        self.exchange_pressures();
        Ok(())
    }

    /// Takes over the state of `other`, the same θ on another grid (a coarse start):
    /// every vessel resampled ([`Vessel::resample_from`](crate::sim::vessel::Vessel::resample_from)),
    /// the Windkessels, the 0D heart and the clock copied. The grids hold slightly
    /// different volumes for the same pressures, so the venous nodes take the difference
    /// (in proportion to their compliance) and this model's total blood volume is kept.
    pub fn adopt_state(&mut self, other: &ClosedLoop) -> Result<()> {
        let v_target = self.total_volume()?;
        for (v, o) in self.net.vessels.iter_mut().zip(&other.net.vessels) {
            v.resample_from(o)?;
        }
        for (w, o) in self.net.windkessels.iter_mut().zip(&other.net.windkessels) {
            w.pc = o.pc;
            w.q_in = o.q_in;
            w.p_out = o.p_out;
        }
        let heart = other.heart()?.clone();
        *self
            .net
            .inlet_mut::<Circulation0d>()
            .context("the inlet is not the 0D circulation")? = heart;
        self.net.time = other.net.time;
        let dv = v_target - self.total_volume()?;
        self.add_venous_volume(dv)
    }

    /// The aortic path of the pulse wave velocity.
    pub fn aortic_path(&self) -> AorticPath {
        self.aortic_path
    }

    /// RR interval, s.
    pub fn rr(&self) -> f64 {
        self.rr
    }

    /// Simulated time, s.
    pub fn time(&self) -> f64 {
        self.net.time
    }

    /// Grid nodes of the 1D tree.
    pub fn nodes(&self) -> usize {
        self.net.node_count()
    }

    /// 1D steps taken.
    pub fn steps(&self) -> u64 {
        self.net.steps
    }

    fn heart(&self) -> Result<&Circulation0d> {
        self.net
            .inlet_ref::<Circulation0d>()
            .context("the inlet is not the 0D circulation")
    }

    fn exchange_pressures(&mut self) {
        let Some(h) = self.net.inlet_ref::<Circulation0d>() else {
            return;
        };
        let (p_sup, p_inf) = h.venous_outlet_pressures();
        for &k in &self.upper {
            self.net.windkessels[k].p_out = p_sup;
        }
        for &k in &self.lower {
            self.net.windkessels[k].p_out = p_inf;
        }
    }

    /// One coupled step; returns dt.
    pub fn step(&mut self) -> Result<f64> {
        let q_sup: f64 = self
            .upper
            .iter()
            .map(|&k| self.net.windkessels[k].q_out())
            .sum();
        let q_inf: f64 = self
            .lower
            .iter()
            .map(|&k| self.net.windkessels[k].q_out())
            .sum();
        self.net
            .inlet_mut::<Circulation0d>()
            .context("the inlet is not the 0D circulation")?
            .set_terminal_outflows(q_sup, q_inf);
        let dt = self.net.step(self.preset.time_step)?;
        self.exchange_pressures();
        Ok(dt)
    }

    /// The periodicity probes now, cheaply: (t, [APW in mmHg, LV volume in mL, PPG in
    /// mL]).
    pub fn probe(&self) -> Result<(f64, [f64; 3])> {
        let v = &self.net.vessels[self.apw_vessel];
        let (p, _, _) = v.sample_at(self.levers[self.apw_vessel].0);
        let y = self.heart()?.state();
        let w = &self.net.windkessels[self.ppg_wk];
        Ok((self.net.time, [p / MMHG, y[StateIndex::V_LV], w.c * w.pc]))
    }

    /// The observables now.
    pub fn observe(&self) -> Result<Observation> {
        let h = self.heart()?;
        let p: Pressures = h.pressures().context("0D pressures")?;
        let y = h.state();
        let mut bcg = [0.0f64; 3];
        for (v, (x_mid, lever)) in self.net.vessels.iter().zip(&self.levers) {
            let (_, q, _) = v.sample_at(*x_mid);
            for d in 0..3 {
                bcg[d] += q * lever[d];
            }
        }
        let pul = &h.params().pulmonary;
        let q_pa_pu = (p.p_pa - p.p_pu) / pul.r_pul;
        let q_pu_la = (p.p_pu - p.p_la) / pul.r_pu_la;
        let hl = &self.heart_levers;
        for (q, lever) in [
            (y[StateIndex::Q_MT], hl.mitral),
            (y[StateIndex::Q_TC], hl.tricuspid),
            (y[StateIndex::Q_PV], hl.pulmonary_valve),
            (q_pa_pu, hl.pulmonary),
            (q_pu_la, hl.pulmonary_veins),
        ] {
            for d in 0..3 {
                bcg[d] += q * lever[d];
            }
        }
        let w = &self.net.windkessels[self.ppg_wk];
        let (p_apw, _, _) = {
            let v = &self.net.vessels[self.apw_vessel];
            v.sample_at(self.levers[self.apw_vessel].0)
        };
        let bif = &self.net.vessels[self.bif_vessel];
        let p_bif = bif.pressure(bif.nodes() - 1, bif.area()[bif.nodes() - 1]);
        Ok(Observation {
            t: self.net.time,
            apw: p_apw / MMHG,
            ppg: w.c * w.pc, // C·Pc: cm⁵/dyn × dyn/cm² = mL
            // Body frame: x left, y anterior, z cranial → (head–foot, lateral, dorso-ventral).
            bcg: [
                self.bcg_scale * bcg[2],
                self.bcg_scale * bcg[0],
                self.bcg_scale * bcg[1],
            ],
            p_root: p.p_root / MMHG,
            q_av: y[StateIndex::Q_AV],
            v_lv: y[StateIndex::V_LV],
            v_rv: y[StateIndex::V_RV],
            p_lv: p.p_lv / MMHG,
            p_ra: p.p_ra / MMHG,
            p_pa: p.p_pa / MMHG,
            p_pu: p.p_pu / MMHG,
            p_bif: p_bif / MMHG,
        })
    }

    /// The volumes the slow mode moves, mL: the 0D compartments ([`StateIndex::VOLUMES`]
    /// order). (The terminal Windkessels and the 1D tree move with it too; adding the
    /// Windkessels' C·Pc without the tree's volume made the jumps no better.)
    pub fn slow_volumes(&self) -> Result<[f64; 15]> {
        Ok(self.heart()?.volumes())
    }

    /// Moves blood between the 0D compartments by an extrapolation jump `c`
    /// ([`Self::slow_volumes`] order; the total blood volume is unchanged, see
    /// [`Circulation0d::apply_volume_jump`]); returns the fraction applied (0 = none).
    pub fn apply_volume_jump(&mut self, c: &[f64]) -> Result<f64> {
        let f = self
            .net
            .inlet_mut::<Circulation0d>()
            .context("the inlet is not the 0D circulation")?
            .apply_volume_jump(c);
        self.exchange_pressures();
        Ok(f)
    }

    /// Where the arterial compliance sits at a uniform pressure `p_mmhg`, mL/mmHg: the
    /// 1D tree's own (Σ dx·dA/dP over the grid, the tube law's local compliance) and the
    /// terminal Windkessels' (Σ C). `None` when `p_mmhg` is outside some node's law.
    pub fn compliance_split(&self, p_mmhg: f64) -> Option<(f64, f64)> {
        let p = p_mmhg * MMHG;
        let mut tree = 0.0;
        for v in &self.net.vessels {
            let n = v.nodes();
            for i in 0..n {
                let a = v.area_at_pressure(i, p)?;
                let end = if i == 0 || i == n - 1 { 0.5 } else { 1.0 };
                tree += end * v.dx / v.dp_da(i, a);
            }
        }
        let terminal: f64 = self.net.windkessels.iter().map(|w| w.c).sum();
        Some((tree * MMHG, terminal * MMHG))
    }

    /// Total blood volume, mL: 0D compartments, 1D vessels, Windkessel compliances.
    pub fn total_volume(&self) -> Result<f64> {
        let zero_d = self.heart()?.total_volume();
        let one_d: f64 = self
            .net
            .vessels
            .iter()
            .map(|v| {
                let a = v.area();
                let n = a.len();
                // Trapezoid over the grid.
                v.dx * (a.iter().sum::<f64>() - 0.5 * (a[0] + a[n - 1]))
            })
            .sum();
        let wk: f64 = self.net.windkessels.iter().map(|w| w.c * w.pc).sum();
        Ok(zero_d + one_d + wk)
    }
}

/// The path from the aortic root to the distal end of the vessel `last` (walking its
/// parents), with its c0 transit time on `net`'s grid (trapezoid over the nodes).
fn aortic_path(tree: &ArterialTree, net: &Network, last: &str) -> Result<AorticPath> {
    let mut at = tree.by_name(last).context("aortic path end missing")?;
    let (mut length_cm, mut c0_transit_s) = (0.0, 0.0);
    loop {
        let k = net
            .vessel_index(&at.name)
            .with_context(|| format!("vessel '{}' missing from the network", at.name))?;
        let v = &net.vessels[k];
        let n = v.nodes();
        let slowness: f64 = (0..n)
            .map(|i| {
                let end = if i == 0 || i == n - 1 { 0.5 } else { 1.0 };
                end / v.wave_speed(i, v.a0(i))
            })
            .sum();
        length_cm += at.length;
        c0_transit_s += slowness * v.dx;
        match at.parent {
            Some(p) => at = &tree.arteries()[p - 1],
            None => break,
        }
    }
    Ok(AorticPath {
        length_cm,
        c0_transit_s,
    })
}

/// Step of the lumped pre-run, s (RK4; the 0D loop alone is smooth at this step: 1e-3
/// and 2e-4 s give the same 1D cycles to convergence and biomarkers within 0.1 %).
const WARM_DT: f64 = 1e-3;
/// The lumped pre-run's pressure–volume table ends at this fraction of the lowest tube-law
/// ceiling in the tree …
const WARM_CEILING_FRACTION: f64 = 0.99;
/// … or at this pressure, mmHg, whichever is lower.
const WARM_P_MAX_MMHG: f64 = 400.0;
/// Cycle cap of the lumped pre-run.
const WARM_MAX_CYCLES: u64 = 400;
/// Relative cycle-to-cycle change at which the lumped pre-run stops (tighter does not
/// shorten the 1D run: what remains there is the lumped-vs-1D difference).
const WARM_TOL: f64 = 1e-3;

/// Kinematic viscosity used by the simulator, cm²/s. The paper prints 4.43 cm²/s, about
/// 100× blood's; we take 0.0443 cm²/s (4.43 mm²/s), see `simulator/data/network55/README.md`.
pub const NU_CM2_S: f64 = 0.0443;

/// Olufsen's boundary layer δ = √(νT/2π), cm, at the heart period.
pub fn boundary_layer_cm(hr: f64) -> f64 {
    (NU_CM2_S * (60.0 / hr) / (2.0 * std::f64::consts::PI)).sqrt()
}
