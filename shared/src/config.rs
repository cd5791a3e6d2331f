//! Per-signal preprocessing configuration and its documented defaults.
//!
//! The defaults are the project's choice (the paper does not specify preprocessing):
//!
//! | signal | band (causal Butterworth biquads at 125 Hz) | baseline |
//! |---|---|---|
//! | `apw` | low-pass 4th order 25 Hz; no high-pass, the absolute pressure level carries MAP | none |
//! | `ppg` | high-pass 2nd order 0.3 Hz (wander), low-pass 4th order 10 Hz | window mean |
//! | `bcg` | high-pass 2nd order 0.5 Hz (posture/respiration drift), low-pass 4th order 25 Hz | window mean |
//!
//! The affine scaling is identity by default: the trained model supplies its own
//! constants.

use crate::error::PreprocessError;

/// Which wearable signal a channel carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum SignalKind {
    /// Arterial pressure wave (mmHg).
    Apw,
    /// Photoplethysmogram (relative volume).
    Ppg,
    /// Head–foot ballistocardiogram.
    Bcg,
}

impl SignalKind {
    /// All kinds, in the model's channel order.
    pub const ALL: [SignalKind; 3] = [SignalKind::Apw, SignalKind::Ppg, SignalKind::Bcg];

    /// Short lowercase name (`apw`, `ppg`, `bcg`).
    pub const fn name(self) -> &'static str {
        match self {
            Self::Apw => "apw",
            Self::Ppg => "ppg",
            Self::Bcg => "bcg",
        }
    }

    /// Stable numeric code (0, 1, 2), used in binary files.
    pub const fn code(self) -> u8 {
        match self {
            Self::Apw => 0,
            Self::Ppg => 1,
            Self::Bcg => 2,
        }
    }

    /// Inverse of [`SignalKind::code`].
    pub const fn from_code(code: u8) -> Option<Self> {
        match code {
            0 => Some(Self::Apw),
            1 => Some(Self::Ppg),
            2 => Some(Self::Bcg),
            _ => None,
        }
    }

    /// Parses `apw`, `ppg` or `bcg`.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == name)
    }
}

/// One filter corner: cutoff and Butterworth order.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Corner {
    /// Cutoff (−3 dB) frequency, Hz, at the model rate.
    pub hz: f32,
    /// Butterworth order: 2 (one biquad) or 4 (two biquads).
    pub order: u8,
}

/// Band limiting applied at the model rate.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Band {
    /// High-pass corner (baseline wander), if any.
    pub highpass: Option<Corner>,
    /// Low-pass corner, if any.
    pub lowpass: Option<Corner>,
}

/// Baseline removal over the window, after band limiting.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub enum Baseline {
    /// Keep the level (e.g. absolute pressure).
    None,
    /// Subtract the window mean.
    Mean,
    /// Subtract the least-squares line through the window.
    Linear,
}

/// Affine scaling `y = (x − shift) · scale`, constants from the trained model.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Affine {
    /// Subtracted first, in signal units.
    pub shift: f32,
    /// Multiplied after the shift.
    pub scale: f32,
}

impl Affine {
    /// `y = x`.
    pub const IDENTITY: Affine = Affine {
        shift: 0.0,
        scale: 1.0,
    };
}

/// Input-quality checks on the raw samples that fall inside a window.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct WindowChecks {
    /// Flat line if the raw peak-to-peak is at or below this, in signal units.
    pub min_peak_to_peak: f32,
    /// Flat line if the raw peak-to-peak is at or below this fraction of the largest
    /// magnitude (catches a constant level plus rounding noise at any scale).
    pub min_relative_peak_to_peak: f32,
    /// Clipped if a run of samples equal to the window's maximum or minimum lasts at
    /// least this long, seconds (at least 3 samples).
    pub clip_run_s: f32,
    /// Clipped if at least this fraction of the window's samples equal its maximum
    /// or minimum.
    pub clip_fraction: f32,
}

impl WindowChecks {
    /// Defaults: relative flatness 1e-5, runs of 0.1 s, 5 % at the rail. A real
    /// 8-bit sensor's flat peaks last ~30 ms and cover ~3 % of samples, so it passes.
    pub const DEFAULT: WindowChecks = WindowChecks {
        min_peak_to_peak: 0.0,
        min_relative_peak_to_peak: 1e-5,
        clip_run_s: 0.1,
        clip_fraction: 0.05,
    };
}

/// Everything that turns one raw channel into a model window.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct SignalConfig {
    /// Band limiting at the model rate.
    pub band: Band,
    /// Baseline removal over the window.
    pub baseline: Baseline,
    /// Scaling applied last.
    pub affine: Affine,
    /// Raw-input quality checks.
    pub checks: WindowChecks,
}

impl SignalConfig {
    /// The documented default for a signal kind (table in the module docs).
    pub const fn default_for(kind: SignalKind) -> Self {
        match kind {
            SignalKind::Apw => Self {
                band: Band {
                    highpass: None,
                    lowpass: Some(Corner { hz: 25.0, order: 4 }),
                },
                baseline: Baseline::None,
                affine: Affine::IDENTITY,
                // An arterial line that moves less than 1 mmHg is not a pulse.
                checks: WindowChecks {
                    min_peak_to_peak: 1.0,
                    ..WindowChecks::DEFAULT
                },
            },
            SignalKind::Ppg => Self {
                band: Band {
                    highpass: Some(Corner { hz: 0.3, order: 2 }),
                    lowpass: Some(Corner { hz: 10.0, order: 4 }),
                },
                baseline: Baseline::Mean,
                affine: Affine::IDENTITY,
                checks: WindowChecks::DEFAULT,
            },
            SignalKind::Bcg => Self {
                band: Band {
                    highpass: Some(Corner { hz: 0.5, order: 2 }),
                    lowpass: Some(Corner { hz: 25.0, order: 4 }),
                },
                baseline: Baseline::Mean,
                affine: Affine::IDENTITY,
                checks: WindowChecks::DEFAULT,
            },
        }
    }

    /// Checks every field against its limit.
    pub fn validate(&self) -> Result<(), PreprocessError> {
        let nyquist = crate::MODEL_RATE_HZ as f32 / 2.0;
        for (corner, field) in [
            (self.band.highpass, "band.highpass"),
            (self.band.lowpass, "band.lowpass"),
        ] {
            if let Some(c) = corner {
                if !(c.hz.is_finite() && c.hz > 0.0 && c.hz < 0.9 * nyquist) {
                    return Err(PreprocessError::InvalidConfig {
                        field,
                        limit: "a cutoff in (0, 56.25) Hz (below 0.9 x the 62.5 Hz Nyquist)",
                    });
                }
                if c.order != 2 && c.order != 4 {
                    return Err(PreprocessError::InvalidConfig {
                        field,
                        limit: "of order 2 or 4",
                    });
                }
            }
        }
        if let (Some(h), Some(l)) = (self.band.highpass, self.band.lowpass)
            && h.hz >= l.hz
        {
            return Err(PreprocessError::InvalidConfig {
                field: "band",
                limit: "a high-pass cutoff below the low-pass cutoff",
            });
        }
        if !(self.affine.shift.is_finite()
            && self.affine.scale.is_finite()
            && self.affine.scale != 0.0)
        {
            return Err(PreprocessError::InvalidConfig {
                field: "affine",
                limit: "finite, with a non-zero scale",
            });
        }
        let c = &self.checks;
        if !(c.min_peak_to_peak.is_finite() && c.min_peak_to_peak >= 0.0) {
            return Err(PreprocessError::InvalidConfig {
                field: "checks.min_peak_to_peak",
                limit: "finite and >= 0",
            });
        }
        if !(c.min_relative_peak_to_peak.is_finite()
            && (0.0..1.0).contains(&c.min_relative_peak_to_peak))
        {
            return Err(PreprocessError::InvalidConfig {
                field: "checks.min_relative_peak_to_peak",
                limit: "in [0, 1)",
            });
        }
        if !(c.clip_run_s.is_finite() && c.clip_run_s > 0.0) {
            return Err(PreprocessError::InvalidConfig {
                field: "checks.clip_run_s",
                limit: "finite and > 0",
            });
        }
        if !(c.clip_fraction.is_finite() && c.clip_fraction > 0.0 && c.clip_fraction <= 1.0) {
            return Err(PreprocessError::InvalidConfig {
                field: "checks.clip_fraction",
                limit: "in (0, 1]",
            });
        }
        Ok(())
    }
}
