//! Flow correctness independent of the simulator: MADE autoregressive structure,
//! MAF invertibility, log-det against a numerical Jacobian, the identity at init.

use burn::tensor::{Device, Tensor, TensorData};
use cardiotwin::npe::config::{Activation, FlowConfig, Permutation};
use cardiotwin::npe::made::Made;
use cardiotwin::npe::maf::{HALF_LN_2PI, Maf};
use cardiotwin::util::rng::Rng;

const D: usize = 13;
const C: usize = 7;

fn dev() -> Device {
    Device::flex()
}

fn t2(v: &[f64], rows: usize, cols: usize) -> Tensor<2> {
    let f: Vec<f32> = v.iter().map(|&x| x as f32).collect();
    Tensor::from_data(TensorData::new(f, [rows, cols]), &dev())
}

fn vec2(t: Tensor<2>) -> Vec<f64> {
    t.into_data()
        .try_to_vec::<f32>()
        .expect("f32")
        .iter()
        .map(|&x| x as f64)
        .collect()
}

fn vec1(t: Tensor<1>) -> Vec<f64> {
    t.into_data()
        .try_to_vec::<f32>()
        .expect("f32")
        .iter()
        .map(|&x| x as f64)
        .collect()
}

fn random(n: usize, rng: &mut Rng) -> Vec<f64> {
    (0..n).map(|_| rng.normal()).collect()
}

fn flow_cfg(zero: bool, perm: Permutation, act: Activation) -> FlowConfig {
    FlowConfig {
        transforms: 3,
        hidden: vec![40, 40],
        activation: act,
        log_scale_bound: 3.0,
        permutation: perm,
        zero_init_output: zero,
    }
}

#[test]
fn made_outputs_depend_only_on_earlier_inputs() {
    let mut rng = Rng::new(11);
    for act in [Activation::Relu, Activation::Tanh] {
        let made = Made::init(D, C, &[30, 30, 30], act, false, &mut rng, &dev());
        let x0 = random(D, &mut rng);
        let c = t2(&random(C, &mut rng), 1, C);
        let ct = made.context_term(c);
        let (mu0, a0) = made.params(t2(&x0, 1, D), ct.clone());
        let (mu0, a0) = (vec2(mu0), vec2(a0));
        for j in 0..D {
            let mut x = x0.clone();
            x[j] += 0.75;
            let (mu, a) = made.params(t2(&x, 1, D), ct.clone());
            let (mu, a) = (vec2(mu), vec2(a));
            for i in 0..D {
                let changed = mu[i] != mu0[i] || a[i] != a0[i];
                if i <= j {
                    // ∂out_i/∂x_j = 0 for j ≥ i: bit-identical outputs.
                    assert!(!changed, "{act:?}: output {i} moved when input {j} changed");
                }
            }
            // With tanh no unit is ever flat, so each input must reach a later output
            // (a ReLU unit can be inactive at this point).
            if j + 1 < D && act == Activation::Tanh {
                let later = (j + 1..D).any(|i| mu[i] != mu0[i] || a[i] != a0[i]);
                assert!(later, "{act:?}: no output after {j} depends on input {j}");
            }
        }
        // Output 0 depends on the context only.
        let exported = made.export();
        assert_eq!(exported.input_degrees, (1..=D).collect::<Vec<_>>());
        let m = exported.output.mask.as_ref().expect("mask");
        let h = exported.output.d_in;
        for o in 0..2 * D {
            let deg = o % D + 1;
            for k in 0..h {
                let hd = exported.hidden_degrees.last().expect("hidden")[k];
                assert_eq!(m[o * h + k] == 1, deg > hd);
            }
        }
    }
}

#[test]
fn untrained_zero_init_flow_is_the_standard_normal() {
    let mut rng = Rng::new(5);
    let flow = Maf::init(
        &flow_cfg(true, Permutation::Random, Activation::Relu),
        D,
        C,
        &mut rng,
        &dev(),
    );
    let n = 64;
    let th = random(n * D, &mut rng);
    let lp = vec1(flow.log_prob(t2(&th, n, D), t2(&random(n * C, &mut rng), n, C)));
    for r in 0..n {
        let want: f64 = -0.5 * th[r * D..(r + 1) * D].iter().map(|v| v * v).sum::<f64>()
            - D as f64 * HALF_LN_2PI;
        assert!((lp[r] - want).abs() < 1e-4, "row {r}: {} vs {want}", lp[r]);
    }
}

#[test]
fn inverse_and_forward_are_inverse_and_densities_agree() {
    let mut rng = Rng::new(9);
    for perm in [Permutation::Reverse, Permutation::Random] {
        let flow = Maf::init(
            &flow_cfg(false, perm, Activation::Relu),
            D,
            C,
            &mut rng,
            &dev(),
        );
        let n = 256;
        let z = random(n * D, &mut rng);
        let ctx = t2(&random(n * C, &mut rng), n, C);
        let (theta, lp_inv) = flow.inverse(t2(&z, n, D), ctx.clone());
        let theta_v = vec2(theta.clone());
        let (z_back, _) = flow.forward(theta.clone(), ctx.clone());
        let z_back = vec2(z_back);
        let err = z
            .iter()
            .zip(&z_back)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(err < 1e-5, "{perm:?}: forward(inverse(z)) − z up to {err}");
        // inverse(forward(θ)) = θ for θ off the sample path.
        let th = random(n * D, &mut rng);
        let (zz, _) = flow.forward(t2(&th, n, D), ctx.clone());
        let (th_back, _) = flow.inverse(zz, ctx.clone());
        let th_back = vec2(th_back);
        let err2 = th
            .iter()
            .zip(&th_back)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(
            err2 < 1e-5,
            "{perm:?}: inverse(forward(θ)) − θ up to {err2}"
        );
        // The density returned by sampling equals log_prob at the sample.
        let lp_fwd = vec1(flow.log_prob(t2(&theta_v, n, D), ctx));
        let lp_inv = vec1(lp_inv);
        for r in 0..n {
            assert!(
                (lp_fwd[r] - lp_inv[r]).abs() < 1e-3 * (1.0 + lp_fwd[r].abs()),
                "{perm:?} row {r}: {} vs {}",
                lp_fwd[r],
                lp_inv[r]
            );
        }
        println!("{perm:?}: max |f(f⁻¹(z)) − z| = {err:.2e}, max |f⁻¹(f(θ)) − θ| = {err2:.2e}");
    }
}

/// log|det| of a square matrix by Gaussian elimination with partial pivoting.
fn log_abs_det(mut a: Vec<f64>, n: usize) -> f64 {
    let mut s = 0.0;
    for k in 0..n {
        let p = (k..n)
            .max_by(|&i, &j| a[i * n + k].abs().total_cmp(&a[j * n + k].abs()))
            .unwrap_or(k);
        if p != k {
            for c in 0..n {
                a.swap(k * n + c, p * n + c);
            }
        }
        let piv = a[k * n + k];
        s += piv.abs().ln();
        for i in k + 1..n {
            let f = a[i * n + k] / piv;
            for c in k..n {
                a[i * n + c] -= f * a[k * n + c];
            }
        }
    }
    s
}

#[test]
fn log_det_matches_numerical_jacobian_and_one_transform_is_triangular() {
    let mut rng = Rng::new(21);
    // Tanh keeps the map smooth for finite differences.
    let cfg = flow_cfg(false, Permutation::Random, Activation::Tanh);
    let flow = Maf::init(&cfg, D, C, &mut rng, &dev());
    let ctx1 = random(C, &mut rng);
    let theta = random(D, &mut rng);
    let h = 1e-2;
    // All 2·D perturbed rows in one batch.
    let mut rows = Vec::new();
    for j in 0..D {
        for sgn in [1.0, -1.0] {
            let mut t = theta.clone();
            t[j] += sgn * h;
            rows.extend(t);
        }
    }
    rows.extend(theta.iter().copied());
    let n = 2 * D + 1;
    let ctx: Vec<f64> = (0..n).flat_map(|_| ctx1.iter().copied()).collect();
    let (z, logdet) = flow.forward(t2(&rows, n, D), t2(&ctx, n, C));
    let z = vec2(z);
    let logdet = vec1(logdet);
    let mut jac = vec![0.0; D * D]; // jac[i][j] = ∂z_i/∂θ_j
    for j in 0..D {
        for i in 0..D {
            jac[i * D + j] = (z[(2 * j) * D + i] - z[(2 * j + 1) * D + i]) / (2.0 * h);
        }
    }
    let numeric = log_abs_det(jac, D);
    let analytic = logdet[n - 1];
    println!("log|det J|: analytic {analytic:.5}, numerical {numeric:.5}");
    assert!(
        (numeric - analytic).abs() < 2e-2,
        "analytic {analytic} vs numerical {numeric}"
    );

    // A single transform (no permutation) has a lower-triangular Jacobian.
    let one = FlowConfig {
        transforms: 1,
        ..cfg
    };
    let flow1 = Maf::init(&one, D, C, &mut rng, &dev());
    let (z1, _) = flow1.forward(t2(&rows, n, D), t2(&ctx, n, C));
    let z1 = vec2(z1);
    for j in 0..D {
        for i in 0..j {
            let d = z1[(2 * j) * D + i] - z1[(2 * j + 1) * D + i];
            assert_eq!(d, 0.0, "∂z_{i}/∂θ_{j} must vanish for j > i");
        }
        let diag = z1[(2 * j) * D + j] - z1[(2 * j + 1) * D + j];
        assert!(diag.abs() > 0.0);
    }
}
