//! Two problems with posteriors known independently of the flow.
//!
//! **Linear Gaussian.** x = Aθ + σε, θ ~ N(0, I₃), with the closed-form posterior
//! N(μ(x), Σ), Σ = (I + AᵀA/σ²)⁻¹, μ = Σ·Aᵀx/σ²; the trained MAF's posterior means,
//! standard deviations and coverage must match it.
//!
//! Tolerances. Coverage is checked on n = 600 test cases × 3 marginals = 1800
//! indicator draws per level; a calibrated posterior's empirical coverage at level c
//! has standard error √(c(1−c)/1800) ≤ 0.012 (and the margins share test cases, so
//! the effective n is a bit lower). MACE averages |error| over the 9 levels: for a
//! perfect posterior its expectation is ≈ 0.8·SE ≈ 0.01, so MACE ≤ 0.03 (the issue's
//! bound) leaves room for ~2 SE of model error. Means are checked to 0.15 posterior
//! standard deviations and standard deviations to 15 % (mean over test cases), about
//! 5× what 300 samples' Monte-Carlo error alone gives (0.06 σ, 4 %).
//!
//! **Bimodal.** θ ~ N(0, I₂), x = (θ₁² + σ_b ε₁, θ₂ + σ_b ε₂). For x₁ well above 0 the
//! posterior of θ₁ has two symmetric modes near ±√x₁ and almost no mass between them;
//! θ₂'s posterior is Gaussian. The reference is the exact marginal posterior of θ₁ by
//! quadrature on a fine grid.
#![allow(clippy::needless_range_loop)]

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Tensor, TensorData};
use cardiotwin::npe::clip::clip_global_norm;
use cardiotwin::npe::config::{Activation, FlowConfig, Permutation};
use cardiotwin::npe::maf::Maf;
use cardiotwin::util::rng::Rng;

const D: usize = 3;
const A: [[f64; 3]; 3] = [[1.0, 0.5, 0.0], [0.0, 1.0, -0.3], [0.2, 0.0, 0.8]];
const SIGMA: f64 = 0.5;

fn simulate(n: usize, rng: &mut Rng) -> (Vec<f64>, Vec<f64>) {
    let mut th = Vec::with_capacity(n * D);
    let mut x = Vec::with_capacity(n * D);
    for _ in 0..n {
        let t: Vec<f64> = (0..D).map(|_| rng.normal()).collect();
        for row in A {
            let v: f64 = row.iter().zip(&t).map(|(a, b)| a * b).sum();
            x.push(v + SIGMA * rng.normal());
        }
        th.extend(t);
    }
    (th, x)
}

fn inv3(m: [[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
    let mut r = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            let (a, b) = ((j + 1) % 3, (j + 2) % 3);
            let (c, d) = ((i + 1) % 3, (i + 2) % 3);
            r[i][j] = (m[a][c] * m[b][d] - m[a][d] * m[b][c]) / det;
        }
    }
    r
}

fn t2(v: &[f64], rows: usize, cols: usize, dev: &Device) -> Tensor<2> {
    let f: Vec<f32> = v.iter().map(|&x| x as f32).collect();
    Tensor::from_data(TensorData::new(f, [rows, cols]), dev)
}

/// 40 epochs of Adam (lr 3e-3, then 1e-3 for the last 10) with global-norm clipping 5
/// on `−log q(θ | x)`, batches of 128; θ and x both have `d` columns.
fn train_flow(
    cfg: &FlowConfig,
    d: usize,
    th_train: &[f64],
    x_train: &[f64],
    init_seed: u64,
    rng: &mut Rng,
) -> Maf {
    let ad = Device::flex().autodiff();
    let mut flow = Maf::init(cfg, d, d, &mut Rng::new(init_seed), &ad);
    let mut optim = AdamConfig::new().with_epsilon(1e-8).init();
    let n = th_train.len() / d;
    let mut order: Vec<usize> = (0..n).collect();
    let rows = |v: &[f64], chunk: &[usize]| -> Vec<f64> {
        chunk
            .iter()
            .flat_map(|&r| v[r * d..(r + 1) * d].iter().copied())
            .collect()
    };
    for epoch in 0..40 {
        rng.shuffle(&mut order);
        let lr = if epoch < 30 { 3e-3 } else { 1e-3 };
        for chunk in order.chunks(128) {
            let b = chunk.len();
            let loss = flow
                .log_prob(
                    t2(&rows(th_train, chunk), b, d, &ad),
                    t2(&rows(x_train, chunk), b, d, &ad),
                )
                .mean()
                .neg();
            let mut grads = GradientsParams::from_grads(loss.backward(), &flow);
            clip_global_norm(&flow, &mut grads, 5.0);
            flow = optim.step(lr, flow, grads);
        }
    }
    flow.valid()
}

#[test]
fn linear_gaussian_posterior_is_recovered_and_calibrated() {
    let mut rng = Rng::new(2024);
    let (th_train, x_train) = simulate(6000, &mut rng);
    let cfg = FlowConfig {
        transforms: 3,
        hidden: vec![48, 48],
        activation: Activation::Relu,
        log_scale_bound: 3.0,
        permutation: Permutation::Reverse,
        zero_init_output: true,
    };
    let flow = train_flow(&cfg, D, &th_train, &x_train, 1, &mut rng);
    let dev = Device::flex();

    // Analytic posterior.
    let mut ata = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            ata[i][j] = (0..3).map(|k| A[k][i] * A[k][j]).sum::<f64>() / (SIGMA * SIGMA);
            if i == j {
                ata[i][j] += 1.0;
            }
        }
    }
    let cov = inv3(ata);
    let sd: Vec<f64> = (0..3).map(|i| cov[i][i].sqrt()).collect();

    let n_test = 600;
    let n_samp = 300;
    let (th_test, x_test) = simulate(n_test, &mut Rng::new(77));
    let (samples, _) = flow.sample(t2(&x_test, n_test, D, &dev), n_samp, &mut Rng::new(5));
    let s: Vec<f64> = samples
        .into_data()
        .try_to_vec::<f32>()
        .expect("f32")
        .iter()
        .map(|&v| v as f64)
        .collect();
    let levels: Vec<f64> = (1..=9).map(|k| k as f64 / 10.0).collect();
    let mut hits = [0usize; 9];
    let (mut mean_err, mut sd_ratio) = (0.0, 0.0);
    for t in 0..n_test {
        let x = &x_test[t * D..(t + 1) * D];
        let mut mu = [0.0; 3];
        for i in 0..3 {
            mu[i] = (0..3)
                .map(|j| cov[i][j] * (0..3).map(|k| A[k][j] * x[k]).sum::<f64>() / (SIGMA * SIGMA))
                .sum();
        }
        for i in 0..D {
            let mut col: Vec<f64> = (0..n_samp).map(|k| s[(t * n_samp + k) * D + i]).collect();
            let m = col.iter().sum::<f64>() / n_samp as f64;
            let v = col.iter().map(|c| (c - m).powi(2)).sum::<f64>() / (n_samp - 1) as f64;
            mean_err += (m - mu[i]).abs() / sd[i];
            sd_ratio += v.sqrt() / sd[i];
            col.sort_by(f64::total_cmp);
            let truth = th_test[t * D + i];
            for (l, &c) in levels.iter().enumerate() {
                let lo = col[(((1.0 - c) / 2.0) * (n_samp - 1) as f64).round() as usize];
                let hi = col[(((1.0 + c) / 2.0) * (n_samp - 1) as f64).round() as usize];
                if truth >= lo && truth <= hi {
                    hits[l] += 1;
                }
            }
        }
    }
    let cases = (n_test * D) as f64;
    mean_err /= cases;
    sd_ratio /= cases;
    let coverage: Vec<f64> = hits.iter().map(|&h| h as f64 / cases).collect();
    let mace = coverage
        .iter()
        .zip(&levels)
        .map(|(c, l)| (c - l).abs())
        .sum::<f64>()
        / 9.0;
    println!(
        "linear-Gaussian: mean |μ̂ − μ|/σ = {mean_err:.3}, mean σ̂/σ = {sd_ratio:.3}, MACE = {mace:.4}, coverage = {coverage:.3?}"
    );
    assert!(mean_err < 0.15, "posterior means off by {mean_err} σ");
    assert!(
        (sd_ratio - 1.0).abs() < 0.15,
        "posterior std ratio {sd_ratio}"
    );
    assert!(mace <= 0.03, "MACE {mace}");
}

const SIGMA_B: f64 = 0.3;

fn simulate_bimodal(n: usize, rng: &mut Rng) -> (Vec<f64>, Vec<f64>) {
    let mut th = Vec::with_capacity(n * 2);
    let mut x = Vec::with_capacity(n * 2);
    for _ in 0..n {
        let (a, b) = (rng.normal(), rng.normal());
        x.push(a * a + SIGMA_B * rng.normal());
        x.push(b + SIGMA_B * rng.normal());
        th.push(a);
        th.push(b);
    }
    (th, x)
}

/// Exact p(θ₁ | x₁) ∝ N(θ₁; 0, 1)·N(x₁; θ₁², σ_b²) on a grid: (mass with θ₁ > 0, mass
/// with |θ₁| < gap, mean of θ₁ given θ₁ > 0).
fn bimodal_reference(x1: f64, gap: f64) -> (f64, f64, f64) {
    let (lo, hi, n) = (-5.0, 5.0, 20001);
    let h = (hi - lo) / (n - 1) as f64;
    let (mut total, mut pos, mut mid, mut pos_mean) = (0.0, 0.0, 0.0, 0.0);
    for k in 0..n {
        let t = lo + k as f64 * h;
        let r = (x1 - t * t) / SIGMA_B;
        let w = (-0.5 * t * t - 0.5 * r * r).exp();
        total += w;
        if t > 0.0 {
            pos += w;
            pos_mean += w * t;
        }
        if t.abs() < gap {
            mid += w;
        }
    }
    (pos / total, mid / total, pos_mean / pos)
}

#[test]
fn bimodal_posterior_keeps_both_modes() {
    let mut rng = Rng::new(7);
    let (th_train, x_train) = simulate_bimodal(8000, &mut rng);
    let cfg = FlowConfig {
        transforms: 5,
        hidden: vec![64, 64],
        activation: Activation::Relu,
        log_scale_bound: 3.0,
        permutation: Permutation::Reverse,
        zero_init_output: true,
    };
    let flow = train_flow(&cfg, 2, &th_train, &x_train, 3, &mut rng);
    let dev = Device::flex();

    // Observations with well separated modes (x₁ ≥ 1) and different θ₂ evidence.
    let obs: [[f64; 2]; 3] = [[1.0, 0.0], [1.5, -1.0], [2.2, 0.8]];
    let n_samp = 2000;
    let x: Vec<f64> = obs.iter().flatten().copied().collect();
    let (samples, _) = flow.sample(t2(&x, obs.len(), 2, &dev), n_samp, &mut Rng::new(11));
    let s: Vec<f64> = samples
        .into_data()
        .try_to_vec::<f32>()
        .expect("f32")
        .iter()
        .map(|&v| v as f64)
        .collect();
    for (o, x) in obs.iter().enumerate() {
        let gap = 0.5 * x[0].sqrt();
        let (p_pos, p_mid, m_pos) = bimodal_reference(x[0], gap);
        let th1: Vec<f64> = (0..n_samp).map(|k| s[(o * n_samp + k) * 2]).collect();
        let th2: Vec<f64> = (0..n_samp).map(|k| s[(o * n_samp + k) * 2 + 1]).collect();
        let pos: Vec<f64> = th1.iter().copied().filter(|&t| t > 0.0).collect();
        let q_pos = pos.len() as f64 / n_samp as f64;
        let q_mid = th1.iter().filter(|t| t.abs() < gap).count() as f64 / n_samp as f64;
        let neg_mean = -th1.iter().filter(|&&t| t < 0.0).sum::<f64>()
            / th1.iter().filter(|&&t| t < 0.0).count().max(1) as f64;
        let pos_mean = pos.iter().sum::<f64>() / pos.len().max(1) as f64;
        // θ₂ | x₂ is N(x₂/(1 + σ²), σ²/(1 + σ²)) exactly.
        let v2 = SIGMA_B * SIGMA_B / (1.0 + SIGMA_B * SIGMA_B);
        let m2 = x[1] / (1.0 + SIGMA_B * SIGMA_B);
        let mean2 = th2.iter().sum::<f64>() / n_samp as f64;
        let sd2 =
            (th2.iter().map(|t| (t - mean2).powi(2)).sum::<f64>() / (n_samp - 1) as f64).sqrt();
        println!(
            "bimodal x = {x:?}: P(θ₁>0) {q_pos:.3} (exact {p_pos:.3}), mass between modes {q_mid:.3} (exact {p_mid:.3}), mode means +{pos_mean:.3} / −{neg_mean:.3} (exact ±{m_pos:.3}); θ₂ mean {mean2:.3} (exact {m2:.3}), sd {sd2:.3} (exact {:.3})",
            v2.sqrt()
        );
        // Both modes hold a real share of the mass (exact: one half each).
        assert!(
            (0.3..=0.7).contains(&q_pos),
            "one mode lost: P(θ₁>0) = {q_pos}"
        );
        // Little mass leaks into the valley between the modes.
        assert!(q_mid < p_mid + 0.1, "valley mass {q_mid} vs exact {p_mid}");
        // Each mode sits where the exact posterior puts it.
        for m in [pos_mean, neg_mean] {
            assert!((m - m_pos).abs() < 0.15, "mode at ±{m}, exact ±{m_pos}");
        }
        assert!((mean2 - m2).abs() < 0.1, "θ₂ mean {mean2} vs {m2}");
        assert!(
            (sd2 / v2.sqrt() - 1.0).abs() < 0.25,
            "θ₂ sd {sd2} vs {}",
            v2.sqrt()
        );
    }
}
