//! The whole chain: streaming = batch bit for bit, band limiting, and a clear error for
//! every kind of bad input, never a panic.

use cardiotwin_shared::biquad::Cascade;
use cardiotwin_shared::pipeline::Preprocessor;
use cardiotwin_shared::{
    Band, Baseline, Corner, MODEL_RATE_HZ, PreprocessError, SignalConfig, SignalKind, Stream,
    WINDOW_LEN, preprocess_window,
};

fn pulse(rate: u32, seconds: f64, level: f64) -> Vec<f32> {
    let n = (rate as f64 * seconds) as usize;
    (0..n)
        .map(|i| {
            let t = i as f64 / rate as f64;
            let ph = (t * 1.2).fract();
            // Fast upstroke, exponential diastolic run-off, respiration, a little noise.
            let beat = 30.0 * (-ph / 0.35).exp() * (1.0 - (-ph / 0.04).exp());
            (level + beat + 3.0 * (0.9 * t).sin() + 0.01 * ((i * 7919 % 977) as f64 / 977.0)) as f32
        })
        .collect()
}

fn stream_windows<const N: usize>(
    raw: &[f32],
    rate: u32,
    cfg: &SignalConfig,
    offset: u64,
) -> Vec<Result<Vec<f32>, PreprocessError>> {
    let mut s = Stream::<N>::new(rate, cfg, offset).unwrap();
    let mut out = Vec::new();
    for &x in raw {
        match s.push(x) {
            Ok(Some(_)) => out.push(Ok(s.window().unwrap().to_vec())),
            Ok(None) => {}
            Err(e) => out.push(Err(e)),
        }
    }
    out
}

#[test]
fn stream_equals_batch_for_every_signal_rate_and_window() {
    for kind in SignalKind::ALL {
        let mut cfg = SignalConfig::default_for(kind);
        cfg.affine.shift = 1.5;
        cfg.affine.scale = 0.25;
        for rate in [25, 50, 100, 125, 200, 250, 256, 500, 1000] {
            let raw = pulse(rate, 30.0, 80.0);
            let offset = 37;
            let streamed = stream_windows::<WINDOW_LEN>(&raw, rate, &cfg, offset);
            assert!(
                streamed.len() >= 2,
                "{kind:?} {rate}: only {} windows",
                streamed.len()
            );
            let pre = Preprocessor::new(rate, &cfg).unwrap();
            for (k, w) in streamed.iter().enumerate() {
                let w = w.as_ref().unwrap();
                let mut b = vec![0.0f32; WINDOW_LEN];
                pre.window(&raw, offset + (k * WINDOW_LEN) as u64, &mut b)
                    .unwrap();
                let same = w.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits());
                assert!(
                    same,
                    "{kind:?} at {rate} Hz, window {k}: stream differs from batch"
                );
            }
        }
    }
}

#[test]
fn baseline_modes_and_short_windows_also_agree() {
    let mut cfg = SignalConfig::default_for(SignalKind::Ppg);
    cfg.baseline = Baseline::Linear;
    let raw = pulse(250, 12.0, 5.0);
    let streamed = stream_windows::<256>(&raw, 250, &cfg, 3);
    assert!(streamed.len() >= 4);
    for (k, w) in streamed.iter().enumerate() {
        let mut b = vec![0.0f32; 256];
        preprocess_window(&raw, 250, &cfg, 3 + 256 * k as u64, &mut b).unwrap();
        assert_eq!(w.as_ref().unwrap(), &b, "window {k}");
    }
}

fn gain_db(band: &Band, f: f64) -> f64 {
    let mut c = Cascade::new(band);
    let fs = MODEL_RATE_HZ as f64;
    let n = 20_000;
    let mut power = 0.0f64;
    for i in 0..n {
        let y = c.step((2.0 * std::f64::consts::PI * f * i as f64 / fs).sin() as f32);
        if i >= n / 2 {
            power += (y as f64).powi(2);
        }
    }
    // RMS, not the peak: at 25 Hz there are only five samples per period.
    10.0 * (2.0 * power / (n / 2) as f64).log10()
}

#[test]
fn butterworth_corners_are_3_db_down_and_flat_inside() {
    for (order, hz) in [(2u8, 10.0f32), (4, 25.0), (4, 10.0)] {
        let lp = Band {
            highpass: None,
            lowpass: Some(Corner { hz, order }),
        };
        let at = gain_db(&lp, hz as f64);
        assert!(
            (at + 3.01).abs() < 0.1,
            "LP{order} {hz} Hz: {at:.3} dB at the corner"
        );
        assert!(gain_db(&lp, hz as f64 * 0.2).abs() < 0.05);
        // Butterworth roll-off: order × 6 dB per octave well above the corner.
        let octave = gain_db(&lp, (hz * 2.0).min(60.0) as f64);
        assert!(
            octave < -(order as f64) * 5.0,
            "LP{order}: {octave:.1} dB an octave up"
        );
    }
    let hp = Band {
        highpass: Some(Corner { hz: 0.5, order: 2 }),
        lowpass: None,
    };
    assert!((gain_db(&hp, 0.5) + 3.01).abs() < 0.1);
    assert!(gain_db(&hp, 5.0).abs() < 0.05);
}

#[test]
fn a_level_step_free_start_does_not_ring() {
    // The cascade settles to the first sample: a constant in gives its DC response out.
    let cfg = SignalConfig::default_for(SignalKind::Apw);
    let mut c = Cascade::new(&cfg.band);
    for _ in 0..500 {
        let y = c.step(97.0);
        assert!((y - 97.0).abs() < 1e-3, "APW low-pass rang: {y}");
    }
    let ppg = SignalConfig::default_for(SignalKind::Ppg);
    let mut c = Cascade::new(&ppg.band);
    for _ in 0..500 {
        assert!(c.step(3.0).abs() < 1e-4);
    }
}

fn err(raw: &[f32], rate: u32, offset: u64) -> PreprocessError {
    let cfg = SignalConfig::default_for(SignalKind::Apw);
    let mut w = vec![0.0f32; WINDOW_LEN];
    preprocess_window(raw, rate, &cfg, offset, &mut w).unwrap_err()
}

#[test]
fn nan_and_infinity_name_the_sample() {
    let mut raw = pulse(250, 10.24, 80.0);
    raw[321] = f32::NAN;
    assert_eq!(err(&raw, 250, 0), PreprocessError::NonFinite { index: 321 });
    raw[321] = 80.0;
    raw[2000] = f32::NEG_INFINITY;
    assert_eq!(
        err(&raw, 250, 0),
        PreprocessError::NonFinite { index: 2000 }
    );
    // The stream refuses the sample and stays refused until reset.
    let cfg = SignalConfig::default_for(SignalKind::Apw);
    let mut s = Stream::<WINDOW_LEN>::new(250, &cfg, 0).unwrap();
    for &x in &raw[..2000] {
        s.push(x).unwrap();
    }
    assert_eq!(
        s.push(f32::NAN),
        Err(PreprocessError::NonFinite { index: 2000 })
    );
    assert!(s.push(1.0).is_err());
    s.reset();
    assert_eq!(s.received(), 0);
    assert!(s.push(1.0).is_ok());
}

#[test]
fn flat_line_is_refused() {
    let raw = vec![80.0f32; 3000];
    assert!(matches!(
        err(&raw, 250, 0),
        PreprocessError::FlatLine { .. }
    ));
    // Constant plus float noise at any level is still flat.
    let raw: Vec<f32> = (0..3000)
        .map(|i| 1e4 + if i % 2 == 0 { 1e-3 } else { 0.0 })
        .collect();
    assert!(matches!(
        err(&raw, 250, 0),
        PreprocessError::FlatLine { .. }
    ));
    // An APW that moves less than 1 mmHg is not a pulse.
    let raw: Vec<f32> = (0..3000)
        .map(|i| 80.0 + 0.4 * (i as f32 * 0.03).sin())
        .collect();
    assert!(matches!(
        err(&raw, 250, 0),
        PreprocessError::FlatLine { .. }
    ));
}

#[test]
fn clipped_sensor_is_refused_but_coarse_quantisation_is_not() {
    let raw: Vec<f32> = pulse(250, 10.24, 80.0)
        .iter()
        .map(|v| v.min(100.0))
        .collect();
    match err(&raw, 250, 0) {
        PreprocessError::Clipped {
            at_extreme,
            samples,
            ..
        } => {
            assert!(at_extreme > samples / 20, "{at_extreme}/{samples}");
        }
        other => panic!("expected Clipped, got {other:?}"),
    }
    // An 8-bit-like sensor: values rounded to 0.1 mmHg, peaks flat for a few samples.
    let raw: Vec<f32> = pulse(250, 10.24, 80.0)
        .iter()
        .map(|v| (v * 10.0).round() / 10.0)
        .collect();
    let cfg = SignalConfig::default_for(SignalKind::Apw);
    let mut w = vec![0.0f32; WINDOW_LEN];
    preprocess_window(&raw, 250, &cfg, 0, &mut w).expect("quantised but unclipped sensor passes");
}

#[test]
fn a_bad_window_is_skipped_and_the_stream_goes_on() {
    let cfg = SignalConfig::default_for(SignalKind::Apw);
    let mut raw = pulse(250, 40.0, 80.0);
    // Clip only the second window's span.
    let pre = Preprocessor::new(250, &cfg).unwrap();
    let r = pre.resampler();
    let (a, b) = (
        r.first_raw_at(WINDOW_LEN as u64) as usize,
        r.first_raw_at(2 * WINDOW_LEN as u64) as usize,
    );
    for v in &mut raw[a..b] {
        *v = v.min(100.0);
    }
    let windows = stream_windows::<WINDOW_LEN>(&raw, 250, &cfg, 0);
    assert!(windows[0].is_ok());
    assert!(matches!(windows[1], Err(PreprocessError::Clipped { .. })));
    let third = windows[2].as_ref().unwrap();
    let mut b3 = vec![0.0f32; WINDOW_LEN];
    pre.window(&raw, 2 * WINDOW_LEN as u64, &mut b3).unwrap();
    assert_eq!(third, &b3);
}

#[test]
fn too_short_and_offset_out_of_range_give_the_limits() {
    let raw = pulse(250, 10.24, 80.0);
    match err(&raw[..1000], 250, 0) {
        PreprocessError::TooShort { needed, got } => {
            assert_eq!(got, 1000);
            assert!(needed > 2046 && needed < 2100, "needed {needed}");
        }
        other => panic!("{other:?}"),
    }
    match err(&raw, 250, 500) {
        PreprocessError::OffsetOutOfRange { offset, max_offset } => {
            assert_eq!(offset, 500);
            let mut w = vec![0.0f32; WINDOW_LEN];
            let cfg = SignalConfig::default_for(SignalKind::Apw);
            preprocess_window(&raw, 250, &cfg, max_offset, &mut w).unwrap();
            assert!(preprocess_window(&raw, 250, &cfg, max_offset + 1, &mut w).is_err());
        }
        other => panic!("{other:?}"),
    }
    assert!(matches!(
        err(&raw, 250, u64::MAX),
        PreprocessError::OffsetOutOfRange { .. }
    ));
}

#[test]
fn unsupported_rate_and_bad_config_are_refused() {
    let raw = pulse(250, 10.24, 80.0);
    assert!(matches!(
        err(&raw, 2001, 0),
        PreprocessError::UnsupportedRate { .. }
    ));
    assert!(matches!(
        err(&raw, 10, 0),
        PreprocessError::UnsupportedRate { .. }
    ));
    let mut cfg = SignalConfig::default_for(SignalKind::Bcg);
    cfg.band.lowpass = Some(Corner { hz: 70.0, order: 4 });
    let e = cfg.validate().unwrap_err();
    assert!(
        matches!(
            e,
            PreprocessError::InvalidConfig {
                field: "band.lowpass",
                ..
            }
        ),
        "{e}"
    );
    cfg = SignalConfig::default_for(SignalKind::Bcg);
    cfg.affine.scale = 0.0;
    assert!(Stream::<WINDOW_LEN>::new(250, &cfg, 0).is_err());
    cfg = SignalConfig::default_for(SignalKind::Bcg);
    cfg.band.highpass = Some(Corner { hz: 30.0, order: 2 });
    assert!(cfg.validate().is_err());
}

#[test]
fn garbage_never_panics() {
    // A deterministic sweep of lengths, rates, offsets and values, NaN and huge included.
    let mut state = 0x1234_5678_9abc_def0u64;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let specials = [0.0, -0.0, 1e38, -1e38, 1e-45, f32::NAN, f32::INFINITY, 3.0];
    for _ in 0..300 {
        let len = (next() % 4000) as usize;
        let rate = (next() % 2100) as u32;
        let offset = next() % 600;
        let raw: Vec<f32> = (0..len)
            .map(|_| {
                let r = next();
                if r % 50 == 0 {
                    specials[(r >> 8) as usize % specials.len()]
                } else {
                    f32::from_bits((r >> 32) as u32 & 0x7f7f_ffff)
                        * if r & 1 == 0 { 1.0 } else { -1.0 }
                }
            })
            .collect();
        let kind = SignalKind::ALL[(next() % 3) as usize];
        let cfg = SignalConfig::default_for(kind);
        let mut w = vec![0.0f32; WINDOW_LEN];
        if let Ok(rep) = preprocess_window(&raw, rate, &cfg, offset, &mut w) {
            assert!(rep.raw_len > 0);
        }
        if let Ok(mut s) = Stream::<WINDOW_LEN>::new(rate, &cfg, offset) {
            for &x in &raw {
                let _ = s.push(x);
            }
        }
    }
}

#[test]
fn stream_built_in_place_behaves_as_idle() {
    // `idle_in` over memory full of garbage, then the same use as `idle()`: the same
    // windows, bit for bit, for every signal and a down- and an up-sampling rate.
    for kind in SignalKind::ALL {
        let cfg = SignalConfig::default_for(kind);
        for rate in [50, 250] {
            let raw = pulse(rate, 25.0, 70.0);
            let mut slot = Box::new(core::mem::MaybeUninit::<Stream<WINDOW_LEN>>::uninit());
            // SAFETY: writing bytes into a MaybeUninit is always allowed.
            unsafe {
                core::ptr::write_bytes(
                    slot.as_mut_ptr().cast::<u8>(),
                    0xA5,
                    core::mem::size_of::<Stream<WINDOW_LEN>>(),
                )
            };
            let a = Stream::<WINDOW_LEN>::idle_in(&mut slot);
            let mut b = Box::new(Stream::<WINDOW_LEN>::idle());
            assert_eq!(a.received(), b.received());
            assert!(a.window().is_none() && b.window().is_none());
            a.configure(rate, &cfg, 11).unwrap();
            b.configure(rate, &cfg, 11).unwrap();
            let mut windows = 0;
            for &x in &raw {
                let (ra, rb) = (a.push(x), b.push(x));
                assert_eq!(ra.is_ok(), rb.is_ok(), "{kind:?} {rate}");
                if let (Ok(Some(_)), Ok(Some(_))) = (&ra, &rb) {
                    let (wa, wb) = (a.window().unwrap(), b.window().unwrap());
                    assert!(
                        wa.iter().zip(wb).all(|(x, y)| x.to_bits() == y.to_bits()),
                        "{kind:?} {rate}: window {windows} differs"
                    );
                    windows += 1;
                }
            }
            assert!(windows >= 2, "{kind:?} {rate}: {windows} windows");
        }
    }
}
