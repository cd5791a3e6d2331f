//! `dataset sensitivity`: which prior parameters each biomarker — and each signal's
//! headline feature — depends on, measured over the dataset's own prior samples.
//!
//! A polynomial in the parameters (each scaled to [−1, 1] over its prior range; cubic
//! when there are at least [`RECORDS_PER_COEFFICIENT`] fitting records per coefficient,
//! else quadratic or linear) is fitted by least squares to the first 80 % of the
//! successful records and scored on the rest:
//!
//! - **R²** (held out): how much of the target a smooth function of the 7 parameters
//!   explains. The rest is numerical noise of the simulator (or structure the
//!   polynomial misses).
//! - **unique share** of parameter k: R² with all parameters minus R² of the same fit
//!   without k (floored at 0) — the part of the target's variance that only k explains. A parameter
//!   whose share is ≈ 0 for every biomarker cannot be learnt from the biomarkers' point
//!   of view, whatever the signals say about it.
//! - **sweep effect** of parameter k: the fitted polynomial's partial derivative,
//!   averaged over the held-out records, times k's prior width — the signed average
//!   change of the target when k goes from the bottom to the top of its range with the
//!   others as sampled (a directional test over the prior, in the target's unit).

use super::manifest::Manifest;
use super::store::read_array;
use anyhow::{Context, Result, bail};
use nalgebra::{DMatrix, DVector};
use serde::Serialize;
use std::path::Path;

/// Fitting records required per polynomial coefficient before a degree is used.
pub const RECORDS_PER_COEFFICIENT: usize = 5;
/// Fraction of the successful records used for fitting (the first ones; the rest score).
pub const FIT_FRACTION: f64 = 0.8;

/// One target (biomarker or signal feature) and how it depends on the parameters.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct TargetSensitivity {
    /// Name.
    pub name: String,
    /// Unit.
    pub unit: String,
    /// Standard deviation over the held-out records.
    pub std: f64,
    /// Held-out R² of the fit on all parameters.
    pub r2: f64,
    /// Held-out R² without each parameter (parameter order).
    pub r2_without: Vec<f64>,
    /// `r2 − max(r2_without[k], 0)`: the variance share only parameter k explains.
    pub unique_share: Vec<f64>,
    /// Mean ∂f/∂θ_k over the held-out records × k's prior width, in `unit`.
    pub sweep_effect: Vec<f64>,
}

/// The whole analysis.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Sensitivity {
    /// Parameter names (columns of `params.npy`).
    pub parameters: Vec<String>,
    /// Records fitted.
    pub n_fit: usize,
    /// Records scored.
    pub n_test: usize,
    /// Polynomial degree used.
    pub degree: usize,
    /// Biomarkers first, then signal features.
    pub targets: Vec<TargetSensitivity>,
}

/// Exponent vectors of all monomials of total degree ≤ `degree` in `d` variables.
fn monomials(d: usize, degree: usize) -> Vec<Vec<u8>> {
    let mut out = vec![vec![0u8; d]];
    let mut last = vec![vec![0u8; d]];
    for _ in 0..degree {
        let mut next = Vec::new();
        for m in &last {
            // Only raise variables at or after the last raised one: each monomial once.
            let start = m.iter().rposition(|&e| e > 0).unwrap_or(0);
            for k in start..d {
                let mut e = m.clone();
                e[k] += 1;
                next.push(e);
            }
        }
        out.extend(next.iter().cloned());
        last = next;
    }
    out
}

fn design(x: &[Vec<f64>], terms: &[Vec<u8>]) -> DMatrix<f64> {
    DMatrix::from_fn(x.len(), terms.len(), |i, j| {
        terms[j]
            .iter()
            .zip(&x[i])
            .map(|(&e, &v)| v.powi(e as i32))
            .product()
    })
}

/// ∂/∂x_k of the polynomial with coefficients `c` at `x`.
fn partial(c: &DVector<f64>, terms: &[Vec<u8>], x: &[f64], k: usize) -> f64 {
    terms
        .iter()
        .zip(c.iter())
        .filter(|(t, _)| t[k] > 0)
        .map(|(t, &cj)| {
            let mut v = cj * t[k] as f64;
            for (i, (&e, &xi)) in t.iter().zip(x).enumerate() {
                let e = if i == k { e - 1 } else { e };
                v *= xi.powi(e as i32);
            }
            v
        })
        .sum()
}

/// One set of polynomial terms on the fixed fitting and scoring records: the SVD of the
/// fitting design and the scoring design are shared by every target.
struct Basis {
    terms: Vec<Vec<u8>>,
    svd: nalgebra::SVD<f64, nalgebra::Dyn, nalgebra::Dyn>,
    test: DMatrix<f64>,
}

impl Basis {
    fn new(x_fit: &[Vec<f64>], x_test: &[Vec<f64>], terms: Vec<Vec<u8>>) -> Self {
        Self {
            svd: design(x_fit, &terms).svd(true, true),
            test: design(x_test, &terms),
            terms,
        }
    }

    /// Least-squares coefficients for `y_fit` and their held-out R² on `y_test`.
    fn fit(&self, y_fit: &[f64], y_test: &[f64]) -> Result<(DVector<f64>, f64)> {
        let coef = self
            .svd
            .solve(&DVector::from_column_slice(y_fit), 1e-12)
            .map_err(|e| anyhow::anyhow!("least squares: {e}"))?;
        let pred = &self.test * &coef;
        let mean = y_test.iter().sum::<f64>() / y_test.len() as f64;
        let ss_tot: f64 = y_test.iter().map(|v| (v - mean).powi(2)).sum();
        let ss_res: f64 = y_test
            .iter()
            .zip(pred.iter())
            .map(|(v, p)| (v - p).powi(2))
            .sum();
        let r2 = if ss_tot <= 0.0 {
            f64::NAN
        } else {
            1.0 - ss_res / ss_tot
        };
        Ok((coef, r2))
    }
}

/// Analyses `targets` (name, unit, one value per record) against `params` (one row of
/// parameters per record) on the prior box `bounds` (low, high per parameter).
pub fn analyse(
    names: &[String],
    bounds: &[(f64, f64)],
    params: &[Vec<f64>],
    targets: &[(String, String, Vec<f64>)],
) -> Result<Sensitivity> {
    let d = names.len();
    if bounds.len() != d || params.iter().any(|p| p.len() != d) {
        bail!("sensitivity: {d} parameter names, but other parameter counts in the bounds or rows");
    }
    if let Some((k, _)) = bounds
        .iter()
        .enumerate()
        .find(|(_, (lo, hi))| hi.partial_cmp(lo) != Some(std::cmp::Ordering::Greater))
    {
        bail!("sensitivity: the prior range of {} is empty", names[k]);
    }
    let n = params.len();
    let n_fit = (FIT_FRACTION * n as f64).round() as usize;
    let n_test = n - n_fit;
    let degree = (1..=3)
        .rev()
        .find(|&g| n_fit >= RECORDS_PER_COEFFICIENT * monomials(d, g).len())
        .unwrap_or(0);
    if degree == 0 || n_test < 10 {
        bail!(
            "sensitivity: {n} successful records are too few (need {} to fit a linear model and score it on 20 %)",
            (RECORDS_PER_COEFFICIENT * (d + 1)) as f64 / FIT_FRACTION
        );
    }
    // Scaled to [−1, 1] over the prior box.
    let scaled: Vec<Vec<f64>> = params
        .iter()
        .map(|p| {
            p.iter()
                .zip(bounds)
                .map(|(v, (lo, hi))| 2.0 * (v - lo) / (hi - lo) - 1.0)
                .collect()
        })
        .collect();
    let (x_fit, x_test) = scaled.split_at(n_fit);
    let all_terms = monomials(d, degree);
    let full = Basis::new(x_fit, x_test, all_terms.clone());
    let without: Vec<Basis> = (0..d)
        .map(|k| {
            let terms = all_terms.iter().filter(|t| t[k] == 0).cloned().collect();
            Basis::new(x_fit, x_test, terms)
        })
        .collect();
    let mut out = Vec::with_capacity(targets.len());
    for (name, unit, y) in targets {
        if y.len() != n {
            bail!("sensitivity: {name} has {} values for {n} records", y.len());
        }
        if y.iter().any(|v| !v.is_finite()) {
            bail!("sensitivity: {name} has non-finite values");
        }
        let (y_fit, y_test) = y.split_at(n_fit);
        let (coef, r2_all) = full.fit(y_fit, y_test)?;
        let r2_without = without
            .iter()
            .map(|b| b.fit(y_fit, y_test).map(|(_, r2)| r2))
            .collect::<Result<Vec<_>>>()?;
        // d/dθ = d/dx · 2/width, so the sweep over the width is 2 × mean ∂f/∂x.
        let sweep_effect = (0..d)
            .map(|k| {
                2.0 * x_test
                    .iter()
                    .map(|x| partial(&coef, &full.terms, x, k))
                    .sum::<f64>()
                    / n_test as f64
            })
            .collect();
        let mean = y_test.iter().sum::<f64>() / n_test as f64;
        let std = (y_test.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n_test as f64).sqrt();
        out.push(TargetSensitivity {
            name: name.clone(),
            unit: unit.clone(),
            std,
            r2: r2_all,
            // A fit worse than the mean (R² < 0 held out) explains nothing, not less.
            unique_share: r2_without.iter().map(|w| r2_all - w.max(0.0)).collect(),
            r2_without,
            sweep_effect,
        });
    }
    Ok(Sensitivity {
        parameters: names.to_vec(),
        n_fit,
        n_test,
        degree,
        targets: out,
    })
}

/// Signal features analysed beside the biomarkers: (channel, feature name, unit
/// suffix, function of the record's samples).
type Feature = (&'static str, &'static str, fn(&[f64]) -> f64);

fn ptp(v: &[f64]) -> f64 {
    let (lo, hi) = v
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &x| {
            (l.min(x), h.max(x))
        });
    hi - lo
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

const FEATURES: [Feature; 4] = [
    ("apw", "APW pulse pressure", ptp),
    ("apw", "APW mean", mean),
    ("ppg", "PPG amplitude", ptp),
    ("bcg_hf", "BCG head-foot amplitude", ptp),
];

/// Reads the dataset in `dir` and analyses its biomarkers and signal features.
pub fn sensitivity(dir: &Path) -> Result<Sensitivity> {
    let Some(m) = Manifest::read(dir)? else {
        bail!(
            "{} has no manifest.json: not a cardiotwin dataset",
            dir.display()
        );
    };
    let (nb, np, nc, ns) = (
        m.biomarkers.len(),
        m.params.len(),
        m.channels.len(),
        m.signal_samples,
    );
    let channel = |name: &str| {
        m.channels
            .iter()
            .position(|c| c.name == name)
            .with_context(|| format!("the dataset has no '{name}' channel"))
    };
    let feature_channels = FEATURES
        .iter()
        .map(|(c, _, _)| channel(c))
        .collect::<Result<Vec<_>>>()?;
    let mut params = Vec::new();
    let mut values: Vec<Vec<f64>> = vec![Vec::new(); nb + FEATURES.len()];
    let mut shards = m.shards.clone();
    shards.sort_by_key(|s| s.index);
    for s in &shards {
        let status = read_array(dir, s, "status")?.to_f64();
        let p = read_array(dir, s, "params")?.to_f64();
        let bio = read_array(dir, s, "biomarkers")?.to_f64();
        let sig = read_array(dir, s, "signals")?.to_f64();
        if p.len() != status.len() * np
            || bio.len() != status.len() * nb
            || sig.len() != status.len() * nc * ns
        {
            bail!("shard {}: array sizes disagree with the manifest", s.index);
        }
        for (row, st) in status.iter().enumerate() {
            if *st != 0.0 {
                continue;
            }
            params.push(p[row * np..(row + 1) * np].to_vec());
            for c in 0..nb {
                values[c].push(bio[row * nb + c]);
            }
            for (f, (&ch, (_, _, func))) in feature_channels.iter().zip(&FEATURES).enumerate() {
                let start = (row * nc + ch) * ns;
                values[nb + f].push(func(&sig[start..start + ns]));
            }
        }
    }
    let names: Vec<String> = m.prior.dims.iter().map(|d| d.name.clone()).collect();
    let bounds: Vec<(f64, f64)> = m.prior.dims.iter().map(|d| (d.low, d.high)).collect();
    let mut targets: Vec<(String, String, Vec<f64>)> = m
        .biomarkers
        .iter()
        .zip(values.iter())
        .map(|(c, v)| (c.name.clone(), c.unit.clone(), v.clone()))
        .collect();
    for ((&ch, (_, name, _)), v) in feature_channels
        .iter()
        .zip(&FEATURES)
        .zip(values.iter().skip(nb))
    {
        targets.push((name.to_string(), m.channels[ch].unit.clone(), v.clone()));
    }
    analyse(&names, &bounds, &params, &targets)
}

/// Prints the unique shares (with the sign of the sweep effect) as a table.
pub fn print(s: &Sensitivity) {
    println!(
        "held-out R² of a degree-{} polynomial in the {} parameters ({} records fitted, {} scored);",
        s.degree,
        s.parameters.len(),
        s.n_fit,
        s.n_test
    );
    println!(
        "per parameter: the variance share only it explains, signed by its sweep effect over the prior"
    );
    print!("{:<26} {:>6}", "target", "R²");
    for p in &s.parameters {
        print!(" {p:>8}");
    }
    println!();
    for t in &s.targets {
        print!("{:<26} {:>6.3}", t.name, t.r2);
        for (u, e) in t.unique_share.iter().zip(&t.sweep_effect) {
            let sign = if *e < 0.0 { '-' } else { '+' };
            print!(" {:>8}", format!("{sign}{:.3}", u.max(0.0)));
        }
        println!();
    }
}

/// A unique share below this counts as "does not depend on".
pub const NEGLIGIBLE_SHARE: f64 = 0.01;

/// A biomarker whose polynomial fit explains less than this (held out) is dominated by
/// simulator noise or structure the fit misses; dependence on it is reported as such.
pub const WELL_EXPLAINED_R2: f64 = 0.9;

/// Findings computed from the numbers (`n_biomarkers` = how many of the targets are
/// biomarkers, the rest being signal features): parameters that no well-explained
/// biomarker depends on, and biomarkers other than the parameters themselves that
/// depend on one parameter alone.
pub fn findings(s: &Sensitivity, n_biomarkers: usize) -> Vec<String> {
    let bio = &s.targets[..n_biomarkers.min(s.targets.len())];
    let mut out = Vec::new();
    for (k, p) in s.parameters.iter().enumerate() {
        let dependents: Vec<&TargetSensitivity> = bio
            .iter()
            .filter(|t| t.unique_share[k] >= NEGLIGIBLE_SHARE)
            .collect();
        if dependents.iter().any(|t| t.r2 >= WELL_EXPLAINED_R2) {
            continue;
        }
        let largest = bio.iter().map(|t| t.unique_share[k]).fold(0.0f64, f64::max);
        let noise = if dependents.is_empty() {
            String::new()
        } else {
            format!(
                "; only {}, whose fit R² of {} says {} mostly simulator noise",
                dependents
                    .iter()
                    .map(|t| t.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", "),
                dependents
                    .iter()
                    .map(|t| format!("{:.2}", t.r2))
                    .collect::<Vec<_>>()
                    .join(", "),
                if dependents.len() == 1 {
                    "it is"
                } else {
                    "they are"
                }
            )
        };
        out.push(format!(
            "No biomarker depends on {p} (largest unique share {largest:.3}{noise}): what the signals say about {p} cannot sharpen the biomarkers' posterior, and uncertainty about it costs nothing."
        ));
    }
    for t in bio {
        let relevant: Vec<usize> = (0..s.parameters.len())
            .filter(|&k| t.unique_share[k] >= NEGLIGIBLE_SHARE)
            .collect();
        if let [k] = relevant[..]
            && t.r2 > 0.99
            && t.name != s.parameters[k]
        {
            out.push(format!(
                "{} is a function of {} alone (R² {:.3}, unique share {:.3}): its R² measures how well the signals identify {}.",
                t.name, s.parameters[k], t.r2, t.unique_share[k], s.parameters[k]
            ));
        }
    }
    out
}

/// The analysis as a Markdown section (table of unique shares signed by the sweep,
/// R², and the [`findings`]).
pub fn markdown(s: &Sensitivity, n_biomarkers: usize, figure: Option<&str>) -> String {
    let mut m = format!(
        "\n## What the biomarkers depend on (dataset sensitivity)\n\n\
         A degree-{} polynomial in the {} prior parameters, fitted on {} simulations and \
         scored on {} others (`cardiotwin dataset sensitivity`). Each cell is the variance \
         share only that parameter explains (R² with all parameters minus R² without it), \
         signed by the direction of its average effect across the prior range.\n\n",
        s.degree,
        s.parameters.len(),
        s.n_fit,
        s.n_test
    );
    if let Some(f) = figure {
        m.push_str(&format!("![sensitivity]({f})\n\n"));
    }
    m.push_str("| target | R² |");
    for p in &s.parameters {
        m.push_str(&format!(" {p} |"));
    }
    m.push_str("\n|---|---|");
    m.push_str(&"---|".repeat(s.parameters.len()));
    m.push('\n');
    for t in &s.targets {
        m.push_str(&format!("| {} [{}] | {:.3} |", t.name, t.unit, t.r2));
        for (u, e) in t.unique_share.iter().zip(&t.sweep_effect) {
            let share = u.max(0.0);
            if share < NEGLIGIBLE_SHARE {
                m.push_str(" · |");
            } else {
                m.push_str(&format!(
                    " {}{share:.2} |",
                    if *e < 0.0 { '−' } else { '+' }
                ));
            }
        }
        m.push('\n');
    }
    m.push_str(&format!(
        "\n· = below {NEGLIGIBLE_SHARE}. The first {n_biomarkers} rows are the biomarkers, the rest signal features.\n"
    ));
    let f = findings(s, n_biomarkers);
    if !f.is_empty() {
        m.push('\n');
        for line in f {
            m.push_str(&format!("- {line}\n"));
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    fn uniform(n: usize, d: usize, seed: u64) -> Vec<Vec<f64>> {
        let mut rng = crate::util::rng::Rng::derived(&[seed]);
        (0..n)
            .map(|_| (0..d).map(|_| rng.uniform()).collect())
            .collect()
    }

    #[test]
    fn monomials_are_counted_once() {
        // C(d + g, g): 1 + 7 + 28 + 84 for a cubic in 7 variables.
        assert_eq!(monomials(7, 3).len(), 120);
        assert_eq!(monomials(7, 1).len(), 8);
        assert_eq!(monomials(2, 2).len(), 6);
    }

    #[test]
    fn recovers_known_dependence_and_sweep() {
        let names: Vec<String> = (0..4).map(|k| format!("p{k}")).collect();
        // p1 on [10, 30]: a sweep of 20 in parameter units.
        let bounds = vec![(0.0, 1.0), (10.0, 30.0), (0.0, 1.0), (-1.0, 1.0)];
        let raw = uniform(1000, 4, 7);
        let params: Vec<Vec<f64>> = raw
            .iter()
            .map(|u| {
                u.iter()
                    .zip(&bounds)
                    .map(|(v, (lo, hi))| lo + v * (hi - lo))
                    .collect()
            })
            .collect();
        let y_lin: Vec<f64> = params.iter().map(|p| 3.0 * p[1] - 2.0 * p[3]).collect();
        let y_sq: Vec<f64> = params.iter().map(|p| p[0] * p[0]).collect();
        let targets = vec![
            ("lin".to_string(), "u".to_string(), y_lin),
            ("sq".to_string(), "u".to_string(), y_sq),
        ];
        let s = analyse(&names, &bounds, &params, &targets).expect("analysis");
        assert_eq!((s.degree, s.n_fit, s.n_test), (3, 800, 200));
        let lin = &s.targets[0];
        assert!(lin.r2 > 1.0 - 1e-9, "{}", lin.r2);
        // Sweeping p1 over 20 adds 60; p3 over 2 subtracts 4; p0 and p2 do nothing.
        assert!(
            (lin.sweep_effect[1] - 60.0).abs() < 1e-6,
            "{:?}",
            lin.sweep_effect
        );
        assert!((lin.sweep_effect[3] + 4.0).abs() < 1e-6);
        assert!(lin.sweep_effect[0].abs() < 1e-6 && lin.sweep_effect[2].abs() < 1e-6);
        assert!(lin.unique_share[0].abs() < 1e-6 && lin.unique_share[2].abs() < 1e-6);
        assert!(lin.unique_share[1] > 0.9 && lin.unique_share[3] > 0.001);
        // p0² over [0, 1]: the average slope 2·p0 over the sweep is 1.
        let sq = &s.targets[1];
        assert!(
            (sq.sweep_effect[0] - 1.0).abs() < 0.05,
            "{:?}",
            sq.sweep_effect
        );
        assert!(sq.unique_share[0] > 0.99);
    }

    #[test]
    fn too_few_records_or_bad_input_are_named() {
        let names = vec!["a".to_string()];
        let bounds = vec![(0.0, 1.0)];
        let params = uniform(12, 1, 1);
        let y = vec![("y".to_string(), "u".to_string(), vec![0.0; 12])];
        let e = analyse(&names, &bounds, &params, &y)
            .unwrap_err()
            .to_string();
        assert!(e.contains("too few"), "{e}");
        let params = uniform(100, 1, 1);
        let y = vec![("y".to_string(), "u".to_string(), vec![f64::NAN; 100])];
        let e = analyse(&names, &bounds, &params, &y)
            .unwrap_err()
            .to_string();
        assert!(e.contains("y has non-finite"), "{e}");
        let e = analyse(&names, &[(1.0, 1.0)], &params, &y)
            .unwrap_err()
            .to_string();
        assert!(e.contains("prior range of a is empty"), "{e}");
    }

    #[test]
    fn findings_name_unused_parameters_and_single_parameter_biomarkers() {
        let names: Vec<String> = ["a", "b", "c"].iter().map(|s| s.to_string()).collect();
        let bounds = vec![(0.0, 1.0); 3];
        let params = uniform(600, 3, 3);
        let only_a: Vec<f64> = params.iter().map(|p| 2.0 * p[0]).collect();
        let a_and_b: Vec<f64> = params.iter().map(|p| p[0] * p[1]).collect();
        let feature: Vec<f64> = params.iter().map(|p| p[2]).collect();
        let targets = vec![
            ("x".to_string(), "u".to_string(), only_a),
            ("y".to_string(), "u".to_string(), a_and_b),
            ("feature".to_string(), "u".to_string(), feature),
        ];
        let s = analyse(&names, &bounds, &params, &targets).expect("analysis");
        // c drives only the signal feature, which is not a biomarker.
        let f = findings(&s, 2);
        assert_eq!(f.len(), 2, "{f:?}");
        assert!(f[0].starts_with("No biomarker depends on c "), "{f:?}");
        assert!(f[1].starts_with("x is a function of a alone"), "{f:?}");
        let md = markdown(&s, 2, Some("sensitivity.png"));
        assert!(md.contains("| x [u] | 1.000 | +0.9"), "{md}");
        assert!(
            md.contains("| feature [u] | 1.000 | · | · | +1.00 |"),
            "{md}"
        );
        assert!(md.contains("![sensitivity](sensitivity.png)"));
    }
}
