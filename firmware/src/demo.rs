//! The built-in demo record: 10.24 s of APW, PPG and head–foot BCG at 250 Hz (the
//! dataset rate) from the `quick` simulation at the centre of the prior (HR 95 bpm,
//! MAP 119 mmHg, CO 6.66 L/min, LV Ees 2.75 mmHg/mL; `host/tests/demo_record.rs`
//! checks it), with the scaling and quantisation constants the preprocessing demo
//! applies.

use cardiotwin_shared::{Affine, PreprocessError, Quantizer, SignalConfig, SignalKind};

/// Raw rate of the demo record, Hz.
pub const RATE_HZ: u32 = 250;
/// Samples per channel.
pub const SAMPLES: usize = 2560;
/// Three channels (apw, ppg, bcg) one after the other, each an f32 centre, an f32
/// step, then `SAMPLES` int8 values, little-endian: `shared/golden/demo_250hz.f32`
/// quantised to 1/254 of each channel's range by `build.rs` (a quarter of the flash).
pub const RECORD: &[u8; 3 * (8 + SAMPLES)] =
    include_bytes!(concat!(env!("OUT_DIR"), "/demo_250hz.i8"));

/// Sample `i` of channel `kind` (0 outside the record).
pub fn sample(kind: SignalKind, i: usize) -> f32 {
    if i >= SAMPLES {
        return 0.0;
    }
    let ch = usize::from(kind.code()) * (8 + SAMPLES);
    let f = |at: usize| {
        RECORD
            .get(at..at + 4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    };
    match (f(ch), f(ch + 4), RECORD.get(ch + 8 + i)) {
        (Some(centre), Some(step), Some(&q)) => f32::from(q as i8) * step + centre,
        _ => 0.0,
    }
}

/// Preprocessing configuration and int8 quantiser of the demo for `kind`: the default
/// band and baseline, an affine map to roughly unit range, 1/32 per int8 step.
pub fn config(kind: SignalKind) -> Result<(SignalConfig, Quantizer), PreprocessError> {
    let mut cfg = SignalConfig::default_for(kind);
    cfg.affine = match kind {
        SignalKind::Apw => Affine {
            shift: 90.0,
            scale: 1.0 / 25.0,
        },
        SignalKind::Ppg => Affine {
            shift: 0.0,
            scale: 2.0,
        },
        SignalKind::Bcg => Affine {
            shift: 0.0,
            scale: 1.0 / 0.3,
        },
    };
    Ok((cfg, Quantizer::new(1.0 / 32.0, 0)?))
}
