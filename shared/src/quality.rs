//! Signal quality of one preprocessed window, and whether several channels agree: the
//! first half of the out-of-distribution guard (the second, the embedding's distance
//! from the training set, needs the model). Runs the same on the host (`infer`) and on
//! the wearable: no allocation, `f32`, `libm`.
//!
//! Each check reads a property every genuine pulse has and a broken input lacks:
//!
//! | check | genuine pulse | flags |
//! |---|---|---|
//! | periodicity (autocorrelation at the beat period) | ≥ [`Thresholds::min_periodicity`] | white noise, motion, a flat line with spikes |
//! | heart rate inside the search range, away from its ends | 35–170 bpm | a rate error of the declared sampling rate (×10 or ÷10) |
//! | excess kurtosis | ≤ [`Thresholds::max_kurtosis`] | spikes on a flat line, single artefacts |
//! | PPG/APW upstroke (foot → peak) as a fraction of the beat | < [`Thresholds::max_upstroke_fraction`] | an inverted or time-reversed PPG/APW (the fall becomes the rise) |
//! | rise skewness of the window ([`rise_skewness`]) and, for the BCG, of its mean beat ([`beat_rise_skewness`]) | above `min_rise_skewness_*`, `min_beat_rise_skewness_bcg` | an inverted or time-reversed signal |
//! | skewness of the PPG's/APW's mean beat | ≥ `min_beat_skewness_*` | an inverted PPG/APW, a BCG in the PPG slot |
//! | channels' heart rates (in [`agreement`]) | within [`Thresholds::hr_agreement_bpm`] or [`Thresholds::hr_agreement_rel`] | a signal in the wrong slot, a channel from another recording |
//!
//! The thresholds ([`Thresholds::DEFAULT`]) were set on simulated validation windows
//! through the measurement model (`cardiotwin quality`, `docs/notes/signal-quality.md`),
//! where their false-alarm and detection rates are stated: each at or beyond the 1 %
//! quantile of the genuine windows. The largest harmonic-to-fundamental ratio is
//! reported but not checked: it exceeds 1 on 5 % of genuine windows (where the
//! autocorrelation picks twice the period), so it cannot flag a wrong signal without
//! flagging genuine ones. The shape checks catch part of the BCG's corruptions and of
//! a BCG in the PPG slot (their statistics overlap the genuine windows' over the
//! prior; `docs/notes/signal-quality.md` gives the rates); the rest is the embedding
//! distance's job.
//!
//! Cost on the Cortex-M4F: ~0.24 M instructions per window (`qemu-infer`'s
//! `quality` stage), most of it the beat-period search, coarse on every fourth sample
//! and then refined (`features::pulse`).

use crate::MODEL_RATE_HZ;
use crate::SignalKind;
use crate::features::{FOLD_BINS, FeatureError, HARMONICS, HR_RANGE_BPM, pulse};

/// Limits of a genuine window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Thresholds {
    /// Lowest periodicity, PPG and APW.
    pub min_periodicity: f32,
    /// Lowest periodicity, BCG (a noisier, multi-peaked beat).
    pub min_periodicity_bcg: f32,
    /// Heart rates this close (relative) to the ends of the search range are flagged.
    pub hr_edge_rel: f32,
    /// Highest excess kurtosis.
    pub max_kurtosis: f32,
    /// Highest upstroke fraction of the beat, PPG and APW.
    pub max_upstroke_fraction: f32,
    /// Lowest rise skewness ([`rise_skewness`]) of a PPG: a pulse rises faster than
    /// it falls, an inverted or time-reversed one the other way round.
    pub min_rise_skewness_ppg: f32,
    /// The same for the APW.
    pub min_rise_skewness_apw: f32,
    /// The same for the BCG (its I–J–K complex rises to J faster than it falls).
    pub min_rise_skewness_bcg: f32,
    /// Lowest skewness of the BCG's folded mean beat's differences
    /// ([`beat_rise_skewness`]): the same rule with the noise averaged out.
    pub min_beat_rise_skewness_bcg: f32,
    /// Lowest skewness of a PPG's folded mean beat's values: a narrow systolic peak
    /// above a broad floor skews positive; inverted, or a BCG in its slot, it does
    /// not.
    pub min_beat_skewness_ppg: f32,
    /// The same for the APW.
    pub min_beat_skewness_apw: f32,
    /// Highest ratio of a third or higher harmonic to the fundamental (when it also
    /// outweighs the second), PPG and APW.
    pub max_harmonic_ratio: f32,
    /// Channels agree if their heart rates differ by at most this (bpm) …
    pub hr_agreement_bpm: f32,
    /// … or by at most this fraction of the lower one.
    pub hr_agreement_rel: f32,
}

impl Thresholds {
    /// The documented defaults (`docs/notes/signal-quality.md`).
    pub const DEFAULT: Thresholds = Thresholds {
        min_periodicity: 0.5,
        min_periodicity_bcg: 0.3,
        hr_edge_rel: 0.03,
        max_kurtosis: 8.0,
        // The genuine 99 % quantiles: PPG 0.75, APW 0.72 (`cardiotwin quality`).
        max_upstroke_fraction: 0.76,
        // Just below the genuine 1 % quantiles through the measurement model on the
        // validation split: PPG −0.308, APW −0.622 (`cardiotwin quality --split val`;
        // wander, motion and 1/f noise at the lowest SNRs flatten the statistic).
        min_rise_skewness_ppg: -0.35,
        min_rise_skewness_apw: -0.65,
        // Below the genuine 1 % quantiles on validation (session 24): BCG rise
        // −0.358, BCG beat rise −0.468, PPG beat skewness 0.267, APW 0.214.
        min_rise_skewness_bcg: -0.40,
        min_beat_rise_skewness_bcg: -0.50,
        min_beat_skewness_ppg: 0.25,
        min_beat_skewness_apw: 0.19,
        // The genuine 99 % quantiles: PPG 1.39, APW 1.35.
        max_harmonic_ratio: 1.5,
        hr_agreement_bpm: 5.0,
        hr_agreement_rel: 0.08,
    };
}

/// What the checks found wrong (bit flags).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Flags(pub u8);

impl Flags {
    /// The window is not periodic enough to hold a pulse.
    pub const NOT_PERIODIC: u8 = 1 << 0;
    /// The heart rate is at the end of the search range (rate error?).
    pub const RATE_AT_LIMIT: u8 = 1 << 1;
    /// Spiky (heavy-tailed) samples.
    pub const SPIKY: u8 = 1 << 2;
    /// The rise is slower than the fall: inverted or time-reversed.
    pub const REVERSED: u8 = 1 << 3;
    /// Features could not be computed (flat, too short, not finite).
    pub const NO_FEATURES: u8 = 1 << 4;
    /// A third or higher harmonic outweighs both the fundamental and the second: the
    /// "beat" holds several beats (a rate error).
    pub const SEVERAL_BEATS: u8 = 1 << 5;
    /// The mean beat's values skew the wrong way for this signal: inverted, or
    /// another signal in its slot (a BCG given as the PPG).
    pub const SKEWED: u8 = 1 << 6;

    /// Every flag with its name, in bit order.
    pub const NAMES: [(u8, &'static str); 7] = [
        (Self::NOT_PERIODIC, "not_periodic"),
        (Self::RATE_AT_LIMIT, "rate_at_limit"),
        (Self::SPIKY, "spiky"),
        (Self::REVERSED, "reversed"),
        (Self::NO_FEATURES, "no_features"),
        (Self::SEVERAL_BEATS, "several_beats"),
        (Self::SKEWED, "skewed"),
    ];

    /// No check failed.
    pub const fn ok(self) -> bool {
        self.0 == 0
    }

    /// Whether `flag` is set.
    pub const fn has(self, flag: u8) -> bool {
        self.0 & flag != 0
    }
}

/// The quality of one window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quality {
    /// Heart rate from the autocorrelation, bpm (NaN without features).
    pub hr_bpm: f32,
    /// Autocorrelation at the beat period.
    pub periodicity: f32,
    /// Periodic-to-aperiodic power, dB: `10 log10(ρ / (1 − ρ))` for periodicity ρ
    /// (signal plus independent noise gives ρ = S / (S + N)).
    pub snr_db: f32,
    /// Excess kurtosis of the samples.
    pub kurtosis: f32,
    /// Foot-to-peak time over the beat period.
    pub upstroke_fraction: f32,
    /// Largest harmonic-to-fundamental amplitude ratio (reported, not checked).
    pub max_harmonic_ratio: f32,
    /// Skewness of the window's 32 ms differences ([`rise_skewness`]).
    pub rise_skewness: f32,
    /// Skewness of the window's samples ([`skewness`]).
    pub skewness: f32,
    /// Skewness of the folded mean beat's bin-to-bin differences, taken round the
    /// cycle ([`beat_rise_skewness`]): the rise skewness with the noise averaged out.
    pub beat_rise_skewness: f32,
    /// Skewness of the folded mean beat's values.
    pub beat_skewness: f32,
    /// Power of the 32 ms differences over the window's variance (how much of the
    /// window moves faster than a beat).
    pub roughness: f32,
    /// Failed checks.
    pub flags: Flags,
}

/// Checks one preprocessed window of `kind` (any affine scaling; model rate).
pub fn assess(kind: SignalKind, window: &[f32], t: &Thresholds) -> Quality {
    let (skew, kurtosis, var) = moments(window.iter().copied());
    let lagged = window.get(RISE_LAG..).unwrap_or(&[]);
    let (rise, _, diff_var) = moments(lagged.iter().zip(window).map(|(a, b)| a - b));
    let roughness = diff_var / var;
    let f = match pulse(window) {
        Ok(f) => f,
        Err(
            FeatureError::TooShort { .. }
            | FeatureError::TooLong { .. }
            | FeatureError::NotFinite { .. }
            | FeatureError::Flat,
        ) => {
            return Quality {
                hr_bpm: f32::NAN,
                periodicity: 0.0,
                snr_db: f32::NEG_INFINITY,
                kurtosis,
                upstroke_fraction: f32::NAN,
                max_harmonic_ratio: f32::NAN,
                rise_skewness: rise,
                skewness: skew,
                beat_rise_skewness: f32::NAN,
                beat_skewness: f32::NAN,
                roughness,
                flags: Flags(Flags::NO_FEATURES),
            };
        }
    };
    let hr_bpm = 60.0 * MODEL_RATE_HZ as f32 / f.lag;
    let rho = f.periodicity.clamp(0.0, 1.0 - 1e-6);
    let snr_db = if rho > 0.0 {
        10.0 * libm::log10f(rho / (1.0 - rho))
    } else {
        f32::NEG_INFINITY
    };
    let upstroke_fraction = f.rise_bins as f32 / FOLD_BINS as f32;
    let fundamental = f.amplitude(0, window.len());
    let mut ratio = [0.0f32; HARMONICS - 1];
    for (k, r) in ratio.iter_mut().enumerate() {
        if fundamental > 0.0 {
            *r = f.amplitude(k + 1, window.len()) / fundamental;
        }
    }
    let max_harmonic_ratio = ratio.iter().copied().fold(0.0f32, f32::max);
    let beat_rise_skewness = beat_rise_skewness(&f.beat);
    let beat_skewness = moments(f.beat.iter().copied()).0;
    let mut flags = 0u8;
    let min_p = match kind {
        SignalKind::Bcg => t.min_periodicity_bcg,
        SignalKind::Ppg | SignalKind::Apw => t.min_periodicity,
    };
    if f.periodicity.is_nan() || f.periodicity < min_p {
        flags |= Flags::NOT_PERIODIC;
    }
    let (lo, hi) = HR_RANGE_BPM;
    if !(hr_bpm >= lo * (1.0 + t.hr_edge_rel) && hr_bpm <= hi * (1.0 - t.hr_edge_rel)) {
        flags |= Flags::RATE_AT_LIMIT;
    }
    if kurtosis.is_nan() || kurtosis > t.max_kurtosis {
        flags |= Flags::SPIKY;
    }
    let reversed = match kind {
        SignalKind::Ppg | SignalKind::Apw => {
            let min_rise = if kind == SignalKind::Apw {
                t.min_rise_skewness_apw
            } else {
                t.min_rise_skewness_ppg
            };
            upstroke_fraction.is_nan()
                || upstroke_fraction >= t.max_upstroke_fraction
                || rise.is_nan()
                || rise < min_rise
        }
        SignalKind::Bcg => {
            rise.is_nan()
                || rise < t.min_rise_skewness_bcg
                || beat_rise_skewness.is_nan()
                || beat_rise_skewness < t.min_beat_rise_skewness_bcg
        }
    };
    if reversed {
        flags |= Flags::REVERSED;
    }
    let min_beat_skew = match kind {
        SignalKind::Ppg => t.min_beat_skewness_ppg,
        SignalKind::Apw => t.min_beat_skewness_apw,
        SignalKind::Bcg => f32::NEG_INFINITY,
    };
    if beat_skewness.is_nan() || beat_skewness < min_beat_skew {
        flags |= Flags::SKEWED;
    }
    // Harmonic k + 2 (k ≥ 1) the strongest, stronger than fundamental and second. A
    // strong second alone is a double-humped pulse or the period read twice too long.
    let h = &ratio;
    let second = h[0];
    if kind != SignalKind::Bcg
        && h[1..]
            .iter()
            .any(|&r| r > t.max_harmonic_ratio && r > second)
    {
        flags |= Flags::SEVERAL_BEATS;
    }
    Quality {
        hr_bpm,
        periodicity: f.periodicity,
        snr_db,
        kurtosis,
        upstroke_fraction,
        max_harmonic_ratio,
        rise_skewness: rise,
        skewness: skew,
        beat_rise_skewness,
        beat_skewness,
        roughness,
        flags: Flags(flags),
    }
}

/// Lag of [`rise_skewness`] at the model rate: 4 samples, 32 ms (shorter than a
/// systolic upstroke, long enough that in-band noise does not dominate the
/// differences).
pub const RISE_LAG: usize = 4;

/// Skewness of the differences `w[t + lag] − w[t]`: positive when the signal rises in
/// short steep stretches and falls in long shallow ones (a PPG's or APW's systolic
/// upstroke and diastolic decay), negative for the same pulse inverted or
/// time-reversed; any affine scaling with a positive gain leaves it unchanged. NaN
/// for a flat or too short window.
pub fn rise_skewness(w: &[f32], lag: usize) -> f32 {
    if lag == 0 {
        return f32::NAN;
    }
    let lagged = w.get(lag..).unwrap_or(&[]);
    moments(lagged.iter().zip(w).map(|(a, b)| a - b)).0
}

/// Skewness of the bin-to-bin differences of a folded mean beat, round the cycle
/// (the last bin to the first included): positive for a beat that rises faster than
/// it falls; an inversion or a time reversal changes its sign.
pub fn beat_rise_skewness(beat: &[f32]) -> f32 {
    let next = beat.iter().cycle().skip(1);
    moments(next.zip(beat).map(|(a, b)| a - b)).0
}

/// Skewness of the samples themselves: positive for a PPG (narrow systolic peaks
/// above a broad diastolic floor), negative for a BCG's deep I and K troughs beside
/// its J; an inversion changes its sign, a time reversal does not, and any affine
/// scaling with a positive gain leaves it unchanged. NaN for a flat or empty window.
pub fn skewness(w: &[f32]) -> f32 {
    moments(w.iter().copied()).0
}

/// Skewness `m3 / m2^1.5`, excess kurtosis `m4 / m2² − 3` and variance `m2` of the
/// values `x` (two passes over the cloned iterator, no allocation; skewness and
/// kurtosis NaN for none or all equal). Not inlined, so that its three uses cost one
/// body each in the wearable's flash.
#[inline(never)]
fn moments(x: impl Iterator<Item = f32> + Clone) -> (f32, f32, f32) {
    let (mut n, mut sum) = (0u32, 0.0f32);
    for v in x.clone() {
        n += 1;
        sum += v;
    }
    if n == 0 {
        return (f32::NAN, f32::NAN, f32::NAN);
    }
    let mean = sum / n as f32;
    let (mut m2, mut m3, mut m4) = (0.0f32, 0.0f32, 0.0f32);
    for v in x {
        let d = v - mean;
        let d2 = d * d;
        m2 += d2;
        m3 += d2 * d;
        m4 += d2 * d2;
    }
    let inv = 1.0 / n as f32;
    let (m2, m3, m4) = (m2 * inv, m3 * inv, m4 * inv);
    if m2 > 0.0 {
        (m3 / (m2 * libm::sqrtf(m2)), m4 / (m2 * m2) - 3.0, m2)
    } else {
        (f32::NAN, f32::NAN, m2)
    }
}

/// Whether the heart rates of several channels agree: every pair within
/// `hr_agreement_bpm` or `hr_agreement_rel` of the lower. Channels without a heart
/// rate are left out; fewer than two channels agree trivially.
pub fn agreement(qualities: &[Quality], t: &Thresholds) -> bool {
    let mut lo = f32::INFINITY;
    let mut hi = f32::NEG_INFINITY;
    for q in qualities.iter().filter(|q| q.hr_bpm.is_finite()) {
        lo = lo.min(q.hr_bpm);
        hi = hi.max(q.hr_bpm);
    }
    if !(lo.is_finite() && hi.is_finite()) {
        return true;
    }
    let d = hi - lo;
    d <= t.hr_agreement_bpm || d <= t.hr_agreement_rel * lo
}

/// Excess kurtosis `m4 / m2² − 3` (0 for a Gaussian, −1.5 for a sine; NaN if flat).
pub fn excess_kurtosis(w: &[f32]) -> f32 {
    moments(w.iter().copied()).1
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{MODEL_RATE_HZ, WINDOW_LEN};

    /// A PPG-like pulse train: a rise over `rise` of the beat, an exponential fall.
    fn pulse(bpm: f32, rise: f32) -> [f32; WINDOW_LEN] {
        let mut w = [0.0; WINDOW_LEN];
        let period = 60.0 / bpm;
        for (i, v) in w.iter_mut().enumerate() {
            let t = i as f32 / MODEL_RATE_HZ as f32;
            let p = libm::fmodf(t / period + 0.3, 1.0);
            *v = if p < rise {
                libm::sinf(core::f32::consts::FRAC_PI_2 * p / rise)
            } else {
                libm::expf(-(p - rise) * 4.0)
            };
        }
        w
    }

    /// Deterministic white noise (xorshift), zero mean, unit-ish variance.
    fn noise(seed: u32) -> [f32; WINDOW_LEN] {
        let mut s = seed.max(1);
        let mut w = [0.0; WINDOW_LEN];
        for v in w.iter_mut() {
            s ^= s << 13;
            s ^= s >> 17;
            s ^= s << 5;
            *v = (s as f32 / u32::MAX as f32) - 0.5;
        }
        w
    }

    const T: Thresholds = Thresholds::DEFAULT;

    #[test]
    fn a_clean_pulse_passes_every_check() {
        for bpm in [45.0, 70.0, 120.0, 150.0] {
            let q = assess(SignalKind::Ppg, &pulse(bpm, 0.2), &T);
            assert!(q.flags.ok(), "{bpm} bpm: {q:?}");
            assert!((q.hr_bpm - bpm).abs() < 1.0, "{bpm}: {}", q.hr_bpm);
            assert!(q.snr_db > 20.0);
        }
    }

    #[test]
    fn white_noise_is_not_periodic() {
        for seed in 1..20 {
            let q = assess(SignalKind::Ppg, &noise(seed), &T);
            assert!(q.flags.has(Flags::NOT_PERIODIC), "seed {seed}: {q:?}");
        }
    }

    #[test]
    fn an_inverted_or_time_reversed_pulse_is_reversed() {
        let w = pulse(70.0, 0.2);
        let mut inv = w;
        inv.iter_mut().for_each(|v| *v = -*v);
        let mut rev = w;
        rev.reverse();
        for (name, x) in [("inverted", inv), ("reversed", rev)] {
            let q = assess(SignalKind::Ppg, &x, &T);
            assert!(q.flags.has(Flags::REVERSED), "{name}: {q:?}");
        }
        // The BCG's rule reads the rise, not the upstroke: a pulse-like BCG passes,
        // inverted or time-reversed it does not.
        assert!(!assess(SignalKind::Bcg, &w, &T).flags.has(Flags::REVERSED));
        for x in [inv, rev] {
            assert!(assess(SignalKind::Bcg, &x, &T).flags.has(Flags::REVERSED));
        }
        // Inverted, a PPG's or APW's mean beat skews the wrong way.
        for kind in [SignalKind::Ppg, SignalKind::Apw] {
            assert!(!assess(kind, &w, &T).flags.has(Flags::SKEWED));
            assert!(assess(kind, &inv, &T).flags.has(Flags::SKEWED), "{kind:?}");
        }
    }

    #[test]
    fn the_rise_skewness_is_positive_for_a_pulse_and_negative_inverted_or_reversed() {
        let w = pulse(70.0, 0.15);
        let r = rise_skewness(&w, RISE_LAG);
        assert!(r > 0.5, "pulse {r}");
        let inv: [f32; WINDOW_LEN] = core::array::from_fn(|i| -w[i]);
        let rev: [f32; WINDOW_LEN] = core::array::from_fn(|i| w[WINDOW_LEN - 1 - i]);
        assert!((rise_skewness(&inv, RISE_LAG) + r).abs() < 1e-4);
        assert!((rise_skewness(&rev, RISE_LAG) + r).abs() < 1e-4);
        // A positive gain and an offset change nothing.
        let scaled: [f32; WINDOW_LEN] = core::array::from_fn(|i| 40.0 * w[i] + 7.0);
        assert!((rise_skewness(&scaled, RISE_LAG) - r).abs() < 1e-3);
        assert!(rise_skewness(&[1.0; 16], RISE_LAG).is_nan());
        assert!(rise_skewness(&[1.0; 3], RISE_LAG).is_nan());
    }

    #[test]
    fn spikes_on_a_flat_line_are_spiky() {
        let mut w = [0.0f32; WINDOW_LEN];
        for k in [100, 333, 517, 800] {
            w[k] = 50.0;
        }
        let q = assess(SignalKind::Ppg, &w, &T);
        assert!(q.flags.has(Flags::SPIKY), "{q:?}");
        assert!(!q.flags.ok());
    }

    #[test]
    fn a_tenfold_rate_error_is_flagged_both_ways() {
        // Declared 10× too slow: 70 bpm reads as 700 bpm; 10× too fast: as 7 bpm.
        for bpm in [700.0, 7.0] {
            let q = assess(SignalKind::Ppg, &pulse(bpm, 0.2), &T);
            assert!(!q.flags.ok(), "{bpm} bpm read as {q:?}");
        }
    }

    #[test]
    fn heart_rates_agree_within_the_tolerance() {
        let q = |hr: f32| Quality {
            hr_bpm: hr,
            periodicity: 0.9,
            snr_db: 10.0,
            kurtosis: 0.0,
            upstroke_fraction: 0.2,
            max_harmonic_ratio: 0.3,
            rise_skewness: 1.0,
            skewness: 0.5,
            beat_rise_skewness: 1.0,
            beat_skewness: 0.5,
            roughness: 0.1,
            flags: Flags::default(),
        };
        assert!(agreement(&[q(70.0), q(74.0), q(72.0)], &T));
        assert!(agreement(&[q(140.0), q(150.0)], &T)); // 10 bpm but 7 %
        assert!(!agreement(&[q(70.0), q(80.0)], &T));
        assert!(agreement(&[q(70.0), q(f32::NAN)], &T));
        assert!(agreement(&[], &T));
    }

    #[test]
    fn kurtosis_of_a_sine_is_minus_one_and_a_half() {
        let w: [f32; 1000] =
            core::array::from_fn(|i| libm::sinf(i as f32 * core::f32::consts::TAU / 100.0));
        assert!((excess_kurtosis(&w) + 1.5).abs() < 1e-3);
        assert!(excess_kurtosis(&[1.0; 8]).is_nan());
    }
}
