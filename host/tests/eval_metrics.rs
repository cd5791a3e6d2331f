//! Metric code on synthetic posteriors with known calibration.
//!
//! Model: θ ~ N(0, I₃), x = θ + ε, ε ~ N(0, σ² I₃). The exact posterior is
//! N(x/(1 + σ²), σ²/(1 + σ²) I₃). With N = 2000 cases and M = 400 draws per case:
//! - the empirical coverage of a calibrated posterior at level c is binomial with sd
//!   √(c(1 − c)/N) ≤ 0.011, and intervals between sample quantiles of M draws cover
//!   about c·(M − 1)/(M + 1) on average, a bias ≤ 0.005. So |Ĉ(c) − c| stays below
//!   0.011·3.3 + 0.005 ≈ 0.04 at every level with probability > 0.999, and MACE (a
//!   mean of 9 such errors, typically 0.8 sd) is below 0.025 with a wide margin;
//! - a posterior whose sd is scaled by s covers 2Φ(z_c·s) − 1 with z_c = Φ⁻¹((1+c)/2):
//!   s = 0.5 gives MACE ≈ 0.2, s = 2 puts every level above the diagonal.
//!
//! Everything is seeded, so the tests are deterministic; the bounds above make them
//! hold for (almost) any seed, and a wrong metric (e.g. a one-sided interval, swapped
//! tails, a rank off by the sample count) breaks them.

use cardiotwin::eval::evaluate::EvalOptions;
use cardiotwin::eval::metrics::compute_metrics;
use cardiotwin::eval::metrics::{
    self, BIMODALITY_THRESHOLD, LEVELS, bimodality_coefficient, chi_square_uniform, coverage,
    gamma_q, interval_widths, mace, quantile_sorted, r2, r2_pearson, rank_histogram, sbc_ranks,
    tarp,
};
use cardiotwin::npe::Samples;
use cardiotwin::util::rng::Rng;

const N: usize = 2000;
const M: usize = 400;
const D: usize = 3;
const SIGMA: f64 = 0.7;

fn phi(x: f64) -> f64 {
    // Abramowitz & Stegun 7.1.26 (|error| < 1.5e-7).
    let z = x.abs() / std::f64::consts::SQRT_2;
    let t = 1.0 / (1.0 + 0.327_591_1 * z);
    let poly = t
        * (0.254_829_592
            + t * (-0.284_496_736
                + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
    let erf = 1.0 - poly * (-z * z).exp();
    if x >= 0.0 {
        0.5 * (1.0 + erf)
    } else {
        0.5 * (1.0 - erf)
    }
}

fn phi_inv(p: f64) -> f64 {
    let (mut lo, mut hi) = (-10.0, 10.0);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if phi(mid) < p {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Truths and draws from the posterior with its sd scaled by `scale` and its mean
/// shifted by `shift` posterior sds.
fn gaussian_case(scale: f64, shift: f64, seed: u64) -> (Samples, Vec<f64>) {
    let mut rng = Rng::new(seed);
    let post_var = SIGMA * SIGMA / (1.0 + SIGMA * SIGMA);
    let post_sd = post_var.sqrt();
    let mut truth = Vec::with_capacity(N * D);
    let mut theta = Vec::with_capacity(N * M * D);
    let mut log_prob = Vec::with_capacity(N * M);
    for _ in 0..N {
        let mut mean = [0.0; D];
        for m in mean.iter_mut() {
            let t = rng.normal();
            let x = t + SIGMA * rng.normal();
            truth.push(t);
            *m = x / (1.0 + SIGMA * SIGMA) + shift * post_sd;
        }
        for _ in 0..M {
            let mut lp = 0.0;
            for m in mean {
                let z = rng.normal();
                theta.push(m + scale * post_sd * z);
                lp -= 0.5 * z * z;
            }
            log_prob.push(lp);
        }
    }
    (
        Samples {
            n_obs: N,
            n_samples: M,
            dim: D,
            theta,
            log_prob,
        },
        truth,
    )
}

fn expected_coverage(scale: f64, c: f64) -> f64 {
    2.0 * phi(scale * phi_inv((1.0 + c) / 2.0)) - 1.0
}

#[test]
fn quantiles_match_numpy_linear() {
    let v = [1.0, 2.0, 3.0, 4.0];
    assert_eq!(quantile_sorted(&v, 0.25), 1.75);
    assert_eq!(quantile_sorted(&v, 0.5), 2.5);
    assert_eq!(quantile_sorted(&v, 0.0), 1.0);
    assert_eq!(quantile_sorted(&v, 1.0), 4.0);
    assert!((quantile_sorted(&v, 0.9) - 3.7).abs() < 1e-12);
    // Equal-tailed: a one-sided interval would also cover an exact posterior at the
    // right rate, so check the tails directly.
    let grid: Vec<f64> = (0..=100).map(f64::from).collect();
    for (c, lo, hi) in [(0.5, 25.0, 75.0), (0.9, 5.0, 95.0), (0.1, 45.0, 55.0)] {
        let (a, b) = metrics::central_interval(&grid, c);
        assert!(
            (a - lo).abs() < 1e-9 && (b - hi).abs() < 1e-9,
            "{c}: {a} {b}"
        );
    }
}

#[test]
fn exact_posterior_is_calibrated() {
    let (s, truth) = gaussian_case(1.0, 0.0, 1);
    let cov = coverage(&s, &truth, &LEVELS);
    for (j, row) in cov.iter().enumerate() {
        for (c, got) in LEVELS.iter().zip(row) {
            assert!((got - c).abs() < 0.04, "dim {j} level {c}: coverage {got}");
        }
        let m = mace(row, &LEVELS);
        assert!(m < 0.025, "dim {j}: MACE {m} of an exact posterior");
    }
}

#[test]
fn overconfident_posterior_follows_the_expected_curve() {
    let (s, truth) = gaussian_case(0.5, 0.0, 2);
    let cov = coverage(&s, &truth, &LEVELS);
    let expected: Vec<f64> = LEVELS.iter().map(|&c| expected_coverage(0.5, c)).collect();
    let expected_mace = mace(&expected, &LEVELS);
    assert!(expected_mace > 0.15, "analytic MACE {expected_mace}");
    for row in &cov {
        for ((c, got), want) in LEVELS.iter().zip(row).zip(&expected) {
            assert!(
                (got - want).abs() < 0.04,
                "level {c}: coverage {got}, expected {want}"
            );
            assert!(
                got < c,
                "over-confident coverage must lie below the diagonal"
            );
        }
        let m = mace(row, &LEVELS);
        assert!(
            (m - expected_mace).abs() < 0.025,
            "MACE {m}, expected {expected_mace}"
        );
    }
}

#[test]
fn underconfident_posterior_lies_above_the_diagonal() {
    let (s, truth) = gaussian_case(2.0, 0.0, 3);
    let cov = coverage(&s, &truth, &LEVELS);
    for row in &cov {
        for ((c, got), scale_c) in LEVELS
            .iter()
            .zip(row)
            .zip(LEVELS.iter().map(|&c| expected_coverage(2.0, c)))
        {
            assert!(*got > c + 0.05, "level {c}: coverage {got}");
            assert!(
                (got - scale_c).abs() < 0.04,
                "level {c}: {got} vs {scale_c}"
            );
        }
    }
}

#[test]
fn interval_widths_match_the_gaussian() {
    let (s, _) = gaussian_case(1.0, 0.0, 4);
    let post_sd = (SIGMA * SIGMA / (1.0 + SIGMA * SIGMA)).sqrt();
    let want = 2.0 * phi_inv(0.95) * post_sd;
    for w in interval_widths(&s, 0.9) {
        let mean = w.iter().sum::<f64>() / w.len() as f64;
        assert!(
            (mean - want).abs() < 0.02 * want,
            "mean 90 % width {mean}, expected {want}"
        );
    }
}

#[test]
fn r2_known_cases() {
    let mut rng = Rng::new(5);
    let truth: Vec<f64> = (0..4000).map(|_| rng.normal()).collect();
    assert_eq!(r2(&truth, &truth, 2), vec![1.0, 1.0]);
    let mean: Vec<f64> = {
        let m0 = truth.iter().step_by(2).sum::<f64>() / 2000.0;
        let m1 = truth.iter().skip(1).step_by(2).sum::<f64>() / 2000.0;
        (0..4000)
            .map(|i| if i % 2 == 0 { m0 } else { m1 })
            .collect()
    };
    for v in r2(&mean, &truth, 2) {
        assert!(v.abs() < 1e-12, "R² of the mean predictor {v}");
    }
    // Noise of variance 0.25 on unit-variance truths: R² ≈ 0.75 (sd ≈ 0.015).
    let noisy: Vec<f64> = truth.iter().map(|t| t + 0.5 * rng.normal()).collect();
    for v in r2(&noisy, &truth, 2) {
        assert!((v - 0.75).abs() < 0.05, "R² {v}");
    }
    // An affine map: the squared correlation is 1, the coefficient of determination
    // is not.
    let affine: Vec<f64> = truth.iter().map(|t| 2.0 * t + 1.0).collect();
    for (a, b) in r2_pearson(&affine, &truth, 2)
        .iter()
        .zip(r2(&affine, &truth, 2))
    {
        assert!((a - 1.0).abs() < 1e-9);
        assert!(b < 0.0, "R² of 2θ + 1 is 1 − E[(θ+1)²]/Var θ = −1, got {b}");
    }
    // Constant truth: undefined.
    assert!(r2(&[1.0, 2.0], &[3.0, 3.0], 1)[0].is_nan());
}

#[test]
fn posterior_median_r2_follows_the_posterior_centre() {
    let post_var = SIGMA * SIGMA / (1.0 + SIGMA * SIGMA);
    // Centre shifted by one posterior sd: the squared error is the posterior variance
    // plus the shift², R² = 1 − 2·σ²/(1 + σ²) = 0.34 (the width does not matter).
    for (scale, shift, want) in [
        (1.0, 0.0, 1.0 - post_var),
        (2.0, 0.0, 1.0 - post_var),
        (1.0, 1.0, 1.0 - 2.0 * post_var),
    ] {
        let (s, truth) = gaussian_case(scale, shift, 21);
        let med = metrics::posterior_median(&s);
        assert_eq!(med.len(), N * D);
        for v in r2(&med, &truth, D) {
            assert!(
                (v - want).abs() < 0.04,
                "scale {scale} shift {shift}: median R² {v}, expected {want:.3}"
            );
        }
    }
    // Non-finite draws are skipped; none at all gives NaN.
    let s = Samples {
        n_obs: 2,
        n_samples: 3,
        dim: 1,
        theta: vec![1.0, f64::NAN, 3.0, f64::NAN, f64::NAN, f64::NAN],
        log_prob: vec![0.0; 6],
    };
    let med = metrics::posterior_median(&s);
    assert_eq!(med[0], 2.0);
    assert!(med[1].is_nan());
}

#[test]
fn sbc_is_uniform_for_the_exact_posterior_only() {
    let (s, truth) = gaussian_case(1.0, 0.0, 6);
    for r in sbc_ranks(&s, &truth) {
        assert!(r.iter().all(|&k| k <= M));
        let h = rank_histogram(&r, M, 20);
        assert_eq!(h.iter().sum::<u64>(), N as u64);
        let chi = chi_square_uniform(&h);
        assert!(chi.p_value > 1e-3, "exact posterior: SBC p {}", chi.p_value);
    }
    let (s, truth) = gaussian_case(0.5, 0.0, 7);
    for r in sbc_ranks(&s, &truth) {
        let h = rank_histogram(&r, M, 20);
        // Over-confident: ranks pile up at both ends (∪ shape).
        assert!(h[0] > 3 * h[10] && h[19] > 3 * h[10], "{h:?}");
        assert!(chi_square_uniform(&h).p_value < 1e-10);
    }
    let (s, truth) = gaussian_case(1.0, 1.0, 8);
    for r in sbc_ranks(&s, &truth) {
        let h = rank_histogram(&r, M, 20);
        // Shifted up: the truth ranks low.
        assert!(h[0] + h[1] > 3 * (h[18] + h[19]), "{h:?}");
    }
}

#[test]
fn chi_square_tail_probabilities() {
    assert!((gamma_q(1.0, 2.0) - (-2.0f64).exp()).abs() < 1e-12);
    // scipy.stats.chi2.sf(30.1435, 19) = 0.0500; chi2.sf(10, 4) = 0.040428.
    assert!((gamma_q(9.5, 30.1435 / 2.0) - 0.05).abs() < 2e-4);
    assert!((gamma_q(2.0, 5.0) - 0.040_427_681_994_512_8).abs() < 1e-9);
    let flat = chi_square_uniform(&[100; 20]);
    assert_eq!(flat.statistic, 0.0);
    assert!((flat.p_value - 1.0).abs() < 1e-12);
}

#[test]
fn tarp_detects_bias_and_overconfidence() {
    let (s, truth) = gaussian_case(1.0, 0.0, 9);
    let t = tarp(&s, &truth, 51, 0);
    // ECP is the empirical CDF of N = 2000 values f_i that are uniform for an exact
    // posterior: max deviation ~ Kolmogorov, P(> 1.63/√N = 0.036) < 1 %.
    assert!(
        t.max_abs_dev < 0.05,
        "exact: TARP max dev {}",
        t.max_abs_dev
    );
    assert!(
        t.mean_abs_dev < 0.02,
        "exact: TARP mean dev {}",
        t.mean_abs_dev
    );
    let (s, truth) = gaussian_case(1.0, 1.5, 10);
    let biased = tarp(&s, &truth, 51, 0);
    assert!(
        biased.max_abs_dev > 0.1,
        "biased: TARP max dev {}",
        biased.max_abs_dev
    );
    let (s, truth) = gaussian_case(0.5, 0.0, 11);
    let over = tarp(&s, &truth, 51, 0);
    assert!(
        over.max_abs_dev > 0.1,
        "over-confident: {}",
        over.max_abs_dev
    );
    assert!(over.mean_signed_dev < 0.0);
}

#[test]
fn contraction_and_bimodality() {
    let (s, _) = gaussian_case(1.0, 0.0, 12);
    // Prior variance 1, posterior σ²/(1 + σ²): contraction 1/(1 + σ²).
    for c in metrics::contraction(&s, &[1.0; D]) {
        assert!((c - 1.0 / (1.0 + SIGMA * SIGMA)).abs() < 0.01, "{c}");
    }
    let mut rng = Rng::new(13);
    let uni: Vec<f64> = (0..2000).map(|_| rng.normal()).collect();
    let bi: Vec<f64> = (0..2000)
        .map(|i| rng.normal() + if i % 2 == 0 { 4.0 } else { -4.0 })
        .collect();
    let bu = bimodality_coefficient(&uni);
    let bb = bimodality_coefficient(&bi);
    assert!((bu - 1.0 / 3.0).abs() < 0.05, "normal BC {bu}");
    assert!(bb > BIMODALITY_THRESHOLD, "mixture BC {bb}");
}

#[test]
fn compute_metrics_bundles_the_pieces() {
    let (s, truth) = gaussian_case(1.0, 0.0, 14);
    let names: Vec<String> = ["a", "b", "c"].iter().map(|s| s.to_string()).collect();
    let m = compute_metrics(
        &s,
        &truth,
        &[1.0; D],
        &names,
        &names,
        &EvalOptions::default().metric_options(),
    );
    assert_eq!(m.coverage.len(), D);
    assert!(m.mace_overall < 0.025);
    assert_eq!(m.sbc_hist[0].len(), 20);
    assert_eq!(m.width90[0].len(), N);
    // The mode of an exact Gaussian posterior is near its mean x/(1 + σ²), so R² ≈
    // Var(mean)/Var(θ) = 1/(1 + σ²) = 0.67.
    for v in &m.r2 {
        assert!((v - 1.0 / (1.0 + SIGMA * SIGMA)).abs() < 0.06, "R² {v}");
    }
    // The median of the same draws estimates the mean with sd 0.57/√400 = 0.03 (vs.
    // the posterior sd 0.57): R² within 0.03 of 0.67 and above the mode's.
    for (v, mode) in m.r2_median.iter().zip(&m.r2) {
        assert!(
            (v - 1.0 / (1.0 + SIGMA * SIGMA)).abs() < 0.03,
            "median R² {v}"
        );
        assert!(v > mode, "median R² {v} not above the mode's {mode}");
    }
    // A constant biomarker gets no MACE and is left out of the overall one.
    let m = compute_metrics(
        &s,
        &truth,
        &[1.0, 0.0, 1.0],
        &names,
        &names,
        &EvalOptions::default().metric_options(),
    );
    assert!(m.mace[1].is_nan() && m.mace_overall.is_finite());
    let json = serde_json::to_string(&m).expect("serialise");
    let back: cardiotwin::eval::metrics::Metrics = serde_json::from_str(&json).expect("parse");
    assert!(back.mace[1].is_nan());
    assert_eq!(back.coverage, m.coverage);
}
