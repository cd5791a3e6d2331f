//! The resampler against its specification: passband flatness, stopband attenuation,
//! phase alignment, exact DC, streaming = batch.

use cardiotwin_shared::resample::{Resampler, StreamingResampler};
use cardiotwin_shared::{MODEL_RATE_HZ, PreprocessError};

const RATES: [u32; 13] = [
    25, 50, 100, 120, 125, 130, 200, 250, 256, 500, 1000, 1999, 2000,
];

fn tone(rate: u32, f: f64, amp: f64, phase: f64, seconds: f64) -> Vec<f32> {
    let n = (rate as f64 * seconds) as usize;
    (0..n)
        .map(|i| {
            (amp * (2.0 * std::f64::consts::PI * f * i as f64 / rate as f64 + phase).sin()) as f32
        })
        .collect()
}

/// Least-squares fit of `c + a·sin(ωt) + b·cos(ωt)`; returns (amplitude, phase).
fn fit_tone(y: &[f32], f: f64, first: usize) -> (f64, f64) {
    let w = 2.0 * std::f64::consts::PI * f / MODEL_RATE_HZ as f64;
    let mut ata = [[0.0f64; 3]; 3];
    let mut atb = [0.0f64; 3];
    for (k, &v) in y.iter().enumerate().skip(first) {
        let t = k as f64;
        let row = [1.0, (w * t).sin(), (w * t).cos()];
        for i in 0..3 {
            for j in 0..3 {
                ata[i][j] += row[i] * row[j];
            }
            atb[i] += row[i] * v as f64;
        }
    }
    let x = solve3(ata, atb);
    ((x[1] * x[1] + x[2] * x[2]).sqrt(), x[2].atan2(x[1]))
}

fn solve3(mut a: [[f64; 3]; 3], mut b: [f64; 3]) -> [f64; 3] {
    for c in 0..3 {
        let p = (c..3)
            .max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))
            .unwrap();
        a.swap(c, p);
        b.swap(c, p);
        for r in c + 1..3 {
            let m = a[r][c] / a[c][c];
            let pivot = a[c];
            for (x, p) in a[r].iter_mut().zip(pivot).skip(c) {
                *x -= m * p;
            }
            b[r] -= m * b[c];
        }
    }
    let mut x = [0.0; 3];
    for r in (0..3).rev() {
        let s: f64 = (r + 1..3).map(|k| a[r][k] * x[k]).sum();
        x[r] = (b[r] - s) / a[r][r];
    }
    x
}

fn resample_all(r: &Resampler, raw: &[f32]) -> Vec<f32> {
    let mut out = vec![0.0f32; r.output_len(raw.len() as u64) as usize];
    let n = r.resample(raw, &mut out);
    out.truncate(n);
    out
}

#[test]
fn passband_within_a_tenth_of_a_db_from_0_to_40_hz() {
    let mut worst = 0.0f64;
    for rate in RATES {
        let r = Resampler::new(rate).unwrap();
        let top = (0.4 * rate as f64).min(40.0);
        let mut f = 0.5;
        while f <= top + 1e-9 {
            let raw = tone(rate, f, 1.0, 0.3, 10.0);
            let y = resample_all(&r, &raw);
            let (a, _) = fit_tone(&y, f, 64);
            let db = 20.0 * a.log10();
            worst = worst.max(db.abs());
            assert!(
                db.abs() <= 0.1,
                "rate {rate} Hz, tone {f} Hz: gain {db:.4} dB"
            );
            f = if f < 2.0 { f + 0.5 } else { f + 2.5 };
        }
    }
    println!("worst passband deviation over all rates: {worst:.5} dB");
}

#[test]
fn tones_above_the_model_nyquist_are_attenuated_by_60_db() {
    let mut worst = f64::NEG_INFINITY;
    for rate in RATES.into_iter().filter(|&r| r > MODEL_RATE_HZ) {
        let r = Resampler::new(rate).unwrap();
        let nyq = rate as f64 / 2.0;
        let mut f = 63.0;
        while f < nyq - 0.5 {
            let raw = tone(rate, f, 1.0, 0.1, 10.0);
            let y = resample_all(&r, &raw);
            // Any leakage lands somewhere in 0–62.5 Hz: measure total output power.
            let tail = &y[64..];
            let rms =
                (tail.iter().map(|&v| (v as f64).powi(2)).sum::<f64>() / tail.len() as f64).sqrt();
            let db = 20.0 * (rms * 2f64.sqrt()).log10();
            worst = worst.max(db);
            assert!(
                db <= -60.0,
                "rate {rate} Hz, tone {f} Hz: only {db:.1} dB down"
            );
            f += if nyq > 200.0 { 37.0 } else { 3.0 };
        }
    }
    println!(
        "weakest stopband attenuation over all rates: {:.1} dB",
        -worst
    );
}

#[test]
fn linear_phase_keeps_tones_aligned_with_the_output_clock() {
    for rate in RATES {
        let r = Resampler::new(rate).unwrap();
        for f in [1.0, 7.0] {
            let raw = tone(rate, f, 1.0, 0.7, 10.0);
            let y = resample_all(&r, &raw);
            let (_, phase) = fit_tone(&y, f, 64);
            // sin(ωt + 0.7) = cos(0.7) sin + sin(0.7) cos → atan2(b, a) = 0.7.
            assert!(
                (phase - 0.7).abs() < 1e-3,
                "rate {rate}, {f} Hz: phase {phase}"
            );
        }
    }
}

#[test]
fn a_constant_comes_out_exactly_constant() {
    for rate in RATES {
        let r = Resampler::new(rate).unwrap();
        let raw = vec![93.25f32; rate as usize * 3];
        for v in resample_all(&r, &raw) {
            assert_eq!(v, 93.25, "rate {rate}");
        }
    }
}

#[test]
fn output_count_and_positions_follow_the_ratio() {
    for rate in RATES {
        let r = Resampler::new(rate).unwrap();
        let n_raw = rate as u64 * 10;
        let n_out = r.output_len(n_raw);
        assert!(r.raw_needed(n_out) <= n_raw);
        assert!(r.raw_needed(n_out + 1) > n_raw);
        // About 125 outputs per second, minus the look-ahead.
        let expect = 1250.0 - r.half_taps() as f64 * 125.0 / rate as f64;
        assert!(
            (n_out as f64 - expect).abs() <= 1.0,
            "rate {rate}: {n_out} vs {expect}"
        );
    }
}

#[test]
fn streaming_equals_batch_bit_for_bit() {
    for rate in RATES {
        let r = Resampler::new(rate).unwrap();
        let raw: Vec<f32> = tone(rate, 3.3, 2.0, 0.0, 4.0)
            .iter()
            .enumerate()
            .map(|(i, v)| v + 0.01 * ((i * 7919) % 101) as f32)
            .collect();
        let batch = resample_all(&r, &raw);
        let mut s = StreamingResampler::new(rate).unwrap();
        let mut streamed = Vec::new();
        for &x in &raw {
            streamed.extend_from_slice(s.push(x).as_slice());
        }
        assert_eq!(streamed.len(), batch.len(), "rate {rate}");
        for (k, (a, b)) in streamed.iter().zip(&batch).enumerate() {
            assert_eq!(a.to_bits(), b.to_bits(), "rate {rate}, output {k}");
        }
    }
}

#[test]
fn unsupported_rates_are_refused_with_the_limits() {
    for rate in [0, 24, 2001, u32::MAX] {
        match Resampler::new(rate) {
            Err(PreprocessError::UnsupportedRate {
                rate_hz,
                min_hz,
                max_hz,
            }) => {
                assert_eq!((rate_hz, min_hz, max_hz), (rate, 25, 2000));
            }
            other => panic!("rate {rate}: {:?}", other.map(|r| r.rate_hz())),
        }
    }
}

#[test]
fn every_integer_rate_builds_within_the_fixed_state() {
    for rate in 25..=2000 {
        let r = Resampler::new(rate).unwrap();
        assert!(
            r.half_taps() <= cardiotwin_shared::resample::MAX_HALF_TAPS,
            "rate {rate}"
        );
    }
}
