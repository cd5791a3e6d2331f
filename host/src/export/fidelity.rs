//! Fidelity of the quantised posterior: on test cases, the f32 reference posterior
//! against the quantised one, per biomarker MACE (coverage at the nine levels) and R²
//! of the mode (the highest-density draw), with the metric functions of
//! [`crate::eval::metrics`].
//!
//! Both posteriors draw case i's samples with the same seed (`derive_seed([seed, i])`)
//! from the same generator, so they share their base noise (common random numbers) and
//! the differences measure the quantisation, not Monte-Carlo noise. The issue's
//! tolerances are |ΔMACE| ≤ [`MACE_TOLERANCE`] and |ΔR²| ≤ [`R2_TOLERANCE`]; a
//! biomarker outside either is flagged.
//!
//! Common random numbers remove most but not all of the sampling noise from a Δ: the
//! draws a tiny density change reorders still depend on the seed. The table is
//! therefore the mean over [`DEFAULT_SEEDS`] sampling seeds (`seed`, `seed + 1`, …),
//! each a common-random-number pair, with the standard error of each Δ beside it; the
//! tolerances apply to the mean.
//!
//! The mode (argmax of the density over the draws) is a noisy point estimate: a tiny
//! change of the density reorders near-equal draws and moves the argmax far, so its R²
//! differs between two seeds of the *same* float model by more than the 0.005
//! tolerance at a few hundred draws (the noise-floor columns show by how much). The
//! table therefore also gives R² of the posterior median, which quantisation moves
//! only as much as it moves the draws.

use crate::eval::metrics::{self, LEVELS};
use crate::eval::nan;
use crate::npe::Samples;
use crate::util::rng::derive_seed;
use anyhow::{Result, bail};
use serde::{Deserialize, Serialize};

/// Largest tolerated |ΔMACE| per biomarker.
pub const MACE_TOLERANCE: f64 = 0.01;
/// Largest tolerated |ΔR²| per biomarker.
pub const R2_TOLERANCE: f64 = 0.005;
/// Sampling seeds the table averages over by default.
pub const DEFAULT_SEEDS: usize = 5;

/// The seed of test case `case`'s draws.
pub fn case_seed(seed: u64, case: usize) -> u64 {
    derive_seed(&[seed, case as u64])
}

/// The sampling seed of the noise-floor run (the f32 posterior drawn again).
pub fn reseeded(seed: u64) -> u64 {
    derive_seed(&[seed, 0x0015_EED5])
}

/// One biomarker's row of the fidelity table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FidelityRow {
    /// Biomarker key.
    pub biomarker: String,
    /// Unit.
    pub unit: String,
    /// MACE of the f32 reference posterior (null for a biomarker constant over the
    /// test set).
    #[serde(with = "nan")]
    pub float_mace: f64,
    /// MACE of the quantised posterior.
    #[serde(with = "nan")]
    pub quant_mace: f64,
    /// `quant_mace − float_mace`.
    #[serde(with = "nan")]
    pub delta_mace: f64,
    /// Standard error of `delta_mace` over the sampling seeds (null with one seed).
    #[serde(with = "nan", default = "nan_default")]
    pub delta_mace_se: f64,
    /// R² of the f32 posterior's mode.
    #[serde(with = "nan")]
    pub float_r2: f64,
    /// R² of the quantised posterior's mode.
    #[serde(with = "nan")]
    pub quant_r2: f64,
    /// `quant_r2 − float_r2`.
    #[serde(with = "nan")]
    pub delta_r2: f64,
    /// Standard error of `delta_r2` over the sampling seeds (null with one seed).
    #[serde(with = "nan", default = "nan_default")]
    pub delta_r2_se: f64,
    /// RMS over all draws of (quantised − f32 draw) — with common random numbers the
    /// per-draw quantisation error — in units of the f32 posterior's width (RMS over
    /// cases of the within-case standard deviation). Coverage moves when this is not
    /// small, however small the error is against the prior.
    #[serde(with = "nan")]
    pub draw_rms_over_posterior_sd: f64,
    /// R² of the f32 posterior's median (a stable point estimate; see the module docs).
    #[serde(with = "nan", default = "nan_default")]
    pub float_r2_median: f64,
    /// R² of the quantised posterior's median.
    #[serde(with = "nan", default = "nan_default")]
    pub quant_r2_median: f64,
    /// `quant_r2_median − float_r2_median`.
    #[serde(with = "nan", default = "nan_default")]
    pub delta_r2_median: f64,
    /// Monte-Carlo noise floor: MACE of the f32 posterior drawn with other seeds
    /// minus `float_mace` (null when not computed).
    #[serde(with = "nan")]
    pub mc_delta_mace: f64,
    /// The same for R² of the mode.
    #[serde(with = "nan")]
    pub mc_delta_r2: f64,
    /// |ΔMACE| or |ΔR²| outside the tolerance.
    pub flagged: bool,
}

fn nan_default() -> f64 {
    f64::NAN
}

fn one() -> usize {
    1
}

/// Mean and standard error of the mean (NaN with fewer than two values).
fn mean_se(v: &[f64]) -> (f64, f64) {
    let (m, sd) = metrics::mean_sd(v);
    let se = if v.len() > 1 {
        sd / (v.len() as f64).sqrt()
    } else {
        f64::NAN
    };
    (m, se)
}

/// The fidelity table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Fidelity {
    /// What the f32 posterior is.
    pub reference: String,
    /// What the quantised posterior is.
    pub quantised: String,
    /// Test cases.
    pub n_test: usize,
    /// Draws per case.
    pub samples: usize,
    /// Sampling seed (case i uses `derive_seed([seed, i])` in both posteriors).
    pub seed: u64,
    /// Sampling seeds averaged over (`seed`, `seed + 1`, …).
    #[serde(default = "one")]
    pub seeds: usize,
    /// Window offset of the test windows.
    pub offset: u64,
    /// Tolerance on |ΔMACE|.
    pub mace_tolerance: f64,
    /// Tolerance on |ΔR²|.
    pub r2_tolerance: f64,
    /// One row per biomarker, model order.
    pub rows: Vec<FidelityRow>,
    /// Mean MACE over biomarkers, f32 and quantised.
    #[serde(with = "nan::vec")]
    pub mace_overall: Vec<f64>,
    /// Mean R² over biomarkers, f32 and quantised.
    #[serde(with = "nan::vec")]
    pub r2_overall: Vec<f64>,
    /// Largest |ΔMACE|.
    #[serde(with = "nan")]
    pub max_abs_delta_mace: f64,
    /// Largest |ΔR²|.
    #[serde(with = "nan")]
    pub max_abs_delta_r2: f64,
    /// Largest |ΔMACE| and |ΔR²| between the f32 posterior and itself with other
    /// seeds (the Monte-Carlo noise floor; null when not computed).
    #[serde(with = "nan::vec")]
    pub mc_max_abs_delta: Vec<f64>,
    /// Flagged biomarkers.
    pub flagged: Vec<String>,
    /// No biomarker flagged.
    pub passes: bool,
    /// Draws with a non-finite value (f32, quantised).
    pub nonfinite_draws: [u64; 2],
    /// Wall seconds of the f32, the quantised and the reseeded f32 sampling.
    pub seconds: [f64; 3],
}

/// Draws of one case: `(samples n×dim physical, log q per draw)`.
pub type Draws = (Vec<f32>, Vec<f32>);

/// Per-case draws (case order) → [`Samples`] with `n` draws of `dim` biomarkers each.
pub fn samples_from_draws(draws: Vec<Draws>, n: usize, dim: usize) -> Result<Samples> {
    let n_cases = draws.len();
    let mut out = Samples {
        n_obs: n_cases,
        n_samples: n,
        dim,
        theta: Vec::with_capacity(n_cases * n * dim),
        log_prob: Vec::with_capacity(n_cases * n),
    };
    for (case, (th, lq)) in draws.into_iter().enumerate() {
        if th.len() != n * dim || lq.len() != n {
            bail!(
                "case {case}: {} values and {} densities for {n} draws of {dim} biomarkers",
                th.len(),
                lq.len()
            );
        }
        out.theta.extend(th.iter().map(|&v| f64::from(v)));
        out.log_prob.extend(lq.iter().map(|&v| f64::from(v)));
    }
    Ok(out)
}

/// Per-biomarker MACE (NaN where the truth is constant) and R² of the mode.
fn mace_r2(samples: &Samples, truth: &[f64], constant: &[bool]) -> (Vec<f64>, Vec<f64>) {
    let cov = metrics::coverage(samples, truth, &LEVELS);
    let mace = cov
        .iter()
        .zip(constant)
        .map(|(c, &k)| {
            if k {
                f64::NAN
            } else {
                metrics::mace(c, &LEVELS)
            }
        })
        .collect();
    let r2 = metrics::r2(&samples.mode(), truth, samples.dim);
    (mace, r2)
}

/// Per-biomarker R² of the posterior median.
fn r2_median(samples: &Samples, truth: &[f64]) -> Vec<f64> {
    let d = samples.dim;
    let mut med = Vec::with_capacity(samples.n_obs * d);
    for i in 0..samples.n_obs {
        for j in 0..d {
            med.push(metrics::quantile_sorted(
                &metrics::sorted_marginal(samples, i, j),
                0.5,
            ));
        }
    }
    metrics::r2(&med, truth, d)
}

/// RMS over all finite draw pairs of biomarker `j` of (b − a).
fn draw_rms(a: &Samples, b: &Samples, j: usize) -> f64 {
    let d = a.dim;
    let (mut acc, mut cnt) = (0.0f64, 0usize);
    for (x, y) in a
        .theta
        .iter()
        .skip(j)
        .step_by(d)
        .zip(b.theta.iter().skip(j).step_by(d))
    {
        let e = y - x;
        if e.is_finite() {
            acc += e * e;
            cnt += 1;
        }
    }
    if cnt == 0 {
        f64::NAN
    } else {
        (acc / cnt as f64).sqrt()
    }
}

/// RMS over cases of the within-case standard deviation of biomarker `j`.
fn posterior_sd(s: &Samples, j: usize) -> f64 {
    let var: Vec<f64> = (0..s.n_obs)
        .map(|i| {
            let sd = metrics::mean_sd(&metrics::sorted_marginal(s, i, j)).1;
            sd * sd
        })
        .collect();
    metrics::mean_sd(&var).0.sqrt()
}

fn nonfinite(s: &Samples) -> u64 {
    s.theta
        .chunks_exact(s.dim.max(1))
        .filter(|r| r.iter().any(|v| !v.is_finite()))
        .count() as u64
}

/// Inputs of [`compare`] besides the draws.
pub struct CompareInfo<'a> {
    /// Biomarker keys.
    pub names: &'a [String],
    /// Units.
    pub units: &'a [String],
    /// Truths `[case][dim]`.
    pub truth: &'a [f64],
    /// What the f32 posterior is.
    pub reference: String,
    /// What the quantised posterior is.
    pub quantised: String,
    /// Sampling seed.
    pub seed: u64,
    /// Test window offset.
    pub offset: u64,
    /// Wall seconds of the f32, quantised and reseeded f32 samplings.
    pub seconds: [f64; 3],
}

/// The fidelity table of quantised draws against f32 draws, one `(float, quant)` pair
/// per sampling seed (same cases, same draw count; the first pair is the base seed).
///
/// `float_reseeded`, if given, is the f32 posterior drawn again with other seeds: its
/// differences from the first pair's `float` are the Monte-Carlo noise floor of the
/// metrics at this draw count for one seed (what any sampler differs by from itself),
/// reported beside the quantisation's.
pub fn compare(
    pairs: &[(Samples, Samples)],
    float_reseeded: Option<&Samples>,
    info: &CompareInfo<'_>,
) -> Result<Fidelity> {
    let Some((float, quant)) = pairs.first() else {
        bail!("fidelity: no posterior pairs to compare");
    };
    let d = float.dim;
    let n = float.n_obs;
    let same = |s: &Samples| s.dim == d && s.n_obs == n && s.n_samples == float.n_samples;
    if !pairs.iter().all(|(f, q)| same(f) && same(q)) || !float_reseeded.is_none_or(same) {
        bail!("fidelity: the posteriors were sampled on different shapes");
    }
    if info.truth.len() != n * d || info.names.len() != d || info.units.len() != d {
        bail!("fidelity: truths/names do not match {n} cases of {d} biomarkers");
    }
    let sd: Vec<f64> = (0..d)
        .map(|j| {
            let col: Vec<f64> = (0..n).map(|i| info.truth[i * d + j]).collect();
            metrics::mean_sd(&col).1
        })
        .collect();
    let constant: Vec<bool> = sd.iter().map(|s| !(s.is_finite() && *s > 0.0)).collect();
    // Per seed: [float mace, quant mace, float r2, quant r2, float r2 med, quant r2 med].
    let per_seed: Vec<[Vec<f64>; 6]> = pairs
        .iter()
        .map(|(f, q)| {
            let (fm, fr) = mace_r2(f, info.truth, &constant);
            let (qm, qr) = mace_r2(q, info.truth, &constant);
            [
                fm,
                qm,
                fr,
                qr,
                r2_median(f, info.truth),
                r2_median(q, info.truth),
            ]
        })
        .collect();
    let col = |k: usize, j: usize| -> Vec<f64> { per_seed.iter().map(|p| p[k][j]).collect() };
    let mean = |k: usize, j: usize| metrics::mean_sd(&col(k, j)).0;
    let delta = |a: usize, b: usize, j: usize| -> (f64, f64) {
        let v: Vec<f64> = per_seed.iter().map(|p| p[b][j] - p[a][j]).collect();
        mean_se(&v)
    };
    let (rm, rr) = match float_reseeded {
        Some(r) => mace_r2(r, info.truth, &constant),
        None => (vec![f64::NAN; d], vec![f64::NAN; d]),
    };
    let mut rows = Vec::with_capacity(d);
    for j in 0..d {
        let ((dm, dm_se), (dr, dr_se)) = (delta(0, 1, j), delta(2, 3, j));
        let rms = draw_rms(float, quant, j) / posterior_sd(float, j);
        let rms = if constant[j] { f64::NAN } else { rms };
        let flagged = dm.abs() > MACE_TOLERANCE || dr.abs() > R2_TOLERANCE;
        rows.push(FidelityRow {
            biomarker: info.names[j].clone(),
            unit: info.units[j].clone(),
            float_mace: mean(0, j),
            quant_mace: mean(1, j),
            delta_mace: dm,
            delta_mace_se: dm_se,
            float_r2: mean(2, j),
            quant_r2: mean(3, j),
            delta_r2: dr,
            delta_r2_se: dr_se,
            float_r2_median: mean(4, j),
            quant_r2_median: mean(5, j),
            delta_r2_median: delta(4, 5, j).0,
            draw_rms_over_posterior_sd: rms,
            mc_delta_mace: rm[j] - per_seed[0][0][j],
            mc_delta_r2: rr[j] - per_seed[0][2][j],
            flagged,
        });
    }
    let max_abs = |v: &dyn Fn(&FidelityRow) -> f64| {
        rows.iter()
            .map(v)
            .filter(|x| x.is_finite())
            .fold(0.0f64, |m, x| m.max(x.abs()))
    };
    let flagged: Vec<String> = rows
        .iter()
        .filter(|r| r.flagged)
        .map(|r| r.biomarker.clone())
        .collect();
    Ok(Fidelity {
        reference: info.reference.clone(),
        quantised: info.quantised.clone(),
        n_test: n,
        samples: float.n_samples,
        seed: info.seed,
        offset: info.offset,
        mace_tolerance: MACE_TOLERANCE,
        r2_tolerance: R2_TOLERANCE,
        seeds: pairs.len(),
        mace_overall: vec![
            metrics::mean_sd(&rows.iter().map(|r| r.float_mace).collect::<Vec<_>>()).0,
            metrics::mean_sd(&rows.iter().map(|r| r.quant_mace).collect::<Vec<_>>()).0,
        ],
        r2_overall: vec![
            metrics::mean_sd(&rows.iter().map(|r| r.float_r2).collect::<Vec<_>>()).0,
            metrics::mean_sd(&rows.iter().map(|r| r.quant_r2).collect::<Vec<_>>()).0,
        ],
        max_abs_delta_mace: max_abs(&|r| r.delta_mace),
        max_abs_delta_r2: max_abs(&|r| r.delta_r2),
        mc_max_abs_delta: if float_reseeded.is_some() {
            vec![max_abs(&|r| r.mc_delta_mace), max_abs(&|r| r.mc_delta_r2)]
        } else {
            vec![f64::NAN, f64::NAN]
        },
        passes: flagged.is_empty(),
        flagged,
        rows,
        nonfinite_draws: [nonfinite(float), nonfinite(quant)],
        seconds: info.seconds,
    })
}

fn cell(v: f64, w: usize, p: usize) -> String {
    if v.is_finite() {
        format!("{v:>w$.p$}")
    } else {
        format!("{:>w$}", "-")
    }
}

/// The table as text (one line per biomarker, then the overall means).
pub fn table(f: &Fidelity) -> String {
    let seeds = if f.seeds > 1 {
        format!(
            "mean over seeds {}..={}",
            f.seed,
            f.seed + f.seeds as u64 - 1
        )
    } else {
        format!("seed {}", f.seed)
    };
    let mut s = format!(
        "fidelity on {} test cases × {} draws ({seeds}): {} vs {}\n",
        f.n_test, f.samples, f.reference, f.quantised
    );
    s.push_str(&format!(
        "{:<9} {:>12} {:>8} {:>8} {:>8} {:>7} {:>8} {:>8} {:>8} {:>7} {:>9} {:>9} {:>8} {:>8}  flag\n",
        "biomarker",
        "unit",
        "MACE f32",
        "MACE q",
        "ΔMACE",
        "± se",
        "R² f32",
        "R² q",
        "ΔR²",
        "± se",
        "ΔR² med",
        "rms/width",
        "MC ΔMACE",
        "MC ΔR²"
    ));
    for r in &f.rows {
        s.push_str(&format!(
            "{:<9} {:>12} {} {} {} {} {} {} {} {} {} {} {} {}  {}\n",
            r.biomarker,
            r.unit,
            cell(r.float_mace, 8, 4),
            cell(r.quant_mace, 8, 4),
            cell(r.delta_mace, 8, 4),
            cell(r.delta_mace_se, 7, 4),
            cell(r.float_r2, 8, 4),
            cell(r.quant_r2, 8, 4),
            cell(r.delta_r2, 8, 4),
            cell(r.delta_r2_se, 7, 4),
            cell(r.delta_r2_median, 9, 4),
            cell(r.draw_rms_over_posterior_sd, 9, 4),
            cell(r.mc_delta_mace, 8, 4),
            cell(r.mc_delta_r2, 8, 4),
            if r.flagged { "!" } else { "" }
        ));
    }
    s.push_str(&format!(
        "{:<9} {:>12} {} {} {} {:>7} {} {} {}\n",
        "mean",
        "",
        cell(f.mace_overall[0], 8, 4),
        cell(f.mace_overall[1], 8, 4),
        cell(f.mace_overall[1] - f.mace_overall[0], 8, 4),
        "",
        cell(f.r2_overall[0], 8, 4),
        cell(f.r2_overall[1], 8, 4),
        cell(f.r2_overall[1] - f.r2_overall[0], 8, 4),
    ));
    if f.mc_max_abs_delta.iter().all(|v| v.is_finite()) {
        s.push_str(&format!(
            "Monte-Carlo noise floor of one seed (f32 vs f32 with other seeds): max |ΔMACE| {:.4}, max |ΔR²| {:.4}\n",
            f.mc_max_abs_delta[0], f.mc_max_abs_delta[1]
        ));
    }
    if f.passes {
        s.push_str(&format!(
            "all biomarkers within |ΔMACE| ≤ {} and |ΔR²| ≤ {} (max {:.4}, {:.4})\n",
            f.mace_tolerance, f.r2_tolerance, f.max_abs_delta_mace, f.max_abs_delta_r2
        ));
    } else {
        s.push_str(&format!(
            "FLAGGED (|ΔMACE| > {} or |ΔR²| > {}): {}\n",
            f.mace_tolerance,
            f.r2_tolerance,
            f.flagged.join(", ")
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One biomarker, `truth.len()` cases, three draws each around `centre + shift`
    /// (the middle one the mode).
    fn draws(truth: &[f64], shift: &[f64]) -> Samples {
        let mut theta = Vec::new();
        let mut log_prob = Vec::new();
        for (t, s) in truth.iter().zip(shift) {
            theta.extend([t + s - 0.5, t + s, t + s + 0.5]);
            log_prob.extend([-1.0, 0.0, -1.0]);
        }
        Samples {
            n_obs: truth.len(),
            n_samples: 3,
            dim: 1,
            theta,
            log_prob,
        }
    }

    fn info<'a>(names: &'a [String], truth: &'a [f64]) -> CompareInfo<'a> {
        CompareInfo {
            names,
            units: names,
            truth,
            reference: "f".into(),
            quantised: "q".into(),
            seed: 0,
            offset: 0,
            seconds: [0.0; 3],
        }
    }

    #[test]
    fn the_table_is_the_mean_over_seeds_with_its_standard_error() {
        let truth = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0];
        let names = ["b".to_string()];
        let zero = [0.0; 6];
        let noisy = [0.3, -0.2, 0.4, -0.1, 0.2, -0.4];
        let exact = (draws(&truth, &zero), draws(&truth, &zero));
        let off = (draws(&truth, &zero), draws(&truth, &noisy));
        let one = compare(std::slice::from_ref(&off), None, &info(&names, &truth)).unwrap();
        let d = one.rows[0].delta_r2;
        assert!(d < -0.01, "a shifted mode loses R²: {d}");
        assert!(one.rows[0].delta_r2_se.is_nan());
        assert_eq!(one.seeds, 1);
        let two = compare(&[exact, off], None, &info(&names, &truth)).unwrap();
        let r = &two.rows[0];
        assert_eq!(two.seeds, 2);
        assert!(
            (r.delta_r2 - d / 2.0).abs() < 1e-12,
            "{} vs {}",
            r.delta_r2,
            d / 2.0
        );
        // Two values 0 and d: sd |d|/√2, standard error |d|/2.
        assert!((r.delta_r2_se - d.abs() / 2.0).abs() < 1e-12);
        assert!((r.quant_r2 - r.float_r2 - r.delta_r2).abs() < 1e-12);
        assert_eq!(r.flagged, r.delta_r2.abs() > R2_TOLERANCE);
        assert!(compare(&[], None, &info(&names, &truth)).is_err());
    }
}
