//! Error-compensating int8 rounding of a weight row (OPTQ/GPTQ, Frantar et al. 2023).
//!
//! Rounding each weight to its nearest int8 step makes independent errors whose
//! effect on the layer output, E[((w − ŵ)·x)²] = (w − ŵ)ᵀ H (w − ŵ) with H = E[x xᵀ],
//! ignores that the inputs are correlated (neighbouring taps of a smooth signal,
//! channels of one feature map). OPTQ rounds the weights one at a time and moves each
//! rounding error onto the weights not yet rounded, along the direction that H says
//! cancels it best. The grid stays the exporter's: symmetric int8 per output row with
//! the same scale, so the firmware and the format are unchanged.

use alloc::vec;
use alloc::vec::Vec;

/// Uncentred second moment E[x xᵀ] of a layer's input vectors (im2col patches for a
/// convolution), accumulated over the calibration set.
#[derive(Debug, Clone, Default)]
pub(crate) struct SecondMoment {
    n: usize,
    /// Upper triangle, row-major `n × n`.
    sum: Vec<f64>,
    count: f64,
}

impl SecondMoment {
    /// Adds one input vector of length `n` (the first call fixes `n`).
    pub(crate) fn add(&mut self, x: &[f32]) {
        if self.n != x.len() || self.sum.is_empty() {
            if self.count > 0.0 {
                return; // a vector of another length: not this layer's input
            }
            self.n = x.len();
            self.sum = vec![0.0; self.n * self.n];
        }
        let n = self.n;
        for (a, &xa) in x.iter().enumerate() {
            if xa == 0.0 {
                continue; // ReLU outputs are mostly zero
            }
            let xa = f64::from(xa);
            let row = &mut self.sum[a * n..(a + 1) * n];
            for (s, &xb) in row[a..].iter_mut().zip(&x[a..]) {
                *s += xa * f64::from(xb);
            }
        }
        self.count += 1.0;
    }

    /// Adds the patches of a convolution input: channel-last `x` with `ch` channels,
    /// kernel `k`, stride `s`, no padding. The patch at output `t` is the contiguous
    /// `x[t·s·ch .. (t·s + k)·ch]`, ordered `[tap][channel]` like the exporter's rows.
    pub(crate) fn add_patches(&mut self, x: &[f32], ch: usize, k: usize, s: usize) {
        let (len, n) = (x.len() / ch.max(1), k * ch);
        if len < k || s == 0 {
            return;
        }
        for t in 0..(len - k) / s + 1 {
            self.add(&x[t * s * ch..t * s * ch + n]);
        }
    }
}

/// The upper Cholesky factor U of H⁻¹ (H⁻¹ = Uᵀ U) that [`round_row`] walks.
#[derive(Debug, Clone)]
pub(crate) struct Compensator {
    n: usize,
    u: Vec<f64>,
}

impl Compensator {
    /// From the calibration moments, with `damp` × mean(diag H) added to the diagonal
    /// (OPTQ's 1 %: keeps H⁻¹ well conditioned where inputs are nearly collinear).
    /// `None` without data or if H is not positive definite even then.
    pub(crate) fn new(m: &SecondMoment, damp: f64) -> Option<Self> {
        let n = m.n;
        if n == 0 || m.count == 0.0 {
            return None;
        }
        let mut h = vec![0.0f64; n * n];
        for a in 0..n {
            for b in a..n {
                let v = m.sum[a * n + b] / m.count;
                h[a * n + b] = v;
                h[b * n + a] = v;
            }
        }
        let mean_diag = (0..n).map(|a| h[a * n + a]).sum::<f64>() / n as f64;
        for a in 0..n {
            // An input that is always zero: its weight has no effect, round it alone.
            if h[a * n + a] == 0.0 {
                h[a * n + a] = 1.0;
            }
            h[a * n + a] += damp * mean_diag.max(f64::MIN_POSITIVE);
        }
        let l = cholesky(&h, n)?;
        let li = invert_lower(&l, n);
        // H⁻¹ = L⁻ᵀ L⁻¹
        let mut hi = vec![0.0f64; n * n];
        for a in 0..n {
            for b in a..n {
                let v: f64 = (b..n).map(|k| li[k * n + a] * li[k * n + b]).sum();
                hi[a * n + b] = v;
                hi[b * n + a] = v;
            }
        }
        let l2 = cholesky(&hi, n)?;
        let mut u = vec![0.0f64; n * n];
        for a in 0..n {
            for b in 0..=a {
                u[b * n + a] = l2[a * n + b];
            }
        }
        Some(Self { n, u })
    }

    /// Row length this compensator was built for.
    pub(crate) fn len(&self) -> usize {
        self.n
    }

    /// Rounds `w` to int8 steps of `scale` in input order, each error carried onto the
    /// inputs after it (the OPTQ update w_k −= (w_j − ŵ_j)/U_jj · U_jk).
    pub(crate) fn round_row(&self, w: &[f32], scale: f64) -> Vec<i8> {
        let n = self.n;
        let mut w: Vec<f64> = w.iter().map(|&v| f64::from(v)).collect();
        let mut q = vec![0i8; n];
        for j in 0..n {
            let qj = (w[j] / scale).round().clamp(-127.0, 127.0);
            q[j] = qj as i8;
            let e = (w[j] - qj * scale) / self.u[j * n + j];
            let urow = &self.u[j * n + j + 1..(j + 1) * n];
            for (wk, &ujk) in w[j + 1..].iter_mut().zip(urow) {
                *wk -= e * ujk;
            }
        }
        q
    }
}

/// Lower Cholesky factor of the symmetric `n × n` matrix `a`, or `None` if a pivot is
/// not positive.
fn cholesky(a: &[f64], n: usize) -> Option<Vec<f64>> {
    let mut l = vec![0.0f64; n * n];
    for i in 0..n {
        for j in 0..=i {
            let s: f64 = (0..j).map(|k| l[i * n + k] * l[j * n + k]).sum();
            if i == j {
                let d = a[i * n + i] - s;
                if !(d > 0.0 && d.is_finite()) {
                    return None;
                }
                l[i * n + i] = libm::sqrt(d);
            } else {
                l[i * n + j] = (a[i * n + j] - s) / l[j * n + j];
            }
        }
    }
    Some(l)
}

/// Inverse of the lower-triangular `l` (forward substitution per column).
fn invert_lower(l: &[f64], n: usize) -> Vec<f64> {
    let mut inv = vec![0.0f64; n * n];
    for c in 0..n {
        inv[c * n + c] = 1.0 / l[c * n + c];
        for i in c + 1..n {
            let s: f64 = (c..i).map(|k| l[i * n + k] * inv[k * n + c]).sum();
            inv[i * n + c] = -s / l[i * n + i];
        }
    }
    inv
}

#[cfg(test)]
mod tests {
    use super::*;

    /// xorshift, uniform in [−1, 1).
    fn rng(state: &mut u64) -> f32 {
        *state ^= *state << 13;
        *state ^= *state >> 7;
        *state ^= *state << 17;
        ((*state >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }

    fn output_mse(w: &[f32], q: &[i8], scale: f64, xs: &[Vec<f32>]) -> f64 {
        xs.iter()
            .map(|x| {
                let e: f64 = w
                    .iter()
                    .zip(q)
                    .zip(x)
                    .map(|((&w, &q), &x)| (f64::from(w) - f64::from(q) * scale) * f64::from(x))
                    .sum();
                e * e
            })
            .sum::<f64>()
            / xs.len() as f64
    }

    /// Correlated inputs (a smoothed random walk, like neighbouring taps of a
    /// waveform): compensated rounding lowers the output error of plain rounding on
    /// held-out inputs, on the same int8 grid.
    #[test]
    fn compensated_rounding_lowers_the_output_error_on_correlated_inputs() {
        let mut st = 0x9e37_79b9_7f4a_7c15u64;
        let n = 48;
        let sample = |st: &mut u64| {
            let mut x = vec![0.0f32; n];
            let mut v = 0.0f32;
            for xi in x.iter_mut() {
                v = 0.9 * v + 0.3 * rng(st);
                *xi = v + 0.5;
            }
            x
        };
        let calib: Vec<Vec<f32>> = (0..2000).map(|_| sample(&mut st)).collect();
        let held: Vec<Vec<f32>> = (0..2000).map(|_| sample(&mut st)).collect();
        let mut m = SecondMoment::default();
        for x in &calib {
            m.add(x);
        }
        let c = Compensator::new(&m, 0.01).expect("positive definite");
        assert_eq!(c.len(), n);
        let (mut plain_sum, mut comp_sum) = (0.0, 0.0);
        for _ in 0..20 {
            let w: Vec<f32> = (0..n).map(|_| rng(&mut st) * 0.3).collect();
            let scale = f64::from(w.iter().fold(0.0f32, |a, v| a.max(v.abs()))) / 127.0;
            let plain: Vec<i8> = w
                .iter()
                .map(|&v| (f64::from(v) / scale).round().clamp(-127.0, 127.0) as i8)
                .collect();
            let comp = c.round_row(&w, scale);
            // Same grid: every step within ±127, and no weight moved far off its value.
            assert!(
                comp.iter()
                    .zip(&w)
                    .all(|(&q, &v)| (f64::from(q) * scale - f64::from(v)).abs() < 8.0 * scale)
            );
            plain_sum += output_mse(&w, &plain, scale, &held);
            comp_sum += output_mse(&w, &comp, scale, &held);
        }
        assert!(
            comp_sum < 0.5 * plain_sum,
            "compensated {comp_sum:.3e} vs plain {plain_sum:.3e}"
        );
    }

    /// Independent unit-variance inputs: H ∝ I, nothing to compensate, and the result
    /// is plain rounding.
    #[test]
    fn uncorrelated_inputs_give_plain_rounding() {
        let n = 4;
        let mut m = SecondMoment::default();
        for a in 0..n {
            let mut x = vec![0.0f32; n];
            x[a] = 1.0;
            m.add(&x);
        }
        let c = Compensator::new(&m, 0.01).expect("identity");
        let w = [0.31f32, -0.77, 0.052, 1.0];
        let scale = 1.0 / 127.0;
        let plain: Vec<i8> = w
            .iter()
            .map(|&v| (f64::from(v) / scale).round() as i8)
            .collect();
        assert_eq!(c.round_row(&w, scale), plain);
    }

    #[test]
    fn patches_are_the_contiguous_tap_channel_windows() {
        // 3 positions × 2 channels, k = 2, stride 1: patches [0..4] and [2..6].
        let x = [1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0];
        let mut m = SecondMoment::default();
        m.add_patches(&x, 2, 2, 1);
        assert_eq!(m.n, 4);
        assert_eq!(m.count, 2.0);
        // H[0][0] = 1·1 + 3·3, H[0][3] = 1·4 + 3·6
        assert_eq!(m.sum[0], 10.0);
        assert_eq!(m.sum[3], 22.0);
        assert!(Compensator::new(&SecondMoment::default(), 0.01).is_none());
    }
}
