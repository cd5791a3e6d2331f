//! A conditional-Gaussian problem with a closed-form posterior: x = Aθ + σε,
//! θ ~ N(0, I₃). The trained MAF's posterior means, standard deviations and
//! coverage must match the analytic posterior N(μ(x), Σ),
//! Σ = (I + AᵀA/σ²)⁻¹, μ = Σ·Aᵀx/σ².
//!
//! Tolerances. Coverage is checked on n = 600 test cases × 3 marginals = 1800
//! indicator draws per level; a calibrated posterior's empirical coverage at level c
//! has standard error √(c(1−c)/1800) ≤ 0.012 (and the margins share test cases, so
//! the effective n is a bit lower). MACE averages |error| over the 9 levels: for a
//! perfect posterior its expectation is ≈ 0.8·SE ≈ 0.01, so MACE ≤ 0.03 (the issue's
//! bound) leaves room for ~2 SE of model error. Means are checked to 0.15 posterior
//! standard deviations and standard deviations to 15 % (mean over test cases), about
//! 5× what 300 samples' Monte-Carlo error alone gives (0.06 σ, 4 %).
#![allow(clippy::needless_range_loop)]

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Tensor, TensorData};
use cardiotwin::npe::clip::clip_global_norm;
use cardiotwin::npe::config::{Activation, FlowConfig, Permutation};
use cardiotwin::npe::maf::Maf;
use cardiotwin::npe::rng::Rng;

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
    let ad = Device::flex().autodiff();
    let mut flow = Maf::init(&cfg, D, D, &mut Rng::new(1), &ad);
    let mut optim = AdamConfig::new().with_epsilon(1e-8).init();
    let n = th_train.len() / D;
    let mut order: Vec<usize> = (0..n).collect();
    let epochs = 40;
    for epoch in 0..epochs {
        rng.shuffle(&mut order);
        let lr = if epoch < 30 { 3e-3 } else { 1e-3 };
        for chunk in order.chunks(128) {
            let th: Vec<f64> = chunk
                .iter()
                .flat_map(|&r| th_train[r * D..(r + 1) * D].iter().copied())
                .collect();
            let x: Vec<f64> = chunk
                .iter()
                .flat_map(|&r| x_train[r * D..(r + 1) * D].iter().copied())
                .collect();
            let b = chunk.len();
            let loss = flow
                .log_prob(t2(&th, b, D, &ad), t2(&x, b, D, &ad))
                .mean()
                .neg();
            let mut grads = GradientsParams::from_grads(loss.backward(), &flow);
            clip_global_norm(&flow, &mut grads, 5.0);
            flow = optim.step(lr, flow, grads);
        }
    }
    let flow = flow.valid();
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
