//! The tube law: the pressure–area relation of the wall, its friction, and the
//! per-node constants and point functions (pressure, area, wave speed, Φ) that the
//! Lax–Wendroff step and the end characteristics evaluate.
//!
//! Two laws, chosen per network: Boileau 2015 / openBF's P = Pext + β(√(A/A0) − 1)
//! for the benchmarks, Olufsen 2000's P − P0 = (4/3)(Eh/r0)(1 − √(A0/A)) for the
//! paper's network. Each has a [`LawKernel`] so the hot loop is monomorphised per law.

use super::{Vessel, VesselSpec};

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

/// Constants of the wall law at one position.
pub(super) struct NodeConstants {
    pub(super) a0: f64,
    pub(super) stiffness: f64,
    pub(super) flux_k: f64,
    pub(super) cw: f64,
    pub(super) src_a: f64,
    pub(super) src_x: f64,
}

impl NodeConstants {
    /// The wall law's constants at position `x` (cm) of a vessel built from `spec`, whose
    /// reference radius tapers as r0(x) = Ru·exp(log_taper·x/L); a message when the wall
    /// stiffness is not positive there.
    pub(super) fn at(
        spec: &VesselSpec,
        law: TubeLaw,
        kind: LawKind,
        rho: f64,
        log_taper: f64,
        x: f64,
    ) -> Result<Self, String> {
        let r0 = spec.r_prox * (log_taper * x / spec.length).exp();
        let dr0 = r0 * log_taper / spec.length;
        let a0 = std::f64::consts::PI * r0 * r0;
        let da0 = 2.0 * std::f64::consts::PI * r0 * dr0;
        let sa0 = a0.sqrt();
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
            return Err(format!(
                "wall stiffness (4/3)Eh/r0 = {k:.4e} dyn/cm^2 at x = {x:.3} cm is not positive"
            ));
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
    }
}

/// Which law a vessel uses (for the non-hot point functions).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum LawKind {
    Benchmark,
    Olufsen,
}

// openBF's empirical wall thickness, coefficients converted to 1/cm.
const H_A: f64 = 0.2802;
const H_B: f64 = -5.053; // −505.3 1/m
const H_C: f64 = 0.1324;
const H_D: f64 = -0.1114; // −11.14 1/m

/// Point functions of the wall law at one node.
impl Vessel {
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
    pub(super) fn phi_from_c(&self, i: usize, c: f64) -> f64 {
        match self.law {
            LawKind::Benchmark => 4.0 * (c - self.c0[i]),
            LawKind::Olufsen => 4.0 * (self.c0[i] - c),
        }
    }

    /// Friction source in the velocity equation, −κ(A)·u/A, at node `i`.
    #[inline]
    pub(super) fn friction_u(&self, a: f64, u: f64) -> f64 {
        let kappa = if self.kappa1 == 0.0 {
            self.kappa0
        } else {
            self.kappa0 + self.kappa1 * a.sqrt()
        };
        -kappa * u / a
    }
}
