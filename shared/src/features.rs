//! Pulse features of one preprocessed window: numbers a physiologist reads off a pulse
//! trace, computed the same way on the host and on the wearable (no allocation, `f32`,
//! `libm`).
//!
//! Every feature is invariant to where in the cardiac cycle the window starts, which
//! a convolutional embedding has to learn from data:
//!
//! - level and spread: mean, standard deviation, peak-to-peak;
//! - rhythm: the beat period from the autocorrelation's strongest peak in the lags of
//!   35–170 bpm (parabolically interpolated, then the shortest of its half, third and
//!   quarter that correlates almost as well, so that a clean or double-humped pulse is
//!   not read at a fraction of its rate), the heart rate it gives, and
//!   how periodic the window is (the normalised autocorrelation at that lag);
//! - the mean beat: the window folded at the beat period into [`FOLD_BINS`] phase bins,
//!   its amplitude and its upstroke time (foot to peak);
//! - the waveform shape: the amplitude of the fundamental and, for harmonics 2..=
//!   [`HARMONICS`], their amplitude relative to it and their phase relative to k times
//!   the fundamental's (cos and sin), from a Hann-tapered DFT at the beat frequency;
//! - the autocorrelation at [`ACF_LAGS`] fixed lags (every [`ACF_STEP`] samples).
//!
//! Used by `cardiotwin baseline` (ridge regression on these features beside the neural
//! posterior: is a weak biomarker the signal's information or the estimator's?).

use crate::MODEL_RATE_HZ;

/// Harmonics of the beat frequency in the shape features (the fundamental included).
pub const HARMONICS: usize = 6;
/// Fixed autocorrelation lags.
pub const ACF_LAGS: usize = 16;
/// Spacing of the fixed lags, samples at [`MODEL_RATE_HZ`] (96 ms).
pub const ACF_STEP: usize = 12;
/// Phase bins of the folded mean beat.
pub const FOLD_BINS: usize = 32;
/// Lowest and highest heart rate looked for, bpm (the prior's 40–150 with margin).
pub const HR_RANGE_BPM: (f32, f32) = (35.0, 170.0);
/// Shortest window the features are defined on: two periods of the slowest rate.
pub const MIN_WINDOW: usize = 2 * (60 * MODEL_RATE_HZ as usize) / 35 + 2;

/// Longest window the features are defined on (one model window).
pub const MAX_WINDOW: usize = crate::WINDOW_LEN;

/// Number of features in [`PulseFeatures::to_array`].
pub const N_FEATURES: usize = 9 + 3 * (HARMONICS - 1) + ACF_LAGS;

/// Why features could not be computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FeatureError {
    /// Fewer samples than [`MIN_WINDOW`].
    TooShort {
        /// Samples given.
        len: usize,
    },
    /// More samples than [`MAX_WINDOW`] (the features' working buffers hold that many).
    TooLong {
        /// Samples given.
        len: usize,
    },
    /// A sample is NaN or infinite.
    NotFinite {
        /// Its index.
        index: usize,
    },
    /// The window is constant: no pulse.
    Flat,
}

/// The features of one window (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PulseFeatures {
    /// Window mean.
    pub mean: f32,
    /// Window standard deviation.
    pub sd: f32,
    /// Largest minus smallest sample.
    pub peak_to_peak: f32,
    /// Beat period, s.
    pub period_s: f32,
    /// 60 / period, bpm.
    pub hr_bpm: f32,
    /// Normalised autocorrelation at the beat period (1 = perfectly periodic).
    pub periodicity: f32,
    /// Largest minus smallest value of the folded mean beat.
    pub beat_amplitude: f32,
    /// Foot (minimum) to peak (maximum) of the mean beat, s.
    pub upstroke_s: f32,
    /// Amplitude of the fundamental.
    pub fundamental: f32,
    /// Harmonics 2..=HARMONICS: amplitude relative to the fundamental.
    pub harmonic_ratio: [f32; HARMONICS - 1],
    /// Harmonics 2..=HARMONICS: cos of the phase relative to k × the fundamental's.
    pub harmonic_cos: [f32; HARMONICS - 1],
    /// Harmonics 2..=HARMONICS: sin of that phase.
    pub harmonic_sin: [f32; HARMONICS - 1],
    /// Normalised autocorrelation at lags ACF_STEP, 2·ACF_STEP, … samples.
    pub acf: [f32; ACF_LAGS],
}

impl PulseFeatures {
    /// All features as one vector, in the documented order: mean, sd, peak_to_peak,
    /// period_s, hr_bpm, periodicity, beat_amplitude, upstroke_s, fundamental, the
    /// ratios, cosines and sines of harmonics 2..=HARMONICS, then the fixed-lag
    /// autocorrelation.
    pub fn to_array(&self) -> [f32; N_FEATURES] {
        let mut out = [0.0; N_FEATURES];
        let head = [
            self.mean,
            self.sd,
            self.peak_to_peak,
            self.period_s,
            self.hr_bpm,
            self.periodicity,
            self.beat_amplitude,
            self.upstroke_s,
            self.fundamental,
        ];
        let tails: [&[f32]; 4] = [
            &self.harmonic_ratio,
            &self.harmonic_cos,
            &self.harmonic_sin,
            &self.acf,
        ];
        for (o, v) in out
            .iter_mut()
            .zip(head.iter().chain(tails.into_iter().flatten()))
        {
            *o = *v;
        }
        out
    }
}

/// Shortest and longest beat lag looked for, samples at [`MODEL_RATE_HZ`]: the floor
/// of 60 fs / 170 bpm and the ceiling of 60 fs / 35 bpm.
const LAG_LO: usize = 60 * MODEL_RATE_HZ as usize / 170;
const LAG_HI: usize = (60 * MODEL_RATE_HZ as usize).div_ceil(35);
/// The coarse search of the beat lag runs on every `DECIMATE`-th sample of the centred
/// window, at lags that are multiples of `DECIMATE`: 1/16 of the full search's
/// products. Its winner is refined at every lag and every sample, so the period and
/// periodicity reported are the full-resolution ones. (The full search cost ~0.4 M
/// instructions per window on the Cortex-M4F, where the whole inference has 20 M.)
const DECIMATE: usize = 4;
/// Lags either side of a coarse winner searched at full resolution (half the coarse
/// step), followed uphill for at most as many more.
const REFINE: usize = DECIMATE / 2;

/// Mean lagged product of `y` at `lag` over the overlap, divided by `var`. (Not
/// inlined: its six call sites would each carry an unrolled copy into the wearable's
/// flash.)
#[inline(never)]
fn acf_at(y: &[f32], var: f32, lag: usize) -> f32 {
    let lagged = y.get(lag..).unwrap_or(&[]);
    if lagged.is_empty() {
        return 0.0;
    }
    let mut s = 0.0f32;
    for (a, b) in y.iter().zip(lagged) {
        s += a * b;
    }
    s / lagged.len() as f32 / var
}

/// The full-resolution peak of the autocorrelation of the centred window `yc` within
/// `REFINE` lags of `centre` (inside `LAG_LO..=LAG_HI`, followed uphill for at most
/// `REFINE` more lags), parabolically interpolated: (lag, value).
fn refine_peak(yc: &[f32], var: f32, centre: usize) -> (f32, f32) {
    let lo = centre.saturating_sub(REFINE).max(LAG_LO);
    let hi = (centre + REFINE).min(LAG_HI);
    let (mut best, mut best_v) = argmax(lo..=hi, |lag| acf_at(yc, var, lag));
    // A winner at the edge of the refined range: follow the slope.
    let mut steps = 0;
    while steps < REFINE && (best == lo && best > LAG_LO || best == hi && best < LAG_HI) {
        let next = if best == lo { best - 1 } else { best + 1 };
        let v = acf_at(yc, var, next);
        if v <= best_v {
            break;
        }
        best = next;
        best_v = v;
        steps += 1;
    }
    // Parabola through the neighbours (inside the search range only).
    if best > LAG_LO && best < LAG_HI {
        let a = acf_at(yc, var, best - 1);
        let c = acf_at(yc, var, best + 1);
        let den = a - 2.0 * best_v + c;
        if den < 0.0 {
            let d = (0.5 * (a - c) / den).clamp(-0.5, 0.5);
            return (best as f32 + d, best_v - 0.25 * (a - c) * d);
        }
    }
    (best as f32, best_v)
}

/// The lag (a multiple of `DECIMATE`, in `lo..=hi` within the search range) where
/// the autocorrelation of the decimated centred window `dec` peaks.
fn coarse_peak(dec: &[f32], var: f32, lo: usize, hi: usize) -> usize {
    let first = lo.max(LAG_LO).div_ceil(DECIMATE);
    let last = hi.min(LAG_HI) / DECIMATE;
    argmax(first..=last, |l| acf_at(dec, var, l)).0 * DECIMATE
}

/// The first `k` in `ks` where `f` is largest, and that value (the range's start and
/// −∞ when `f` is NaN throughout).
fn argmax(ks: core::ops::RangeInclusive<usize>, f: impl Fn(usize) -> f32) -> (usize, f32) {
    let mut best = (*ks.start(), f32::NEG_INFINITY);
    for k in ks {
        let v = f(k);
        if v > best.1 {
            best = (k, v);
        }
    }
    best
}

/// Sine and cosine of `x` for |x| ≤ π (Taylor series to x¹⁵ after halving the argument
/// twice: within 5e-7 of libm's). Plain `f32` arithmetic, so the host and the wearable
/// agree to the bit.
fn sin_cos(x: f32) -> (f32, f32) {
    let h = x * 0.25;
    let h2 = h * h;
    let mut s = 1.0f32;
    let mut c = 1.0f32;
    // Horner, from the highest term.
    for k in (1..=7).rev() {
        let k = k as f32;
        s = 1.0 - h2 / ((2.0 * k) * (2.0 * k + 1.0)) * s;
        c = 1.0 - h2 / ((2.0 * k - 1.0) * (2.0 * k)) * c;
    }
    let (mut sn, mut cs) = (h * s, c);
    // Two doublings: sin 2a = 2 sin a cos a, cos 2a = 1 − 2 sin² a.
    for _ in 0..2 {
        let s2 = 2.0 * sn * cs;
        cs = 1.0 - 2.0 * sn * sn;
        sn = s2;
    }
    (sn, cs)
}

/// The rhythm, mean beat and harmonic content of a window: everything of the features
/// except the harmonic phases and the fixed-lag autocorrelation, and all the
/// signal-quality checks need (`crate::quality`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pulse {
    /// Window mean.
    pub mean: f32,
    /// Window variance.
    pub var: f32,
    /// Smallest and largest sample.
    pub range: (f32, f32),
    /// Beat period, samples (fractional).
    pub lag: f32,
    /// Normalised autocorrelation at the beat period.
    pub periodicity: f32,
    /// Largest minus smallest value of the folded mean beat.
    pub beat_amplitude: f32,
    /// Phase bins from the mean beat's foot (minimum) to its peak (maximum).
    pub rise_bins: usize,
    /// The folded mean beat, [`FOLD_BINS`] phase bins.
    pub beat: [f32; FOLD_BINS],
    /// Hann-tapered DFT at k / period, k = 1..=HARMONICS: real parts.
    pub re: [f32; HARMONICS],
    /// Imaginary parts.
    pub im: [f32; HARMONICS],
}

impl Pulse {
    /// Amplitude of harmonic `k` (0 = the fundamental); Hann's coherent gain is 1/2,
    /// so amplitude = 2|X| / (n/2).
    pub fn amplitude(&self, k: usize, n: usize) -> f32 {
        match (self.re.get(k), self.im.get(k)) {
            (Some(r), Some(i)) => 4.0 * libm::sqrtf(r * r + i * i) / n as f32,
            _ => 0.0,
        }
    }
}

/// [`Pulse`] of `window` (model-rate samples, [`MODEL_RATE_HZ`]; at most
/// [`MAX_WINDOW`]).
pub fn pulse(window: &[f32]) -> Result<Pulse, FeatureError> {
    let len = window.len();
    if len < MIN_WINDOW {
        return Err(FeatureError::TooShort { len });
    }
    if len > MAX_WINDOW {
        return Err(FeatureError::TooLong { len });
    }
    if let Some(index) = window.iter().position(|v| !v.is_finite()) {
        return Err(FeatureError::NotFinite { index });
    }
    let n = len as f32;
    let mean = window.iter().sum::<f32>() / n;
    // The centred window (the autocorrelation's and the DFT's input) and every
    // DECIMATE-th sample of it (the coarse search's).
    let mut yc = [0.0f32; MAX_WINDOW];
    let mut dec = [0.0f32; MAX_WINDOW / DECIMATE];
    let yc = &mut yc[..len];
    for (c, &v) in yc.iter_mut().zip(window) {
        *c = v - mean;
    }
    let n_dec = len.div_ceil(DECIMATE);
    for (d, &c) in dec.iter_mut().zip(yc.iter().step_by(DECIMATE)) {
        *d = c;
    }
    let dec = &dec[..n_dec];
    let var = yc.iter().map(|c| c * c).sum::<f32>() / n;
    let (lo_v, hi_v) = window
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    if var <= 0.0 || hi_v <= lo_v {
        return Err(FeatureError::Flat);
    }

    // Rhythm: the strongest autocorrelation peak among the plausible beat lags, coarse
    // then refined.
    let (mut lag, mut periodicity) = refine_peak(yc, var, coarse_peak(dec, var, LAG_LO, LAG_HI));
    // A clean periodic window correlates as well at 2, 3 or 4 periods as at one: take
    // the shortest submultiple of the peak that is (almost) as strong.
    for k in [4.0f32, 3.0, 2.0] {
        let sub = libm::roundf(lag / k) as usize;
        if sub.saturating_sub(3) >= LAG_LO {
            let (l2, v2) = refine_peak(yc, var, coarse_peak(dec, var, sub - 3, sub + 3));
            if v2 >= 0.85 * periodicity {
                lag = l2;
                periodicity = v2;
                break;
            }
        }
    }

    // The mean beat: fold at the (fractional) period, the phase carried sample to
    // sample.
    let mut sum = [0.0f32; FOLD_BINS];
    let mut count = [0u32; FOLD_BINS];
    let mut at = 0.0f32;
    for &v in window.iter() {
        let b = ((at / lag * FOLD_BINS as f32) as usize).min(FOLD_BINS - 1);
        sum[b] += v;
        count[b] += 1;
        at += 1.0;
        if at >= lag {
            at -= lag;
        }
    }
    let mut beat = [0.0f32; FOLD_BINS];
    for b in 0..FOLD_BINS {
        beat[b] = if count[b] > 0 {
            sum[b] / count[b] as f32
        } else {
            mean
        };
    }
    let (mut i_min, mut i_max) = (0, 0);
    for b in 1..FOLD_BINS {
        if beat[b] < beat[i_min] {
            i_min = b;
        }
        if beat[b] > beat[i_max] {
            i_max = b;
        }
    }

    // Shape: Hann-tapered DFT at k / period. The taper is applied in place (the
    // autocorrelation is done with `yc`), then each harmonic's phasor is rotated
    // sample to sample (one complex product) instead of evaluating a sine and a
    // cosine per sample and harmonic.
    let two_pi = 2.0 * core::f32::consts::PI;
    let (t_sin, t_cos) = sin_cos(two_pi / (n - 1.0));
    let mut tz = (1.0f32, 0.0f32);
    for c in yc.iter_mut() {
        *c *= 0.5 - 0.5 * tz.0;
        tz = (tz.0 * t_cos - tz.1 * t_sin, tz.0 * t_sin + tz.1 * t_cos);
    }
    let mut re = [0.0f32; HARMONICS];
    let mut im = [0.0f32; HARMONICS];
    for k in 0..HARMONICS {
        // The angle per sample, 2π (k + 1) / lag, wrapped into [−π, π].
        let cycles = (k + 1) as f32 / lag;
        let (sn, cs) = sin_cos(two_pi * (cycles - libm::roundf(cycles)));
        let (mut zr, mut zi) = (1.0f32, 0.0f32);
        let (mut r, mut i) = (0.0f32, 0.0f32);
        for &y in yc.iter() {
            r += y * zr;
            i -= y * zi;
            (zr, zi) = (zr * cs - zi * sn, zr * sn + zi * cs);
        }
        re[k] = r;
        im[k] = i;
    }
    Ok(Pulse {
        mean,
        var,
        range: (lo_v, hi_v),
        lag,
        periodicity,
        beat_amplitude: beat[i_max] - beat[i_min],
        rise_bins: (i_max + FOLD_BINS - i_min) % FOLD_BINS,
        beat,
        re,
        im,
    })
}

/// The features of `window` (model-rate samples, [`MODEL_RATE_HZ`]).
pub fn pulse_features(window: &[f32]) -> Result<PulseFeatures, FeatureError> {
    let p = pulse(window)?;
    let len = window.len();
    let period_s = p.lag / MODEL_RATE_HZ as f32;
    let phase = |k: usize| libm::atan2f(p.im[k], p.re[k]);
    let fundamental = p.amplitude(0, len);
    let mut harmonic_ratio = [0.0; HARMONICS - 1];
    let mut harmonic_cos = [0.0; HARMONICS - 1];
    let mut harmonic_sin = [0.0; HARMONICS - 1];
    for k in 1..HARMONICS {
        harmonic_ratio[k - 1] = if fundamental > 0.0 {
            p.amplitude(k, len) / fundamental
        } else {
            0.0
        };
        let psi = phase(k) - (k + 1) as f32 * phase(0);
        harmonic_cos[k - 1] = libm::cosf(psi);
        harmonic_sin[k - 1] = libm::sinf(psi);
    }
    let mut yc = [0.0f32; MAX_WINDOW];
    for (c, &v) in yc.iter_mut().zip(window) {
        *c = v - p.mean;
    }
    let mut acf_fixed = [0.0; ACF_LAGS];
    for (j, a) in acf_fixed.iter_mut().enumerate() {
        *a = acf_at(&yc[..len], p.var, (j + 1) * ACF_STEP);
    }
    Ok(PulseFeatures {
        mean: p.mean,
        sd: libm::sqrtf(p.var),
        peak_to_peak: p.range.1 - p.range.0,
        period_s,
        hr_bpm: 60.0 / period_s,
        periodicity: p.periodicity,
        beat_amplitude: p.beat_amplitude,
        upstroke_s: p.rise_bins as f32 / FOLD_BINS as f32 * period_s,
        fundamental,
        harmonic_ratio,
        harmonic_cos,
        harmonic_sin,
        acf: acf_fixed,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::WINDOW_LEN;

    /// A pulse train at `bpm`: a fast upstroke over `rise` of the beat, then an
    /// exponential-like fall, starting at phase `phase0` of the beat.
    fn pulse(bpm: f32, rise: f32, phase0: f32) -> [f32; WINDOW_LEN] {
        let mut w = [0.0; WINDOW_LEN];
        let period = 60.0 / bpm;
        for (i, v) in w.iter_mut().enumerate() {
            let t = i as f32 / MODEL_RATE_HZ as f32;
            let p = libm::fmodf(t / period + phase0, 1.0);
            *v = if p < rise {
                80.0 + 40.0 * p / rise
            } else {
                80.0 + 40.0 * libm::expf(-(p - rise) * 4.0)
            };
        }
        w
    }

    #[test]
    fn the_heart_rate_of_a_pulse_train_is_found_to_a_tenth_of_a_beat() {
        for bpm in [40.0f32, 55.0, 75.0, 96.0, 120.0, 150.0] {
            let f = pulse_features(&pulse(bpm, 0.15, 0.3)).unwrap();
            // Measured: at most 0.037 bpm off (75 and 96 bpm).
            assert!(
                (f.hr_bpm - bpm).abs() < 0.1,
                "{bpm} bpm read as {}",
                f.hr_bpm
            );
            assert!(f.periodicity > 0.9, "{bpm}: periodicity {}", f.periodicity);
        }
    }

    #[test]
    fn a_double_humped_pulse_is_not_read_at_half_its_rate() {
        // A second, smaller hump half a beat later (a dicrotic-like wave).
        let mut w = pulse(60.0, 0.1, 0.0);
        let b = pulse(120.0, 0.1, 0.0);
        for (x, y) in w.iter_mut().zip(b) {
            *x += 0.6 * (y - 80.0);
        }
        let f = pulse_features(&w).unwrap();
        assert!((f.hr_bpm - 60.0).abs() < 0.5, "read {}", f.hr_bpm);
    }

    #[test]
    fn features_do_not_depend_on_where_the_window_starts() {
        let a = pulse_features(&pulse(72.0, 0.2, 0.0)).unwrap();
        let b = pulse_features(&pulse(72.0, 0.2, 0.37)).unwrap();
        // Measured: 72.008 against 72.188 bpm (0.25 %). The parabola through the
        // autocorrelation's peak sees this sawtooth's jump at another phase.
        assert!(
            (a.hr_bpm - b.hr_bpm).abs() < 0.2,
            "{} vs {}",
            a.hr_bpm,
            b.hr_bpm
        );
        assert!((a.upstroke_s - b.upstroke_s).abs() <= a.period_s / FOLD_BINS as f32 + 1e-6);
        for k in 0..HARMONICS - 1 {
            assert!(
                (a.harmonic_ratio[k] - b.harmonic_ratio[k]).abs() < 0.03,
                "ratio {k}"
            );
            // Same relative phase: the angle between them is small.
            let dot = a.harmonic_cos[k] * b.harmonic_cos[k] + a.harmonic_sin[k] * b.harmonic_sin[k];
            assert!(dot > 0.95, "phase {k}: cos difference {dot}");
        }
    }

    #[test]
    fn the_upstroke_time_and_amplitudes_are_those_of_the_pulse() {
        // 75 bpm, upstroke over 20 % of 0.8 s = 160 ms, amplitude 40.
        let f = pulse_features(&pulse(75.0, 0.2, 0.1)).unwrap();
        assert!(
            (f.upstroke_s - 0.16).abs() <= 0.8 / FOLD_BINS as f32 + 1e-3,
            "{}",
            f.upstroke_s
        );
        assert!(
            (f.beat_amplitude - 40.0).abs() < 4.0,
            "{}",
            f.beat_amplitude
        );
        assert!((f.peak_to_peak - 40.0).abs() < 0.5, "{}", f.peak_to_peak);
        // A pure sinusoid of amplitude 10: the fundamental is 10, harmonics vanish.
        let mut s = [0.0f32; WINDOW_LEN];
        for (i, v) in s.iter_mut().enumerate() {
            *v = 5.0 + 10.0 * libm::sinf(2.0 * core::f32::consts::PI * 1.25 * i as f32 / 125.0);
        }
        let f = pulse_features(&s).unwrap();
        assert!((f.fundamental - 10.0).abs() < 0.3, "{}", f.fundamental);
        assert!(
            f.harmonic_ratio.iter().all(|r| *r < 0.05),
            "{:?}",
            f.harmonic_ratio
        );
        assert!((f.mean - 5.0).abs() < 0.2);
    }

    #[test]
    fn sin_cos_is_within_1e6_of_libm_over_minus_pi_to_pi() {
        let mut worst = 0.0f32;
        for i in -1000..=1000 {
            let x = i as f32 * core::f32::consts::PI / 1000.0;
            let (s, c) = sin_cos(x);
            worst = worst
                .max((s - libm::sinf(x)).abs())
                .max((c - libm::cosf(x)).abs());
        }
        // Measured: 4.8e-7 (one ulp near ±1 after the doublings).
        assert!(worst < 1e-6, "{worst}");
    }

    /// The coarse-then-refined search finds the lag the exhaustive full-resolution
    /// search finds, on noisy pulses over the prior's heart rates.
    #[test]
    fn the_coarse_search_finds_the_exhaustive_search_peak() {
        let mut s = 0x2545_F491u32;
        let mut noise = || {
            s ^= s << 13;
            s ^= s >> 17;
            s ^= s << 5;
            s as f32 / u32::MAX as f32 - 0.5
        };
        for (i, bpm) in [38.0f32, 47.0, 61.0, 75.0, 88.0, 103.0, 127.0, 139.0, 149.0]
            .into_iter()
            .enumerate()
        {
            let mut w = pulse(bpm, 0.12 + 0.04 * i as f32, 0.1 * i as f32);
            for v in w.iter_mut() {
                *v += 8.0 * noise();
            }
            let p = super::pulse(&w).unwrap();
            let mean = p.mean;
            let yc: [f32; WINDOW_LEN] = core::array::from_fn(|i| w[i] - mean);
            let (best, _) = (LAG_LO..=LAG_HI)
                .map(|l| (l, acf_at(&yc, p.var, l)))
                .fold((0, f32::NEG_INFINITY), |a, b| if b.1 > a.1 { b } else { a });
            // The exhaustive peak or one of its submultiples (the search takes the
            // shortest that correlates almost as well).
            let ok = [1.0f32, 2.0, 3.0, 4.0]
                .iter()
                .any(|k| (p.lag * k - best as f32).abs() <= 1.0 + *k);
            assert!(ok, "{bpm} bpm: lag {} against the exhaustive {best}", p.lag);
            assert!(
                (60.0 * MODEL_RATE_HZ as f32 / p.lag - bpm).abs() < 0.5,
                "{bpm}: {}",
                p.lag
            );
        }
    }

    #[test]
    fn bad_windows_are_errors() {
        assert_eq!(
            pulse_features(&[1.0; 100]),
            Err(FeatureError::TooShort { len: 100 })
        );
        assert_eq!(pulse_features(&[1.0; WINDOW_LEN]), Err(FeatureError::Flat));
        assert_eq!(
            pulse_features(&[1.0; WINDOW_LEN + 1]),
            Err(FeatureError::TooLong {
                len: WINDOW_LEN + 1
            })
        );
        let mut w = pulse(70.0, 0.2, 0.0);
        w[17] = f32::NAN;
        assert_eq!(
            pulse_features(&w),
            Err(FeatureError::NotFinite { index: 17 })
        );
        assert_eq!(pulse(70.0, 0.2, 0.0).len(), WINDOW_LEN);
        assert_eq!(
            pulse_features(&pulse(70.0, 0.2, 0.0))
                .unwrap()
                .to_array()
                .len(),
            N_FEATURES
        );
    }
}
