//! Deterministic synthetic wearable signals for golden vectors and demos (f64 maths
//! on the host; only the f32 samples written out matter).

use std::f64::consts::PI;

/// splitmix64: tiny, seedable, and the same everywhere.
#[derive(Debug, Clone)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// Seeded generator.
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }
    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    /// Uniform in [-1, 1).
    pub fn symmetric(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
}

fn bump(phase: f64, centre: f64, width: f64) -> f64 {
    // Periodic Gaussian bump on the unit cycle.
    let d = (phase - centre + 0.5).rem_euclid(1.0) - 0.5;
    (-(d / width).powi(2)).exp()
}

/// Signal kinds the synthesiser knows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Shape {
    /// Radial pressure (mmHg): systolic peak, reflected wave, dicrotic notch, respiration.
    Apw,
    /// PPG (relative volume): delayed, smoother pulse on a wandering baseline.
    Ppg,
    /// Head–foot BCG: damped oscillation after each ejection, plus respiration.
    Bcg,
}

/// `seconds` of a synthetic signal at `rate_hz`, heart rate `hr_bpm`, seeded noise.
pub fn signal(shape: Shape, rate_hz: u32, seconds: f64, hr_bpm: f64, seed: u64) -> Vec<f32> {
    let mut rng = SplitMix64::new(seed);
    let n = (seconds * f64::from(rate_hz)).round() as usize;
    let f_heart = hr_bpm / 60.0;
    (0..n)
        .map(|i| {
            let t = i as f64 / f64::from(rate_hz);
            let phase = (t * f_heart).rem_euclid(1.0);
            let resp = (2.0 * PI * 0.25 * t).sin();
            let v = match shape {
                Shape::Apw => {
                    78.0 + 36.0 * bump(phase, 0.16, 0.07) + 14.0 * bump(phase, 0.33, 0.09)
                        - 4.0 * bump(phase, 0.42, 0.02)
                        + 6.0 * bump(phase, 0.48, 0.08)
                        + 2.0 * resp
                        + 0.15 * rng.symmetric()
                }
                Shape::Ppg => {
                    1.0 + 0.05 * (2.0 * PI * 0.07 * t).sin()
                        + 0.012 * bump(phase, 0.28, 0.11)
                        + 0.004 * bump(phase, 0.52, 0.1)
                        + 0.001 * resp
                        + 2e-5 * rng.symmetric()
                }
                Shape::Bcg => {
                    let since = (phase - 0.12).rem_euclid(1.0) / f_heart;
                    0.4 * (-since / 0.12).exp() * (2.0 * PI * 6.5 * since).sin()
                        + 0.05 * resp
                        + 0.004 * rng.symmetric()
                }
            };
            v as f32
        })
        .collect()
}
