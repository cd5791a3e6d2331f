//! Lumped stand-in for the 1D arterial tree (tests and initial states only): a 3-element
//! Windkessel from the aortic valve to the two capillary compartments,
//! P_root = P_art + Zc·Q_av, P_art = V_art / C, outflows (P_art − P_cap)/R per region.
//! Its values are derived from the project's 55-artery tree (`circulation_0d.toml`).
//! With a [`PressureVolumeCurve`] the compliance is the tree's own nonlinear one
//! (the closed loop's initial state uses that: soft walls near their tube law's
//! pressure ceiling hold far more blood than a linear compliance says).

use super::params::LumpedArteriesParams;

/// Arterial pressures and outflows of the lumped tree at one instant.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LumpedState {
    /// Aortic-root pressure, dyn/cm².
    pub p_root: f64,
    /// Pressure on the arterial compliance, dyn/cm².
    pub p_art: f64,
    /// Outflow to the superior capillaries, cm³/s.
    pub q_superior: f64,
    /// Outflow to the inferior capillaries, cm³/s.
    pub q_inferior: f64,
}

/// Points of a [`PressureVolumeCurve`].
pub const PV_POINTS: usize = 128;

/// A strictly increasing pressure–volume relation, tabulated and interpolated linearly
/// (linear extrapolation with the end slopes outside the table).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PressureVolumeCurve {
    /// Stressed volumes, cm³, strictly increasing.
    v: [f64; PV_POINTS],
    /// Pressures, dyn/cm², strictly increasing.
    p: [f64; PV_POINTS],
}

impl PressureVolumeCurve {
    /// Tabulates `volume(p)` (stressed volume, cm³, increasing in p) at `PV_POINTS`
    /// pressures evenly spaced on [0, `p_max`] dyn/cm²; `None` if it is not finite and
    /// strictly increasing there.
    pub fn tabulate(p_max: f64, volume: impl Fn(f64) -> f64) -> Option<Self> {
        let mut c = Self {
            v: [0.0; PV_POINTS],
            p: [0.0; PV_POINTS],
        };
        for k in 0..PV_POINTS {
            c.p[k] = p_max * k as f64 / (PV_POINTS - 1) as f64;
            c.v[k] = volume(c.p[k]);
        }
        let ok =
            p_max > 0.0 && c.v.iter().all(|v| v.is_finite()) && c.v.windows(2).all(|w| w[1] > w[0]);
        ok.then_some(c)
    }

    fn interp(x: &[f64; PV_POINTS], y: &[f64; PV_POINTS], at: f64) -> f64 {
        let k = x.partition_point(|&v| v < at).clamp(1, PV_POINTS - 1);
        let (x0, x1, y0, y1) = (x[k - 1], x[k], y[k - 1], y[k]);
        y0 + (at - x0) * (y1 - y0) / (x1 - x0)
    }

    /// Pressure at stressed volume `v`, dyn/cm².
    pub fn pressure(&self, v: f64) -> f64 {
        Self::interp(&self.v, &self.p, v)
    }

    /// Stressed volume at pressure `p`, cm³.
    pub fn volume(&self, p: f64) -> f64 {
        Self::interp(&self.p, &self.v, p)
    }
}

impl LumpedArteriesParams {
    /// Pressure of the compartment at stressed volume `v_art`, dyn/cm².
    #[inline]
    pub fn pressure_at(&self, v_art: f64) -> f64 {
        match &self.curve {
            Some(c) => c.pressure(v_art),
            None => v_art / self.c,
        }
    }

    /// Stressed volume of the compartment at pressure `p`, cm³.
    pub fn volume_at(&self, p: f64) -> f64 {
        match &self.curve {
            Some(c) => c.volume(p),
            None => self.c * p,
        }
    }

    /// State from the stored (stressed) volume, aortic-valve flow and capillary pressures.
    #[inline]
    pub fn state(&self, v_art: f64, q_av: f64, p_cap_sup: f64, p_cap_inf: f64) -> LumpedState {
        let p_art = self.pressure_at(v_art);
        LumpedState {
            p_root: p_art + self.zc * q_av,
            p_art,
            q_superior: (p_art - p_cap_sup) / self.r_superior,
            q_inferior: (p_art - p_cap_inf) / self.r_inferior,
        }
    }

    /// Total resistance seen by the aortic valve at steady flow (Zc + parallel R), dyn·s/cm⁵.
    pub fn total_resistance(&self) -> f64 {
        self.zc + 1.0 / (1.0 / self.r_superior + 1.0 / self.r_inferior)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn curve_inverts_and_extrapolates_with_the_end_slopes() {
        // Olufsen-like: V = v0·(1/(1 − p/β)² − 1), steep near the ceiling β.
        let beta = 2.0e5;
        let vol = |p: f64| 100.0 * (1.0 / (1.0 - p / beta).powi(2) - 1.0);
        let c = PressureVolumeCurve::tabulate(0.99 * beta, vol).unwrap();
        for p in [0.0, 1.0e4, 1.0e5, 1.5e5, 1.9e5] {
            let v = c.volume(p);
            assert!((c.pressure(v) - p).abs() < 1e-6 * beta, "{p}");
            assert!(
                (v - vol(p)).abs() <= 0.01 * vol(p) + 1e-9,
                "{p}: {v} vs {}",
                vol(p)
            );
        }
        // Below the table: the first slope; above: the last.
        assert!(c.pressure(-1.0) < 0.0);
        assert!(c.pressure(1e9) > 0.99 * beta);
        // Not increasing → None.
        assert!(PressureVolumeCurve::tabulate(1.0, |p| -p).is_none());
        assert!(PressureVolumeCurve::tabulate(1.0, |_| f64::NAN).is_none());
    }

    #[test]
    fn linear_and_tabulated_compartments_agree_on_a_linear_law() {
        let lin = LumpedArteriesParams {
            zc: 1.0,
            c: 2e-3,
            r_superior: 10.0,
            r_inferior: 5.0,
            curve: None,
        };
        let tab = LumpedArteriesParams {
            curve: PressureVolumeCurve::tabulate(3e5, |p| 2e-3 * p),
            ..lin
        };
        for v in [0.0, 50.0, 300.0, 700.0] {
            let (a, b) = (lin.pressure_at(v), tab.pressure_at(v));
            assert!((a - b).abs() < 1e-6 * a.max(1.0), "{v}: {a} vs {b}");
            assert!((lin.volume_at(a) - tab.volume_at(a)).abs() < 1e-9 * v.max(1.0));
        }
    }
}
