//! `.ctm` format 4 on synthetic models: inputs conditioned before the affine scaling
//! (centred, RMS-normalised) and context scalars after the CNN features.
//!
//! - A conditioned model is written as format 4, a plain one as format 3 (the same
//!   bytes as before format 4 existed).
//! - The quantised posterior with scalars follows the f32 reference; the scalars
//!   reach the flow; a missing, extra or non-finite scalar is a named error.
//! - The streaming path (the shared `Stream` conditioning the window and handing the
//!   scalar) equals the batch path bit for bit.
//! - The loader refuses broken extensions with the field and the rule.
#![cfg(feature = "export")]

use cardiotwin_firmware::export::{self, QuantizeOptions, synthetic};
use cardiotwin_firmware::format::{self, Extension, InputConditioning, Record};
use cardiotwin_firmware::model::parse_payload_v;
use cardiotwin_firmware::{InferError, LoadError, Scratch, demo, load, summarize};
use cardiotwin_shared::pipeline::Preprocessor;
use cardiotwin_shared::{Condition, Conditioning};

fn conditioned() -> synthetic::SyntheticSpec {
    synthetic::SyntheticSpec {
        conditioned: true,
        ..synthetic::SyntheticSpec::small()
    }
}

fn quantised(spec: &synthetic::SyntheticSpec, seed: u64) -> (export::FloatModel, Vec<u8>) {
    let fm = synthetic::model(spec, seed);
    let cal = synthetic::calibration(&fm, 16, seed + 1);
    let bytes = export::quantize(&fm, &cal, &QuantizeOptions::default()).expect("quantize");
    (fm, bytes)
}

fn version(bytes: &[u8]) -> u16 {
    u16::from_le_bytes([bytes[4], bytes[5]])
}

#[test]
fn conditioned_models_are_format_4_and_plain_ones_format_3() {
    let (_, plain) = quantised(&synthetic::SyntheticSpec::small(), 3);
    assert_eq!(version(&plain), 3);
    let m = load(&plain).expect("load v3");
    assert_eq!((m.format_version(), m.scalars()), (3, 0));
    assert_eq!(m.conditioning(0), Conditioning::KEEP);

    let (fm, bytes) = quantised(&conditioned(), 3);
    assert_eq!(version(&bytes), 4);
    let m = load(&bytes).expect("load v4");
    assert_eq!((m.format_version(), m.scalars()), (4, 2));
    assert_eq!(m.conditioning(0).condition, Condition::Centre);
    assert_eq!(m.conditioning(1).condition, Condition::NormaliseLn);
    assert_eq!(m.conditioning(1), fm.conditioning(1));
    // The scalars follow every CNN feature, in input order.
    let cnn: usize = m.feature_counts().iter().sum();
    assert_eq!(m.features(), cnn + 2);
    assert_eq!(m.scalar_slot(0).map(|s| s.0), Some(cnn));
    assert_eq!(m.scalar_slot(1).map(|s| s.0), Some(cnn + 1));
}

#[test]
fn the_quantised_posterior_with_scalars_follows_the_f32_reference() {
    let spec = conditioned();
    let (fm, bytes) = quantised(&spec, 21);
    let m = load(&bytes).expect("load");
    let mut s = Box::new(Scratch::new());
    let n = 400;
    let (mut th, mut lq) = (vec![0.0f32; n * spec.dim], vec![0.0f32; n]);
    let mut worst = 0.0f32;
    for case in 0..3u64 {
        let w = synthetic::windows(spec.signals, 100 + case);
        let refs: Vec<&[f32]> = w.iter().map(|v| v.as_slice()).collect();
        let sc = synthetic::scalars(&fm, 900 + case);
        let (ft, fl) =
            export::float_posterior_scalars(&fm, &refs, &sc, n, case).expect("float posterior");
        m.posterior_scalars(&refs, &sc, n, case, &mut s, &mut th, &mut lq)
            .expect("quantised posterior");
        let fs = summarize(&ft, &fl, n, spec.dim).expect("f32 summaries");
        let qs = summarize(&th, &lq, n, spec.dim).expect("summaries");
        for j in 0..spec.dim {
            let spread = (fs[j].q95 - fs[j].q05).abs().max(1e-6);
            for (a, b) in [(fs[j].median, qs[j].median), (fs[j].q05, qs[j].q05)] {
                worst = worst.max((a - b).abs() / spread);
            }
        }
    }
    println!("format-4 synthetic fidelity: worst |Δ summary| / (q95 − q05) = {worst:.4}");
    assert!(
        worst < 0.05,
        "quantised summaries drift {worst} of the 90 % width"
    );

    // The scalars reach the flow: moving one moves the draws.
    let w = synthetic::windows(spec.signals, 7);
    let refs: Vec<&[f32]> = w.iter().map(|v| v.as_slice()).collect();
    let mut sc = synthetic::scalars(&fm, 7);
    m.posterior_scalars(&refs, &sc, 16, 1, &mut s, &mut th, &mut lq)
        .expect("a");
    let a = th.clone();
    sc[1] += 1.5;
    m.posterior_scalars(&refs, &sc, 16, 1, &mut s, &mut th, &mut lq)
        .expect("b");
    assert_ne!(a[..16 * spec.dim], th[..16 * spec.dim]);

    // Named errors, never a panic or stale scalars.
    assert_eq!(
        m.posterior(&refs, 16, 1, &mut s, &mut th, &mut lq),
        Err(InferError::WrongScalarCount {
            expected: 2,
            got: 0
        })
    );
    assert_eq!(
        m.posterior_scalars(&refs, &[0.0, f32::NAN], 16, 1, &mut s, &mut th, &mut lq),
        Err(InferError::BadScalar { signal: 1 })
    );
    for (i, win) in refs.iter().enumerate() {
        m.embed_signal(i, win, &mut s).expect("embed_signal");
    }
    m.set_scalar(0, 0.1, &mut s).expect("set_scalar");
    assert_eq!(
        m.finish_embed(&mut s),
        Err(InferError::MissingScalar { signal: 1 })
    );
    let (_, plain) = quantised(&synthetic::SyntheticSpec::small(), 21);
    let p = load(&plain).expect("load plain");
    assert_eq!(
        p.set_scalar(0, 0.1, &mut s),
        Err(InferError::BadScalar { signal: 0 })
    );
}

/// The device's path: each input's stream conditions its window and hands the
/// scalar, `embed_stream` takes both; the same as conditioning with the batch
/// preprocessor and `posterior_scalars`, bit for bit.
#[test]
fn the_stream_conditions_and_hands_the_scalar_as_the_batch_path_does() {
    let (_, bytes) = quantised(&conditioned(), 5);
    let m = load(&bytes).expect("load");
    let mut s = Box::new(Scratch::new());
    let mut windows = Vec::new();
    let mut scalars = Vec::new();
    for (i, &kind) in m.signals().iter().enumerate() {
        let stream = s.stream();
        stream
            .configure_conditioned(demo::RATE_HZ, &m.signal_config(i), &m.conditioning(i), 0)
            .expect("configure");
        let mut k = 0;
        while stream.push(demo::sample(kind, k)).expect("push").is_none() {
            k += 1;
        }
        let w = stream.window().expect("window").to_vec();
        let scalar = stream.scalar();
        // The batch preprocessor with the same conditioning gives the same bits.
        let raw: Vec<f32> = (0..=k).map(|j| demo::sample(kind, j)).collect();
        let pre = Preprocessor::new(demo::RATE_HZ, &m.signal_config(i))
            .expect("preprocessor")
            .with_conditioning(&m.conditioning(i));
        let mut b = vec![0.0f32; m.window_len()];
        let report = pre.window(&raw, 0, &mut b).expect("batch window");
        assert_eq!(bits(&b), bits(&w), "window {i}");
        assert_eq!(report.scalar.map(f32::to_bits), scalar.map(f32::to_bits));
        assert_eq!(scalar.is_some(), m.scalar_slot(i).is_some());
        windows.push(w);
        scalars.extend(scalar);
        m.embed_stream(i, &mut s).expect("embed_stream");
    }
    m.finish_embed(&mut s).expect("finish_embed");
    let n = 32;
    let (th, lq) = m.sample_in_scratch(n, 3, &mut s).expect("sample");
    let (th, lq) = (th.to_vec(), lq.to_vec());
    let refs: Vec<&[f32]> = windows.iter().map(|v| v.as_slice()).collect();
    let (mut rth, mut rlq) = (vec![0.0f32; n * m.dim()], vec![0.0f32; n]);
    m.posterior_scalars(&refs, &scalars, n, 3, &mut s, &mut rth, &mut rlq)
        .expect("batch posterior");
    assert_eq!(bits(&th), bits(&rth));
    assert_eq!(bits(&lq), bits(&rlq));
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// The version-3 part of a format-4 file's payload, and its extension.
fn split_payload(bytes: &[u8]) -> (Vec<u8>, Extension<'static>) {
    let payload = &bytes[format::HEADER_LEN..];
    let m = parse_payload_v(payload, 4).expect("v4 payload");
    let ext = Extension {
        records: heapless::Vec::from_slice(&[Record::Inputs(
            (0..m.signals().len())
                .map(|i| InputConditioning {
                    conditioning: m.conditioning(i),
                    scalar_inv_scale: m.scalar_slot(i).map_or(1.0, |s| s.1),
                })
                .collect(),
        )])
        .expect("one record"),
    };
    let tail = postcard::to_allocvec(&ext).expect("extension bytes");
    assert!(
        payload.ends_with(&tail),
        "the extension re-encodes to its bytes"
    );
    (payload[..payload.len() - tail.len()].to_vec(), ext)
}

fn with_extension(base: &[u8], ext: &Extension) -> Vec<u8> {
    let mut p = base.to_vec();
    p.extend(postcard::to_allocvec(ext).expect("extension"));
    p
}

#[test]
fn broken_extensions_are_named_errors() {
    let (_, bytes) = quantised(&conditioned(), 11);
    let (base, ext) = split_payload(&bytes);
    // Version 3 with an extension after it, and version 4 without one.
    let full = with_extension(&base, &ext);
    assert!(matches!(
        parse_payload_v(&full, 3),
        Err(LoadError::Malformed {
            what: "bytes after the payload"
        })
    ));
    assert!(matches!(
        parse_payload_v(&base, 4),
        Err(LoadError::Malformed { .. })
    ));
    assert!(parse_payload_v(&full, 4).is_ok());
    assert!(matches!(
        parse_payload_v(&full, 5),
        Err(LoadError::UnsupportedVersion { found: 5, .. })
    ));
    let mutate = |f: &dyn Fn(&mut Vec<InputConditioning>)| {
        let mut e = ext.clone();
        let Record::Inputs(c) = &mut e.records[0] else {
            panic!("the first record holds the inputs");
        };
        let mut v: Vec<InputConditioning> = c.iter().copied().collect();
        f(&mut v);
        *c = heapless::Vec::from_slice(&v).expect("fits");
        parse_payload_v(&with_extension(&base, &e), 4).map(|_| ())
    };
    let field = |r: Result<(), LoadError>| match r {
        Err(LoadError::Invalid { field, .. }) => field,
        other => panic!("expected an invalid field, got {other:?}"),
    };
    assert_eq!(
        field(mutate(&|v| v[0].scalar_inv_scale = f32::NAN)),
        "extension.inputs[].scalar_inv_scale"
    );
    assert_eq!(
        field(mutate(&|v| v[1].conditioning.scalar.scale = 0.0)),
        "extension.inputs[].conditioning.scalar"
    );
    assert_eq!(
        field(mutate(&|v| {
            v.pop();
        })),
        "extension.inputs"
    );
    // A condition that hands no scalar where the weights expect one: the projection's
    // input no longer matches.
    assert_eq!(
        field(mutate(&|v| v[0].conditioning.condition = Condition::Keep)),
        "projection.d_in"
    );
    // The same record twice, and no record at all.
    let mut twice = ext.clone();
    twice.records.push(ext.records[0].clone()).expect("room");
    assert_eq!(
        field(parse_payload_v(&with_extension(&base, &twice), 4).map(|_| ())),
        "extension.records"
    );
    assert_eq!(
        field(parse_payload_v(&with_extension(&base, &Extension::default()), 4).map(|_| ())),
        "extension.records"
    );
    // An unknown record kind (a newer exporter's) is refused, not skipped.
    let mut unknown = base.clone();
    unknown.extend([1u8, 7u8]);
    assert!(matches!(
        parse_payload_v(&unknown, 4),
        Err(LoadError::Malformed { .. })
    ));
}

/// A model with bounds: every draw lies inside them, the rejected ones are drawn
/// again (the count is reported), the f32 reference rejects in the same rounds, and
/// a posterior far outside the bounds is a named error, not a stuck loop.
#[test]
fn draws_stay_inside_the_bounds_and_the_acceptance_is_reported() {
    let spec = synthetic::SyntheticSpec::small();
    let mut fm = synthetic::model(&spec, 13);
    let w = synthetic::windows(spec.signals, 40);
    let refs: Vec<&[f32]> = w.iter().map(|v| v.as_slice()).collect();
    // Bounds at the 5–95 % quantiles of the unbounded f32 posterior of this case.
    let n = 400;
    let (free, _) = export::float_posterior(&fm, &refs, n, 1).expect("unbounded");
    fm.bounds = (0..spec.dim)
        .map(|j| {
            let mut v: Vec<f32> = (0..n).map(|k| free[k * spec.dim + j]).collect();
            v.sort_by(f32::total_cmp);
            [v[n / 20], v[n - n / 20]]
        })
        .collect();
    let cal = synthetic::calibration(&fm, 16, 14);
    let bytes = export::quantize(&fm, &cal, &QuantizeOptions::default()).expect("quantize");
    assert_eq!(version(&bytes), 4);
    let m = load(&bytes).expect("load");
    assert_eq!((m.bounds().len(), m.scalars()), (spec.dim, 0));
    assert_eq!(m.conditioning(1), Conditioning::KEEP);
    let mut s = Box::new(Scratch::new());
    let (mut th, mut lq) = (vec![0.0f32; n * spec.dim], vec![0.0f32; n]);
    let stats = m
        .posterior(&refs, n, 3, &mut s, &mut th, &mut lq)
        .expect("bounded posterior");
    let inside = |t: &[f32]| {
        t.chunks_exact(spec.dim).all(|r| {
            r.iter()
                .zip(&fm.bounds)
                .all(|(v, b)| *v >= b[0] && *v <= b[1])
        })
    };
    assert!(inside(&th), "a draw left the bounds");
    assert!(
        stats.drawn > n && stats.drawn == s.drawn(),
        "drawn {}",
        stats.drawn
    );
    let rate = n as f64 / stats.drawn as f64;
    println!(
        "bounded synthetic posterior: acceptance {rate:.3} ({} draws for {n})",
        stats.drawn
    );
    // 10 % outside per biomarker, 5 biomarkers, correlated: between 0.59 and 0.9.
    assert!((0.4..0.95).contains(&rate), "acceptance {rate}");
    let (ft, _) = export::float_posterior(&fm, &refs, n, 3).expect("f32 bounded");
    assert!(inside(&ft));
    // Far outside: a named error after the capped number of draws.
    fm.bounds[0] = [1e6, 2e6];
    let cal = synthetic::calibration(&fm, 16, 14);
    let far = export::quantize(&fm, &cal, &QuantizeOptions::default()).expect("quantize");
    let m = load(&far).expect("load");
    let e = m.posterior(&refs, n, 3, &mut s, &mut th, &mut lq);
    assert_eq!(
        e,
        Err(InferError::OutsideBounds {
            accepted: 0,
            drawn: 16 * n
        })
    );
    assert!(matches!(
        export::float_posterior(&fm, &refs, n, 3),
        Err(export::BuildError::Infer(InferError::OutsideBounds { .. }))
    ));
    // Without bounds nothing changes: one round, the plain draws.
    fm.bounds.clear();
    let (_, plain) = quantised(&spec, 13);
    let m = load(&plain).expect("load plain");
    let stats = m
        .posterior(&refs, n, 3, &mut s, &mut th, &mut lq)
        .expect("plain");
    assert_eq!(stats.drawn, n);
}

#[test]
fn broken_bounds_are_named_errors() {
    let spec = synthetic::SyntheticSpec::small();
    let mut fm = synthetic::model(&spec, 13);
    fm.bounds = vec![[0.0, 1.0]; spec.dim];
    let cal = synthetic::calibration(&fm, 8, 14);
    let bytes = export::quantize(&fm, &cal, &QuantizeOptions::default()).expect("quantize");
    let payload = &bytes[format::HEADER_LEN..];
    let ext_bounds = |b: Vec<format::Bound>| Extension {
        records: heapless::Vec::from_slice(&[Record::Bounds(
            heapless::Vec::from_slice(&b).expect("fits"),
        )])
        .expect("one record"),
    };
    let good = postcard::to_allocvec(&ext_bounds(vec![
        format::Bound { lo: 0.0, hi: 1.0 };
        spec.dim
    ]))
    .expect("bytes");
    assert!(payload.ends_with(&good));
    let base = &payload[..payload.len() - good.len()];
    let field =
        |b: Vec<format::Bound>| match parse_payload_v(&with_extension(base, &ext_bounds(b)), 4) {
            Err(LoadError::Invalid { field, .. }) => field,
            other => panic!("expected an invalid field, got {other:?}"),
        };
    assert_eq!(
        field(vec![format::Bound { lo: 1.0, hi: 1.0 }; spec.dim]),
        "extension.bounds[]"
    );
    assert_eq!(
        field(vec![
            format::Bound {
                lo: 0.0,
                hi: f32::INFINITY
            };
            spec.dim
        ]),
        "extension.bounds[]"
    );
    assert_eq!(
        field(vec![format::Bound { lo: 0.0, hi: 1.0 }; spec.dim - 1]),
        "extension.bounds"
    );
}

/// The guard: fitted to the quantised model's contexts of training windows, its
/// threshold set on held-out ones; the device's distance equals the exporter's bit
/// for bit, genuine held-out windows pass at about the stated rate, and white noise
/// in one input is flagged far more often.
#[test]
fn the_guard_measures_the_distance_the_exporter_set_its_threshold_on() {
    let spec = synthetic::SyntheticSpec::small();
    let (mut fm, plain) = quantised(&spec, 17);
    let m = load(&plain).expect("load");
    let mut s = Box::new(Scratch::new());
    let context = |m: &cardiotwin_firmware::Model<'_>, w: &[Vec<f32>], s: &mut Scratch| {
        let refs: Vec<&[f32]> = w.iter().map(|v| v.as_slice()).collect();
        m.embed(&refs, s).expect("embed");
        s.context(m)
            .iter()
            .map(|&v| f32::from(v))
            .collect::<Vec<f32>>()
    };
    let train: Vec<Vec<f32>> = (0..300)
        .map(|c| context(&m, &synthetic::windows(spec.signals, 1000 + c), &mut s))
        .collect();
    let held: Vec<Vec<f32>> = (0..200)
        .map(|c| context(&m, &synthetic::windows(spec.signals, 5000 + c), &mut s))
        .collect();
    let g = export::fit_guard(&train, 1e-3).expect("fit");
    let d: Vec<f32> = held.iter().map(|x| export::guard_distance(&g, x)).collect();
    let g = export::with_threshold(g, &d, 0.05).expect("threshold");
    fm.guard = Some(g.clone());
    let cal = synthetic::calibration(&fm, 16, 18);
    let bytes = export::quantize(&fm, &cal, &QuantizeOptions::default()).expect("quantize");
    assert_eq!(version(&bytes), 4);
    let m = load(&bytes).expect("load guarded");
    assert_eq!(m.guard().map(|g| g.threshold), Some(g.threshold));
    // Device = exporter, bit for bit, on fresh windows.
    let mut fired = 0;
    for c in 0..100u64 {
        let w = synthetic::windows(spec.signals, 9000 + c);
        let x = context(&m, &w, &mut s);
        let dev = m.context_distance(&s).expect("distance").expect("guarded");
        assert_eq!(dev.to_bits(), export::guard_distance(&g, &x).to_bits());
        fired += usize::from(dev > g.threshold);
    }
    println!("guard on genuine synthetic windows: {fired} of 100 fired (threshold at 5 %)");
    assert!(fired <= 15, "{fired} of 100 genuine windows fired");
    // White noise in the first input.
    let mut rng = cardiotwin_firmware::rng::Rng::new(3);
    let mut noisy = 0;
    for c in 0..20u64 {
        let mut w = synthetic::windows(spec.signals, 9000 + c);
        w[0].iter_mut().for_each(|v| *v = 3.0 * rng.normal());
        context(&m, &w, &mut s);
        let dev = m.context_distance(&s).expect("distance").expect("guarded");
        noisy += usize::from(dev > g.threshold);
    }
    println!("guard on white noise in one input: {noisy} of 20 fired");
    // A random-weight model's context is not trained to tell noise from a pulse;
    // still, a guard that measured nothing would fire on ~5 % (1 of 20) here. The
    // trained model's detection rates are in `docs/notes/ood-guard.md`.
    assert!(noisy >= 10, "white noise flagged in only {noisy} of 20");
    // A model without a guard says so; a broken guard is a named error.
    assert_eq!(load(&plain).expect("plain").context_distance(&s), Ok(None));
    let mut bad = fm.clone();
    if let Some(g) = bad.guard.as_mut() {
        g.threshold = f32::NAN;
    }
    assert!(export::quantize(&bad, &cal, &QuantizeOptions::default()).is_err());
}
