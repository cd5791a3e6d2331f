//! One arterial segment: geometry, wall law, state (A, Q) on a uniform grid, and the
//! two-step (Richtmyer) Lax–Wendroff update of its interior nodes.
//!
//! Conservative form: U = (A, Q), F = (Q, Q²/A + B(A, x)), S = (0, S_Q) with
//! B = (1/ρ)∫A ∂P/∂A dA (the constant of integration dropped) and
//! S_Q = friction + ∂B/∂x|_A − (A/ρ) ∂P/∂x|_A, the last two being the taper terms that
//! keep a tapered vessel at rest in equilibrium (they vanish for a uniform vessel).
//!
//! All quantities are CGS: cm, g, s, dyn/cm², cm³/s.

use super::error::{SimError, SimResult};

/// Blood properties (CGS).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Blood {
    /// Density ρ, g/cm³.
    pub rho: f64,
    /// Dynamic viscosity μ, poise (g·cm⁻¹·s⁻¹).
    pub mu: f64,
}

impl Blood {
    /// Kinematic viscosity ν = μ/ρ, cm²/s.
    pub fn nu(&self) -> f64 {
        self.mu / self.rho
    }
}

/// The pressure–area relation ("tube law"), chosen per network.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TubeLaw {
    /// Boileau 2015 / openBF: P = Pext + β(√(A/A0) − 1), β = (4/3)·E·h0/R0.
    Benchmark,
    /// Olufsen 2000 / the paper: P − P0 = (4/3)(Eh/r0)(1 − √(A0/A)) with
    /// Eh/r0 = k1·exp(k2·r0) + k3 (k1, k3 in dyn/cm², k2 in 1/cm).
    Olufsen {
        /// k1, dyn/cm².
        k1: f64,
        /// k2, 1/cm.
        k2: f64,
        /// k3, dyn/cm².
        k3: f64,
    },
}

/// Wall friction model, chosen per network.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Friction {
    /// −2(γ+2)πμ/ρ · Q/A with the vessel's velocity-profile exponent γ (benchmark).
    Profile,
    /// −2πνr/δ · Q/A with r = √(A/π) the current radius and δ the boundary-layer
    /// thickness (Olufsen 2000), cm.
    BoundaryLayer {
        /// δ, cm (Olufsen: √(νT/2π) ≈ 0.1 cm).
        delta: f64,
    },
}

/// Wall thickness of a benchmark-law vessel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum WallThickness {
    /// Constant h0, cm.
    Given(f64),
    /// openBF's default when `h0` is absent: h0 = R0(0.2802·e^(−505.3 R0) + 0.1324·e^(−11.14 R0)), R0 in m.
    Empirical,
}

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

/// Per-law arithmetic of the hot loop, monomorphised so the kernel has no branches.
pub(crate) trait LawKernel {
    /// B(A) given s = √A and the per-node flux coefficient k.
    fn flux(a: f64, s: f64, k: f64) -> f64;
    /// Taper source terms given the per-node coefficients.
    fn geom(a: f64, s: f64, ca: f64, cx: f64) -> f64;
    /// c² given s = √A and the per-node coefficient.
    fn c2(s: f64, cw: f64) -> f64;
}

/// Benchmark law: B = g·A^{3/2}, c² = cw·√A, taper S = ca·A + cx·A√A.
pub(crate) struct BenchmarkKernel;
impl LawKernel for BenchmarkKernel {
    #[inline(always)]
    fn flux(a: f64, s: f64, k: f64) -> f64 {
        k * a * s
    }
    #[inline(always)]
    fn geom(a: f64, s: f64, ca: f64, cx: f64) -> f64 {
        a * (ca + cx * s)
    }
    #[inline(always)]
    fn c2(s: f64, cw: f64) -> f64 {
        cw * s
    }
}

/// Olufsen law: B = f·√A, c² = cw/√A, taper S = ca·A + cx·√A.
pub(crate) struct OlufsenKernel;
impl LawKernel for OlufsenKernel {
    #[inline(always)]
    fn flux(_a: f64, s: f64, k: f64) -> f64 {
        k * s
    }
    #[inline(always)]
    fn geom(a: f64, s: f64, ca: f64, cx: f64) -> f64 {
        ca * a + cx * s
    }
    #[inline(always)]
    fn c2(s: f64, cw: f64) -> f64 {
        cw / s
    }
}

/// Speeds and sanity probes of one vessel's state, from [`Vessel::prepare`].
#[derive(Clone, Copy, Debug)]
pub(crate) struct Probe {
    /// max |u|, cm/s.
    pub umax: f64,
    /// max c², cm²/s².
    pub c2max: f64,
    /// Sum of fluxes and sources: non-finite iff something in the state is.
    pub finite_probe: f64,
}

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

/// Whether the 4-wide (AVX2) build of the kernels can run here (detected once, cached).
#[cfg(target_arch = "x86_64")]
#[inline]
fn wide_simd() -> bool {
    std::arch::is_x86_feature_detected!("avx2")
}

/// Constants of the wall law at one position.
struct NodeConstants {
    a0: f64,
    stiffness: f64,
    flux_k: f64,
    cw: f64,
    src_a: f64,
    src_x: f64,
}

/// Which law a vessel uses (for the non-hot point functions).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum LawKind {
    Benchmark,
    Olufsen,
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

// openBF's empirical wall thickness, coefficients converted to 1/cm.
const H_A: f64 = 0.2802;
const H_B: f64 = -5.053; // −505.3 1/m
const H_C: f64 = 0.1324;
const H_D: f64 = -0.1114; // −11.14 1/m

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

        let consts_at = |x: f64| -> SimResult<NodeConstants> {
            let r0 = spec.r_prox * (log_taper * x / spec.length).exp();
            let dr0 = r0 * log_taper / spec.length;
            let a0 = std::f64::consts::PI * r0 * r0;
            let da0 = 2.0 * std::f64::consts::PI * r0 * dr0;
            let sa0 = a0.sqrt();
            let rho = blood.rho;
            let (k, dk_dr) = match (law, spec.h0) {
                (TubeLaw::Benchmark, WallThickness::Given(h)) => {
                    let k = 4.0 / 3.0 * spec.young * h / r0;
                    (k, -k / r0)
                }
                (TubeLaw::Benchmark, WallThickness::Empirical) => {
                    let (eb, ed) = ((H_B * r0).exp(), (H_D * r0).exp());
                    let e43 = 4.0 / 3.0 * spec.young;
                    (
                        e43 * (H_A * eb + H_C * ed),
                        e43 * (H_A * H_B * eb + H_C * H_D * ed),
                    )
                }
                (TubeLaw::Olufsen { k1, k2, k3 }, _) => {
                    let e = (k2 * r0).exp();
                    (4.0 / 3.0 * (k1 * e + k3), 4.0 / 3.0 * k1 * k2 * e)
                }
            };
            if !(k.is_finite() && k > 0.0) {
                return Err(bad(format!(
                    "wall stiffness (4/3)Eh/r0 = {k:.4e} dyn/cm^2 at x = {x:.3} cm is not positive"
                )));
            }
            let dk = dk_dr * dr0;
            let c = match kind {
                LawKind::Benchmark => NodeConstants {
                    a0,
                    stiffness: k,
                    flux_k: k / (3.0 * rho * sa0),
                    cw: k / (2.0 * rho * sa0),
                    src_a: dk / rho,
                    src_x: -2.0 / 3.0 * dk / (rho * sa0) + k * da0 / (3.0 * rho * a0 * sa0),
                },
                LawKind::Olufsen => NodeConstants {
                    a0,
                    stiffness: k,
                    flux_k: k * sa0 / rho,
                    cw: k * sa0 / (2.0 * rho),
                    src_a: -dk / rho,
                    src_x: (2.0 * dk * sa0 + k * da0 / sa0) / rho,
                },
            };
            Ok(c)
        };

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

    /// Pressure at node `i` for area `a`, dyn/cm².
    #[inline]
    pub fn pressure(&self, i: usize, a: f64) -> f64 {
        match self.law {
            LawKind::Benchmark => self.p_ref + self.stiffness[i] * ((a / self.a0[i]).sqrt() - 1.0),
            LawKind::Olufsen => self.p_ref + self.stiffness[i] * (1.0 - (self.a0[i] / a).sqrt()),
        }
    }

    /// Area at node `i` for pressure `p`, or `None` outside the law's range.
    pub fn area_at_pressure(&self, i: usize, p: f64) -> Option<f64> {
        let x = (p - self.p_ref) / self.stiffness[i];
        let a = match self.law {
            LawKind::Benchmark if x > -1.0 => self.a0[i] * (x + 1.0) * (x + 1.0),
            LawKind::Olufsen if x < 1.0 => self.a0[i] / ((1.0 - x) * (1.0 - x)),
            _ => return None,
        };
        (a.is_finite() && a > 0.0).then_some(a)
    }

    /// The pressure the tube law approaches as A → ∞ at node `i`, dyn/cm²: P_ref +
    /// (4/3)Eh/r0 for Olufsen's law (no area holds more), +∞ for the benchmark law.
    pub fn pressure_ceiling(&self, i: usize) -> f64 {
        match self.law {
            LawKind::Benchmark => f64::INFINITY,
            LawKind::Olufsen => self.p_ref + self.stiffness[i],
        }
    }

    /// Pulse wave speed c = √(A/ρ·∂P/∂A) at node `i` for area `a`, cm/s.
    #[inline]
    pub fn wave_speed(&self, i: usize, a: f64) -> f64 {
        let s = a.sqrt();
        match self.law {
            LawKind::Benchmark => BenchmarkKernel::c2(s, self.cw[i]).sqrt(),
            LawKind::Olufsen => OlufsenKernel::c2(s, self.cw[i]).sqrt(),
        }
    }

    /// ∂P/∂A at node `i` for area `a` (= ρc²/A).
    #[inline]
    pub fn dp_da(&self, i: usize, a: f64) -> f64 {
        let c = self.wave_speed(i, a);
        self.rho * c * c / a
    }

    /// Riemann-invariant function Φ(A) = ∫_{A0}^{A} c/A dA at node `i`, so that
    /// W± = u ± Φ(A) are the characteristic variables of the frictionless uniform tube.
    #[inline]
    pub fn phi(&self, i: usize, a: f64) -> f64 {
        self.phi_from_c(i, self.wave_speed(i, a))
    }

    #[inline]
    fn phi_from_c(&self, i: usize, c: f64) -> f64 {
        match self.law {
            LawKind::Benchmark => 4.0 * (c - self.c0[i]),
            LawKind::Olufsen => 4.0 * (self.c0[i] - c),
        }
    }

    /// Friction source in the velocity equation, −κ(A)·u/A, at node `i`.
    #[inline]
    fn friction_u(&self, a: f64, u: f64) -> f64 {
        let kappa = if self.kappa1 == 0.0 {
            self.kappa0
        } else {
            self.kappa0 + self.kappa1 * a.sqrt()
        };
        -kappa * u / a
    }

    /// Blood density, g/cm³.
    pub fn rho(&self) -> f64 {
        self.rho
    }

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

    /// Step 0: fluxes and sources at the nodes for the current state, and the probes
    /// used for the CFL time step and the state check.
    pub(crate) fn prepare(&mut self) -> Probe {
        #[cfg(target_arch = "x86_64")]
        if wide_simd() {
            // SAFETY: `wide_simd` checked at run time that this CPU has AVX2.
            return unsafe { self.prepare_avx2() };
        }
        self.prepare_any()
    }

    /// Steps 1 and 2: the Lax–Wendroff update of the interior nodes 1..n−1 over `dt`,
    /// using the fluxes from [`Self::prepare`]; then the end nodes take the values the
    /// boundaries/junctions computed.
    pub(crate) fn advance_interior(&mut self, dt: f64) {
        #[cfg(target_arch = "x86_64")]
        if wide_simd() {
            // SAFETY: `wide_simd` checked at run time that this CPU has AVX2.
            unsafe { self.advance_avx2(dt) };
        } else {
            self.advance_any(dt);
        }
        #[cfg(not(target_arch = "x86_64"))]
        self.advance_any(dt);
        let n = self.nodes();
        (self.a[0], self.q[0]) = self.new_left;
        (self.a[n - 1], self.q[n - 1]) = self.new_right;
    }

    // The same kernels compiled for 4-wide f64 vectors. Only element-wise IEEE
    // operations (no FMA contraction) and fixed 4-lane reductions, so both builds give
    // bit-identical results; the wide one is ~1.3× faster on the sqrt/div-bound loops.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn prepare_avx2(&mut self) -> Probe {
        self.prepare_any()
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn advance_avx2(&mut self, dt: f64) {
        self.advance_any(dt)
    }

    #[inline(always)]
    fn prepare_any(&mut self) -> Probe {
        match (self.law, self.tapered) {
            (LawKind::Benchmark, false) => self.prepare_k::<BenchmarkKernel, false>(),
            (LawKind::Benchmark, true) => self.prepare_k::<BenchmarkKernel, true>(),
            (LawKind::Olufsen, false) => self.prepare_k::<OlufsenKernel, false>(),
            (LawKind::Olufsen, true) => self.prepare_k::<OlufsenKernel, true>(),
        }
    }

    #[inline(always)]
    fn advance_any(&mut self, dt: f64) {
        match (self.law, self.tapered) {
            (LawKind::Benchmark, false) => self.advance_k::<BenchmarkKernel, false>(dt),
            (LawKind::Benchmark, true) => self.advance_k::<BenchmarkKernel, true>(dt),
            (LawKind::Olufsen, false) => self.advance_k::<OlufsenKernel, false>(dt),
            (LawKind::Olufsen, true) => self.advance_k::<OlufsenKernel, true>(dt),
        }
    }

    #[inline(always)]
    fn prepare_k<K: LawKernel, const TAPER: bool>(&mut self) -> Probe {
        // Independent lanes so the max/sum reductions vectorise without reassociation.
        const L: usize = 4;
        let n = self.nodes();
        let (a, q) = (&self.a[..n], &self.q[..n]);
        let (fk, cw) = (&self.flux_k[..n], &self.cw[..n]);
        let (ca, cx) = if TAPER {
            (&self.src_a[..n], &self.src_x[..n])
        } else {
            (&a[..0], &a[..0])
        };
        let (fq, sq) = (&mut self.fq[..n], &mut self.sq[..n]);
        let (k0, k1) = (self.kappa0, self.kappa1);
        // Pass 1 (vectorises): fluxes, sources, |u| and c² per node; the latter two go
        // to the half-node scratch arrays, free until `advance_interior`.
        let (uabs, c2) = (&mut self.qh[..], &mut self.fqh[..]);
        let m = n - 1;
        for i in 0..m {
            let (ai, qi) = (a[i], q[i]);
            let s = ai.sqrt();
            let u = qi / ai;
            fq[i] = qi * u + K::flux(ai, s, fk[i]);
            let mut src = -(k0 + k1 * s) * u;
            if TAPER {
                src += K::geom(ai, s, ca[i], cx[i]);
            }
            sq[i] = src;
            uabs[i] = u.abs();
            c2[i] = K::c2(s, cw[i]);
        }
        // The last node separately (the scratch arrays have n − 1 entries).
        let (ai, qi) = (a[m], q[m]);
        let s = ai.sqrt();
        let u = qi / ai;
        fq[m] = qi * u + K::flux(ai, s, fk[m]);
        sq[m] = -(k0 + k1 * s) * u
            + if TAPER {
                K::geom(ai, s, ca[m], cx[m])
            } else {
                0.0
            };
        let mut umax = [u.abs(); L];
        let mut c2max = [K::c2(s, cw[m]); L];
        let mut probe = [0.0f64; L];
        // Pass 2: reductions in independent lanes.
        let (uc, cc) = (uabs[..m].chunks_exact(L), c2[..m].chunks_exact(L));
        let (ur, cr) = (uc.remainder(), cc.remainder());
        for (uu, c2c) in uc.zip(cc) {
            for l in 0..L {
                umax[l] = umax[l].max(uu[l]);
                c2max[l] = c2max[l].max(c2c[l]);
            }
        }
        for (x, y) in ur.iter().zip(cr) {
            umax[0] = umax[0].max(*x);
            c2max[0] = c2max[0].max(*y);
        }
        let (fc, sc) = (fq.chunks_exact(L), sq.chunks_exact(L));
        let (frm, srm) = (fc.remainder(), sc.remainder());
        for (f, sr) in fc.zip(sc) {
            for l in 0..L {
                probe[l] += f[l] + sr[l];
            }
        }
        for (f, sr) in frm.iter().zip(srm) {
            probe[0] += f + sr;
        }
        // A NaN anywhere makes `probe` NaN (A < 0 gives a NaN square root, A = 0 an infinity).
        Probe {
            umax: umax.into_iter().fold(0.0, f64::max),
            c2max: c2max.into_iter().fold(0.0, f64::max),
            finite_probe: probe.iter().sum(),
        }
    }

    #[inline(always)]
    fn advance_k<K: LawKernel, const TAPER: bool>(&mut self, dt: f64) {
        let n = self.nodes();
        let m = n - 1;
        let lam = dt / self.dx;
        let hl = 0.5 * lam;
        let qdt = 0.25 * dt;
        let hdt = 0.5 * dt;
        let (k0, k1) = (self.kappa0, self.kappa1);
        {
            // Step 1: half nodes i+1/2 at t + dt/2. Left/right neighbours as equal-length
            // slices so the loop has no bounds checks and vectorises.
            let (al, ar) = (&self.a[..m], &self.a[1..n]);
            let (ql, qr) = (&self.q[..m], &self.q[1..n]);
            let (fl, fr) = (&self.fq[..m], &self.fq[1..n]);
            let (sl, sr) = (&self.sq[..m], &self.sq[1..n]);
            let fk = &self.flux_k_h[..m];
            let (ca, cx) = if TAPER {
                (&self.src_a_h[..m], &self.src_x_h[..m])
            } else {
                (&al[..0], &al[..0])
            };
            let (qh, fqh, sqh) = (&mut self.qh[..m], &mut self.fqh[..m], &mut self.sqh[..m]);
            for i in 0..m {
                let ah = 0.5 * (al[i] + ar[i]) - hl * (qr[i] - ql[i]);
                let qhi = 0.5 * (ql[i] + qr[i]) - hl * (fr[i] - fl[i]) + qdt * (sl[i] + sr[i]);
                let s = ah.sqrt();
                let u = qhi / ah;
                qh[i] = qhi;
                fqh[i] = qhi * u + K::flux(ah, s, fk[i]);
                let mut src = -(k0 + k1 * s) * u;
                if TAPER {
                    src += K::geom(ah, s, ca[i], cx[i]);
                }
                sqh[i] = src;
            }
        }
        // Step 2: interior nodes 1..n−1 at t + dt.
        let k = m - 1;
        let (qa, qb) = (&self.qh[..k], &self.qh[1..m]);
        let (fa, fb) = (&self.fqh[..k], &self.fqh[1..m]);
        let (sa, sb) = (&self.sqh[..k], &self.sqh[1..m]);
        let (a, q) = (&mut self.a[1..m], &mut self.q[1..m]);
        for i in 0..k {
            a[i] -= lam * (qb[i] - qa[i]);
            q[i] += hdt * (sb[i] + sa[i]) - lam * (fb[i] - fa[i]);
        }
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
