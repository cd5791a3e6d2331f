//! The measurement model: what a real sensor does to a simulated signal, applied on
//! the fly to every training window (`[measurement]` in the training configuration;
//! `model = "off"` leaves the windows exactly as before).
//!
//! The dataset holds noise-free signals in simulator units. A wearable gives a PPG
//! with an unknown gain, breathing in its baseline, noise and motion; a tonometer's
//! APW carries a calibration error; a BCG sensor's axis is never the body's
//! head–foot axis; and three sensors never share one clock. Each of these is drawn
//! per window from the ranges of [`SensorRanges`] (each with its source in
//! `docs/notes/measurement-model.md`) by a generator seeded from (training seed,
//! epoch, record), so runs stay reproducible and the dataset stays clean.
//!
//! Where it acts. Training works on the band-limited 125 Hz stream of each record
//! (`data.rs`). Every perturbation here is linear in the signal or a change of time
//! base, so it is applied to that stream the way it would act on the raw signal:
//! - gain, offset and axis rotation commute with the linear resampler and biquads;
//! - time offset and clock error resample the stream at shifted, stretched
//!   positions (Catmull–Rom interpolation);
//! - additive wander, noise and motion are generated at 125 Hz and passed through
//!   the same biquad cascade as the signal (from 4 s before the window, so the
//!   filters have settled), as the device's filters would shape them;
//! - a sensor rate below the model's 125 Hz is sampled from the stream and brought
//!   back by the shared crate's resampler, as the device would do it. Rates at or
//!   above 125 Hz change nothing a 75 dB resampler lets through, so they are not
//!   simulated.
//!
//! Not modelled, on purpose: PPG polarity (the sensor driver knows its optical
//! geometry; an inverted PPG is the out-of-distribution guard's job), the PPG's and
//! BCG's DC offset (the high-pass and baseline removal take it out exactly).

use crate::util::rng::Rng;
use anyhow::{Result, bail};
use cardiotwin_shared::biquad::Cascade;
use cardiotwin_shared::{MODEL_RATE_HZ, Resampler, SignalConfig, SignalKind, WINDOW_LEN};
use serde::{Deserialize, Serialize};

/// Which measurement model training applies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MeasurementKind {
    /// Clean simulator output (every model before the measurement model).
    #[default]
    Off,
    /// Draws from [`SensorRanges`].
    Sensor,
}

/// A closed interval `[lo, hi]`.
pub type Range = [f64; 2];

/// The ranges every perturbation is drawn from (uniform unless said otherwise).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorRanges {
    /// PPG gain, drawn log-uniformly (simulator mL → sensor units).
    pub ppg_gain: Range,
    /// BCG gain, drawn log-uniformly.
    pub bcg_gain: Range,
    /// APW relative gain error: `1 + U(−x, x)`.
    pub apw_gain_error: f64,
    /// APW offset error, mmHg: `U(−x, x)`.
    pub apw_offset_mmhg: f64,
    /// BCG sensor axis: rotation about a uniformly random axis by `U(0, x)` degrees.
    pub bcg_rotation_deg: f64,
    /// In-band signal-to-noise ratio, dB, per signal.
    pub ppg_snr_db: Range,
    /// APW in-band SNR, dB.
    pub apw_snr_db: Range,
    /// BCG in-band SNR, dB.
    pub bcg_snr_db: Range,
    /// Fraction of the noise power that is 1/f (the rest white).
    pub pink_fraction: Range,
    /// Respiratory wander frequency, Hz.
    pub wander_hz: Range,
    /// PPG wander amplitude, relative to the window's pulsatile RMS.
    pub ppg_wander: Range,
    /// BCG wander amplitude, relative to the window's RMS.
    pub bcg_wander: Range,
    /// APW wander amplitude, mmHg.
    pub apw_wander_mmhg: Range,
    /// Probability that a window holds one motion burst.
    pub motion_probability: f64,
    /// Motion burst duration, s.
    pub motion_duration_s: Range,
    /// Motion burst peak amplitude, relative to the window's RMS.
    pub motion_amplitude: Range,
    /// Motion frequency content, Hz.
    pub motion_hz: Range,
    /// Time offset of each sensor against the others, ms: `U(−x, x)`.
    pub time_offset_ms: f64,
    /// Relative clock error of each sensor: `U(−x, x)`.
    pub clock_error: f64,
    /// Probability that a sensor runs below the model rate, at one of `low_rates_hz`.
    pub low_rate_probability: f64,
    /// Sensor rates below 125 Hz drawn from (uniformly).
    pub low_rates_hz: Vec<u32>,
}

impl Default for SensorRanges {
    fn default() -> Self {
        Self {
            ppg_gain: [0.1, 10.0],
            bcg_gain: [0.5, 2.0],
            apw_gain_error: 0.15,
            apw_offset_mmhg: 10.0,
            bcg_rotation_deg: 30.0,
            ppg_snr_db: [10.0, 40.0],
            apw_snr_db: [25.0, 45.0],
            bcg_snr_db: [5.0, 30.0],
            pink_fraction: [0.0, 1.0],
            wander_hz: [0.1, 0.5],
            ppg_wander: [0.0, 1.0],
            bcg_wander: [0.0, 0.5],
            apw_wander_mmhg: [0.0, 5.0],
            motion_probability: 0.2,
            motion_duration_s: [0.2, 1.0],
            motion_amplitude: [0.5, 3.0],
            motion_hz: [1.0, 4.0],
            time_offset_ms: 50.0,
            clock_error: 0.015,
            low_rate_probability: 0.25,
            low_rates_hz: vec![25, 50, 64, 100],
        }
    }
}

/// `[measurement]`: the model and its ranges.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MeasurementConfig {
    /// `off` or `sensor`.
    pub model: MeasurementKind,
    /// Ranges (`[measurement.ranges]`; used when `model = "sensor"`).
    pub ranges: SensorRanges,
}

impl MeasurementConfig {
    /// Training sees clean windows.
    pub fn is_off(&self) -> bool {
        self.model == MeasurementKind::Off
    }

    /// Checks every range (ordered, finite, within physical limits).
    pub fn validate(&self) -> Result<()> {
        let r = &self.ranges;
        let ordered = |name: &str, v: Range, lo: f64, hi: f64| -> Result<()> {
            if !(v[0].is_finite() && v[1].is_finite() && lo <= v[0] && v[0] <= v[1] && v[1] <= hi) {
                bail!("measurement.{name} = {v:?}: need {lo} ≤ lo ≤ hi ≤ {hi}");
            }
            Ok(())
        };
        let within = |name: &str, v: f64, lo: f64, hi: f64| -> Result<()> {
            if !(v.is_finite() && lo <= v && v <= hi) {
                bail!("measurement.{name} = {v}: need {lo} ≤ value ≤ {hi}");
            }
            Ok(())
        };
        ordered("ppg_gain", r.ppg_gain, 1e-6, 1e6)?;
        ordered("bcg_gain", r.bcg_gain, 1e-6, 1e6)?;
        within("apw_gain_error", r.apw_gain_error, 0.0, 0.9)?;
        within("apw_offset_mmhg", r.apw_offset_mmhg, 0.0, 100.0)?;
        within("bcg_rotation_deg", r.bcg_rotation_deg, 0.0, 180.0)?;
        for (n, v) in [
            ("ppg_snr_db", r.ppg_snr_db),
            ("apw_snr_db", r.apw_snr_db),
            ("bcg_snr_db", r.bcg_snr_db),
        ] {
            ordered(n, v, -20.0, 200.0)?;
        }
        ordered("pink_fraction", r.pink_fraction, 0.0, 1.0)?;
        ordered("wander_hz", r.wander_hz, 0.01, 5.0)?;
        ordered("ppg_wander", r.ppg_wander, 0.0, 100.0)?;
        ordered("bcg_wander", r.bcg_wander, 0.0, 100.0)?;
        ordered("apw_wander_mmhg", r.apw_wander_mmhg, 0.0, 100.0)?;
        within("motion_probability", r.motion_probability, 0.0, 1.0)?;
        ordered("motion_duration_s", r.motion_duration_s, 0.01, 8.0)?;
        ordered("motion_amplitude", r.motion_amplitude, 0.0, 100.0)?;
        ordered("motion_hz", r.motion_hz, 0.05, 25.0)?;
        within("time_offset_ms", r.time_offset_ms, 0.0, 500.0)?;
        within("clock_error", r.clock_error, 0.0, 0.2)?;
        within("low_rate_probability", r.low_rate_probability, 0.0, 1.0)?;
        for &rate in &r.low_rates_hz {
            if !(cardiotwin_shared::MIN_RATE_HZ..MODEL_RATE_HZ).contains(&rate) {
                bail!(
                    "measurement.low_rates_hz holds {rate}: need {} ≤ rate < {MODEL_RATE_HZ}",
                    cardiotwin_shared::MIN_RATE_HZ
                );
            }
            Resampler::new(rate)
                .map_err(|e| anyhow::anyhow!("measurement.low_rates_hz {rate}: {e:?}"))?;
        }
        if r.low_rate_probability > 0.0 && r.low_rates_hz.is_empty() {
            bail!("measurement.low_rate_probability > 0 needs at least one low_rates_hz entry");
        }
        Ok(())
    }
}

/// One sensor's draw for one window: plain data, so an evaluation can set any of it.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorDraw {
    /// Multiplies the signal.
    pub gain: f64,
    /// Added to the signal, signal units (APW only).
    pub offset: f64,
    /// In-band SNR, dB (`f64::INFINITY`: no noise).
    pub snr_db: f64,
    /// Fraction of the noise power that is 1/f.
    pub pink_fraction: f64,
    /// Wander: amplitude (relative to the window RMS, or mmHg for the APW),
    /// frequency (Hz) and phase (rad).
    pub wander: (f64, f64, f64),
    /// Motion burst: centre (s into the window), duration (s), peak amplitude
    /// (relative) and two frequencies (Hz); `None`: no burst.
    pub motion: Option<(f64, f64, f64, f64, f64)>,
    /// Time offset, model-rate samples.
    pub shift: f64,
    /// Relative clock error.
    pub clock_error: f64,
    /// Sensor rate below 125 Hz, if any.
    pub low_rate_hz: Option<u32>,
    /// BCG only: the sensed axis as weights of (head–foot, lateral, dorso-ventral).
    pub axis: [f64; 3],
    /// Seed of the noise sequence.
    pub noise_seed: u64,
}

impl SensorDraw {
    /// No perturbation at all.
    pub fn identity() -> Self {
        Self {
            gain: 1.0,
            offset: 0.0,
            snr_db: f64::INFINITY,
            pink_fraction: 0.0,
            wander: (0.0, 0.25, 0.0),
            motion: None,
            shift: 0.0,
            clock_error: 0.0,
            low_rate_hz: None,
            axis: [1.0, 0.0, 0.0],
            noise_seed: 0,
        }
    }
}

/// Draws one sensor's perturbation for `kind` from `ranges`.
pub fn draw(ranges: &SensorRanges, kind: SignalKind, rng: &mut Rng) -> SensorDraw {
    let r = ranges;
    let u = |rng: &mut Rng, v: Range| rng.uniform_range(v[0], v[1]);
    let log_u = |rng: &mut Rng, v: Range| (rng.uniform_range(v[0].ln(), v[1].ln())).exp();
    let sym = |rng: &mut Rng, x: f64| rng.uniform_range(-x, x);
    let (gain, offset, snr, wander_amp) = match kind {
        SignalKind::Ppg => (
            log_u(rng, r.ppg_gain),
            0.0,
            u(rng, r.ppg_snr_db),
            u(rng, r.ppg_wander),
        ),
        SignalKind::Bcg => (
            log_u(rng, r.bcg_gain),
            0.0,
            u(rng, r.bcg_snr_db),
            u(rng, r.bcg_wander),
        ),
        SignalKind::Apw => (
            1.0 + sym(rng, r.apw_gain_error),
            sym(rng, r.apw_offset_mmhg),
            u(rng, r.apw_snr_db),
            u(rng, r.apw_wander_mmhg),
        ),
    };
    let pink_fraction = u(rng, r.pink_fraction);
    let wander = (
        wander_amp,
        u(rng, r.wander_hz),
        rng.uniform_range(0.0, std::f64::consts::TAU),
    );
    let window_s = WINDOW_LEN as f64 / MODEL_RATE_HZ as f64;
    let motion = (rng.uniform() < r.motion_probability).then(|| {
        (
            rng.uniform_range(0.0, window_s),
            u(rng, r.motion_duration_s),
            u(rng, r.motion_amplitude),
            u(rng, r.motion_hz),
            u(rng, r.motion_hz),
        )
    });
    let shift = sym(rng, r.time_offset_ms) * 1e-3 * MODEL_RATE_HZ as f64;
    let clock_error = sym(rng, r.clock_error);
    let low_rate_hz = (rng.uniform() < r.low_rate_probability && !r.low_rates_hz.is_empty())
        .then(|| r.low_rates_hz[rng.below(r.low_rates_hz.len() as u64) as usize]);
    let axis = if kind == SignalKind::Bcg {
        rotated_head_foot_axis(r.bcg_rotation_deg, rng)
    } else {
        [1.0, 0.0, 0.0]
    };
    SensorDraw {
        gain,
        offset,
        snr_db: snr,
        pink_fraction,
        wander,
        motion,
        shift,
        clock_error,
        low_rate_hz,
        axis,
        noise_seed: rng.next_u64(),
    }
}

/// The head–foot unit vector rotated about a uniformly random axis by `U(0, max)`
/// degrees (Rodrigues): what a misaligned sensor's first axis measures.
fn rotated_head_foot_axis(max_deg: f64, rng: &mut Rng) -> [f64; 3] {
    let angle = rng.uniform_range(0.0, max_deg).to_radians();
    // Uniform direction on the sphere.
    let z = rng.uniform_range(-1.0, 1.0);
    let phi = rng.uniform_range(0.0, std::f64::consts::TAU);
    let s = (1.0 - z * z).sqrt();
    let k = [s * phi.cos(), s * phi.sin(), z];
    let v = [1.0, 0.0, 0.0];
    let (c, sn) = (angle.cos(), angle.sin());
    let kxv = [
        k[1] * v[2] - k[2] * v[1],
        k[2] * v[0] - k[0] * v[2],
        k[0] * v[1] - k[1] * v[0],
    ];
    let kdv = k[0] * v[0] + k[1] * v[1] + k[2] * v[2];
    // The sensed signal is the projection of the body's motion on the rotated axis.
    let mut out = [0.0; 3];
    for i in 0..3 {
        out[i] = v[i] * c + kxv[i] * sn + k[i] * kdv * (1.0 - c);
    }
    out
}

/// The band-limited 125 Hz streams of one record that a window is cut from: the
/// signal's own, and for the BCG the lateral and dorso-ventral components too.
pub struct StreamView<'a> {
    /// The signal's stream (head–foot for the BCG).
    pub main: &'a [f32],
    /// BCG lateral and dorso-ventral streams (same length), if loaded.
    pub bcg_axes: Option<(&'a [f32], &'a [f32])>,
}

/// Catmull–Rom interpolation of `s` at position `p` (clamped to the stream).
fn interpolate(s: &[f32], p: f64) -> f64 {
    let last = s.len() as i64 - 1;
    let p = p.clamp(0.0, last as f64);
    let i = p.floor() as i64;
    let t = p - i as f64;
    let at = |k: i64| f64::from(s[k.clamp(0, last) as usize]);
    let (p0, p1, p2, p3) = (at(i - 1), at(i), at(i + 1), at(i + 2));
    0.5 * (2.0 * p1
        + (-p0 + p2) * t
        + (2.0 * p0 - 5.0 * p1 + 4.0 * p2 - p3) * t * t
        + (-p0 + 3.0 * p1 - 3.0 * p2 + p3) * t * t * t)
}

/// Seconds of additive input the filters see before the window.
const SETTLE_S: f64 = 4.0;

/// Applies `d` to the window of `kind` at model-rate `offset` of `view`, writing the
/// band-limited window (before baseline removal) to `out`, as the device would see
/// it from that sensor.
pub fn apply(
    d: &SensorDraw,
    kind: SignalKind,
    view: &StreamView,
    offset: u64,
    out: &mut [f32],
) -> Result<()> {
    let n = out.len();
    if n != WINDOW_LEN || view.main.len() < n {
        bail!("a measurement window needs {WINDOW_LEN} samples from a stream of at least as many");
    }
    // The sensed stream at a (possibly shifted, stretched, rotated) time base.
    let axes = match (kind, view.bcg_axes) {
        (SignalKind::Bcg, Some((lat, dv))) if d.axis != [1.0, 0.0, 0.0] => Some((lat, dv)),
        (SignalKind::Bcg, None) if d.axis != [1.0, 0.0, 0.0] => {
            bail!("a rotated BCG axis needs the lateral and dorso-ventral streams")
        }
        _ => None,
    };
    let sensed = |p: f64| -> f64 {
        let hf = interpolate(view.main, p);
        match axes {
            Some((lat, dv)) => {
                d.axis[0] * hf + d.axis[1] * interpolate(lat, p) + d.axis[2] * interpolate(dv, p)
            }
            None => hf,
        }
    };
    let centre = n as f64 / 2.0;
    let stretch = 1.0 + d.clock_error;
    let position = |i: f64| offset as f64 + d.shift + centre + (i - centre) * stretch;
    let mut w: Vec<f64> = match d.low_rate_hz {
        None => (0..n).map(|i| sensed(position(i as f64))).collect(),
        Some(rate) => with_resampler(rate, |rs| {
            // The sensor samples at `rate`; the device resamples back to 125 Hz.
            // Raw sample j sits at model-rate time (j − lead)·125/rate from the
            // window's start; a lead of whole seconds puts output k0 = 125·S exactly
            // on the window's first sample, with the filter's half-length before it.
            let secs = (rs.half_taps() as u64 + 2).div_ceil(u64::from(rate));
            let lead = u64::from(rate) * secs;
            let k0 = u64::from(MODEL_RATE_HZ) * secs;
            let step = f64::from(MODEL_RATE_HZ) / f64::from(rate);
            let raw_len = rs.raw_needed(k0 + n as u64) as usize;
            let raw: Vec<f32> = (0..raw_len)
                .map(|j| sensed(position((j as f64 - lead as f64) * step)) as f32)
                .collect();
            (0..n as u64)
                .map(|i| f64::from(rs.output_at(&raw, k0 + i).unwrap_or(0.0)))
                .collect()
        })?,
    };
    for v in w.iter_mut() {
        *v = *v * d.gain + d.offset;
    }
    // In-band RMS of the clean (gained) pulsatile part sets the noise and motion levels.
    let m = w.iter().sum::<f64>() / n as f64;
    let rms = (w.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / n as f64).sqrt();
    let additive = additive(d, kind, rms, n);
    for (o, (v, a)) in out.iter_mut().zip(w.iter().zip(&additive)) {
        *o = (v + a) as f32;
    }
    Ok(())
}

/// Runs `f` with the shared resampler for `rate`, designed once per thread and rate
/// (its design costs far more than one window).
fn with_resampler<T>(rate: u32, f: impl FnOnce(&Resampler) -> T) -> Result<T> {
    thread_local! {
        static CACHE: std::cell::RefCell<Vec<(u32, Resampler)>> =
            const { std::cell::RefCell::new(Vec::new()) };
    }
    CACHE.with(|c| {
        let mut c = c.borrow_mut();
        let at = match c.iter().position(|(r, _)| *r == rate) {
            Some(i) => i,
            None => {
                let r = Resampler::new(rate)
                    .map_err(|e| anyhow::anyhow!("sensor rate {rate} Hz: {e:?}"))?;
                c.push((rate, r));
                c.len() - 1
            }
        };
        Ok(f(&c[at].1))
    })
}

/// Wander + noise + motion over the window, through the signal's biquad cascade.
fn additive(d: &SensorDraw, kind: SignalKind, rms: f64, n: usize) -> Vec<f64> {
    let fs = f64::from(MODEL_RATE_HZ);
    let settle = (SETTLE_S * fs) as usize;
    let total = settle + n;
    let band = SignalConfig::default_for(kind).band;
    let filter = |x: &[f64]| -> Vec<f64> {
        let mut c = Cascade::new(&band);
        let y: Vec<f64> = x.iter().map(|&v| f64::from(c.step(v as f32))).collect();
        y[settle..].to_vec()
    };
    let mut out = vec![0.0; n];
    // Respiratory wander.
    let (amp, hz, phase) = d.wander;
    let amp = if kind == SignalKind::Apw {
        amp
    } else {
        amp * rms
    };
    if amp > 0.0 {
        let x: Vec<f64> = (0..total)
            .map(|k| amp * (std::f64::consts::TAU * hz * k as f64 / fs + phase).sin())
            .collect();
        for (o, v) in out.iter_mut().zip(filter(&x)) {
            *o += v;
        }
    }
    // White + 1/f noise, scaled after filtering to the in-band SNR.
    if d.snr_db.is_finite() && rms > 0.0 {
        let mut rng = Rng::new(d.noise_seed);
        let white: Vec<f64> = (0..total).map(|_| rng.normal()).collect();
        let pink = pink(&white);
        let unit = |x: Vec<f64>| {
            let s = (x.iter().map(|v| v * v).sum::<f64>() / x.len() as f64).sqrt();
            x.into_iter()
                .map(move |v| if s > 0.0 { v / s } else { 0.0 })
        };
        let (fw, fp) = ((1.0 - d.pink_fraction).sqrt(), d.pink_fraction.sqrt());
        let noise: Vec<f64> = unit(filter(&white))
            .zip(unit(filter(&pink)))
            .map(|(a, b)| fw * a + fp * b)
            .collect();
        // SNR over the window: the clean window's standard deviation over the
        // noise's (its window mean, large for 1/f noise, is the wander's business).
        let sigma = rms / 10f64.powf(d.snr_db / 20.0);
        let nm = noise.iter().sum::<f64>() / n as f64;
        let s = (noise.iter().map(|v| (v - nm) * (v - nm)).sum::<f64>() / n as f64).sqrt();
        if s > 0.0 {
            for (o, v) in out.iter_mut().zip(&noise) {
                *o += v * sigma / s;
            }
        }
    }
    // One motion burst: two tones under a Hann envelope.
    if let Some((t0, dur, peak, f1, f2)) = d.motion {
        let amp = peak
            * if kind == SignalKind::Apw {
                rms.max(1.0)
            } else {
                rms
            };
        let x: Vec<f64> = (0..total)
            .map(|k| {
                let t = (k as f64 - settle as f64) / fs;
                let u = (t - t0) / dur + 0.5;
                if (0.0..=1.0).contains(&u) {
                    let env = 0.5 - 0.5 * (std::f64::consts::TAU * u).cos();
                    amp * env
                        * 0.5
                        * ((std::f64::consts::TAU * f1 * t).sin()
                            + (std::f64::consts::TAU * f2 * t + 1.0).sin())
                } else {
                    0.0
                }
            })
            .collect();
        for (o, v) in out.iter_mut().zip(filter(&x)) {
            *o += v;
        }
    }
    out
}

/// 1/f noise from white noise: Paul Kellett's three-pole "economy" filter (poles at
/// z = 0.99765, 0.963, 0.57). At 125 Hz its power response stays within ±0.46 dB of
/// −10 dB/decade from 0.05 to 20 Hz (`pink_noise_falls_ten_db_per_decade`).
fn pink(white: &[f64]) -> Vec<f64> {
    let (mut b0, mut b1, mut b2) = (0.0, 0.0, 0.0);
    white
        .iter()
        .map(|&w| {
            b0 = 0.99765 * b0 + w * 0.099_046;
            b1 = 0.963 * b1 + w * 0.296_516_4;
            b2 = 0.57 * b2 + w * 1.052_691_3;
            b0 + b1 + b2 + w * 0.1848
        })
        .collect()
}

/// Draws, per signal of `kinds`, one sensor for one window of record `record`. Each
/// signal's sensor comes from its own stream of (`seed`, record, signal), so a record
/// meets the same PPG sensor in every combination that holds a PPG.
pub fn draw_all(
    cfg: &MeasurementConfig,
    kinds: &[SignalKind],
    seed: u64,
    record: u64,
) -> Vec<SensorDraw> {
    kinds
        .iter()
        .map(|&k| match cfg.model {
            MeasurementKind::Off => SensorDraw::identity(),
            MeasurementKind::Sensor => {
                let mut rng = Rng::derived(&[seed, record, u64::from(k.code()), STREAM]);
                draw(&cfg.ranges, k, &mut rng)
            }
        })
        .collect()
}

/// Stream label of the measurement model's draws.
const STREAM: u64 = 0x5E75;

#[cfg(test)]
mod tests {
    use super::*;

    fn stream(len: usize) -> Vec<f32> {
        // A 1.25 Hz pulse with a harmonic, band-limited already.
        (0..len)
            .map(|k| {
                let t = k as f64 / 125.0;
                (90.0
                    + 15.0 * (std::f64::consts::TAU * 1.25 * t).sin()
                    + 5.0 * (std::f64::consts::TAU * 2.5 * t).sin()) as f32
            })
            .collect()
    }

    fn rms_dev(x: &[f32]) -> f64 {
        let m = x.iter().map(|v| f64::from(*v)).sum::<f64>() / x.len() as f64;
        (x.iter().map(|v| (f64::from(*v) - m).powi(2)).sum::<f64>() / x.len() as f64).sqrt()
    }

    #[test]
    fn the_identity_draw_returns_the_stream_slice() {
        let s = stream(1400);
        let view = StreamView {
            main: &s,
            bcg_axes: None,
        };
        let mut out = vec![0.0f32; WINDOW_LEN];
        for kind in SignalKind::ALL {
            let r = apply(&SensorDraw::identity(), kind, &view, 300, &mut out);
            assert!(r.is_ok());
            for (a, b) in out.iter().zip(&s[300..300 + WINDOW_LEN]) {
                assert!((a - b).abs() < 1e-4, "{a} vs {b}");
            }
        }
    }

    #[test]
    fn every_draw_stays_inside_its_stated_range() {
        let r = SensorRanges::default();
        let mut rng = Rng::new(11);
        let mut motions = 0;
        let mut low = 0;
        let n = 4000;
        for i in 0..n {
            let kind = SignalKind::ALL[i % 3];
            let d = draw(&r, kind, &mut rng);
            match kind {
                SignalKind::Ppg => {
                    assert!((0.1..=10.0).contains(&d.gain));
                    assert!((10.0..=40.0).contains(&d.snr_db));
                }
                SignalKind::Apw => {
                    assert!((0.85..=1.15).contains(&d.gain));
                    assert!(d.offset.abs() <= 10.0);
                    assert!((25.0..=45.0).contains(&d.snr_db));
                }
                SignalKind::Bcg => {
                    assert!((0.5..=2.0).contains(&d.gain));
                    let norm: f64 = d.axis.iter().map(|v| v * v).sum::<f64>().sqrt();
                    assert!((norm - 1.0).abs() < 1e-12);
                    // The angle to head–foot is at most 30°.
                    assert!(
                        d.axis[0] >= 30f64.to_radians().cos() - 1e-12,
                        "{:?}",
                        d.axis
                    );
                }
            }
            assert!(d.shift.abs() <= 0.05 * 125.0);
            assert!(d.clock_error.abs() <= 0.015);
            assert!((0.1..=0.5).contains(&d.wander.1));
            motions += usize::from(d.motion.is_some());
            low += usize::from(d.low_rate_hz.is_some());
        }
        // 20 % and 25 %, within 4 standard errors.
        let frac = motions as f64 / n as f64;
        assert!(
            (frac - 0.2).abs() < 4.0 * (0.2f64 * 0.8 / n as f64).sqrt(),
            "{frac}"
        );
        let frac = low as f64 / n as f64;
        assert!(
            (frac - 0.25).abs() < 4.0 * (0.25f64 * 0.75 / n as f64).sqrt(),
            "{frac}"
        );
    }

    #[test]
    fn noise_lands_at_the_drawn_snr() {
        let s = stream(1400);
        let view = StreamView {
            main: &s,
            bcg_axes: None,
        };
        for snr in [10.0, 20.0, 30.0] {
            for pink_fraction in [0.0, 1.0] {
                let d = SensorDraw {
                    snr_db: snr,
                    pink_fraction,
                    noise_seed: 5,
                    ..SensorDraw::identity()
                };
                let mut noisy = vec![0.0f32; WINDOW_LEN];
                assert!(apply(&d, SignalKind::Apw, &view, 300, &mut noisy).is_ok());
                let clean = &s[300..300 + WINDOW_LEN];
                let diff: Vec<f32> = noisy.iter().zip(clean).map(|(a, b)| a - b).collect();
                let got = 20.0 * (rms_dev(clean) / rms_dev(&diff)).log10();
                // The noise's standard deviation over the window is set exactly.
                assert!(
                    (got - snr).abs() < 0.01,
                    "snr {snr} pink {pink_fraction}: {got}"
                );
            }
        }
    }

    #[test]
    fn gain_offset_and_a_time_shift_act_as_stated() {
        let s = stream(1400);
        let view = StreamView {
            main: &s,
            bcg_axes: None,
        };
        let d = SensorDraw {
            gain: 1.1,
            offset: -7.0,
            shift: 5.0,
            ..SensorDraw::identity()
        };
        let mut out = vec![0.0f32; WINDOW_LEN];
        assert!(apply(&d, SignalKind::Apw, &view, 300, &mut out).is_ok());
        for (i, o) in out.iter().enumerate() {
            let want = 1.1 * f64::from(s[305 + i]) - 7.0;
            assert!((f64::from(*o) - want).abs() < 1e-3, "{i}: {o} vs {want}");
        }
    }

    #[test]
    fn a_rotated_bcg_mixes_the_other_axes_and_needs_them() {
        let hf = stream(1400);
        let lat: Vec<f32> = hf.iter().map(|v| 2.0 * v).collect();
        let dv: Vec<f32> = hf.iter().map(|v| -v).collect();
        let d = SensorDraw {
            axis: [0.8, 0.6, 0.0],
            ..SensorDraw::identity()
        };
        let mut out = vec![0.0f32; WINDOW_LEN];
        let alone = StreamView {
            main: &hf,
            bcg_axes: None,
        };
        assert!(apply(&d, SignalKind::Bcg, &alone, 0, &mut out).is_err());
        let full = StreamView {
            main: &hf,
            bcg_axes: Some((&lat, &dv)),
        };
        assert!(apply(&d, SignalKind::Bcg, &full, 0, &mut out).is_ok());
        for (o, h) in out.iter().zip(&hf) {
            assert!((f64::from(*o) - 2.0 * f64::from(*h)).abs() < 1e-3);
        }
    }

    #[test]
    fn pink_noise_falls_ten_db_per_decade() {
        // The filter's response from its impulse response (it decays by e^-38 over
        // 2^14 samples), at log-spaced frequencies from 0.05 to 20 Hz.
        let mut impulse = vec![0.0; 1 << 14];
        impulse[0] = 1.0;
        let h = pink(&impulse);
        let excess: Vec<f64> = (0..=24)
            .map(|k| {
                let f = 0.05 * (400f64).powf(k as f64 / 24.0);
                let w = std::f64::consts::TAU * f / 125.0;
                let (re, im) = h.iter().enumerate().fold((0.0, 0.0), |(re, im), (i, v)| {
                    (re + v * (w * i as f64).cos(), im - v * (w * i as f64).sin())
                });
                // Power in dB above the −10 dB/decade line through 1 Hz.
                10.0 * (re * re + im * im).log10() + 10.0 * f.log10()
            })
            .collect();
        let (lo, hi) = excess
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                (a.min(v), b.max(v))
            });
        assert!(
            (hi - lo) / 2.0 < 0.5,
            "±{:.2} dB about 1/f",
            (hi - lo) / 2.0
        );
    }

    #[test]
    fn a_low_sensor_rate_keeps_a_slow_pulse_and_its_timing() {
        let s = stream(1600);
        let view = StreamView {
            main: &s,
            bcg_axes: None,
        };
        for rate in [25u32, 50, 64, 100] {
            let d = SensorDraw {
                low_rate_hz: Some(rate),
                ..SensorDraw::identity()
            };
            let mut out = vec![0.0f32; WINDOW_LEN];
            assert!(apply(&d, SignalKind::Apw, &view, 400, &mut out).is_ok());
            let clean = &s[400..400 + WINDOW_LEN];
            let err: Vec<f32> = out.iter().zip(clean).map(|(a, b)| a - b).collect();
            // A 2.5 Hz pulse survives 25 Hz sampling; what is left is the resampler's
            // sub-sample alignment.
            let rel = rms_dev(&err) / rms_dev(clean);
            assert!(rel < 0.05, "{rate} Hz: relative error {rel}");
        }
    }
}
