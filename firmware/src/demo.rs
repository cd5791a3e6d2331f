//! The built-in demo record: 10.24 s of synthetic APW, PPG and BCG at 250 Hz (the
//! dataset rate), with the scaling and quantisation constants the demo applies.

use cardiotwin_shared::{Affine, PreprocessError, Quantizer, SignalConfig, SignalKind};

/// Raw rate of the demo record, Hz.
pub const RATE_HZ: u32 = 250;
/// Samples per channel.
pub const SAMPLES: usize = 2560;
/// Three channels (apw, ppg, bcg), little-endian f32, one after the other.
pub const RECORD: &[u8; 3 * SAMPLES * 4] = include_bytes!("../../shared/golden/demo_250hz.f32");

/// Sample `i` of channel `kind` (0 outside the record).
pub fn sample(kind: SignalKind, i: usize) -> f32 {
    let at = (usize::from(kind.code()) * SAMPLES + i) * 4;
    match RECORD.get(at..at + 4) {
        Some(b) => f32::from_le_bytes([b[0], b[1], b[2], b[3]]),
        None => 0.0,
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
            scale: 100.0,
        },
        SignalKind::Bcg => Affine {
            shift: 0.0,
            scale: 1.0 / 0.3,
        },
    };
    Ok((cfg, Quantizer::new(1.0 / 32.0, 0)?))
}
