//! The false-alarm and detection rates (`cardiotwin quality`) of the shared crate's
//! signal-quality checks ([`cardiotwin_shared::quality`]), measured on a dataset's
//! held-out windows (`--split val` chose the thresholds; `test` reports them).
//!
//! - **False alarms**: the genuine windows as simulated, and as sensors drawn from the
//!   measurement model give them (`SensorRanges::default`, one sensor per record and
//!   signal).
//! - **Detections**, each made from the same genuine windows: white noise of the
//!   window's RMS; a flat line with four spikes; the PPG/APW inverted; the PPG/APW
//!   time-reversed; the BCG in the PPG slot (the BCG stream through the PPG's band);
//!   the signal declared at a tenth of its true rate (it then looks ten times slower);
//!   and, for the heart-rate agreement, the PPG of one record beside the APW of
//!   another.
//!
//! A rate error the other way (declared ten times too fast) needs a record ten times
//! longer than the dataset's 10 s; the shared crate's unit test covers it on a
//! synthetic pulse.

use crate::npe::config::DataConfig;
use crate::npe::data::{Records, Split, load_records_with};
use crate::npe::measurement::{
    MeasurementConfig, MeasurementKind, SensorDraw, SensorRanges, draw_all,
};
use anyhow::{Result, bail};
use cardiotwin_shared::biquad::Cascade;
use cardiotwin_shared::pipeline::finish_window;
use cardiotwin_shared::quality::{Flags, Quality, Thresholds, agreement, assess};
use cardiotwin_shared::window::remove_baseline;
use cardiotwin_shared::{Affine, SignalConfig, SignalKind, WINDOW_LEN};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::PathBuf;

/// What `cardiotwin quality` measures (its arguments).
#[derive(Debug, Clone)]
pub struct QualityOptions {
    /// Dataset directory.
    pub dataset: PathBuf,
    /// Records: `val` (where the thresholds were chosen) or `test` (where their rates
    /// are reported).
    pub split: crate::npe::data::EvalSplit,
    /// Evaluate only the first N records.
    pub max_cases: Option<usize>,
    /// Sensor seed.
    pub seed: u64,
    /// Also measure an exported model's whole verdict.
    pub model: Option<PathBuf>,
}

/// One case's rate.
#[derive(Debug, Clone, Serialize)]
pub struct Rate {
    /// Signal (or `ppg+apw` for agreement).
    pub signal: String,
    /// Case.
    pub case: String,
    /// `false_alarm` (genuine windows) or `detection` (broken ones).
    pub kind: &'static str,
    /// Windows.
    pub n: usize,
    /// Windows flagged.
    pub flagged: usize,
    /// Windows flagged per check.
    pub by_flag: BTreeMap<&'static str, usize>,
}

impl Rate {
    /// Flagged fraction.
    pub fn fraction(&self) -> f64 {
        self.flagged as f64 / self.n.max(1) as f64
    }
}

/// Everything `cardiotwin quality` measured.
#[derive(Debug, Clone, Serialize)]
pub struct QualityReport {
    /// Dataset.
    pub dataset: String,
    /// Split measured.
    pub split: String,
    /// Records used.
    pub n_records: usize,
    /// Every rate.
    pub rates: Vec<Rate>,
    /// Quantiles (1, 5, 50, 95, 99 %) of each statistic over the genuine windows
    /// through the measurement model, per signal: what the thresholds are set on.
    pub genuine_quantiles: BTreeMap<String, BTreeMap<&'static str, [f32; 5]>>,
    /// The same quantiles over the BCG given in the PPG slot (what a check that tells
    /// the two apart must separate from the genuine PPG's).
    pub bcg_as_ppg_quantiles: BTreeMap<&'static str, [f32; 5]>,
}

/// The 1, 5, 50, 95 and 99 % quantiles of the finite values of `v`.
fn quantiles(mut v: Vec<f32>) -> [f32; 5] {
    v.retain(|x| x.is_finite());
    v.sort_by(f32::total_cmp);
    let at = |p: f32| {
        if v.is_empty() {
            f32::NAN
        } else {
            v[((p * (v.len() - 1) as f32).round() as usize).min(v.len() - 1)]
        }
    };
    [at(0.01), at(0.05), at(0.5), at(0.95), at(0.99)]
}

/// A named statistic of a window's quality.
type Statistic = (&'static str, fn(&Quality) -> f32);

/// The statistics whose quantiles the report carries.
const STATISTICS: [Statistic; 10] = [
    ("periodicity", |q| q.periodicity),
    ("hr_bpm", |q| q.hr_bpm),
    ("kurtosis", |q| q.kurtosis),
    ("upstroke_fraction", |q| q.upstroke_fraction),
    ("max_harmonic_ratio", |q| q.max_harmonic_ratio),
    ("rise_skewness", |q| q.rise_skewness),
    ("skewness", |q| q.skewness),
    ("beat_rise_skewness", |q| q.beat_rise_skewness),
    ("beat_skewness", |q| q.beat_skewness),
    ("roughness", |q| q.roughness),
];

/// Each statistic's quantiles over `qs`.
fn statistic_quantiles(qs: &[Quality]) -> BTreeMap<&'static str, [f32; 5]> {
    STATISTICS
        .iter()
        .map(|(k, f)| (*k, quantiles(qs.iter().map(f).collect())))
        .collect()
}

fn tally(signal: &str, case: &str, kind: &'static str, qs: &[Quality]) -> Rate {
    let mut by_flag = BTreeMap::new();
    for (bit, name) in Flags::NAMES {
        let c = qs.iter().filter(|q| q.flags.has(bit)).count();
        if c > 0 {
            by_flag.insert(name, c);
        }
    }
    Rate {
        signal: signal.into(),
        case: case.into(),
        kind,
        n: qs.len(),
        flagged: qs.iter().filter(|q| !q.flags.ok()).count(),
        by_flag,
    }
}

/// The rate at which the heart rates of several channels disagree.
fn agreement_rate(signal: &str, case: &str, kind: &'static str, disagree: &[bool]) -> Rate {
    Rate {
        signal: signal.into(),
        case: case.into(),
        kind,
        n: disagree.len(),
        flagged: disagree.iter().filter(|d| **d).count(),
        by_flag: BTreeMap::new(),
    }
}

/// The band-limited, baseline-removed window of row `r` (as the device's checks see
/// it; the affine scaling changes no check), optionally through a sensor.
fn window(rec: &Records, slot: usize, r: usize, sensor: Option<&SensorDraw>) -> Result<Vec<f32>> {
    let mut w = vec![0.0f32; WINDOW_LEN];
    rec.window_as(
        slot,
        r,
        rec.max_offset,
        &Default::default(),
        Affine::IDENTITY,
        None,
        sensor,
        &mut w,
    )?;
    Ok(w)
}

/// What the model's verdict says about one observation (band-limited windows in
/// model order): the guard fired, a signal-quality check fired.
fn verdict(
    model: &cardiotwin_firmware::Model<'_>,
    windows: &[Vec<f32>],
    t: &Thresholds,
    scratch: &mut cardiotwin_firmware::Scratch,
) -> Result<(bool, bool)> {
    let kinds = model.signals();
    let qs: Vec<Quality> = kinds
        .iter()
        .zip(windows)
        .map(|(&k, w)| assess(k, w, t))
        .collect();
    let sqi = qs.iter().any(|q| !q.flags.ok()) || !agreement(&qs, t);
    let mut inputs = Vec::with_capacity(windows.len());
    let mut scalars = Vec::new();
    for (i, w) in windows.iter().enumerate() {
        let mut x = w.clone();
        scalars.extend(finish_window(
            &mut x,
            &model.signal_config(i),
            &model.conditioning(i),
        ));
        inputs.push(x);
    }
    let refs: Vec<&[f32]> = inputs.iter().map(|v| v.as_slice()).collect();
    model
        .embed_scalars(&refs, &scalars, scratch)
        .map_err(|e| anyhow::anyhow!("embedding: {e}"))?;
    let d = model
        .context_distance(scratch)
        .map_err(|e| anyhow::anyhow!("guard: {e}"))?;
    let fired = match (d, model.guard()) {
        (Some(d), Some(g)) => d > g.threshold,
        _ => false,
    };
    Ok((fired, sqi))
}

/// One verdict rate: `flagged` counts observations whose verdict is `suspect`
/// (guard or signal quality), `by_flag` each of the two.
fn verdict_rate(combo: &str, case: String, kind: &'static str, v: &[(bool, bool)]) -> Rate {
    let mut by_flag = BTreeMap::new();
    by_flag.insert("guard", v.iter().filter(|x| x.0).count());
    by_flag.insert("signal quality", v.iter().filter(|x| x.1).count());
    Rate {
        signal: format!("model {combo}"),
        case,
        kind,
        n: v.len(),
        flagged: v.iter().filter(|x| x.0 || x.1).count(),
        by_flag,
    }
}

/// The verdict rates of `model` on the records `rec`: genuine observations as
/// simulated and through the measurement model, then each input in turn broken
/// (white noise, a flat line with spikes, inverted, time-reversed, a tenth of its
/// rate, and the BCG in the PPG slot) beside the others' genuine sensor windows.
fn model_rates(
    model: &cardiotwin_firmware::Model<'_>,
    rec: &Records,
    seed: u64,
    t: &Thresholds,
) -> Result<Vec<Rate>> {
    let kinds: Vec<SignalKind> = model.signals().to_vec();
    let combo = kinds.iter().map(|k| k.name()).collect::<Vec<_>>().join("+");
    let slots = kinds
        .iter()
        .map(|&k| rec.slot(k))
        .collect::<Result<Vec<_>>>()?;
    let sensor_cfg = MeasurementConfig {
        model: MeasurementKind::Sensor,
        ranges: SensorRanges::default(),
    };
    let mut scratch = Box::new(cardiotwin_firmware::Scratch::new());
    let mut clean = Vec::new();
    let mut sensed = Vec::new();
    let mut broken: BTreeMap<String, Vec<(bool, bool)>> = BTreeMap::new();
    for r in 0..rec.len() {
        let draws = draw_all(&sensor_cfg, &kinds, seed, rec.index[r]);
        let plain = slots
            .iter()
            .map(|&s| window(rec, s, r, None))
            .collect::<Result<Vec<_>>>()?;
        let genuine = slots
            .iter()
            .zip(&draws)
            .map(|(&s, d)| window(rec, s, r, Some(d)))
            .collect::<Result<Vec<_>>>()?;
        clean.push(verdict(model, &plain, t, &mut scratch)?);
        sensed.push(verdict(model, &genuine, t, &mut scratch)?);
        let mut rng = crate::util::rng::Rng::derived(&[seed, rec.index[r], 0x6A4E]);
        for (i, &kind) in kinds.iter().enumerate() {
            let w = &plain[i];
            let rms = (w.iter().map(|v| v * v).sum::<f32>() / w.len() as f32).sqrt();
            let mut noise: Vec<f32> = (0..WINDOW_LEN).map(|_| rng.normal() as f32 * rms).collect();
            let mut c = Cascade::new(&SignalConfig::default_for(kind).band);
            noise.iter_mut().for_each(|v| *v = c.step(*v));
            let mut spikes = vec![0.0f32; WINDOW_LEN];
            for _ in 0..4 {
                spikes[rng.below(WINDOW_LEN as u64) as usize] = 10.0 * rms.max(1e-3);
            }
            let inverted: Vec<f32> = w.iter().map(|v| -v).collect();
            let mut reversed = w.clone();
            reversed.reverse();
            let tenth = SensorDraw {
                clock_error: -0.9,
                ..SensorDraw::identity()
            };
            let slow = window(rec, slots[i], r, Some(&tenth))?;
            let mut cases = vec![
                ("white noise", noise),
                ("flat line with spikes", spikes),
                ("inverted", inverted),
                ("time-reversed", reversed),
                ("rate declared 10x too low", slow),
            ];
            if kind == SignalKind::Ppg {
                let view = rec.view(rec.slot(SignalKind::Bcg)?, r);
                let band = SignalConfig::default_for(SignalKind::Ppg);
                let mut c = Cascade::new(&band.band);
                let x: Vec<f32> = view.main.iter().map(|v| c.step(*v)).collect();
                let start = rec.max_offset as usize;
                let mut b = x[start..start + WINDOW_LEN].to_vec();
                remove_baseline(&mut b, band.baseline);
                cases.push(("BCG in the PPG slot", b));
            }
            for (name, bad) in cases {
                let mut obs = genuine.clone();
                obs[i] = bad;
                let v = verdict(model, &obs, t, &mut scratch)?;
                broken
                    .entry(format!("{name} ({})", kind.name()))
                    .or_default()
                    .push(v);
            }
        }
    }
    let mut rates = vec![
        verdict_rate(&combo, "simulated".into(), "false_alarm", &clean),
        verdict_rate(
            &combo,
            "through the measurement model".into(),
            "false_alarm",
            &sensed,
        ),
    ];
    for (case, v) in broken {
        rates.push(verdict_rate(&combo, case, "detection", &v));
    }
    Ok(rates)
}

/// Measures every rate on the validation records of `dataset`.
pub fn measure(args: &QualityOptions) -> Result<QualityReport> {
    let split = Split::make(&args.dataset, &DataConfig::default())?;
    let mut wanted = split.held_out(args.split).to_vec();
    if let Some(k) = args.max_cases {
        wanted.truncate(k);
    }
    let kinds = [SignalKind::Ppg, SignalKind::Apw, SignalKind::Bcg];
    let rec = load_records_with(&args.dataset, &wanted, &kinds, true)?;
    if rec.is_empty() {
        bail!(
            "{}: no usable {} records",
            args.dataset.display(),
            args.split.name()
        );
    }
    let t = Thresholds::DEFAULT;
    let sensor_cfg = MeasurementConfig {
        model: MeasurementKind::Sensor,
        ranges: SensorRanges::default(),
    };
    let n = rec.len();
    let mut rates = Vec::new();
    let mut genuine_sensor: Vec<Vec<Quality>> = vec![Vec::new(); n];
    let mut genuine_quantiles = BTreeMap::new();
    for (j, &kind) in kinds.iter().enumerate() {
        let slot = rec.slot(kind)?;
        let name = kind.name();
        let mut clean = Vec::new();
        let mut sensed = Vec::new();
        let mut white = Vec::new();
        let mut spikes = Vec::new();
        let mut inverted = Vec::new();
        let mut reversed = Vec::new();
        let mut slow = Vec::new();
        #[allow(clippy::needless_range_loop)] // r indexes the records and their sensors
        for r in 0..n {
            let w = window(&rec, slot, r, None)?;
            clean.push(assess(kind, &w, &t));
            let draws = draw_all(&sensor_cfg, &kinds, args.seed, rec.index[r]);
            let s = window(&rec, slot, r, Some(&draws[j]))?;
            let q = assess(kind, &s, &t);
            sensed.push(q);
            genuine_sensor[r].push(q);
            // White noise of the window's RMS (seeded per record).
            let rms = (w.iter().map(|v| v * v).sum::<f32>() / w.len() as f32).sqrt();
            let mut rng = crate::util::rng::Rng::derived(&[args.seed, rec.index[r], 0x0415E]);
            let mut x: Vec<f32> = (0..WINDOW_LEN).map(|_| rng.normal() as f32 * rms).collect();
            let mut c = Cascade::new(&SignalConfig::default_for(kind).band);
            x.iter_mut().for_each(|v| *v = c.step(*v));
            white.push(assess(kind, &x, &t));
            // A flat line with four spikes.
            let mut f = vec![0.0f32; WINDOW_LEN];
            for _ in 0..4 {
                f[rng.below(WINDOW_LEN as u64) as usize] = 10.0 * rms.max(1e-3);
            }
            spikes.push(assess(kind, &f, &t));
            // Inverted and time-reversed.
            let inv: Vec<f32> = w.iter().map(|v| -v).collect();
            inverted.push(assess(kind, &inv, &t));
            let mut rev = w.clone();
            rev.reverse();
            reversed.push(assess(kind, &rev, &t));
            // Declared at a tenth of its rate, the stream looks ten times slower: a
            // clock running at −90 %.
            let tenth = SensorDraw {
                clock_error: -0.9,
                ..SensorDraw::identity()
            };
            let sl = window(&rec, slot, r, Some(&tenth))?;
            slow.push(assess(kind, &sl, &t));
        }
        genuine_quantiles.insert(name.to_string(), statistic_quantiles(&sensed));
        rates.push(tally(name, "simulated", "false_alarm", &clean));
        rates.push(tally(
            name,
            "through the measurement model",
            "false_alarm",
            &sensed,
        ));
        rates.push(tally(name, "white noise", "detection", &white));
        rates.push(tally(name, "flat line with spikes", "detection", &spikes));
        rates.push(tally(name, "inverted", "detection", &inverted));
        rates.push(tally(name, "time-reversed", "detection", &reversed));
        rates.push(tally(name, "rate declared 10x too low", "detection", &slow));
    }
    // The BCG in the PPG slot: the BCG stream through the PPG's band.
    let bcg_as_ppg_quantiles = {
        let slot = rec.slot(SignalKind::Bcg)?;
        let band = SignalConfig::default_for(SignalKind::Ppg);
        let mut qs = Vec::new();
        for r in 0..n {
            let view = rec.view(slot, r);
            let mut c = Cascade::new(&band.band);
            let x: Vec<f32> = view.main.iter().map(|v| c.step(*v)).collect();
            let start = rec.max_offset as usize;
            let mut w = x[start..start + WINDOW_LEN].to_vec();
            remove_baseline(&mut w, band.baseline);
            qs.push(assess(SignalKind::Ppg, &w, &t));
        }
        rates.push(tally("ppg", "BCG in the PPG slot", "detection", &qs));
        statistic_quantiles(&qs)
    };
    // Heart-rate agreement: genuine triples, and the PPG of record r beside the APW
    // of record r + 1.
    let disagree = |qs: &[Quality]| !agreement(qs, &t);
    let genuine: Vec<bool> = genuine_sensor.iter().map(|q| disagree(q)).collect();
    rates.push(agreement_rate(
        "ppg+apw+bcg",
        "heart rates disagree (through the measurement model)",
        "false_alarm",
        &genuine,
    ));
    let swapped: Vec<bool> = (0..n)
        .map(|r| disagree(&[genuine_sensor[r][0], genuine_sensor[(r + 1) % n][1]]))
        .collect();
    rates.push(agreement_rate(
        "ppg+apw",
        "APW of another record",
        "detection",
        &swapped,
    ));
    if let Some(path) = &args.model {
        let bytes = std::fs::read(path)
            .map_err(|e| anyhow::anyhow!("cannot read model {}: {e}", path.display()))?;
        let model = cardiotwin_firmware::load(&bytes)
            .map_err(|e| anyhow::anyhow!("{} is not a usable model: {e}", path.display()))?;
        if model.guard().is_none() {
            bail!(
                "{} has no guard (export it without --no-guard)",
                path.display()
            );
        }
        rates.extend(model_rates(&model, &rec, args.seed, &t)?);
    }
    Ok(QualityReport {
        dataset: args.dataset.display().to_string(),
        split: args.split.name().to_string(),
        n_records: n,
        rates,
        genuine_quantiles,
        bcg_as_ppg_quantiles,
    })
}
