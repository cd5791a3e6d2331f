//! Calibration and accuracy metrics on posterior draws (pure functions, no I/O).
//!
//! Every function takes draws as [`Samples`] (`theta` is `[obs][sample][dim]` flat) and
//! truths as `[obs][dim]` flat, so tests can feed exact posteriors of analytic models.
//!
//! - [`coverage`]: for each biomarker and level c, the fraction of cases whose truth
//!   lies in the central equal-tailed c-interval of the marginal draws (quantiles by
//!   linear interpolation between order statistics, NumPy's default); [`mace`] is the
//!   mean of |Ĉ(c) − c| over the levels (paper §II.H, K = 9).
//! - [`r2`]: coefficient of determination 1 − SS_res/SS_tot of a point estimate (the
//!   highest-density draw, [`Samples::mode`]; or, as a diagnostic, the marginal
//!   [`posterior_median`]); [`r2_pearson`]: squared correlation.
//! - [`interval_widths`]: width of the central c-interval per case.
//! - [`sbc_ranks`], [`rank_histogram`], [`chi_square_uniform`]: simulation-based
//!   calibration (Talts et al. 2018) with a χ² uniformity test.
//! - [`tarp`]: expected coverage of random-reference-point regions (Lemos et al. 2023).
//! - [`contraction`]: 1 − posterior variance / prior variance.
//! - [`bimodality_coefficient`]: Sarle's coefficient (> 5/9 suggests multimodality).
//! - [`compute_metrics`]: all of them for one model's draws, as one [`Metrics`].

use super::nan;
use crate::npe::Samples;
use crate::util::rng::Rng;
use serde::{Deserialize, Serialize};

/// The paper's nine nominal levels 0.1, …, 0.9.
pub const LEVELS: [f64; 9] = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9];

/// Sarle's bimodality coefficient of a uniform distribution; larger values suggest
/// more than one mode (or strong skew).
pub const BIMODALITY_THRESHOLD: f64 = 5.0 / 9.0;

/// The draws of one observation and biomarker, finite ones only, sorted.
pub fn sorted_marginal(samples: &Samples, obs: usize, j: usize) -> Vec<f64> {
    let d = samples.dim;
    let mut v: Vec<f64> = samples
        .of(obs)
        .chunks_exact(d)
        .map(|row| row[j])
        .filter(|x| x.is_finite())
        .collect();
    v.sort_by(f64::total_cmp);
    v
}

pub use cardiotwin_sim::util::quantile_sorted;

/// The central equal-tailed interval of level `c`: quantiles (1 − c)/2 and (1 + c)/2.
pub fn central_interval(sorted: &[f64], c: f64) -> (f64, f64) {
    (
        quantile_sorted(sorted, (1.0 - c) / 2.0),
        quantile_sorted(sorted, (1.0 + c) / 2.0),
    )
}

fn check_shapes(samples: &Samples, truth: &[f64]) {
    assert_eq!(
        truth.len(),
        samples.n_obs * samples.dim,
        "truth must be [obs][dim]"
    );
}

/// Empirical coverage `[dim][level]`: the fraction of observations whose truth lies in
/// the central `levels[k]` interval of its marginal draws (interval ends included).
pub fn coverage(samples: &Samples, truth: &[f64], levels: &[f64]) -> Vec<Vec<f64>> {
    check_shapes(samples, truth);
    let d = samples.dim;
    let mut hits = vec![vec![0u64; levels.len()]; d];
    for i in 0..samples.n_obs {
        for j in 0..d {
            let s = sorted_marginal(samples, i, j);
            let t = truth[i * d + j];
            for (k, &c) in levels.iter().enumerate() {
                let (lo, hi) = central_interval(&s, c);
                if t >= lo && t <= hi {
                    hits[j][k] += 1;
                }
            }
        }
    }
    let n = samples.n_obs.max(1) as f64;
    hits.into_iter()
        .map(|h| h.into_iter().map(|x| x as f64 / n).collect())
        .collect()
}

/// Mean absolute coverage error: mean over levels of |Ĉ(c) − c|.
pub fn mace(coverage: &[f64], levels: &[f64]) -> f64 {
    assert_eq!(coverage.len(), levels.len());
    coverage
        .iter()
        .zip(levels)
        .map(|(c, l)| (c - l).abs())
        .sum::<f64>()
        / levels.len().max(1) as f64
}

/// Standard deviation (n − 1) of |Ĉ(c) − c| over the levels (a candidate for the
/// "±" of the paper's Table 2, which the paper does not define).
pub fn mace_level_sd(coverage: &[f64], levels: &[f64]) -> f64 {
    let e: Vec<f64> = coverage
        .iter()
        .zip(levels)
        .map(|(c, l)| (c - l).abs())
        .collect();
    mean_sd(&e).1
}

/// Mean and sample standard deviation (n − 1; NaN for fewer than two values) of the
/// finite values.
pub fn mean_sd(v: &[f64]) -> (f64, f64) {
    let f: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if f.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = f.len() as f64;
    let m = f.iter().sum::<f64>() / n;
    if f.len() < 2 {
        return (m, f64::NAN);
    }
    let var = f.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0);
    (m, var.sqrt())
}

/// Median of the finite values (NaN for none).
pub fn median(v: &[f64]) -> f64 {
    let mut f: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    f.sort_by(f64::total_cmp);
    quantile_sorted(&f, 0.5)
}

/// Marginal posterior median of each observation and biomarker (finite draws only;
/// NaN where there are none), `[obs][dim]` flat.
pub fn posterior_median(samples: &Samples) -> Vec<f64> {
    let mut out = Vec::with_capacity(samples.n_obs * samples.dim);
    for i in 0..samples.n_obs {
        for j in 0..samples.dim {
            out.push(quantile_sorted(&sorted_marginal(samples, i, j), 0.5));
        }
    }
    out
}

/// Coefficient of determination per biomarker, `1 − Σ(ŷ − y)² / Σ(y − ȳ)²`, for point
/// estimates `pred` and truths `truth` (both `[obs][dim]`). NaN where the truth is
/// constant.
pub fn r2(pred: &[f64], truth: &[f64], dim: usize) -> Vec<f64> {
    assert_eq!(pred.len(), truth.len());
    let n = truth.len() / dim.max(1);
    (0..dim)
        .map(|j| {
            let y: Vec<f64> = (0..n).map(|i| truth[i * dim + j]).collect();
            let mean = y.iter().sum::<f64>() / n.max(1) as f64;
            let ss_tot: f64 = y.iter().map(|v| (v - mean).powi(2)).sum();
            let ss_res: f64 = (0..n)
                .map(|i| (pred[i * dim + j] - truth[i * dim + j]).powi(2))
                .sum();
            if ss_tot <= 1e-300 || !ss_res.is_finite() {
                f64::NAN
            } else {
                1.0 - ss_res / ss_tot
            }
        })
        .collect()
}

/// Squared Pearson correlation between `pred` and `truth` per biomarker (the R² of a
/// least-squares line through the points; ≥ the coefficient of determination).
pub fn r2_pearson(pred: &[f64], truth: &[f64], dim: usize) -> Vec<f64> {
    assert_eq!(pred.len(), truth.len());
    let n = truth.len() / dim.max(1);
    (0..dim)
        .map(|j| {
            let x: Vec<f64> = (0..n).map(|i| pred[i * dim + j]).collect();
            let y: Vec<f64> = (0..n).map(|i| truth[i * dim + j]).collect();
            let mx = x.iter().sum::<f64>() / n.max(1) as f64;
            let my = y.iter().sum::<f64>() / n.max(1) as f64;
            let sxy: f64 = x.iter().zip(&y).map(|(a, b)| (a - mx) * (b - my)).sum();
            let sxx: f64 = x.iter().map(|a| (a - mx).powi(2)).sum();
            let syy: f64 = y.iter().map(|b| (b - my).powi(2)).sum();
            if sxx <= 1e-300 || syy <= 1e-300 {
                f64::NAN
            } else {
                sxy * sxy / (sxx * syy)
            }
        })
        .collect()
}

/// Width of the central `level` interval, `[dim][obs]`.
pub fn interval_widths(samples: &Samples, level: f64) -> Vec<Vec<f64>> {
    let d = samples.dim;
    let mut out = vec![Vec::with_capacity(samples.n_obs); d];
    for i in 0..samples.n_obs {
        for (j, col) in out.iter_mut().enumerate() {
            let s = sorted_marginal(samples, i, j);
            let (lo, hi) = central_interval(&s, level);
            col.push(hi - lo);
        }
    }
    out
}

/// SBC rank of each truth among its draws, `[dim][obs]`: the number of draws below
/// the truth (0 ..= n_samples); ties between a draw and the truth count as half, a
/// deterministic mid-rank (rounded down) so that a point mass does not pile up at 0.
pub fn sbc_ranks(samples: &Samples, truth: &[f64]) -> Vec<Vec<usize>> {
    check_shapes(samples, truth);
    let d = samples.dim;
    let mut out = vec![Vec::with_capacity(samples.n_obs); d];
    for i in 0..samples.n_obs {
        let draws = samples.of(i);
        for (j, col) in out.iter_mut().enumerate() {
            let t = truth[i * d + j];
            let (mut below, mut tie) = (0usize, 0usize);
            for row in draws.chunks_exact(d) {
                if row[j] < t {
                    below += 1;
                } else if row[j] == t {
                    tie += 1;
                }
            }
            col.push(below + tie / 2);
        }
    }
    out
}

/// Histogram of ranks in `0 ..= n_samples` over `bins` equal bins.
pub fn rank_histogram(ranks: &[usize], n_samples: usize, bins: usize) -> Vec<u64> {
    let bins = bins.max(1);
    let mut h = vec![0u64; bins];
    for &r in ranks {
        let b = (r.min(n_samples) * bins) / (n_samples + 1);
        h[b.min(bins - 1)] += 1;
    }
    h
}

/// A χ² test of a histogram against the uniform distribution.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChiSquare {
    /// Σ (O − E)² / E.
    #[serde(with = "super::nan")]
    pub statistic: f64,
    /// Degrees of freedom (bins − 1).
    pub dof: usize,
    /// Upper-tail probability P(χ²_dof ≥ statistic).
    #[serde(with = "super::nan")]
    pub p_value: f64,
}

/// χ² statistic of `hist` against equal expected counts, with its p-value.
pub fn chi_square_uniform(hist: &[u64]) -> ChiSquare {
    let n: u64 = hist.iter().sum();
    let k = hist.len();
    if n == 0 || k < 2 {
        return ChiSquare {
            statistic: f64::NAN,
            dof: k.saturating_sub(1),
            p_value: f64::NAN,
        };
    }
    let e = n as f64 / k as f64;
    let stat: f64 = hist.iter().map(|&o| (o as f64 - e).powi(2) / e).sum();
    let dof = k - 1;
    ChiSquare {
        statistic: stat,
        dof,
        p_value: gamma_q(dof as f64 / 2.0, stat / 2.0),
    }
}

fn ln_gamma(x: f64) -> f64 {
    // Lanczos (g = 7, n = 9), |error| < 1e-13 for x > 0.
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = C[0];
    let t = x + 7.5;
    for (i, &c) in C.iter().enumerate().skip(1) {
        a += c / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// Regularised upper incomplete gamma Q(a, x) (series / continued fraction).
pub fn gamma_q(a: f64, x: f64) -> f64 {
    if !(x.is_finite() && a > 0.0) {
        return f64::NAN;
    }
    if x <= 0.0 {
        return 1.0;
    }
    let gln = ln_gamma(a);
    if x < a + 1.0 {
        let (mut ap, mut sum) = (a, 1.0 / a);
        let mut del = sum;
        for _ in 0..1000 {
            ap += 1.0;
            del *= x / ap;
            sum += del;
            if del.abs() < sum.abs() * 1e-15 {
                break;
            }
        }
        (1.0 - sum * (-x + a * x.ln() - gln).exp()).clamp(0.0, 1.0)
    } else {
        let tiny = 1e-300;
        let mut b = x + 1.0 - a;
        let mut c = 1.0 / tiny;
        let mut d = 1.0 / b;
        let mut h = d;
        for i in 1..1000 {
            let an = -(i as f64) * (i as f64 - a);
            b += 2.0;
            d = an * d + b;
            if d.abs() < tiny {
                d = tiny;
            }
            c = b + an / c;
            if c.abs() < tiny {
                c = tiny;
            }
            d = 1.0 / d;
            let del = d * c;
            h *= del;
            if (del - 1.0).abs() < 1e-15 {
                break;
            }
        }
        ((-x + a * x.ln() - gln).exp() * h).clamp(0.0, 1.0)
    }
}

/// TARP expected coverage (Lemos et al. 2023, arXiv:2302.03026).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Tarp {
    /// Credibility levels α (0 … 1).
    pub alpha: Vec<f64>,
    /// Expected coverage probability at each α.
    pub ecp: Vec<f64>,
    /// Mean |ECP(α) − α| over the levels (0 for a calibrated posterior).
    pub mean_abs_dev: f64,
    /// max |ECP(α) − α| (a Kolmogorov–Smirnov-type distance).
    pub max_abs_dev: f64,
    /// Signed mean of ECP(α) − α: > 0 under-confident, < 0 over-confident.
    pub mean_signed_dev: f64,
    /// Per observation: the fraction of draws closer to the reference than the truth.
    pub f: Vec<f64>,
}

/// TARP with random reference points, normalised as in Lemos et al.'s reference code
/// (`tarp.get_tarp_coverage(norm=True, references="random")`): every dimension is
/// scaled by the minimum and maximum of the truths to [0, 1], one reference point per
/// observation is drawn uniformly in the unit cube, and
/// `f_i = #{ j : ‖θ_ij − r_i‖ < ‖θ*_i − r_i‖ } / n`; `ECP(α) = mean_i 1[f_i < α]`.
/// Constant dimensions (max = min) are left out of the distances.
pub fn tarp(samples: &Samples, truth: &[f64], n_alpha: usize, seed: u64) -> Tarp {
    check_shapes(samples, truth);
    let d = samples.dim;
    let n = samples.n_obs;
    let (mut lo, mut hi) = (vec![f64::INFINITY; d], vec![f64::NEG_INFINITY; d]);
    for i in 0..n {
        for j in 0..d {
            let t = truth[i * d + j];
            lo[j] = lo[j].min(t);
            hi[j] = hi[j].max(t);
        }
    }
    let active: Vec<usize> = (0..d).filter(|&j| hi[j] - lo[j] > 1e-12).collect();
    let mut rng = Rng::derived(&[seed, 0x7A4F]);
    let mut f = Vec::with_capacity(n);
    let mut r = vec![0.0f64; d];
    for i in 0..n {
        for &j in &active {
            r[j] = rng.uniform();
        }
        let dist = |row: &[f64]| -> f64 {
            active
                .iter()
                .map(|&j| ((row[j] - lo[j]) / (hi[j] - lo[j]) - r[j]).powi(2))
                .sum::<f64>()
                .sqrt()
        };
        let dt = dist(&truth[i * d..(i + 1) * d]);
        let draws = samples.of(i);
        let closer = draws.chunks_exact(d).filter(|row| dist(row) < dt).count();
        f.push(closer as f64 / samples.n_samples.max(1) as f64);
    }
    let n_alpha = n_alpha.max(2);
    let alpha: Vec<f64> = (0..n_alpha)
        .map(|k| k as f64 / (n_alpha - 1) as f64)
        .collect();
    let ecp: Vec<f64> = alpha
        .iter()
        .map(|&a| f.iter().filter(|&&v| v < a).count() as f64 / n.max(1) as f64)
        .collect();
    let devs: Vec<f64> = ecp.iter().zip(&alpha).map(|(e, a)| e - a).collect();
    Tarp {
        mean_abs_dev: devs.iter().map(|v| v.abs()).sum::<f64>() / devs.len() as f64,
        max_abs_dev: devs.iter().fold(0.0f64, |m, v| m.max(v.abs())),
        mean_signed_dev: devs.iter().sum::<f64>() / devs.len() as f64,
        alpha,
        ecp,
        f,
    }
}

/// Posterior contraction per biomarker: the mean over observations of
/// `1 − Var_post / prior_var[j]` (1: the posterior is a point, 0: it is the prior).
pub fn contraction(samples: &Samples, prior_var: &[f64]) -> Vec<f64> {
    let d = samples.dim;
    (0..d)
        .map(|j| {
            if prior_var[j].is_nan() || prior_var[j] <= 0.0 {
                return f64::NAN;
            }
            let mut acc = 0.0;
            for i in 0..samples.n_obs {
                let s = sorted_marginal(samples, i, j);
                let sd = mean_sd(&s).1;
                acc += 1.0 - sd * sd / prior_var[j];
            }
            acc / samples.n_obs.max(1) as f64
        })
        .collect()
}

/// Sarle's bimodality coefficient `(g² + 1) / (k + 3(n−1)²/((n−2)(n−3)))` with sample
/// skewness g and excess kurtosis k (bias-corrected). NaN for fewer than 4 values or
/// zero variance.
pub fn bimodality_coefficient(v: &[f64]) -> f64 {
    let n = v.len();
    if n < 4 {
        return f64::NAN;
    }
    let nf = n as f64;
    let m = v.iter().sum::<f64>() / nf;
    let m2 = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / nf;
    if m2 <= 1e-300 {
        return f64::NAN;
    }
    let m3 = v.iter().map(|x| (x - m).powi(3)).sum::<f64>() / nf;
    let m4 = v.iter().map(|x| (x - m).powi(4)).sum::<f64>() / nf;
    let g1 = m3 / m2.powf(1.5);
    let g = g1 * (nf * (nf - 1.0)).sqrt() / (nf - 2.0);
    let k0 = m4 / (m2 * m2) - 3.0;
    let k = ((nf + 1.0) * k0 + 6.0) * (nf - 1.0) / ((nf - 2.0) * (nf - 3.0));
    (g * g + 1.0) / (k + 3.0 * (nf - 1.0).powi(2) / ((nf - 2.0) * (nf - 3.0)))
}

/// The settings [`compute_metrics`] takes from an evaluation.
#[derive(Debug, Clone, Copy)]
pub struct MetricOptions {
    /// SBC histogram bins.
    pub sbc_bins: usize,
    /// TARP credibility levels (including 0 and 1).
    pub tarp_levels: usize,
    /// TARP reference seed.
    pub seed: u64,
}

/// Metrics of one set of posterior draws against truths (model-independent part).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// Biomarker keys.
    pub biomarkers: Vec<String>,
    /// Units.
    pub units: Vec<String>,
    /// Test cases.
    pub n_test: usize,
    /// Draws per case.
    pub n_samples: usize,
    /// Nominal levels.
    pub levels: Vec<f64>,
    /// Empirical coverage `[biomarker][level]`.
    #[serde(with = "nan::vec2")]
    pub coverage: Vec<Vec<f64>>,
    /// MACE per biomarker.
    #[serde(with = "nan::vec")]
    pub mace: Vec<f64>,
    /// sd of |Ĉ(c) − c| over the levels, per biomarker.
    #[serde(with = "nan::vec")]
    pub mace_level_sd: Vec<f64>,
    /// MACE of the coverage averaged over biomarkers (= mean of `mace` only when all
    /// errors have the same sign; we report the mean of per-biomarker MACE).
    #[serde(with = "nan")]
    pub mace_overall: f64,
    /// Signed mean coverage error per biomarker (mean of Ĉ(c) − c): < 0 over-confident.
    #[serde(with = "nan::vec")]
    pub coverage_bias: Vec<f64>,
    /// Coefficient of determination of the mode, per biomarker.
    #[serde(with = "nan::vec")]
    pub r2: Vec<f64>,
    /// Squared Pearson correlation of mode and truth.
    #[serde(with = "nan::vec")]
    pub r2_pearson: Vec<f64>,
    /// Coefficient of determination of the marginal posterior median, per biomarker:
    /// a diagnostic beside the paper's mode (the highest-density draw is a noisy point
    /// estimate where the flow's density is sharply peaked).
    #[serde(with = "nan::vec")]
    pub r2_median: Vec<f64>,
    /// Mean of the finite `r2`.
    #[serde(with = "nan")]
    pub r2_overall: f64,
    /// Mean 90 % interval width per biomarker (units of the biomarker).
    #[serde(with = "nan::vec")]
    pub width90_mean: Vec<f64>,
    /// Median 90 % interval width per biomarker.
    #[serde(with = "nan::vec")]
    pub width90_median: Vec<f64>,
    /// 90 % interval width per biomarker and case `[biomarker][case]`.
    #[serde(with = "nan::vec2")]
    pub width90: Vec<Vec<f64>>,
    /// Posterior mode per case `[case][biomarker]` flat.
    #[serde(with = "nan::vec")]
    pub mode: Vec<f64>,
    /// SBC rank histograms `[biomarker][bin]`.
    pub sbc_hist: Vec<Vec<u64>>,
    /// χ² uniformity test of each histogram.
    pub sbc_chi2: Vec<ChiSquare>,
    /// TARP expected coverage over all biomarkers jointly.
    pub tarp: Tarp,
    /// Posterior contraction per biomarker.
    #[serde(with = "nan::vec")]
    pub contraction: Vec<f64>,
    /// Sarle's bimodality coefficient of each marginal `[biomarker][case]`.
    #[serde(with = "nan::vec2")]
    pub bimodality: Vec<Vec<f64>>,
    /// Fraction of cases whose marginal has a bimodality coefficient above 5/9.
    #[serde(with = "nan::vec")]
    pub multimodal_fraction: Vec<f64>,
    /// Draws with a non-finite value (left out of the marginal quantiles).
    pub nonfinite_draws: u64,
}

/// Computes all metrics of `samples` against `truth` (`[obs][dim]`).
pub fn compute_metrics(
    samples: &Samples,
    truth: &[f64],
    prior_var: &[f64],
    names: &[String],
    units: &[String],
    opts: &MetricOptions,
) -> Metrics {
    let d = samples.dim;
    let n = samples.n_obs;
    let coverage = self::coverage(samples, truth, &LEVELS);
    // A biomarker constant over the test set (a toy simulator's) has no calibration
    // to speak of: its MACE is NaN and it is left out of the overall mean.
    let constant: Vec<bool> = prior_var.iter().map(|v| v.is_nan() || *v <= 0.0).collect();
    let mace: Vec<f64> = coverage
        .iter()
        .zip(&constant)
        .map(|(c, k)| if *k { f64::NAN } else { mace(c, &LEVELS) })
        .collect();
    let mace_level_sd = coverage.iter().map(|c| mace_level_sd(c, &LEVELS)).collect();
    let coverage_bias = coverage
        .iter()
        .map(|c| c.iter().zip(&LEVELS).map(|(a, b)| a - b).sum::<f64>() / LEVELS.len() as f64)
        .collect();
    let mode = samples.mode();
    let r2 = self::r2(&mode, truth, d);
    let r2_pearson = self::r2_pearson(&mode, truth, d);
    let r2_median = self::r2(&self::posterior_median(samples), truth, d);
    let width90 = self::interval_widths(samples, 0.9);
    let ranks = self::sbc_ranks(samples, truth);
    let sbc_hist: Vec<Vec<u64>> = ranks
        .iter()
        .map(|r| rank_histogram(r, samples.n_samples, opts.sbc_bins))
        .collect();
    let sbc_chi2 = sbc_hist.iter().map(|h| chi_square_uniform(h)).collect();
    let tarp = self::tarp(samples, truth, opts.tarp_levels, opts.seed);
    let contraction = self::contraction(samples, prior_var);
    let mut bimodality = vec![Vec::with_capacity(n); d];
    for i in 0..n {
        for (j, col) in bimodality.iter_mut().enumerate() {
            col.push(bimodality_coefficient(&sorted_marginal(samples, i, j)));
        }
    }
    let multimodal_fraction = bimodality
        .iter()
        .map(|c| c.iter().filter(|v| **v > BIMODALITY_THRESHOLD).count() as f64 / n.max(1) as f64)
        .collect();
    let nonfinite_draws = samples
        .theta
        .chunks_exact(d)
        .filter(|r| r.iter().any(|v| !v.is_finite()))
        .count() as u64;
    Metrics {
        biomarkers: names.to_vec(),
        units: units.to_vec(),
        n_test: n,
        n_samples: samples.n_samples,
        levels: LEVELS.to_vec(),
        mace_overall: mean_sd(&mace).0,
        r2_overall: mean_sd(&r2).0,
        width90_mean: width90.iter().map(|w| mean_sd(w).0).collect(),
        width90_median: width90.iter().map(|w| median(w)).collect(),
        coverage,
        mace,
        mace_level_sd,
        coverage_bias,
        r2,
        r2_pearson,
        r2_median,
        width90,
        mode,
        sbc_hist,
        sbc_chi2,
        tarp,
        contraction,
        bimodality,
        multimodal_fraction,
        nonfinite_draws,
    }
}
