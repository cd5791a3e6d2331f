//! Causal band limiting at the model rate: cascades of Butterworth biquads.
//!
//! Causal (not zero-phase) on purpose: the device can only run a causal filter, so the
//! training data must see the same phase. Coefficients follow the bilinear transform
//! with pre-warping (R. Bristow-Johnson's cookbook); sections run in transposed direct
//! form II. The state starts at the steady state for the first sample, so a signal
//! that starts at a non-zero level does not ring.

use crate::MODEL_RATE_HZ;
use crate::config::{Band, Corner};

/// Most sections in one cascade (a 4th-order high-pass and a 4th-order low-pass).
pub const MAX_SECTIONS: usize = 4;

/// One second-order section, normalised so `a0 = 1`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Biquad {
    b0: f32,
    b1: f32,
    b2: f32,
    a1: f32,
    a2: f32,
    s1: f32,
    s2: f32,
}

#[derive(Clone, Copy)]
enum Kind {
    LowPass,
    HighPass,
}

impl Default for Biquad {
    fn default() -> Self {
        Self::PASS
    }
}

impl Biquad {
    /// The identity section.
    pub const PASS: Biquad = Biquad {
        b0: 1.0,
        b1: 0.0,
        b2: 0.0,
        a1: 0.0,
        a2: 0.0,
        s1: 0.0,
        s2: 0.0,
    };

    fn design(kind: Kind, cutoff_hz: f32, q: f32, rate_hz: f32) -> Self {
        let w0 = 2.0 * core::f32::consts::PI * cutoff_hz / rate_hz;
        let cos = libm::cosf(w0);
        let alpha = libm::sinf(w0) / (2.0 * q);
        let a0 = 1.0 + alpha;
        let (b0, b1, b2) = match kind {
            Kind::LowPass => ((1.0 - cos) / 2.0, 1.0 - cos, (1.0 - cos) / 2.0),
            Kind::HighPass => ((1.0 + cos) / 2.0, -(1.0 + cos), (1.0 + cos) / 2.0),
        };
        Self {
            b0: b0 / a0,
            b1: b1 / a0,
            b2: b2 / a0,
            a1: -2.0 * cos / a0,
            a2: (1.0 - alpha) / a0,
            s1: 0.0,
            s2: 0.0,
        }
    }

    /// Gain at 0 Hz.
    pub fn dc_gain(&self) -> f32 {
        (self.b0 + self.b1 + self.b2) / (1.0 + self.a1 + self.a2)
    }

    /// Sets the state to the steady state for a constant input `x`.
    fn settle(&mut self, x: f32) -> f32 {
        let y = self.dc_gain() * x;
        self.s2 = self.b2 * x - self.a2 * y;
        self.s1 = self.b1 * x - self.a1 * y + self.s2;
        y
    }

    /// Filters one sample.
    #[inline]
    pub fn step(&mut self, x: f32) -> f32 {
        let y = self.b0 * x + self.s1;
        self.s1 = self.b1 * x - self.a1 * y + self.s2;
        self.s2 = self.b2 * x - self.a2 * y;
        y
    }
}

/// A cascade of up to [`MAX_SECTIONS`] biquads realising a [`Band`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cascade {
    sections: [Biquad; MAX_SECTIONS],
    len: usize,
    primed: bool,
}

/// Section Q values of an even-order Butterworth filter.
fn butterworth_q(order: u8, k: usize) -> f32 {
    let n = f32::from(order);
    1.0 / (2.0 * libm::cosf(core::f32::consts::PI * (2 * k + 1) as f32 / (2.0 * n)))
}

impl Cascade {
    /// No sections: passes samples through.
    pub const EMPTY: Cascade = Cascade {
        sections: [Biquad::PASS; MAX_SECTIONS],
        len: 0,
        primed: false,
    };

    /// Designs the cascade for `band` at the model rate. `band` must have passed
    /// [`crate::SignalConfig::validate`].
    pub fn new(band: &Band) -> Self {
        let mut c = Self::EMPTY;
        let fs = MODEL_RATE_HZ as f32;
        let mut add = |corner: Option<Corner>, kind: Kind| {
            if let Some(corner) = corner {
                for k in 0..usize::from(corner.order / 2) {
                    if c.len < MAX_SECTIONS {
                        let q = butterworth_q(corner.order, k);
                        c.sections[c.len] = Biquad::design(kind, corner.hz, q, fs);
                        c.len += 1;
                    }
                }
            }
        };
        add(band.highpass, Kind::HighPass);
        add(band.lowpass, Kind::LowPass);
        c
    }

    /// The active sections.
    pub fn sections(&self) -> &[Biquad] {
        &self.sections[..self.len]
    }

    /// Forgets the state; the next sample primes it again.
    pub fn reset(&mut self) {
        self.primed = false;
    }

    /// Filters one sample. The first sample after construction or reset sets every
    /// section to its steady state for that level.
    #[inline]
    pub fn step(&mut self, x: f32) -> f32 {
        let mut v = x;
        if !self.primed {
            self.primed = true;
            let mut level = x;
            for s in &mut self.sections[..self.len] {
                level = s.settle(level);
            }
        }
        for s in &mut self.sections[..self.len] {
            v = s.step(v);
        }
        v
    }
}
