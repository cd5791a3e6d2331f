//! Window conditioning after band limiting: baseline removal, then the model's
//! [`Condition`] (centring or RMS normalisation, which may hand the window's level or
//! amplitude to the flow's context: the APW's mean pressure, a PPG's unknown gain),
//! then affine scaling.

use crate::config::{Affine, Baseline};

/// What a model does to a window between baseline removal and the affine scaling
/// (`.ctm` format 4 stores it per input; format 3 is always [`Condition::Keep`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum Condition {
    /// The window as it is (its level and amplitude stay in it).
    #[default]
    Keep,
    /// The window's mean is removed and handed to the context (the APW's level).
    Centre,
    /// The window is divided by its RMS; the amplitude is discarded.
    Normalise,
    /// The window is divided by its RMS and ln RMS goes to the context.
    NormaliseLn,
}

impl Condition {
    /// Stable code (golden files): 0 keep, 1 centre, 2 normalise, 3 normalise + ln.
    pub const fn code(self) -> u8 {
        match self {
            Self::Keep => 0,
            Self::Centre => 1,
            Self::Normalise => 2,
            Self::NormaliseLn => 3,
        }
    }

    /// The condition of a [`Condition::code`].
    pub const fn from_code(code: u8) -> Option<Self> {
        match code {
            0 => Some(Self::Keep),
            1 => Some(Self::Centre),
            2 => Some(Self::Normalise),
            3 => Some(Self::NormaliseLn),
            _ => None,
        }
    }

    /// Whether this condition hands a scalar to the context.
    pub const fn has_scalar(self) -> bool {
        matches!(self, Self::Centre | Self::NormaliseLn)
    }

    /// Applies the condition to a window whose baseline is already removed; returns
    /// the scalar it hands to the context (unscaled), if any.
    pub fn apply(self, w: &mut [f32]) -> Option<f32> {
        match self {
            Self::Keep => None,
            Self::Centre => {
                let level = mean(w);
                remove_baseline(w, Baseline::Mean);
                Some(level)
            }
            Self::Normalise => {
                normalise_rms(w);
                None
            }
            Self::NormaliseLn => Some(ln_amplitude(normalise_rms(w))),
        }
    }
}

/// A [`Condition`] and the standardisation of the scalar it hands to the context:
/// `s' = (s − shift)·scale`, the same form as the window's [`Affine`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Conditioning {
    /// What happens to the window.
    pub condition: Condition,
    /// Standardisation of the scalar (unused when the condition hands none).
    pub scalar: Affine,
}

impl Conditioning {
    /// No conditioning (every format-3 model).
    pub const KEEP: Conditioning = Conditioning {
        condition: Condition::Keep,
        scalar: Affine::IDENTITY,
    };

    /// Applies the condition; returns the standardised scalar, if any.
    pub fn apply(&self, w: &mut [f32]) -> Option<f32> {
        self.condition
            .apply(w)
            .map(|s| (s - self.scalar.shift) * self.scalar.scale)
    }
}

impl Default for Affine {
    fn default() -> Self {
        Affine::IDENTITY
    }
}

/// Removes the baseline from `w` in place.
///
/// `Linear` fits `a + b·(i − c)` by least squares with `c` the window centre, which
/// keeps the two sums independent (no 2×2 solve, no cancellation).
pub fn remove_baseline(w: &mut [f32], baseline: Baseline) {
    let n = w.len();
    if n == 0 {
        return;
    }
    match baseline {
        Baseline::None => {}
        Baseline::Mean => {
            let m = mean(w);
            for v in w.iter_mut() {
                *v -= m;
            }
        }
        Baseline::Linear => {
            let centre = (n as f32 - 1.0) * 0.5;
            let m = mean(w);
            let mut sxy = 0.0f32;
            let mut sxx = 0.0f32;
            for (i, &v) in w.iter().enumerate() {
                let x = i as f32 - centre;
                sxy += x * v;
                sxx += x * x;
            }
            let slope = if sxx > 0.0 { sxy / sxx } else { 0.0 };
            for (i, v) in w.iter_mut().enumerate() {
                *v -= m + slope * (i as f32 - centre);
            }
        }
    }
}

/// Applies `y = (x − shift)·scale` in place.
pub fn apply_affine(w: &mut [f32], affine: Affine) {
    for v in w.iter_mut() {
        *v = (*v - affine.shift) * affine.scale;
    }
}

/// Mean of `w` (0 for an empty window), summed in the same blocks as
/// [`remove_baseline`].
pub fn mean(w: &[f32]) -> f32 {
    if w.is_empty() {
        return 0.0;
    }
    sum(w) / w.len() as f32
}

/// Root mean square of `w` (0 for an empty window).
pub fn rms(w: &[f32]) -> f32 {
    if w.is_empty() {
        return 0.0;
    }
    libm::sqrtf(sum_by(w, |v| v * v) / w.len() as f32)
}

/// Divides `w` by its RMS in place and returns that RMS. A window whose RMS is not a
/// positive normal number (flat, or so small its reciprocal overflows) is left as it
/// is; the window checks reject such input before it gets here.
pub fn normalise_rms(w: &mut [f32]) -> f32 {
    let r = rms(w);
    if r.is_normal() && (1.0 / r).is_finite() {
        let inv = 1.0 / r;
        for v in w.iter_mut() {
            *v *= inv;
        }
    }
    r
}

/// Natural log of an amplitude, floored at the smallest normal `f32` (`libm`, so the
/// host and the device agree bit for bit).
pub fn ln_amplitude(r: f32) -> f32 {
    libm::logf(r.max(f32::MIN_POSITIVE))
}

/// Sum in blocks of 64 (pairwise at the top level): far less rounding than a running
/// sum over 1024 samples, and the same order on every platform.
fn sum(w: &[f32]) -> f32 {
    sum_by(w, |v| v)
}

/// [`sum`] of `f` of every sample.
fn sum_by(w: &[f32], f: impl Fn(f32) -> f32) -> f32 {
    let mut total = 0.0f32;
    for block in w.chunks(64) {
        let mut s = 0.0f32;
        for &v in block {
            s += f(v);
        }
        total += s;
    }
    total
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rms_of_a_sine_is_its_amplitude_over_root_two_and_normalising_makes_it_one() {
        let mut w = [0.0f32; 1000];
        for (i, v) in w.iter_mut().enumerate() {
            // 10 whole periods, so the mean is 0 and the RMS exactly A/√2.
            *v = 3.0 * libm::sinf(i as f32 * core::f32::consts::TAU / 100.0);
        }
        let r = rms(&w);
        assert!(
            (r - 3.0 / core::f32::consts::SQRT_2).abs() < 1e-4,
            "rms {r}"
        );
        assert_eq!(normalise_rms(&mut w), r);
        assert!((rms(&w) - 1.0).abs() < 1e-5);
        assert!(mean(&w).abs() < 1e-5);
        let mut flat = [0.0f32; 16];
        assert_eq!(normalise_rms(&mut flat), 0.0);
        assert!(flat.iter().all(|v| *v == 0.0));
    }

    #[test]
    fn mean_removal_zeroes_the_mean() {
        let mut w = [0.0f32; 1024];
        for (i, v) in w.iter_mut().enumerate() {
            *v = 100.0 + libm::sinf(i as f32 * 0.05);
        }
        remove_baseline(&mut w, Baseline::Mean);
        let m: f32 = w.iter().sum::<f32>() / 1024.0;
        assert!(m.abs() < 1e-4, "mean after removal {m}");
    }

    #[test]
    fn linear_removal_removes_a_ramp_exactly_enough() {
        let mut w = [0.0f32; 1024];
        for (i, v) in w.iter_mut().enumerate() {
            *v = 3.0 + 0.01 * i as f32;
        }
        remove_baseline(&mut w, Baseline::Linear);
        let worst = w.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        assert!(worst < 1e-4, "residual of a pure ramp {worst}");
    }

    #[test]
    fn conditions_centre_or_normalise_and_hand_the_right_scalar() {
        let pulse = |level: f32, amp: f32| {
            let mut w = [0.0f32; 1000];
            for (i, v) in w.iter_mut().enumerate() {
                *v = level + amp * libm::sinf(i as f32 * core::f32::consts::TAU / 100.0);
            }
            w
        };
        let mut w = pulse(93.0, 20.0);
        let c = Conditioning {
            condition: Condition::Centre,
            scalar: Affine {
                shift: 90.0,
                scale: 0.5,
            },
        };
        let s = c.apply(&mut w).unwrap_or(f32::NAN);
        assert!((s - 1.5).abs() < 1e-3, "standardised level {s}");
        assert!(mean(&w).abs() < 1e-3);
        // Normalising removes the gain: two gains give the same window.
        let (mut a, mut b) = (pulse(0.0, 0.5), pulse(0.0, 400.0));
        let la = Condition::NormaliseLn.apply(&mut a).unwrap_or(f32::NAN);
        let lb = Condition::NormaliseLn.apply(&mut b).unwrap_or(f32::NAN);
        assert!(a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-5));
        assert!((lb - la - libm::logf(800.0)).abs() < 1e-4);
        assert_eq!(Condition::Normalise.apply(&mut pulse(0.0, 3.0)), None);
        assert!(!Condition::Normalise.has_scalar() && Condition::Centre.has_scalar());
        let mut k = pulse(5.0, 1.0);
        let before = k;
        assert_eq!(Conditioning::KEEP.apply(&mut k), None);
        assert_eq!(k, before);
    }

    #[test]
    fn affine_is_shift_then_scale() {
        let mut w = [3.0f32, 5.0];
        apply_affine(
            &mut w,
            Affine {
                shift: 1.0,
                scale: 0.5,
            },
        );
        assert_eq!(w, [1.0, 2.0]);
    }
}
