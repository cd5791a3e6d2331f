//! Pure-f32 `exp`, `expm1`, `tanh`, `ln` and `sqrt` for the flow and the Gaussian
//! draws: IEEE single-precision adds, multiplies and one divide only (no FMA: Rust
//! never contracts, and nothing here calls `mul_add`), so the host and the
//! Cortex-M4F produce the same bits. `libm`'s versions are correct but cost several
//! hundred M4 instructions per call in places (and its `sqrtf` is a software loop
//! there); these are 20–40.
//!
//! Accuracy (checked against f64 in the tests below): `exp` ≤ 2e-7 relative on
//! [−87, 88]; `expm1` ≤ 3e-7 relative; `tanh` ≤ 4e-7 relative; `ln` ≤ 3e-7
//! relative (or 1e-7 absolute near 1); `sqrt` is `libm::sqrtf` (correctly rounded).
//! `micromath` would be the crate for fast f32 maths, but at about 1e-3 relative it
//! is too coarse for the flow's log densities and the acceptance test on them.

const LOG2E: f32 = core::f32::consts::LOG2_E;
/// ln 2 split so that `k · LN2_HI` is exact for |k| < 2^10.
const LN2_HI: f32 = f32::from_bits(0x3f31_7200); // 0.693145751953125
const LN2_LO: f32 = f32::from_bits(0x35bf_be8e); // 1.4286068e-6
/// 1.5 · 2^23: adding and subtracting it rounds to the nearest integer.
const ROUNDER: f32 = 12_582_912.0;

/// `e^r − 1 − r` over |r| ≤ 0.35 (Taylor to r^7: truncation < 3e-9 relative).
#[inline(always)]
fn em1_tail(r: f32) -> f32 {
    let p = 1.0 / 5040.0;
    let p = p * r + 1.0 / 720.0;
    let p = p * r + 1.0 / 120.0;
    let p = p * r + 1.0 / 24.0;
    let p = p * r + 1.0 / 6.0;
    let p = p * r + 0.5;
    (r * r) * p
}

/// Range reduction: `x = k·ln2 + r`, |r| ≤ ln2/2 (+ rounding).
#[inline(always)]
fn reduce(x: f32) -> (i32, f32) {
    let kf = (x * LOG2E + ROUNDER) - ROUNDER;
    let r = (x - kf * LN2_HI) - kf * LN2_LO;
    (kf as i32, r)
}

/// `2^k` for `k` in −126..=127.
#[inline(always)]
fn pow2(k: i32) -> f32 {
    f32::from_bits(((k + 127) as u32) << 23)
}

/// `e^x` for |x| < 87 (no range checks: the same bits as [`exp`] there).
#[inline(always)]
pub fn exp_small(x: f32) -> f32 {
    let (k, r) = reduce(x);
    (1.0 + (r + em1_tail(r))) * pow2(k)
}

/// `e^x`.
#[inline]
pub fn exp(x: f32) -> f32 {
    if x.is_nan() {
        return x;
    }
    if x > 88.72 {
        return f32::INFINITY;
    }
    if x < -87.33 {
        return 0.0;
    }
    let (k, r) = reduce(x);
    let y = 1.0 + (r + em1_tail(r));
    if k > 127 {
        y * pow2(127) * 2.0
    } else {
        y * pow2(k)
    }
}

/// `e^x − 1`, accurate near 0.
#[inline]
pub fn expm1(x: f32) -> f32 {
    if x.abs() <= 0.346 {
        x + em1_tail(x)
    } else {
        exp(x) - 1.0
    }
}

/// `tanh x`.
#[inline]
pub fn tanh(x: f32) -> f32 {
    let a = x.abs();
    // One compare for the common case: NaN and |x| > 9.1 both fail `a <= 9.1`.
    let t = if a <= 9.1 {
        // expm1(2a): 2a ≤ 18.2 here, so `exp_small` gives `exp`'s bits.
        let b = 2.0 * a;
        let e = if b <= 0.346 {
            b + em1_tail(b)
        } else {
            exp_small(b) - 1.0
        };
        e / (e + 2.0)
    } else if a.is_nan() {
        return x;
    } else {
        1.0
    };
    if x < 0.0 { -t } else { t }
}

/// Natural logarithm (`NaN` below 0, `−∞` at 0).
#[inline]
pub fn ln(x: f32) -> f32 {
    if x.is_nan() || x < 0.0 {
        return f32::NAN;
    }
    if x == 0.0 {
        return f32::NEG_INFINITY;
    }
    if x == f32::INFINITY {
        return x;
    }
    let (mut bits, mut e) = (x.to_bits(), 0i32);
    if bits < 0x0080_0000 {
        // Subnormal: scale by 2^23 first.
        bits = (x * 8_388_608.0).to_bits();
        e = -23;
    }
    e += ((bits >> 23) as i32) - 127;
    let mut m = f32::from_bits((bits & 0x007f_ffff) | 0x3f80_0000);
    if m > core::f32::consts::SQRT_2 {
        m *= 0.5;
        e += 1;
    }
    // ln m = 2·atanh(s), s = (m − 1)/(m + 1), |s| ≤ 0.1716.
    let f = m - 1.0;
    let s = f / (2.0 + f);
    let z = s * s;
    let r = 2.0 / 11.0;
    let r = r * z + 2.0 / 9.0;
    let r = r * z + 2.0 / 7.0;
    let r = r * z + 2.0 / 5.0;
    let r = r * z + 2.0 / 3.0;
    let lnm = 2.0 * s + s * (z * r);
    let ef = e as f32;
    ef * LN2_HI + (ef * LN2_LO + lnm)
}

/// Correctly rounded square root (`libm::sqrtf`: IEEE, so the same bits everywhere).
#[inline]
pub fn sqrt(x: f32) -> f32 {
    libm::sqrtf(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rel(a: f32, b: f64) -> f64 {
        ((f64::from(a) - b) / b.abs().max(1e-30)).abs()
    }

    /// Max relative errors vs f64 (printed; the bounds are the documented ones).
    #[test]
    fn accuracy_against_f64() {
        let (mut e_exp, mut e_em1, mut e_tanh, mut e_ln) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        let n = 200_000;
        for i in 0..=n {
            let u = i as f64 / n as f64;
            let x = (-87.0 + 175.0 * u) as f32;
            e_exp = e_exp.max(rel(exp(x), f64::from(x).exp()));
            let y = (-3.0 + 6.0 * u) as f32;
            e_exp = e_exp.max(rel(exp(y), f64::from(y).exp()));
            if y != 0.0 {
                e_em1 = e_em1.max(rel(expm1(y), f64::from(y).exp_m1()));
                let t = (-12.0 + 24.0 * u) as f32;
                if t != 0.0 {
                    e_tanh = e_tanh.max(rel(tanh(t), f64::from(t).tanh()));
                }
                e_tanh = e_tanh.max(rel(tanh(y * 1e-3), f64::from(y * 1e-3).tanh()));
            }
            let l = (1e-7 + u * (1.0 - 1e-7)) as f32;
            let lx = f64::from(l).ln();
            let err = (f64::from(ln(l)) - lx).abs();
            e_ln = e_ln.max(if lx.abs() < 1.0 { err } else { err / lx.abs() });
            let big = (1.0 + 1e4 * u) as f32;
            let lb = f64::from(big).ln();
            e_ln = e_ln.max((f64::from(ln(big)) - lb).abs() / lb.abs().max(1.0));
        }
        std::println!(
            "fastmath max error vs f64: exp {e_exp:.2e}, expm1 {e_em1:.2e}, tanh {e_tanh:.2e}, ln {e_ln:.2e}"
        );
        assert!(e_exp <= 2e-7, "exp {e_exp}");
        assert!(e_em1 <= 3e-7, "expm1 {e_em1}");
        assert!(e_tanh <= 4e-7, "tanh {e_tanh}");
        assert!(e_ln <= 3e-7, "ln {e_ln}");
        assert!(exp(f32::NAN).is_nan());
        assert_eq!(exp(100.0), f32::INFINITY);
        assert_eq!(exp(-100.0), 0.0);
        assert_eq!(tanh(20.0), 1.0);
        assert_eq!(tanh(-20.0), -1.0);
        assert_eq!(ln(0.0), f32::NEG_INFINITY);
        assert!(ln(-1.0).is_nan());
        assert!((ln(1e-40) as f64 - (1e-40f64).ln()).abs() < 1e-4);
        for v in [0.0f32, 1.0, 2.0, 1e-20, 3.7e12] {
            assert_eq!(sqrt(v).to_bits(), libm::sqrtf(v).to_bits());
        }
    }
}
