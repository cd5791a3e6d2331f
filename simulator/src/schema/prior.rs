//! The prior of `docs/design.md` (Prior; paper Table 1): seven independent uniforms, sampled
//! deterministically from (seed, sample index) so any subset of a dataset can be
//! regenerated on its own and shards of a job array never overlap.

use super::THETA_NAMES;
use serde::{Deserialize, Serialize};

/// One prior dimension.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PriorDim {
    /// Parameter name.
    pub name: String,
    /// Unit.
    pub unit: String,
    /// Lower bound.
    pub low: f64,
    /// Upper bound.
    pub high: f64,
}

/// The uniform prior over the simulator parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Prior {
    /// Dimensions, in the column order of `params.npy`.
    pub dims: Vec<PriorDim>,
}

/// Number of simulator parameters.
pub const N_PARAMS: usize = THETA_NAMES.len();

impl Prior {
    /// The prior of `docs/design.md` (Prior): hr, k1, k2, k3, lv_ees, r2_scale, c_scale.
    pub fn paper() -> Self {
        let d = |name: &str, unit: &str, low: f64, high: f64| PriorDim {
            name: name.into(),
            unit: unit.into(),
            low,
            high,
        };
        // Paper Table 1, in the order of [`THETA_NAMES`].
        let table = [
            ("bpm", 40.0, 150.0),
            ("g/(s^2 cm)", 1.5e6, 5e6),
            ("1/cm", -15.0, -5.0),
            ("g/(s^2 cm)", 1.5e5, 5e5),
            ("mmHg/mL", 0.5, 5.0),
            ("1", 0.9, 2.0),
            ("1", 0.5, 2.0),
        ];
        Self {
            dims: THETA_NAMES
                .iter()
                .zip(table)
                .map(|(name, (unit, low, high))| d(name, unit, low, high))
                .collect(),
        }
    }

    /// Sample `index` of the dataset with `seed`: the same values whatever else is
    /// generated, in whichever order.
    pub fn sample(&self, seed: u64, index: u64) -> Vec<f64> {
        self.dims
            .iter()
            .enumerate()
            .map(|(d, dim)| dim.low + (dim.high - dim.low) * unit_uniform(seed, index, d as u64))
            .collect()
    }

    /// True when every value lies inside its range.
    pub fn contains(&self, theta: &[f64]) -> bool {
        theta.len() == self.dims.len()
            && theta
                .iter()
                .zip(&self.dims)
                .all(|(v, d)| (d.low..=d.high).contains(v))
    }
}

/// A counter-based uniform in [0, 1): SplitMix64's finaliser over (seed, index, dim).
/// Statistically sound for this use (SplitMix64 passes BigCrush) and trivially
/// reproducible in any language.
pub fn unit_uniform(seed: u64, index: u64, dim: u64) -> f64 {
    let mut z = seed
        ^ index.wrapping_mul(0x9e37_79b9_7f4a_7c15)
        ^ dim.wrapping_mul(0xd1b5_4a32_d192_ed03).rotate_left(17);
    for _ in 0..2 {
        z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
    }
    (z >> 11) as f64 / (1u64 << 53) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_are_reproducible_in_range_and_uniform() {
        let p = Prior::paper();
        assert_eq!(p.sample(7, 12345), p.sample(7, 12345));
        assert_ne!(p.sample(7, 12345), p.sample(8, 12345));
        let n = 20_000;
        let mut means = vec![0.0; N_PARAMS];
        for i in 0..n {
            let s = p.sample(42, i);
            assert!(p.contains(&s));
            for (m, (v, d)) in means.iter_mut().zip(s.iter().zip(&p.dims)) {
                *m += (v - d.low) / (d.high - d.low) / n as f64;
            }
        }
        // Mean of U(0,1) over 20 000 draws: 0.5 ± 0.002 (1 s.d.); allow 4 s.d.
        for m in means {
            assert!((m - 0.5).abs() < 0.009, "mean {m}");
        }
    }

    #[test]
    fn dimensions_are_not_correlated() {
        let n = 20_000u64;
        let (mut sxy, mut sx, mut sy, mut sxx, mut syy) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for i in 0..n {
            let (x, y) = (unit_uniform(1, i, 0), unit_uniform(1, i, 1));
            sxy += x * y;
            sx += x;
            sy += y;
            sxx += x * x;
            syy += y * y;
        }
        let nf = n as f64;
        let r = (sxy / nf - sx * sy / nf / nf)
            / ((sxx / nf - (sx / nf).powi(2)).sqrt() * (syy / nf - (sy / nf).powi(2)).sqrt());
        assert!(r.abs() < 0.03, "correlation {r}");
    }
}
