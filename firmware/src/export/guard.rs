//! Fitting the out-of-distribution guard ([`crate::format::Guard`]): the mean and the
//! whitening matrix of the flow contexts of training windows, as the quantised model
//! computes them, and the distance the device computes, for choosing its threshold
//! on held-out windows.

use super::{BuildError, invalid};
use alloc::format;
use alloc::vec;
use alloc::vec::Vec;

/// A fitted guard, before it goes into the `.ctm` ([`super::FloatModel::guard`]).
#[derive(Debug, Clone, PartialEq)]
pub struct GuardSpec {
    /// Mean context `[C]`.
    pub mean: Vec<f32>,
    /// Lower-triangular rows of the int8 whitening matrix, packed.
    pub whiten: Vec<i8>,
    /// Scale of each row `[C]`.
    pub row_scale: Vec<f32>,
    /// Squared distance above which an observation is outside.
    pub threshold: f32,
    /// The false-alarm rate the threshold was set at.
    pub false_alarm: f32,
}

/// Fits the guard to `contexts` (each `C` values, the int16 context of one training
/// window as plain numbers): mean, covariance with a ridge of `ridge` × the mean
/// variance (so a context value that never varies cannot make the whitening
/// singular), its Cholesky factor `L`, and `W = L⁻¹` rounded per row to int8. The
/// threshold is left at +∞ (`false_alarm` 0.5) until [`with_threshold`] sets it.
pub fn fit_guard(contexts: &[Vec<f32>], ridge: f64) -> Result<GuardSpec, BuildError> {
    let n = contexts.len();
    let c = contexts.first().map_or(0, |v| v.len());
    if n < 2 || c == 0 || contexts.iter().any(|v| v.len() != c) {
        return Err(invalid(
            "guard",
            format!("needs at least 2 contexts of one length (got {n})"),
        ));
    }
    let mut mean = vec![0.0f64; c];
    for v in contexts {
        for (m, &x) in mean.iter_mut().zip(v) {
            *m += f64::from(x) / n as f64;
        }
    }
    let mut cov = vec![0.0f64; c * c];
    for v in contexts {
        for i in 0..c {
            let di = f64::from(v[i]) - mean[i];
            for j in 0..=i {
                cov[i * c + j] += di * (f64::from(v[j]) - mean[j]) / (n - 1) as f64;
            }
        }
    }
    let avg_var = (0..c).map(|i| cov[i * c + i]).sum::<f64>() / c as f64;
    let lambda = ridge * avg_var.max(1e-12);
    for i in 0..c {
        cov[i * c + i] += lambda;
    }
    // Cholesky, lower triangle.
    let mut l = vec![0.0f64; c * c];
    for i in 0..c {
        for j in 0..=i {
            let mut s = cov[i * c + j];
            for k in 0..j {
                s -= l[i * c + k] * l[j * c + k];
            }
            if i == j {
                if s <= 0.0 {
                    return Err(invalid(
                        "guard",
                        "context covariance is not positive definite",
                    ));
                }
                l[i * c + i] = s.sqrt();
            } else {
                l[i * c + j] = s / l[j * c + j];
            }
        }
    }
    // W = L⁻¹ (lower triangular), by forward substitution column by column.
    let mut w = vec![0.0f64; c * c];
    for col in 0..c {
        for i in col..c {
            let mut s = if i == col { 1.0 } else { 0.0 };
            for k in col..i {
                s -= l[i * c + k] * w[k * c + col];
            }
            w[i * c + col] = s / l[i * c + i];
        }
    }
    let mut whiten = Vec::with_capacity(c * (c + 1) / 2);
    let mut row_scale = Vec::with_capacity(c);
    for i in 0..c {
        let row = &w[i * c..i * c + i + 1];
        let amax = row.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        let sc = if amax > 0.0 { amax / 127.0 } else { 1.0 };
        whiten.extend(
            row.iter()
                .map(|v| (v / sc).round().clamp(-127.0, 127.0) as i8),
        );
        row_scale.push(sc as f32);
    }
    Ok(GuardSpec {
        mean: mean.iter().map(|&m| m as f32).collect(),
        whiten,
        row_scale,
        threshold: f32::INFINITY,
        false_alarm: 0.5,
    })
}

/// The squared distance of context `x` as the device computes it
/// ([`crate::Model::context_distance`]: the same f32 operations in the same order).
pub fn guard_distance(g: &GuardSpec, x: &[f32]) -> f32 {
    let c = g.mean.len();
    let (mut d2, mut at) = (0.0f32, 0usize);
    for k in 0..c {
        let mut acc = 0.0f32;
        let row = g.whiten.get(at..at + k + 1).unwrap_or(&[]);
        for ((&wv, &xv), &m) in row.iter().zip(x).zip(&g.mean) {
            acc += f32::from(wv) * (xv - m);
        }
        at += k + 1;
        let y = acc * g.row_scale[k];
        d2 += y * y;
    }
    d2
}

/// `g` with its threshold at the `1 − false_alarm` quantile of `held_out` distances
/// (the guard then fires on that fraction of genuine held-out windows).
pub fn with_threshold(
    mut g: GuardSpec,
    held_out: &[f32],
    false_alarm: f32,
) -> Result<GuardSpec, BuildError> {
    if held_out.is_empty() || !(false_alarm > 0.0 && false_alarm < 1.0) {
        return Err(invalid(
            "guard threshold",
            "needs held-out distances and a false-alarm rate in (0, 1)",
        ));
    }
    let mut d: Vec<f32> = held_out.iter().copied().filter(|v| v.is_finite()).collect();
    d.sort_by(f32::total_cmp);
    let k = (((1.0 - false_alarm) * d.len() as f32).ceil() as usize).clamp(1, d.len());
    g.threshold = d[k - 1].max(f32::MIN_POSITIVE);
    g.false_alarm = false_alarm;
    Ok(g)
}
