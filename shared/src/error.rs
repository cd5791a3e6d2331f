//! Errors of the preprocessing chain. Every variant names the thing and the limit.

use core::fmt;

/// Why a signal could not be turned into a model window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PreprocessError {
    /// The raw rate is outside the supported range.
    UnsupportedRate {
        /// Rate given, Hz.
        rate_hz: u32,
        /// Lowest supported rate, Hz.
        min_hz: u32,
        /// Highest supported rate, Hz.
        max_hz: u32,
    },
    /// A sample is NaN or infinite.
    NonFinite {
        /// Index of the first bad raw sample.
        index: u64,
    },
    /// The record is too short for even one window at offset 0.
    TooShort {
        /// Raw samples needed.
        needed: u64,
        /// Raw samples given.
        got: u64,
    },
    /// The record is long enough for a window, but not at this offset.
    OffsetOutOfRange {
        /// Offset asked for, in model-rate samples.
        offset: u64,
        /// Largest offset this record allows, in model-rate samples.
        max_offset: u64,
    },
    /// The window's raw samples hardly move: sensor off or disconnected.
    FlatLine {
        /// Peak-to-peak of the raw samples in the window, in signal units.
        peak_to_peak: f32,
        /// The threshold it fell below, in signal units.
        threshold: f32,
    },
    /// The window's raw samples sit on the sensor's rail.
    Clipped {
        /// Raw samples equal to the window's extreme value.
        at_extreme: u32,
        /// Longest run of consecutive samples at the extreme value.
        longest_run: u32,
        /// Raw samples in the window.
        samples: u32,
    },
    /// A configuration value is outside its valid range.
    InvalidConfig {
        /// The field at fault.
        field: &'static str,
        /// What it must satisfy.
        limit: &'static str,
    },
    /// A golden-vector file is malformed (see [`crate::golden`]).
    MalformedGolden {
        /// What was wrong.
        what: &'static str,
        /// Byte offset in the file.
        at: u32,
    },
}

impl PreprocessError {
    /// A stable numeric code, used by the golden vectors and firmware reports.
    pub const fn code(&self) -> u32 {
        match self {
            Self::UnsupportedRate { .. } => 1,
            Self::NonFinite { .. } => 2,
            Self::TooShort { .. } => 3,
            Self::OffsetOutOfRange { .. } => 4,
            Self::FlatLine { .. } => 5,
            Self::Clipped { .. } => 6,
            Self::InvalidConfig { .. } => 7,
            Self::MalformedGolden { .. } => 8,
        }
    }
}

impl fmt::Display for PreprocessError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Self::UnsupportedRate {
                rate_hz,
                min_hz,
                max_hz,
            } => write!(
                f,
                "sample rate {rate_hz} Hz is not supported (must be an integer rate in {min_hz}..={max_hz} Hz)"
            ),
            Self::NonFinite { index } => {
                write!(f, "raw sample {index} is NaN or infinite")
            }
            Self::TooShort { needed, got } => write!(
                f,
                "signal too short: one window needs {needed} raw samples, got {got}"
            ),
            Self::OffsetOutOfRange { offset, max_offset } => write!(
                f,
                "window offset {offset} (model-rate samples) out of range: this record allows at most {max_offset}"
            ),
            Self::FlatLine {
                peak_to_peak,
                threshold,
            } => write!(
                f,
                "flat line: peak-to-peak {peak_to_peak:e} is at or below the threshold {threshold:e} (sensor off?)"
            ),
            Self::Clipped {
                at_extreme,
                longest_run,
                samples,
            } => write!(
                f,
                "clipped or saturated sensor: {at_extreme} of {samples} raw samples sit at the extreme value (longest run {longest_run})"
            ),
            Self::InvalidConfig { field, limit } => {
                write!(
                    f,
                    "invalid preprocessing configuration: {field} must be {limit}"
                )
            }
            Self::MalformedGolden { what, at } => {
                write!(f, "malformed golden-vector file at byte {at}: {what}")
            }
        }
    }
}

impl core::error::Error for PreprocessError {}
