//! Writes the golden vectors (`shared/golden/preprocess.ctgv`) from deterministic
//! synthetic signals, with the expected digests computed by the host. (The demo
//! record `shared/golden/demo_250hz.f32` is the `quick` simulation at the prior's
//! centre;
//! `host/tests/demo_record.rs` checks it.) Run after a deliberate change to the
//! preprocessing; the host and QEMU tests then check that nothing else changed it.
//!
//! `cargo run -p cardiotwin-tests --bin make-golden [-- --check]`: `--check` only
//! compares what it would write with the files on disk.

use anyhow::{Context, Result, bail};
use cardiotwin_shared::golden::{self, CaseHeader};
use cardiotwin_shared::resample::Resampler;
use cardiotwin_shared::{Condition, SignalKind, WINDOW_LEN};
use cardiotwin_tests::synth::{Shape, signal};
use std::path::PathBuf;

struct Spec {
    name: &'static str,
    kind: SignalKind,
    rate: u32,
    offset: u32,
    windows: u32,
    affine: (f32, f32),
    quant: (f32, i32),
    // Seconds of signal; `None` = just enough for the windows plus a little.
    seconds: Option<f64>,
    hr: f64,
    corrupt: Corrupt,
    // The window's conditioning (a format-4 model's input contract).
    condition: Condition,
}

#[derive(Clone, Copy)]
enum Corrupt {
    None,
    Nan(usize),
    Inf(usize),
    Flat(f32),
    ClipAbove(f32),
}

fn shape(kind: SignalKind) -> Shape {
    match kind {
        SignalKind::Apw => Shape::Apw,
        SignalKind::Ppg => Shape::Ppg,
        SignalKind::Bcg => Shape::Bcg,
    }
}

const APW: (f32, f32) = (90.0, 1.0 / 25.0);
const PPG: (f32, f32) = (0.0, 100.0);
const BCG: (f32, f32) = (0.0, 1.0 / 0.3);
const Q: (f32, i32) = (1.0 / 32.0, 0);

fn spec(name: &'static str, kind: SignalKind, rate: u32) -> Spec {
    let affine = match kind {
        SignalKind::Apw => APW,
        SignalKind::Ppg => PPG,
        SignalKind::Bcg => BCG,
    };
    Spec {
        name,
        kind,
        rate,
        offset: 0,
        windows: 1,
        affine,
        quant: Q,
        seconds: None,
        hr: 72.0,
        corrupt: Corrupt::None,
        condition: Condition::Keep,
    }
}

fn specs() -> Vec<Spec> {
    use SignalKind::*;
    vec![
        // The dataset rate, every signal, offsets inside the 10.24 s record.
        Spec {
            offset: 0,
            seconds: Some(10.24),
            ..spec("apw_250_dataset", Apw, 250)
        },
        Spec {
            offset: 128,
            seconds: Some(10.24),
            hr: 110.0,
            ..spec("ppg_250_dataset", Ppg, 250)
        },
        Spec {
            offset: 240,
            seconds: Some(10.24),
            hr: 48.0,
            ..spec("bcg_250_dataset", Bcg, 250)
        },
        // Sensor rates: up-, down- and non-integer-ratio resampling.
        Spec {
            hr: 60.0,
            ..spec("apw_25", Apw, 25)
        },
        spec("ppg_50", Ppg, 50),
        spec("bcg_100", Bcg, 100),
        spec("apw_125_identity", Apw, 125),
        spec("ppg_200", Ppg, 200),
        spec("bcg_256_l125", Bcg, 256),
        Spec {
            offset: 17,
            ..spec("ppg_500", Ppg, 500)
        },
        spec("apw_1000", Apw, 1000),
        Spec {
            hr: 140.0,
            ..spec("bcg_2000", Bcg, 2000)
        },
        spec("ppg_1999_l125", Ppg, 1999),
        // Consecutive windows through one stream (filters run on across windows).
        Spec {
            windows: 2,
            offset: 40,
            ..spec("ppg_100_two_windows", Ppg, 100)
        },
        Spec {
            windows: 3,
            ..spec("bcg_25_three_windows", Bcg, 25)
        },
        // Quantiser saturation: a scale too fine for the signal.
        Spec {
            quant: (1.0 / 256.0, 10),
            ..spec("apw_250_saturating", Apw, 250)
        },
        // Bad input: each must give its error, on both sides.
        Spec {
            corrupt: Corrupt::Nan(1234),
            ..spec("err_nan_ppg", Ppg, 250)
        },
        Spec {
            corrupt: Corrupt::Inf(7),
            ..spec("err_inf_apw", Apw, 500)
        },
        Spec {
            corrupt: Corrupt::Flat(1.0),
            ..spec("err_flat_bcg", Bcg, 250)
        },
        Spec {
            corrupt: Corrupt::ClipAbove(100.0),
            ..spec("err_clipped_apw", Apw, 250)
        },
        Spec {
            seconds: Some(2.0),
            ..spec("err_too_short_apw", Apw, 250)
        },
        Spec {
            seconds: Some(10.0),
            ..spec("err_rate_24_ppg", Ppg, 24)
        },
        Spec {
            offset: 400,
            seconds: Some(10.24),
            ..spec("err_offset_bcg", Bcg, 250)
        },
        // The input contract's conditioning (appended, so the cases above keep their
        // samples): the APW centred with its level handed over, the PPG normalised
        // with ln RMS handed over (two windows: the scalar per window), the BCG
        // normalised at a sensor rate.
        Spec {
            condition: Condition::Centre,
            seconds: Some(10.24),
            ..spec("apw_250_centred", Apw, 250)
        },
        Spec {
            condition: Condition::NormaliseLn,
            windows: 2,
            ..spec("ppg_100_normalised_ln", Ppg, 100)
        },
        Spec {
            condition: Condition::Normalise,
            ..spec("bcg_64_normalised", Bcg, 64)
        },
    ]
}

fn samples(s: &Spec, seed: u64) -> Result<Vec<f32>> {
    let seconds = match s.seconds {
        Some(t) => t,
        None => {
            let r = Resampler::new(s.rate).with_context(|| s.name)?;
            let needed =
                r.raw_needed(u64::from(s.offset) + u64::from(s.windows) * WINDOW_LEN as u64);
            (needed + 8) as f64 / f64::from(s.rate)
        }
    };
    let mut x = signal(shape(s.kind), s.rate, seconds, s.hr, seed);
    match s.corrupt {
        Corrupt::None => {}
        Corrupt::Nan(i) => x[i] = f32::NAN,
        Corrupt::Inf(i) => x[i] = f32::INFINITY,
        Corrupt::Flat(v) => x.iter_mut().for_each(|s| *s = v),
        Corrupt::ClipAbove(v) => x.iter_mut().for_each(|s| *s = s.min(v)),
    }
    Ok(x)
}

fn golden_bytes() -> Result<(Vec<u8>, usize)> {
    let specs = specs();
    let mut out = golden::file_header(specs.len() as u32).to_vec();
    let mut max_raw = 0;
    for (k, s) in specs.iter().enumerate() {
        let raw = samples(s, 0xC0FFEE + k as u64)?;
        max_raw = max_raw.max(raw.len());
        let h = CaseHeader {
            name: CaseHeader::name_from(s.name),
            kind: u32::from(s.kind.code()) | u32::from(s.condition.code()) << 8,
            rate_hz: s.rate,
            offset: s.offset,
            windows: s.windows,
            shift: s.affine.0,
            scale: s.affine.1,
            q_scale: s.quant.0,
            q_zero: s.quant.1,
            n_raw: raw.len() as u32,
        };
        let r = golden::run_case(&h, &raw, &mut cardiotwin_shared::Stream::idle());
        if r.batch != r.stream {
            bail!(
                "case {}: stream {:?} differs from batch {:?}",
                s.name,
                r.stream,
                r.batch
            );
        }
        let expect_error = s.name.starts_with("err_");
        if expect_error == (r.batch.status == 0) {
            bail!(
                "case {}: status {} is not what the case is for",
                s.name,
                r.batch.status
            );
        }
        eprintln!(
            "{:<24} rate {:>4} raw {:>6} status {} saturated {}",
            s.name,
            s.rate,
            raw.len(),
            r.batch.status,
            r.batch.saturated
        );
        out.extend_from_slice(&h.to_bytes());
        for v in &raw {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out.extend_from_slice(&r.batch.to_bytes());
    }
    Ok((out, max_raw))
}

fn main() -> Result<()> {
    let check = std::env::args().any(|a| a == "--check");
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/golden");
    let (golden, max_raw) = golden_bytes()?;
    eprintln!("largest case: {max_raw} raw samples (the QEMU runner holds 20000)");
    if max_raw > 20_000 {
        bail!("a case has {max_raw} raw samples; qemu-golden's buffer holds 20000");
    }
    let path = dir.join("preprocess.ctgv");
    if check {
        let on_disk = std::fs::read(&path).with_context(|| format!("read {}", path.display()))?;
        if on_disk != golden {
            bail!("{} differs from what make-golden produces", path.display());
        }
        eprintln!("{} is up to date", path.display());
    } else {
        let tmp = path.with_extension("tmp");
        std::fs::write(&tmp, &golden).with_context(|| format!("write {}", tmp.display()))?;
        std::fs::rename(&tmp, &path).with_context(|| format!("rename to {}", path.display()))?;
        eprintln!("wrote {} ({} bytes)", path.display(), golden.len());
    }
    Ok(())
}
