//! Host tests of the whole integer path on synthetic models: quantise → load →
//! posterior; one-pass = naive sampling bit for bit; portable = DSP-layout kernels;
//! quantised posterior close to the f32 reference.
#![cfg(feature = "export")]

use cardiotwin_firmware::export::{self, QuantizeOptions, synthetic};
use cardiotwin_firmware::flow::Sampler;
use cardiotwin_firmware::kernels::Path;
use cardiotwin_firmware::{Scratch, load, summarize};

fn model_bytes(spec: &synthetic::SyntheticSpec, seed: u64) -> (export::FloatModel, Vec<u8>) {
    let fm = synthetic::model(spec, seed);
    let cal = synthetic::calibration(&fm, 16, seed + 1);
    let bytes = export::quantize(&fm, &cal, &QuantizeOptions::default()).expect("quantize");
    (fm, bytes)
}

fn draw(
    bytes: &[u8],
    windows: &[Vec<f32>],
    n: usize,
    seed: u64,
    path: Path,
    sampler: Sampler,
) -> (Vec<f32>, Vec<f32>) {
    let m = load(bytes).expect("load");
    let refs: Vec<&[f32]> = windows.iter().map(|w| w.as_slice()).collect();
    let mut s = Box::new(Scratch::new());
    let mut th = vec![0.0f32; n * m.dim()];
    let mut lq = vec![0.0f32; n];
    m.embed_with(&refs, &mut s, path).expect("embed");
    m.sample_with(n, seed, sampler, &mut s, &mut th, &mut lq)
        .expect("sample");
    (th, lq)
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// The batched one-pass sampler (4 draws per pass, a partial last batch included)
/// equals the naive sampler bit for bit, on the small and the device-shaped
/// (64-wide) synthetic models; a 72-wide model falls back to the naive sampler.
#[test]
fn batched_one_pass_equals_naive_for_partial_batches() {
    let mut wide = synthetic::SyntheticSpec::small();
    wide.hidden = vec![72, 40];
    for (spec, seed) in [
        (synthetic::SyntheticSpec::small(), 3u64),
        (synthetic::SyntheticSpec::device(), 4),
        (wide, 5),
    ] {
        let (_, bytes) = model_bytes(&spec, seed);
        let w = synthetic::windows(spec.signals, seed + 20);
        for n in [1usize, 7, 12] {
            let a = draw(&bytes, &w, n, seed, Path::DEFAULT, Sampler::OnePass);
            let c = draw(&bytes, &w, n, seed, Path::DEFAULT, Sampler::Naive);
            assert_eq!(
                bits(&a.0),
                bits(&c.0),
                "samples vs naive, seed {seed}, n {n}"
            );
            assert_eq!(bits(&a.1), bits(&c.1), "log q vs naive, seed {seed}, n {n}");
        }
    }
}

#[test]
fn one_pass_equals_naive_bit_for_bit() {
    for seed in [1u64, 2, 3] {
        let (_, bytes) = model_bytes(&synthetic::SyntheticSpec::small(), seed);
        let w = synthetic::windows(2, seed + 10);
        let a = draw(&bytes, &w, 40, seed, Path::Portable, Sampler::OnePass);
        let b = draw(&bytes, &w, 40, seed, Path::Portable, Sampler::Naive);
        assert_eq!(
            bits(&a.0),
            bits(&b.0),
            "samples differ for model seed {seed}"
        );
        assert_eq!(
            bits(&a.1),
            bits(&b.1),
            "log q differs for model seed {seed}"
        );
        assert!(a.0.iter().all(|v| v.is_finite()));
    }
}

#[test]
fn portable_and_dsp_layout_kernels_agree() {
    let (_, bytes) = model_bytes(&synthetic::SyntheticSpec::small(), 9);
    let w = synthetic::windows(2, 4);
    let a = draw(&bytes, &w, 16, 5, Path::Portable, Sampler::OnePass);
    let b = draw(&bytes, &w, 16, 5, Path::Dsp, Sampler::OnePass);
    assert_eq!(bits(&a.0), bits(&b.0));
}

#[test]
fn quantised_posterior_is_close_to_the_f32_reference() {
    let spec = synthetic::SyntheticSpec::small();
    let (fm, bytes) = model_bytes(&spec, 21);
    let n = 400;
    let mut worst = 0.0f32;
    for case in 0..3u64 {
        let w = synthetic::windows(spec.signals, 100 + case);
        let refs: Vec<&[f32]> = w.iter().map(|v| v.as_slice()).collect();
        let (ft, fl) = export::float_posterior(&fm, &refs, n, case).expect("float");
        let (qt, ql) = draw(&bytes, &w, n, case, Path::DEFAULT, Sampler::OnePass);
        let fs = summarize(&ft, &fl, n, spec.dim).unwrap();
        let qs = summarize(&qt, &ql, n, spec.dim).unwrap();
        for j in 0..spec.dim {
            let spread = (fs[j].q95 - fs[j].q05).abs().max(1e-6);
            for (a, b) in [
                (fs[j].mean, qs[j].mean),
                (fs[j].median, qs[j].median),
                (fs[j].q05, qs[j].q05),
                (fs[j].q95, qs[j].q95),
            ] {
                worst = worst.max((a - b).abs() / spread);
            }
        }
    }
    println!("synthetic fidelity: worst |Δ summary| / (q95 − q05) = {worst:.4}");
    assert!(
        worst < 0.05,
        "quantised summaries drift {worst} of the 90 % width"
    );
}

/// A synthetic model (`seed`) quantised with one option on and off (calibration seed
/// `seed + 1`, 32 cases; every other option the default).
fn with_and_without(
    spec: &synthetic::SyntheticSpec,
    seed: u64,
    set: fn(&mut QuantizeOptions, bool),
) -> (export::FloatModel, Vec<u8>, Vec<u8>) {
    let fm = synthetic::model(spec, seed);
    let cal = synthetic::calibration(&fm, 32, seed + 1);
    let quant = |on| {
        let mut o = QuantizeOptions::default();
        set(&mut o, on);
        export::quantize(&fm, &cal, &o).expect("quantize")
    };
    let (with, without) = (quant(true), quant(false));
    (fm, with, without)
}

#[test]
fn bias_correction_lowers_the_draws_systematic_error() {
    // Same base draws (common random numbers) from the f32 reference and from the
    // model quantised with and without the correction: the mean of (quantised − f32)
    // over all draws and cases, per variable, in units of the posterior's 90 % width.
    let spec = synthetic::SyntheticSpec::small();
    let (fm, with, without) = with_and_without(&spec, 21, |o, on| o.bias_correction = on);
    assert_ne!(with, without, "the correction changes the biases");
    let n = 200;
    let mut shift = [vec![0.0f64; spec.dim], vec![0.0f64; spec.dim]];
    for case in 0..6u64 {
        let w = synthetic::windows(spec.signals, 300 + case);
        let refs: Vec<&[f32]> = w.iter().map(|v| v.as_slice()).collect();
        let (ft, fl) = export::float_posterior(&fm, &refs, n, case).expect("float");
        let fs = summarize(&ft, &fl, n, spec.dim).unwrap();
        for (k, bytes) in [&with, &without].into_iter().enumerate() {
            let (qt, _) = draw(bytes, &w, n, case, Path::DEFAULT, Sampler::OnePass);
            for j in 0..spec.dim {
                let width = f64::from((fs[j].q95 - fs[j].q05).abs().max(1e-6));
                let d: f64 = (0..n)
                    .map(|i| f64::from(qt[i * spec.dim + j] - ft[i * spec.dim + j]))
                    .sum();
                shift[k][j] += d / (n as f64 * width);
            }
        }
    }
    let total = |v: &[f64]| v.iter().map(|x| x.abs()).sum::<f64>();
    let (a, b) = (total(&shift[0]), total(&shift[1]));
    println!("systematic draw error, Σ|mean Δ|/width over cases: corrected {a:.4}, plain {b:.4}");
    assert!(
        a < b,
        "bias correction did not lower the systematic error: {a} vs {b}"
    );
}

#[test]
fn error_compensation_lowers_the_cnn_feature_error() {
    // The CNN features of held-out windows through the integer path, with and without
    // OPTQ's error-compensating rounding of the conv weights, against the f32
    // features: relative RMS error after the one scale per signal that maps int16
    // features to real values (fitted by least squares, so the test needs no
    // internals of the quantiser).
    let spec = synthetic::SyntheticSpec::small();
    let (fm, with, without) = with_and_without(&spec, 31, |o, on| o.error_compensation = on);
    assert_ne!(with, without, "the compensation changes the conv weights");
    let mut err = [0.0f64; 2];
    for (k, bytes) in [&with, &without].into_iter().enumerate() {
        let m = load(bytes).expect("load");
        let mut s = Box::new(Scratch::new());
        // Per signal: Σ f·q, Σ q², Σ f² over the cases.
        let mut acc = vec![[0.0f64; 3]; spec.signals];
        let mut pairs: Vec<Vec<(f64, f64)>> = vec![Vec::new(); spec.signals];
        for case in 0..8u64 {
            let w = synthetic::windows(spec.signals, 500 + case);
            let refs: Vec<&[f32]> = w.iter().map(|v| v.as_slice()).collect();
            let f = export::float_features(&fm, &refs).expect("f32 features");
            m.embed(&refs, &mut s).expect("embed");
            let q = s.features();
            let (mut host0, mut fw0) = (0, 0);
            for (sig, cnn) in fm.cnns.iter().enumerate() {
                let n = m.feature_counts()[sig];
                let c = cnn.convs.last().expect("convs").c_out;
                let t_len = n / c;
                for t in 0..t_len {
                    for ch in 0..c {
                        // host `[c][t]`, firmware `[t][c]`
                        let fv = f64::from(f[host0 + ch * t_len + t]);
                        let qv = f64::from(q[fw0 + t * c + ch]);
                        acc[sig][0] += fv * qv;
                        acc[sig][1] += qv * qv;
                        acc[sig][2] += fv * fv;
                        pairs[sig].push((fv, qv));
                    }
                }
                host0 += n;
                fw0 += n;
            }
        }
        for (sig, a) in acc.iter().enumerate() {
            let scale = a[0] / a[1].max(1e-30);
            let res: f64 = pairs[sig]
                .iter()
                .map(|(f, q)| (f - scale * q).powi(2))
                .sum();
            err[k] += (res / a[2].max(1e-30)).sqrt() / spec.signals as f64;
        }
    }
    println!(
        "CNN feature error, relative RMS: compensated {:.3e}, nearest rounding {:.3e}",
        err[0], err[1]
    );
    assert!(
        err[0] < 0.8 * err[1],
        "error compensation did not lower the CNN feature error: {} vs {}",
        err[0],
        err[1]
    );
}

#[test]
fn errors_not_panics_for_bad_inputs() {
    let (_, bytes) = model_bytes(&synthetic::SyntheticSpec::small(), 3);
    let m = load(&bytes).unwrap();
    let mut s = Box::new(Scratch::new());
    let mut th = vec![0.0f32; 10 * m.dim()];
    let mut lq = vec![0.0f32; 10];
    let good = synthetic::windows(2, 1);
    let one: Vec<&[f32]> = vec![&good[0]];
    assert!(m.posterior(&one, 10, 0, &mut s, &mut th, &mut lq).is_err());
    let short = vec![0.0f32; 100];
    assert!(
        m.posterior(&[&good[0], &short], 10, 0, &mut s, &mut th, &mut lq)
            .is_err()
    );
    let mut bad = good[1].clone();
    bad[7] = f32::NAN;
    let e = m
        .posterior(&[&good[0], &bad], 10, 0, &mut s, &mut th, &mut lq)
        .unwrap_err();
    assert_eq!(e.to_string(), "window 1 sample 7 is not finite");
    assert!(
        m.posterior(&[&good[0], &good[1]], 11, 0, &mut s, &mut th, &mut lq)
            .is_err()
    );
    assert!(
        m.posterior(&[&good[0], &good[1]], 0, 0, &mut s, &mut th, &mut lq)
            .is_err()
    );
    m.posterior(&[&good[0], &good[1]], 10, 0, &mut s, &mut th, &mut lq)
        .unwrap();
}

#[test]
fn arena_stream_and_samples_equal_the_caller_buffer_path() {
    use cardiotwin_firmware::{InferError, demo, load_into};
    let (_, bytes) = model_bytes(&synthetic::SyntheticSpec::small(), 7);
    let mut slot = core::mem::MaybeUninit::uninit();
    let m = load_into(&bytes, &mut slot).expect("load_into");
    let mut s = Box::new(Scratch::new());
    assert_eq!(m.embed_stream(0, &mut s), Err(InferError::NoWindow));
    let mut windows = Vec::new();
    for (i, &kind) in m.signals().iter().enumerate() {
        let stream = s.stream();
        stream
            .configure(demo::RATE_HZ, &m.signal_config(i), 0)
            .expect("configure");
        let mut k = 0;
        while stream.push(demo::sample(kind, k)).expect("push").is_none() {
            k += 1;
        }
        windows.push(stream.window().expect("window").to_vec());
        m.embed_stream(i, &mut s).expect("embed_stream");
        // The stream ended with the CNN run: no window to embed twice.
        assert_eq!(m.embed_stream(i, &mut s), Err(InferError::NoWindow));
    }
    m.finish_embed(&mut s).expect("finish_embed");
    let n = 64;
    let (th, lq) = m
        .sample_in_scratch(n, 9, &mut s)
        .expect("sample_in_scratch");
    let (th, lq) = (th.to_vec(), lq.to_vec());
    let (rth, rlq) = draw(&bytes, &windows, n, 9, Path::DEFAULT, Sampler::OnePass);
    assert_eq!(bits(&th), bits(&rth));
    assert_eq!(bits(&lq), bits(&rlq));
    assert!(matches!(
        m.sample_in_scratch(1 << 12, 9, &mut s),
        Err(InferError::BufferTooSmall { .. })
    ));
}
