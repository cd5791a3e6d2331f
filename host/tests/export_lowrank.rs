//! `export-model --context-rank`: the low-rank factorisation of the context map
//! (`cardiotwin::export::lowrank`) on synthetic models, without a dataset.
//!
//! - Features in a known rank-k subspace: at rank k the factorised model reproduces
//!   every transform's context terms (to f32 rounding) and keeps all of the variance;
//!   the projection outputs have zero mean and unit variance over the calibration set.
//! - At a rank below k the mean squared error of the stacked context terms over the
//!   calibration set is the sum of the dropped eigenvalues.
//! - The factorised model is an ordinary model with a projection: it quantises and
//!   loads through the firmware unchanged.
//! - Errors: a model that already has a projection, rank 0, above `MAX_CONTEXT`,
//!   above the feature width, above the calibration features' rank.
#![allow(clippy::needless_range_loop)]

use cardiotwin::export::lowrank::factorise;
use cardiotwin::util::rng::Rng;
use cardiotwin_firmware::export::synthetic::{self, SyntheticSpec};
use cardiotwin_firmware::export::{self, FloatDense, FloatModel, QuantizeOptions};

fn spec_without_projection() -> SyntheticSpec {
    SyntheticSpec {
        context: None,
        ..SyntheticSpec::small()
    }
}

/// `n` features `μ₀ + V c` with `V` a random `p × k` matrix and `c_i ~ N(0, s_i²)`,
/// `s_i = 2^{-i/2}` (well separated eigenvalues).
fn subspace_features(p: usize, k: usize, n: usize, seed: u64) -> Vec<Vec<f32>> {
    let mut rng = Rng::new(seed);
    let mu0: Vec<f64> = (0..p).map(|_| rng.normal()).collect();
    let v: Vec<Vec<f64>> = (0..k)
        .map(|_| (0..p).map(|_| rng.normal()).collect())
        .collect();
    (0..n)
        .map(|_| {
            let c: Vec<f64> = (0..k)
                .map(|i| rng.normal() * 0.5f64.powf(i as f64 / 2.0))
                .collect();
            (0..p)
                .map(|j| (mu0[j] + (0..k).map(|i| v[i][j] * c[i]).sum::<f64>()) as f32)
                .collect()
        })
        .collect()
}

fn apply(d: &FloatDense, x: &[f64]) -> Vec<f64> {
    (0..d.d_out)
        .map(|o| {
            d.bias[o] as f64
                + (0..d.d_in)
                    .map(|i| d.weight[o * d.d_in + i] as f64 * x[i])
                    .sum::<f64>()
        })
        .collect()
}

/// Stacked context terms `[W_k f + b_k]_k` of a model (through its projection, if any)
/// and the projection output.
fn context_terms(m: &FloatModel, f: &[f32]) -> (Vec<f64>, Vec<f64>) {
    let f: Vec<f64> = f.iter().map(|&v| v as f64).collect();
    let ctx = match &m.projection {
        Some(p) => apply(p, &f),
        None => f,
    };
    let terms = m
        .flow
        .transforms
        .iter()
        .flat_map(|t| apply(&t.context, &ctx))
        .collect();
    (terms, ctx)
}

#[test]
fn at_the_features_rank_the_context_terms_are_reproduced_and_all_variance_kept() {
    let fm = synthetic::model(&spec_without_projection(), 11);
    let p = fm.flow.transforms[0].context.d_in;
    let k = 6;
    let feats = subspace_features(p, k, 200, 1);
    let fac = factorise(&fm, &feats, k, 1.0).expect("factorise");
    assert_eq!(fac.info.rank, k);
    assert_eq!(fac.info.features, p);
    assert!(
        (fac.info.retained - 1.0).abs() < 1e-9,
        "retained {}",
        fac.info.retained
    );
    let proj = fac.model.projection.as_ref().expect("projection");
    assert_eq!((proj.d_in, proj.d_out), (p, k));
    for t in &fac.model.flow.transforms {
        assert_eq!(t.context.d_in, k);
    }
    let mut worst = 0.0f64;
    let mut scale = 0.0f64;
    let mut z_sum = vec![0.0f64; k];
    let mut z_sq = vec![0.0f64; k];
    for f in &feats {
        let (a, _) = context_terms(&fm, f);
        let (b, z) = context_terms(&fac.model, f);
        for (x, y) in a.iter().zip(&b) {
            worst = worst.max((x - y).abs());
            scale = scale.max(x.abs());
        }
        for i in 0..k {
            z_sum[i] += z[i];
            z_sq[i] += z[i] * z[i];
        }
    }
    assert!(
        worst <= 1e-5 * scale.max(1.0),
        "max |Δ context term| {worst} (terms up to {scale})"
    );
    let n = feats.len() as f64;
    for i in 0..k {
        let mean = z_sum[i] / n;
        let var = z_sq[i] / n - mean * mean;
        assert!(mean.abs() < 1e-4, "z[{i}] mean {mean}");
        assert!((var - 1.0).abs() < 1e-4, "z[{i}] variance {var}");
    }
    // Held-out windows from the same subspace keep everything too.
    let other = subspace_features(p, k, 50, 1);
    let kept = fac.retained_on(&other).expect("retained_on");
    assert!((kept - 1.0).abs() < 1e-6, "held-out retained {kept}");
}

#[test]
fn below_the_features_rank_the_error_is_the_dropped_eigenvalues() {
    let fm = synthetic::model(&spec_without_projection(), 12);
    let p = fm.flow.transforms[0].context.d_in;
    let feats = subspace_features(p, 6, 300, 2);
    for (r, beta) in [(1, 1.0), (3, 0.0), (5, 0.5)] {
        let fac = factorise(&fm, &feats, r, beta).expect("factorise");
        let dropped = fac.info.total_variance - fac.info.eigenvalues.iter().sum::<f64>();
        assert!(dropped > 0.0);
        let mut sq = 0.0f64;
        for f in &feats {
            let (a, _) = context_terms(&fm, f);
            let (b, _) = context_terms(&fac.model, f);
            sq += a
                .iter()
                .zip(&b)
                .map(|(x, y)| (x - y) * (x - y))
                .sum::<f64>();
        }
        let mse = sq / feats.len() as f64;
        assert!(
            (mse - dropped).abs() <= 1e-3 * dropped + 1e-8 * fac.info.total_variance,
            "rank {r}: mean squared error {mse}, dropped eigenvalues {dropped}"
        );
        let expect = 1.0 - dropped / fac.info.total_variance;
        assert!((fac.info.retained - expect).abs() < 1e-9);
        assert!(fac.info.retained < 1.0);
        let on_cal = fac.retained_on(&feats).expect("retained_on");
        assert!(
            (on_cal - fac.info.retained).abs() < 1e-6,
            "rank {r}: {on_cal} vs {}",
            fac.info.retained
        );
        assert!(fac.info.eigenvalues.windows(2).all(|w| w[0] >= w[1]));
    }
}

#[test]
fn the_factorised_model_quantises_and_loads_through_the_projection_slot() {
    let fm = synthetic::model(&spec_without_projection(), 13);
    let cal = synthetic::calibration(&fm, 40, 3);
    let feats: Vec<Vec<f32>> = cal
        .windows
        .iter()
        .map(|c| {
            let w: Vec<&[f32]> = c.iter().map(|v| v.as_slice()).collect();
            export::float_features(&fm, &w).expect("features")
        })
        .collect();
    assert_eq!(feats[0].len(), fm.flow.transforms[0].context.d_in);
    let fac = factorise(&fm, &feats, 8, 0.0).expect("factorise");
    assert!(fac.info.retained > 0.0 && fac.info.retained < 1.0);
    let ctm = export::quantize(&fac.model, &cal, &QuantizeOptions::default()).expect("quantize");
    let model = cardiotwin_firmware::load(&ctm).expect("load");
    let proj = model.payload().projection.as_ref().expect("projection");
    assert_eq!(proj.weight.bytes().len(), 8 * feats[0].len());
    let plain = export::quantize(&fm, &cal, &QuantizeOptions::default()).expect("quantize");
    assert!(
        ctm.len() < plain.len(),
        "{} vs {} bytes",
        ctm.len(),
        plain.len()
    );
    let w: Vec<&[f32]> = cal.windows[0].iter().map(|v| v.as_slice()).collect();
    let (s, _) = export::float_posterior(&fac.model, &w, 4, 1).expect("f32 posterior");
    assert!(s.iter().all(|v| v.is_finite()));
}

#[test]
fn unsuitable_models_and_ranks_are_named_errors() {
    let with_proj = synthetic::model(&SyntheticSpec::small(), 14);
    let pw = with_proj.projection.as_ref().unwrap().d_in;
    let e = factorise(&with_proj, &subspace_features(pw, 4, 50, 4), 2, 0.0).unwrap_err();
    assert!(
        e.to_string().contains("already has a context projection"),
        "{e}"
    );

    let fm = synthetic::model(&spec_without_projection(), 15);
    let p = fm.flow.transforms[0].context.d_in;
    let feats = subspace_features(p, 6, 100, 5);
    let e = factorise(&fm, &feats, 0, 0.0).unwrap_err();
    assert!(e.to_string().contains("at least 1"), "{e}");
    let e = factorise(&fm, &feats, 257, 0.0).unwrap_err();
    assert!(e.to_string().contains("MAX_CONTEXT"), "{e}");
    let e = factorise(&fm, &feats, 7, 0.0).unwrap_err();
    assert!(e.to_string().contains("rank of the calibration"), "{e}");
    let e = factorise(&fm, &feats[..1], 1, 0.0).unwrap_err();
    assert!(e.to_string().contains("at least 2"), "{e}");
    let e = factorise(&fm, &feats, 2, 1.5).unwrap_err();
    assert!(e.to_string().contains("within 0..=1"), "{e}");

    let narrow = synthetic::model(
        &SyntheticSpec {
            signals: 1,
            channels: vec![4, 4, 2],
            strides: vec![2, 2, 1],
            pool_after: 2,
            pool_kernel: 8,
            ..spec_without_projection()
        },
        16,
    );
    let pn = narrow.flow.transforms[0].context.d_in;
    assert!(pn < 256, "{pn}");
    let e = factorise(&narrow, &subspace_features(pn, 4, 50, 6), pn + 1, 0.0).unwrap_err();
    assert!(e.to_string().contains("feature width"), "{e}");
}
