//! The board inference demo's fixed inputs, shared by the board binaries and the
//! host tests that recompute what the boards print: the built-in demo record
//! ([`crate::demo`]) through each model input's own preprocessing, window at offset
//! 0, [`SAMPLES`] posterior draws from [`SEED`].

/// Posterior draws of the demo.
pub const SAMPLES: usize = 256;
/// Seed of the demo's base draws.
pub const SEED: u64 = 0x00C0_FFEE;
/// Biomarkers the boards report (their summaries array).
pub const MAX_DIM: usize = 13;

/// FNV-1a over the bits of `samples` then `log_q`: the parity digest.
pub fn digest(samples: &[f32], log_q: &[f32]) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for v in samples.iter().chain(log_q) {
        for b in v.to_bits().to_le_bytes() {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    h
}

/// `v` as a decimal with 4 fractional digits, without core's float formatting (which
/// would add ~30 KiB of flash): `(negative, integer part, fraction × 10⁴)`, or `None`
/// if it is not finite or too large.
pub fn fixed4(v: f32) -> Option<(bool, u64, u32)> {
    if !v.is_finite() || v.abs() >= 1e15 {
        return None;
    }
    let neg = v < 0.0;
    let scaled = libm::round(f64::from(v.abs()) * 10_000.0) as u64;
    Some((neg, scaled / 10_000, (scaled % 10_000) as u32))
}
