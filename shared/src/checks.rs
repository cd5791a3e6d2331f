//! Raw-input quality checks: flat line and clipped/saturated sensor.
//!
//! Statistics accumulate one sample at a time, so the batch form (a slice) and the
//! streaming form (samples as they arrive) reach the same verdict on the same span.

use crate::config::WindowChecks;
use crate::error::PreprocessError;

/// Running statistics of the raw samples that fall inside one window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RawStats {
    count: u32,
    min: f32,
    max: f32,
    at_max: u32,
    at_min: u32,
    run_max: u32,
    run_min: u32,
    best_run_max: u32,
    best_run_min: u32,
}

impl Default for RawStats {
    fn default() -> Self {
        Self::new()
    }
}

impl RawStats {
    /// No samples yet.
    pub const fn new() -> Self {
        Self {
            count: 0,
            min: f32::INFINITY,
            max: f32::NEG_INFINITY,
            at_max: 0,
            at_min: 0,
            run_max: 0,
            run_min: 0,
            best_run_max: 0,
            best_run_min: 0,
        }
    }

    /// Adds one finite sample.
    #[inline]
    pub fn push(&mut self, x: f32) {
        self.count += 1;
        if x > self.max {
            self.max = x;
            self.at_max = 1;
            self.run_max = 1;
            self.best_run_max = 1;
        } else if x == self.max {
            self.at_max += 1;
            self.run_max += 1; // 0 if the previous sample was below the maximum
            self.best_run_max = self.best_run_max.max(self.run_max);
        } else {
            self.run_max = 0;
        }
        if x < self.min {
            self.min = x;
            self.at_min = 1;
            self.run_min = 1;
            self.best_run_min = 1;
        } else if x == self.min {
            self.at_min += 1;
            self.run_min += 1;
            self.best_run_min = self.best_run_min.max(self.run_min);
        } else {
            self.run_min = 0;
        }
    }

    /// Samples seen.
    pub const fn count(&self) -> u32 {
        self.count
    }

    /// Peak-to-peak of the samples seen (0 if none).
    pub fn peak_to_peak(&self) -> f32 {
        if self.count == 0 {
            0.0
        } else {
            self.max - self.min
        }
    }

    /// The verdict for a window sampled at `rate_hz`.
    pub fn verdict(&self, checks: &WindowChecks, rate_hz: u32) -> Result<(), PreprocessError> {
        let ptp = self.peak_to_peak();
        let magnitude = libm::fabsf(self.max).max(libm::fabsf(self.min));
        let threshold = checks
            .min_peak_to_peak
            .max(checks.min_relative_peak_to_peak * magnitude);
        if self.count == 0 || ptp <= threshold {
            return Err(PreprocessError::FlatLine {
                peak_to_peak: ptp,
                threshold,
            });
        }
        let run_limit = (libm::ceilf(checks.clip_run_s * rate_hz as f32) as u32).max(3);
        let count_limit = (libm::ceilf(checks.clip_fraction * self.count as f32) as u32).max(3);
        let at_extreme = self.at_max.max(self.at_min);
        let longest_run = self.best_run_max.max(self.best_run_min);
        if longest_run >= run_limit || at_extreme >= count_limit {
            return Err(PreprocessError::Clipped {
                at_extreme,
                longest_run,
                samples: self.count,
            });
        }
        Ok(())
    }
}
