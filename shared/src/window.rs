//! Window conditioning after band limiting: baseline removal, then affine scaling.

use crate::config::{Affine, Baseline};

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
            let mean = sum(w) / n as f32;
            for v in w.iter_mut() {
                *v -= mean;
            }
        }
        Baseline::Linear => {
            let centre = (n as f32 - 1.0) * 0.5;
            let mean = sum(w) / n as f32;
            let mut sxy = 0.0f32;
            let mut sxx = 0.0f32;
            for (i, &v) in w.iter().enumerate() {
                let x = i as f32 - centre;
                sxy += x * v;
                sxx += x * x;
            }
            let slope = if sxx > 0.0 { sxy / sxx } else { 0.0 };
            for (i, v) in w.iter_mut().enumerate() {
                *v -= mean + slope * (i as f32 - centre);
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

/// Sum in blocks of 64 (pairwise at the top level): far less rounding than a running
/// sum over 1024 samples, and the same order on every platform.
fn sum(w: &[f32]) -> f32 {
    let mut total = 0.0f32;
    for block in w.chunks(64) {
        let mut s = 0.0f32;
        for &v in block {
            s += v;
        }
        total += s;
    }
    total
}

#[cfg(test)]
mod tests {
    use super::*;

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
