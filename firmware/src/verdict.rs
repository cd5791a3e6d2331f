//! The out-of-distribution verdict on the device: the signal-quality checks of every
//! input window (`cardiotwin_shared::quality`, the same code `infer` runs on the host),
//! whether the inputs' heart rates agree, and the embedding guard
//! ([`Model::context_distance`](crate::Model::context_distance)). One window is
//! `suspect` when any of the three fires; the posterior is still drawn, and the
//! summary carries the verdict so the wearable's user sees both.

use crate::limits::MAX_SIGNALS;
use cardiotwin_shared::SignalKind;
use cardiotwin_shared::quality::{Quality, Thresholds, agreement, assess};

/// What the checks found on one observation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Verdict {
    quality: [Option<Quality>; MAX_SIGNALS],
    /// The embedding's distance from the training contexts (`None`: the model has no
    /// guard).
    pub distance: Option<f32>,
    /// `distance > threshold`.
    pub guard_outside: bool,
}

impl Default for Verdict {
    fn default() -> Self {
        Self::new()
    }
}

impl Verdict {
    /// No window checked yet.
    pub const fn new() -> Self {
        Self {
            quality: [None; MAX_SIGNALS],
            distance: None,
            guard_outside: false,
        }
    }

    /// Checks input `i`'s finished window (model order, any positive affine scaling:
    /// the checks do not depend on it). An index beyond [`MAX_SIGNALS`] is ignored.
    pub fn check_window(&mut self, i: usize, kind: SignalKind, window: &[f32]) -> Option<Quality> {
        let q = assess(kind, window, &Thresholds::DEFAULT);
        let slot = self.quality.get_mut(i)?;
        *slot = Some(q);
        Some(q)
    }

    /// Records the guard's distance against `threshold`.
    pub fn set_guard(&mut self, distance: Option<f32>, threshold: Option<f32>) {
        self.distance = distance;
        self.guard_outside = matches!((distance, threshold), (Some(d), Some(t)) if d > t);
    }

    /// The quality of input `i`, if it was checked.
    pub fn quality(&self, i: usize) -> Option<&Quality> {
        self.quality.get(i).and_then(|q| q.as_ref())
    }

    /// Whether the checked inputs' heart rates agree.
    pub fn hr_agreement(&self) -> bool {
        // `agreement` takes a slice: the checked qualities side by side.
        let mut dense = [EMPTY; MAX_SIGNALS];
        let mut n = 0;
        for (d, q) in dense.iter_mut().zip(self.quality.iter().flatten()) {
            *d = *q;
            n += 1;
        }
        agreement(&dense[..n], &Thresholds::DEFAULT)
    }

    /// Whether any signal-quality check failed or the heart rates disagree.
    pub fn quality_failed(&self) -> bool {
        self.quality.iter().flatten().any(|q| !q.flags.ok()) || !self.hr_agreement()
    }

    /// The window is suspect: a quality check, the agreement or the guard fired.
    pub fn suspect(&self) -> bool {
        self.quality_failed() || self.guard_outside
    }
}

/// A placeholder quality (never read: only the first `n` are passed on).
const EMPTY: Quality = Quality {
    hr_bpm: f32::NAN,
    periodicity: 0.0,
    snr_db: 0.0,
    kurtosis: 0.0,
    upstroke_fraction: 0.0,
    max_harmonic_ratio: 0.0,
    rise_skewness: 0.0,
    skewness: 0.0,
    beat_rise_skewness: 0.0,
    beat_skewness: 0.0,
    roughness: 0.0,
    flags: cardiotwin_shared::quality::Flags(0),
};

#[cfg(test)]
mod tests {
    use super::*;
    use cardiotwin_shared::{MODEL_RATE_HZ, WINDOW_LEN};

    fn pulse(bpm: f32) -> [f32; WINDOW_LEN] {
        let period = 60.0 / bpm;
        core::array::from_fn(|i| {
            let p = libm::fmodf(i as f32 / MODEL_RATE_HZ as f32 / period, 1.0);
            if p < 0.2 {
                libm::sinf(core::f32::consts::FRAC_PI_2 * p / 0.2)
            } else {
                libm::expf(-(p - 0.2) * 4.0)
            }
        })
    }

    #[test]
    fn a_genuine_pair_is_ok_and_a_disagreeing_or_inverted_one_suspect() {
        let mut v = Verdict::new();
        v.check_window(0, SignalKind::Ppg, &pulse(70.0));
        v.check_window(1, SignalKind::Apw, &pulse(71.0));
        v.set_guard(Some(10.0), Some(50.0));
        assert!(v.hr_agreement() && !v.suspect(), "{v:?}");
        v.set_guard(Some(60.0), Some(50.0));
        assert!(v.suspect());
        v.set_guard(None, None);
        v.check_window(1, SignalKind::Apw, &pulse(95.0));
        assert!(!v.hr_agreement() && v.suspect());
        let inv = pulse(70.0).map(|x| -x);
        v.check_window(1, SignalKind::Apw, &inv);
        assert!(v.quality(1).is_some_and(|q| !q.flags.ok()) && v.suspect());
        assert!(v.check_window(MAX_SIGNALS, SignalKind::Ppg, &inv).is_none());
    }
}
