//! Is the prior's circulation a human one? The acceptance ranges of simulator version 3
//! (issue #21) as data, checked against the spread of `bench robustness`: resting-adult
//! pressures, flows and wave speeds over the prior, how the circulation answers one
//! parameter moved at a time, and the baseline's own numbers.
//!
//! Sources of the ranges: aortic and radial pulse pressures and their amplification
//! (McEniery et al., J Am Coll Cardiol 46:1753, 2005; Avolio et al., Hypertension
//! 54:375, 2009); CO, CVP, PCWP, mPAP (right-heart catheterisation norms, Kovacs et al.
//! Eur Respir J 34:888, 2009); peak aortic flow and its ratio to stroke volume (ADAN56's
//! inflow, Boileau et al. 2015: 573 mL/s for 117 mL); aortic PWV (Reference Values for
//! Arterial Stiffness Collaboration, Eur Heart J 31:2338, 2010).

use serde::Serialize;
use std::collections::BTreeMap;

/// What a quantity must do over the converged runs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Target {
    /// At least `at_least` of the values lie in `[lo, hi]`.
    FractionIn {
        /// Lower bound.
        lo: f64,
        /// Upper bound.
        hi: f64,
        /// Smallest passing fraction.
        at_least: f64,
    },
    /// The median lies in `[lo, hi]`.
    MedianIn {
        /// Lower bound.
        lo: f64,
        /// Upper bound.
        hi: f64,
    },
    /// No value lies below `min`.
    NoneBelow {
        /// The floor.
        min: f64,
    },
    /// Every value lies in `[lo, hi]` (either may be infinite): the target of one
    /// measured number.
    Within {
        /// Lower bound.
        lo: f64,
        /// Upper bound.
        hi: f64,
    },
    /// At least `at_least` of the paired changes are positive (each value is one pair's
    /// change, signed so that positive is the expected direction; a pair with a failed
    /// run is NaN and counts against).
    PairsAgree {
        /// Smallest passing fraction.
        at_least: f64,
    },
}

impl Target {
    /// The target in words, e.g. `>= 90 % in 15-80`.
    pub fn describe(&self) -> String {
        match *self {
            Target::FractionIn { lo, hi, at_least } => {
                format!(">= {:.0} % in {lo}-{hi}", 100.0 * at_least)
            }
            Target::MedianIn { lo, hi } => format!("median {lo}-{hi}"),
            Target::NoneBelow { min } => format!("none below {min}"),
            Target::Within { lo, hi } => match (lo.is_finite(), hi.is_finite()) {
                _ if lo == hi => format!("{lo}"),
                (true, true) => format!("{lo}-{hi}"),
                (true, false) => format!(">= {lo}"),
                _ => format!("<= {hi}"),
            },
            Target::PairsAgree { at_least } => format!(">= {:.0} % of pairs", 100.0 * at_least),
        }
    }

    /// The measured value the target is judged on (fraction, median or minimum) and
    /// whether it passes; `None` for no values.
    pub fn judge(&self, values: &[f64]) -> Option<(f64, bool)> {
        if let Target::PairsAgree { at_least } = *self {
            if values.is_empty() {
                return None;
            }
            let f = values.iter().filter(|&&x| x > 0.0).count() as f64 / values.len() as f64;
            return Some((f, f >= at_least));
        }
        let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
        if v.is_empty() {
            return None;
        }
        v.sort_by(f64::total_cmp);
        Some(match *self {
            Target::FractionIn { lo, hi, at_least } => {
                let f =
                    v.iter().filter(|&&x| (lo..=hi).contains(&x)).count() as f64 / v.len() as f64;
                (f, f >= at_least)
            }
            Target::MedianIn { lo, hi } => {
                let m = crate::util::quantile_sorted(&v, 0.5);
                (m, (lo..=hi).contains(&m))
            }
            Target::NoneBelow { min } => (v[0], v[0] >= min),
            Target::Within { lo, hi } => {
                let worst = if v[0] < lo { v[0] } else { v[v.len() - 1] };
                (worst, v[0] >= lo && v[v.len() - 1] <= hi)
            }
            Target::PairsAgree { .. } => unreachable!("judged above"),
        })
    }
}

/// One acceptance row over the prior.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Criterion {
    /// Row of the acceptance table.
    pub row: u8,
    /// Haemodynamic index (a key of the robustness spread).
    pub index: &'static str,
    /// What it must do.
    pub target: Target,
}

/// The acceptance rows 2–9 over the prior (row 1, no failures, is the failure count).
pub fn prior_criteria() -> Vec<Criterion> {
    use Target::*;
    let c = |row, index, target| Criterion { row, index, target };
    let frac = |lo, hi, at_least| FractionIn { lo, hi, at_least };
    let median = |lo, hi| MedianIn { lo, hi };
    vec![
        c(2, "aortic_pulse_pressure_mmhg", frac(15.0, 80.0, 0.9)),
        c(2, "aortic_pulse_pressure_mmhg", median(22.0, 45.0)),
        c(3, "radial_pulse_pressure_mmhg", frac(20.0, 100.0, 0.9)),
        c(3, "pulse_amplification", median(1.2, 1.7)),
        c(3, "pulse_amplification", frac(1.0, 2.2, 0.9)),
        c(4, "map_mmhg", median(95.0, 130.0)),
        c(4, "map_mmhg", frac(60.0, 160.0, 0.8)),
        c(5, "co_l_min", median(4.5, 6.5)),
        c(5, "co_l_min", frac(2.5, 9.0, 0.9)),
        c(6, "cvp_mmhg", NoneBelow { min: 0.0 }),
        c(6, "cvp_mmhg", frac(1.0, 12.0, 0.95)),
        c(6, "cvp_mmhg", median(3.0, 8.0)),
        c(7, "pcwp_mmhg", NoneBelow { min: 2.0 }),
        c(7, "pcwp_mmhg", frac(4.0, 25.0, 0.95)),
        c(7, "pcwp_mmhg", median(6.0, 12.0)),
        c(7, "mpap_mmhg", frac(10.0, 35.0, 0.95)),
        c(8, "peak_aortic_flow_ml_s", median(400.0, 650.0)),
        c(8, "peak_flow_per_stroke_volume_1_s", median(4.5, 6.5)),
        c(9, "aortic_pwv_m_s", frac(2.8, 7.0, 0.95)),
        c(9, "aortic_pwv_over_c0", frac(0.85, 1.35, 0.95)),
    ]
}

/// One judged row.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Check {
    /// Row of the acceptance table.
    pub row: u8,
    /// The quantity.
    pub quantity: String,
    /// The target.
    pub target: Target,
    /// The target in words.
    pub target_text: String,
    /// The value it is judged on (fraction, median, minimum, count …); NaN for none.
    pub measured: f64,
    /// Whether it passes (false when nothing was measured).
    pub pass: bool,
}

impl Check {
    /// Judges `values` of `quantity` against `target`.
    pub fn of(row: u8, quantity: &str, target: Target, values: &[f64]) -> Self {
        let (measured, pass) = target.judge(values).unwrap_or((f64::NAN, false));
        Check {
            row,
            quantity: quantity.into(),
            target,
            target_text: target.describe(),
            measured,
            pass,
        }
    }
}

/// Judges every prior criterion on the per-index values of the converged runs, after
/// row 1 (`failures` of `runs` must be 0).
pub fn check_prior(values: &BTreeMap<&'static str, Vec<f64>>, failures: usize) -> Vec<Check> {
    let mut out = vec![Check::of(
        1,
        "failures",
        Target::Within { lo: 0.0, hi: 0.0 },
        &[failures as f64],
    )];
    for c in prior_criteria() {
        let v = values.get(c.index).map_or(&[][..], |v| &v[..]);
        out.push(Check::of(c.row, c.index, c.target, v));
    }
    out
}

/// The pass/fail table as text.
pub fn table(checks: &[Check]) -> String {
    let mut s = format!(
        "{:>3}  {:<34} {:<22} {:>10}  {}\n",
        "row", "quantity", "target", "measured", "pass"
    );
    for c in checks {
        let measured = match c.target {
            Target::FractionIn { .. } | Target::PairsAgree { .. } => {
                format!("{:.1} %", 100.0 * c.measured)
            }
            _ => format!("{:.3}", c.measured),
        };
        s.push_str(&format!(
            "{:>3}  {:<34} {:<22} {:>10}  {}\n",
            c.row,
            c.quantity,
            c.target_text,
            measured,
            if c.pass { "pass" } else { "FAIL" }
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn targets_judge_fractions_medians_and_floors() {
        let v: Vec<f64> = (0..10).map(f64::from).collect();
        let f = Target::FractionIn {
            lo: 1.0,
            hi: 9.0,
            at_least: 0.9,
        };
        assert_eq!(f.judge(&v), Some((0.9, true)));
        let f = Target::FractionIn {
            lo: 2.0,
            hi: 9.0,
            at_least: 0.9,
        };
        assert_eq!(f.judge(&v), Some((0.8, false)));
        assert_eq!(
            Target::MedianIn { lo: 4.0, hi: 5.0 }.judge(&v),
            Some((4.5, true))
        );
        assert_eq!(Target::NoneBelow { min: 0.5 }.judge(&v), Some((0.0, false)));
        assert_eq!(Target::NoneBelow { min: 0.0 }.judge(&[f64::NAN]), None);
        let within = Target::Within {
            lo: 5.0,
            hi: f64::INFINITY,
        };
        assert_eq!(within.judge(&[5.5]), Some((5.5, true)));
        assert_eq!(within.judge(&[4.0]), Some((4.0, false)));
        assert_eq!(within.describe(), ">= 5");
        let pairs = Target::PairsAgree { at_least: 0.75 };
        // A failed pair (NaN) counts against.
        assert_eq!(pairs.judge(&[1.0, 2.0, -1.0, f64::NAN]), Some((0.5, false)));
        assert_eq!(pairs.judge(&[1.0, 2.0, 3.0, -1.0]), Some((0.75, true)));
        assert_eq!(pairs.describe(), ">= 75 % of pairs");
    }

    #[test]
    fn a_failure_fails_row_one_and_a_missing_index_fails_its_rows() {
        let checks = check_prior(&BTreeMap::new(), 1);
        assert!(!checks[0].pass && checks[0].measured == 1.0);
        assert!(checks[1..].iter().all(|c| !c.pass && c.measured.is_nan()));
        assert!(check_prior(&BTreeMap::new(), 0)[0].pass);
        assert!(table(&checks).contains("FAIL"));
    }
}
