//! One arterial segment: its geometry, state (A, Q) on a uniform grid and the scratch
//! arrays of its update, built once from a [`VesselSpec`]; the concerns around it each
//! have a file:
//! - [`tube_law`]: the pressure–area relation, friction, per-node constants and point
//!   functions;
//! - [`lax_wendroff`]: the two-step (Richtmyer) update of the interior nodes;
//! - [`characteristics`]: what boundaries and junctions read at the vessel ends.
//!
//! Conservative form: U = (A, Q), F = (Q, Q²/A + B(A, x)), S = (0, S_Q) with
//! B = (1/ρ)∫A ∂P/∂A dA (the constant of integration dropped) and
//! S_Q = friction + ∂B/∂x|_A − (A/ρ) ∂P/∂x|_A, the last two being the taper terms that
//! keep a tapered vessel at rest in equilibrium (they vanish for a uniform vessel).
//!
//! All quantities are CGS: cm, g, s, dyn/cm², cm³/s.

mod characteristics;
mod lax_wendroff;
mod tube_law;

pub(crate) use characteristics::EndEval;
pub use tube_law::{Blood, Friction, TubeLaw, WallThickness};

use super::error::{SimError, SimResult};
use tube_law::{LawKind, NodeConstants};

/// Everything needed to build one vessel (CGS).
#[derive(Clone, Debug, PartialEq)]
pub struct VesselSpec {
    /// Name, used in errors and output file names.
    pub label: String,
    /// Length L, cm.
    pub length: f64,
    /// Inlet (proximal) reference radius Ru, cm.
    pub r_prox: f64,
    /// Outlet (distal) reference radius Rd, cm; the taper is r0(x) = Ru·exp(ln(Rd/Ru)·x/L).
    pub r_dist: f64,
    /// Young's modulus E, dyn/cm² (benchmark law only).
    pub young: f64,
    /// Wall thickness (benchmark law only).
    pub h0: WallThickness,
    /// Reference pressure: Pext (benchmark law) or P0 (Olufsen law), dyn/cm².
    pub p_ref: f64,
    /// Velocity-profile exponent γ (friction `Profile`).
    pub gamma_profile: f64,
}

/// One vessel: geometry, precomputed per-node constants, state and scratch arrays
/// (structure of arrays; nothing is allocated after construction).
#[derive(Debug, Clone)]
pub struct Vessel {
    /// Name from the network file.
    pub label: String,
    /// Length, cm.
    pub length: f64,
    /// Grid spacing, cm.
    pub dx: f64,
    law: LawKind,
    tapered: bool,
    p_ref: f64,
    rho: f64,
    kappa0: f64,
    kappa1: f64,
    // State at the nodes.
    pub(crate) a: Vec<f64>,
    pub(crate) q: Vec<f64>,
    // Per-node constants.
    a0: Vec<f64>,
    sqrt_a0: Vec<f64>,
    c0: Vec<f64>,
    stiffness: Vec<f64>,
    flux_k: Vec<f64>,
    cw: Vec<f64>,
    src_a: Vec<f64>,
    src_x: Vec<f64>,
    // Per-half-node constants (n − 1).
    flux_k_h: Vec<f64>,
    src_a_h: Vec<f64>,
    src_x_h: Vec<f64>,
    // Scratch: fluxes and sources at nodes, and at half nodes.
    fq: Vec<f64>,
    sq: Vec<f64>,
    qh: Vec<f64>,
    fqh: Vec<f64>,
    sqh: Vec<f64>,
    /// New end states computed by boundaries/junctions, applied after the interior.
    pub(crate) new_left: (f64, f64),
    pub(crate) new_right: (f64, f64),
}

impl Vessel {
    /// Builds a vessel on a uniform grid with spacing at most `dx_target` (cm, at least
    /// 4 cells), at rest (A = A0, Q = 0).
    pub fn new(
        spec: &VesselSpec,
        law: TubeLaw,
        friction: Friction,
        blood: Blood,
        dx_target: f64,
    ) -> SimResult<Self> {
        let bad = |message: String| SimError::VesselConfig {
            path: Default::default(),
            vessel: spec.label.clone(),
            message,
        };
        let positive = |name: &str, v: f64| -> SimResult<()> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(bad(format!("{name} must be positive and finite, got {v}")))
            }
        };
        positive("L", spec.length)?;
        positive("proximal radius", spec.r_prox)?;
        positive("distal radius", spec.r_dist)?;
        if !(dx_target.is_finite() && dx_target > 0.0) {
            return Err(SimError::Options(format!(
                "dx must be positive, got {dx_target}"
            )));
        }
        if !spec.p_ref.is_finite() {
            return Err(bad("reference pressure must be finite".into()));
        }
        let kind = match law {
            TubeLaw::Benchmark => {
                positive("E", spec.young)?;
                if let WallThickness::Given(h) = spec.h0 {
                    positive("h0", h)?;
                }
                LawKind::Benchmark
            }
            TubeLaw::Olufsen { k1, k2, k3 } => {
                if !(k1.is_finite() && k2.is_finite() && k3.is_finite()) {
                    return Err(SimError::Network("k1, k2, k3 must be finite".into()));
                }
                LawKind::Olufsen
            }
        };
        let (kappa0, kappa1) = match friction {
            Friction::Profile => {
                if !(spec.gamma_profile.is_finite() && spec.gamma_profile > -2.0) {
                    return Err(bad(format!(
                        "gamma_profile must be > -2, got {}",
                        spec.gamma_profile
                    )));
                }
                (
                    2.0 * (spec.gamma_profile + 2.0) * std::f64::consts::PI * blood.mu / blood.rho,
                    0.0,
                )
            }
            Friction::BoundaryLayer { delta } => {
                if !(delta.is_finite() && delta > 0.0) {
                    return Err(SimError::Network(format!(
                        "boundary-layer thickness must be positive, got {delta}"
                    )));
                }
                // 2πνr/δ with r = √(A/π): (2√π ν/δ)·√A.
                (0.0, 2.0 * std::f64::consts::PI.sqrt() * blood.nu() / delta)
            }
        };
        let cells = ((spec.length / dx_target - 1e-9).ceil() as usize).max(4);
        let n = cells + 1;
        let dx = spec.length / cells as f64;
        let log_taper = (spec.r_dist / spec.r_prox).ln();
        let tapered = log_taper.abs() > 1e-12;

        let consts_at =
            |x: f64| NodeConstants::at(spec, law, kind, blood.rho, log_taper, x).map_err(&bad);

        let mut v = Vessel {
            label: spec.label.clone(),
            length: spec.length,
            dx,
            law: kind,
            tapered,
            p_ref: spec.p_ref,
            rho: blood.rho,
            kappa0,
            kappa1,
            a: vec![0.0; n],
            q: vec![0.0; n],
            a0: Vec::with_capacity(n),
            sqrt_a0: Vec::with_capacity(n),
            c0: Vec::with_capacity(n),
            stiffness: Vec::with_capacity(n),
            flux_k: Vec::with_capacity(n),
            cw: Vec::with_capacity(n),
            src_a: Vec::new(),
            src_x: Vec::new(),
            flux_k_h: Vec::with_capacity(n - 1),
            src_a_h: Vec::new(),
            src_x_h: Vec::new(),
            fq: vec![0.0; n],
            sq: vec![0.0; n],
            qh: vec![0.0; n - 1],
            fqh: vec![0.0; n - 1],
            sqh: vec![0.0; n - 1],
            new_left: (0.0, 0.0),
            new_right: (0.0, 0.0),
        };
        for i in 0..n {
            let c = consts_at(i as f64 * dx)?;
            v.a0.push(c.a0);
            v.sqrt_a0.push(c.a0.sqrt());
            v.stiffness.push(c.stiffness);
            v.flux_k.push(c.flux_k);
            v.cw.push(c.cw);
            if tapered {
                v.src_a.push(c.src_a);
                v.src_x.push(c.src_x);
            }
        }
        for i in 0..n - 1 {
            let c = consts_at((i as f64 + 0.5) * dx)?;
            v.flux_k_h.push(c.flux_k);
            if tapered {
                v.src_a_h.push(c.src_a);
                v.src_x_h.push(c.src_x);
            }
        }
        v.a.copy_from_slice(&v.a0);
        v.c0 = (0..n).map(|i| v.wave_speed(i, v.a0[i])).collect();
        Ok(v)
    }

    /// Number of grid nodes.
    pub fn nodes(&self) -> usize {
        self.a.len()
    }

    /// Cross-sectional areas at the nodes, cm².
    pub fn area(&self) -> &[f64] {
        &self.a
    }

    /// Flows at the nodes, cm³/s.
    pub fn flow(&self) -> &[f64] {
        &self.q
    }

    /// Reference area A0 at node `i`, cm².
    pub fn a0(&self, i: usize) -> f64 {
        self.a0[i]
    }

    /// Whether the reference radius varies along the vessel.
    pub fn is_tapered(&self) -> bool {
        self.tapered
    }

    /// Sets the whole vessel to a uniform pressure `p` (dyn/cm²) and flow `q` (cm³/s).
    pub fn set_uniform(&mut self, p: f64, q: f64) -> SimResult<()> {
        for i in 0..self.nodes() {
            self.a[i] = self.area_at_pressure(i, p).ok_or_else(|| {
                SimError::Network(format!(
                    "initial pressure {p:.4e} dyn/cm^2 is outside the tube law of vessel '{}'",
                    self.label
                ))
            })?;
            self.q[i] = q;
        }
        Ok(())
    }

    /// Takes over the state of the same vessel on another grid (e.g. a coarser dx):
    /// pressure and flow interpolated linearly in x, the area from this grid's tube law
    /// at that pressure, so tapering is exact.
    pub fn resample_from(&mut self, other: &Vessel) -> SimResult<()> {
        let m = other.nodes();
        if self.label != other.label || (self.length - other.length).abs() > 1e-9 * self.length {
            return Err(SimError::Network(format!(
                "cannot resample vessel '{}' from '{}' (different vessels)",
                self.label, other.label
            )));
        }
        for i in 0..self.nodes() {
            let x = (i as f64 * self.dx).min(other.length);
            let f = (x / other.dx).min((m - 1) as f64);
            let j = (f.floor() as usize).min(m - 2);
            let w = f - j as f64;
            let p = (1.0 - w) * other.pressure(j, other.a[j])
                + w * other.pressure(j + 1, other.a[j + 1]);
            let q = (1.0 - w) * other.q[j] + w * other.q[j + 1];
            self.a[i] = self.area_at_pressure(i, p).ok_or_else(|| {
                SimError::Network(format!(
                    "resampled pressure {p:.4e} dyn/cm^2 is outside the tube law of vessel '{}'",
                    self.label
                ))
            })?;
            self.q[i] = q;
        }
        Ok(())
    }

    /// Blood density, g/cm³.
    pub fn rho(&self) -> f64 {
        self.rho
    }

    /// Locates the first bad node after a failed probe, as a typed error.
    pub(crate) fn diagnose(&self, time: f64, umax_limit: f64) -> Option<SimError> {
        for i in 0..self.nodes() {
            let (a, q) = (self.a[i], self.q[i]);
            if !a.is_finite() || !q.is_finite() {
                return Some(SimError::NonFinite {
                    vessel: self.label.clone(),
                    node: i,
                    time,
                });
            }
            if a <= 0.0 {
                return Some(SimError::NonPositiveArea {
                    vessel: self.label.clone(),
                    node: i,
                    time,
                    area: a,
                });
            }
            let u = q / a;
            if u.abs() > umax_limit {
                return Some(SimError::Exploding {
                    vessel: self.label.clone(),
                    node: i,
                    time,
                    what: format!("|u| = {:.3e} cm/s", u.abs()),
                });
            }
            let ratio = a / self.a0[i];
            if !(1e-3..=1e3).contains(&ratio) {
                return Some(SimError::Exploding {
                    vessel: self.label.clone(),
                    node: i,
                    time,
                    what: format!("A/A0 = {ratio:.3e}"),
                });
            }
        }
        None
    }

    /// The raw state the recorder needs (A, Q at the inlet node, the two nodes around
    /// the midpoint, and the outlet node): a cheap copy taken every step.
    #[inline]
    pub(crate) fn raw_probe(&self) -> [f64; 8] {
        let n = self.nodes();
        let i = ((0.5 * self.length / self.dx).floor() as usize).min(n - 2);
        [
            self.a[0],
            self.q[0],
            self.a[i],
            self.q[i],
            self.a[i + 1],
            self.q[i + 1],
            self.a[n - 1],
            self.q[n - 1],
        ]
    }

    /// [p_in, p_mid, p_out, q_in, q_mid, q_out, r_mid] (CGS) from [`Self::raw_probe`].
    pub(crate) fn channels(&self, raw: &[f64; 8]) -> [f64; 7] {
        let n = self.nodes();
        let f = 0.5 * self.length / self.dx;
        let i = (f.floor() as usize).min(n - 2);
        let w = f - i as f64;
        let pm = (1.0 - w) * self.pressure(i, raw[2]) + w * self.pressure(i + 1, raw[4]);
        let qm = (1.0 - w) * raw[3] + w * raw[5];
        let am = (1.0 - w) * raw[2] + w * raw[4];
        [
            self.pressure(0, raw[0]),
            pm,
            self.pressure(n - 1, raw[6]),
            raw[1],
            qm,
            raw[7],
            (am / std::f64::consts::PI).sqrt(),
        ]
    }

    /// Pressure, flow and radius at position `x` (cm) by linear interpolation between
    /// the two nearest nodes.
    pub fn sample_at(&self, x: f64) -> (f64, f64, f64) {
        let n = self.nodes();
        let f = (x / self.dx).clamp(0.0, (n - 1) as f64);
        let i = (f.floor() as usize).min(n - 2);
        let w = f - i as f64;
        let p = (1.0 - w) * self.pressure(i, self.a[i]) + w * self.pressure(i + 1, self.a[i + 1]);
        let q = (1.0 - w) * self.q[i] + w * self.q[i + 1];
        let a = (1.0 - w) * self.a[i] + w * self.a[i + 1];
        (p, q, (a / std::f64::consts::PI).sqrt())
    }
}
