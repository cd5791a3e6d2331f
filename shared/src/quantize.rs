//! int8 input quantisation: `q = clamp(round(y / scale) + zero_point, −128, 127)`.

use crate::error::PreprocessError;

/// Affine int8 quantiser (scale and zero point from the model).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Quantizer {
    scale: f32,
    inv_scale: f32,
    zero_point: i32,
}

/// What quantising a window did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct QuantReport {
    /// Values that fell outside the int8 range and were clamped.
    pub saturated: u32,
}

impl Quantizer {
    /// A quantiser; `scale` must be finite and > 0, `zero_point` in −128..=127.
    pub fn new(scale: f32, zero_point: i32) -> Result<Self, PreprocessError> {
        if !(scale.is_finite() && scale > 0.0 && (1.0 / scale).is_finite()) {
            return Err(PreprocessError::InvalidConfig {
                field: "quantizer.scale",
                limit: "finite and > 0 (with a finite reciprocal)",
            });
        }
        if !(-128..=127).contains(&zero_point) {
            return Err(PreprocessError::InvalidConfig {
                field: "quantizer.zero_point",
                limit: "in -128..=127",
            });
        }
        Ok(Self {
            scale,
            inv_scale: 1.0 / scale,
            zero_point,
        })
    }

    /// The scale.
    pub const fn scale(&self) -> f32 {
        self.scale
    }

    /// The zero point.
    pub const fn zero_point(&self) -> i32 {
        self.zero_point
    }

    /// Quantises one value (ties to even); returns the value and whether it clamped.
    #[inline]
    pub fn quantize_one(&self, y: f32) -> (i8, bool) {
        // rint is ties-to-even on every IEEE platform; NaN maps to the zero point.
        let r = libm::rintf(y * self.inv_scale);
        let shifted = if r.is_nan() {
            self.zero_point as f32
        } else {
            r + self.zero_point as f32
        };
        if shifted > 127.0 {
            (127, true)
        } else if shifted < -128.0 {
            (-128, true)
        } else {
            (shifted as i8, false)
        }
    }

    /// Quantises `window` into `out` (the shorter length wins) and counts saturation.
    pub fn quantize(&self, window: &[f32], out: &mut [i8]) -> QuantReport {
        let mut report = QuantReport::default();
        for (y, q) in window.iter().zip(out.iter_mut()) {
            let (v, clamped) = self.quantize_one(*y);
            *q = v;
            report.saturated += u32::from(clamped);
        }
        report
    }

    /// Back to signal units (for checks and reports).
    pub fn dequantize(&self, q: i8) -> f32 {
        (i32::from(q) - self.zero_point) as f32 * self.scale
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rounds_and_saturates() {
        let q = Quantizer::new(0.5, 3).unwrap();
        let mut out = [0i8; 6];
        let r = q.quantize(&[0.0, 0.25, 0.75, 1000.0, -1000.0, -0.25], &mut out);
        // 0.25/0.5 = 0.5 → 0 (ties to even); 0.75/0.5 = 1.5 → 2; −0.5 → −0.
        assert_eq!(out, [3, 3, 5, 127, -128, 3]);
        assert_eq!(r.saturated, 2);
    }

    #[test]
    fn round_trip_within_half_a_step() {
        let q = Quantizer::new(0.01, -5).unwrap();
        for i in -100..100 {
            let y = i as f32 * 0.0037;
            let (v, clamped) = q.quantize_one(y);
            assert!(!clamped);
            assert!((q.dequantize(v) - y).abs() <= 0.005 + 1e-6);
        }
    }

    #[test]
    fn rejects_bad_constants() {
        assert!(Quantizer::new(0.0, 0).is_err());
        assert!(Quantizer::new(f32::NAN, 0).is_err());
        assert!(Quantizer::new(1e-40, 0).is_err());
        assert!(Quantizer::new(1.0, 128).is_err());
    }
}
