//! `cardiotwin infer`: posterior biomarkers from raw recordings with an exported
//! `.ctm` model, through the same code the wearable runs — the shared preprocessing
//! with the model's own configuration, then the firmware library (int8 CNN, one-pass
//! MAF sampling, summaries) on the host.
//!
//! Signals are read at their own rates (`FILE@HZ`, or `--rate` for all files without
//! a suffix) by [`crate::signal_io::read_signal`], the reader `preprocess` uses too:
//! `.csv`/`.txt` (one column, by index or header name: `FILE@HZ:COLUMN`), raw
//! little-endian `.f32`, or `.npy` (a 1-D array, or 2-D with one row or column, of any
//! float or integer type). The window starts at `--offset` model-rate samples (125 Hz); by
//! default at the largest offset all signals allow (the latest 8.192 s, and the
//! offset the evaluation uses for dataset-length records).

use anyhow::{Context, Result, bail};
use cardiotwin_firmware::{Model, Scratch};
use cardiotwin_shared::SignalKind;
use cardiotwin_shared::pipeline::Preprocessor;
use serde::Serialize;

/// One raw recording.
#[derive(Debug, Clone)]
pub struct Recording {
    /// Signal.
    pub kind: SignalKind,
    /// Raw samples.
    pub samples: Vec<f32>,
    /// Rate, Hz.
    pub rate_hz: u32,
    /// Where it came from (for messages).
    pub source: String,
}

/// One biomarker's posterior summary.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BiomarkerResult {
    /// Key.
    pub name: String,
    /// Unit.
    pub unit: String,
    /// Posterior mean.
    pub mean: f32,
    /// Posterior median.
    pub median: f32,
    /// 5 % quantile.
    pub q05: f32,
    /// 95 % quantile.
    pub q95: f32,
    /// Mode estimate.
    pub mode: f32,
}

/// What `infer` reports.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct InferReport {
    /// Model file.
    pub model: String,
    /// Signals used, model order.
    pub signals: Vec<String>,
    /// Signals given but not used by the model.
    pub ignored: Vec<String>,
    /// Window offset (model-rate samples).
    pub offset: u64,
    /// Draws.
    pub samples: usize,
    /// Seed.
    pub seed: u64,
    /// Per biomarker, model order.
    pub biomarkers: Vec<BiomarkerResult>,
    /// Signal quality per input, model order (`cardiotwin_shared::quality`).
    pub quality: Vec<ChannelQuality>,
    /// The inputs' heart rates agree.
    pub hr_agreement: bool,
    /// The model's out-of-distribution guard on the flow's context, if it has one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub guard: Option<GuardResult>,
    /// Fraction of the posterior draws inside the model's bounds (1 without bounds;
    /// the others were drawn again).
    pub acceptance: f64,
    /// `ok`, or `suspect` when a quality check or the guard fired or the heart rates
    /// disagree: the posterior is then not to be trusted.
    pub verdict: &'static str,
}

/// The guard's reading of one observation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GuardResult {
    /// Squared Mahalanobis distance of the context from the training windows'.
    pub distance: f32,
    /// Threshold (set at `false_alarm` on held-out simulations).
    pub threshold: f32,
    /// False-alarm rate of the threshold.
    pub false_alarm: f32,
    /// `distance > threshold`.
    pub outside: bool,
}

/// The signal-quality checks of one input window.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ChannelQuality {
    /// Signal.
    pub signal: String,
    /// Heart rate from the window's autocorrelation, bpm.
    pub hr_bpm: f32,
    /// Autocorrelation at the beat period.
    pub periodicity: f32,
    /// Periodic-to-aperiodic power, dB.
    pub snr_db: f32,
    /// Checks that failed (empty: none).
    pub flags: Vec<&'static str>,
}

/// The signal-quality verdict of `windows` (model order, `kinds`).
pub fn quality_of(kinds: &[SignalKind], windows: &[Vec<f32>]) -> (Vec<ChannelQuality>, bool) {
    use cardiotwin_shared::quality::{Flags, Thresholds, agreement, assess};
    let t = Thresholds::DEFAULT;
    let qs: Vec<_> = kinds
        .iter()
        .zip(windows)
        .map(|(k, w)| assess(*k, w, &t))
        .collect();
    let channels = kinds
        .iter()
        .zip(&qs)
        .map(|(k, q)| ChannelQuality {
            signal: k.name().to_string(),
            hr_bpm: q.hr_bpm,
            periodicity: q.periodicity,
            snr_db: q.snr_db,
            flags: Flags::NAMES
                .iter()
                .filter(|(bit, _)| q.flags.has(*bit))
                .map(|(_, n)| *n)
                .collect(),
        })
        .collect();
    (channels, agreement(&qs, &t))
}

/// The model's inputs, in model order.
pub fn model_signals(model: &Model<'_>) -> Vec<SignalKind> {
    model.signals().to_vec()
}

/// Runs inference on `recordings` with the loaded `model` (library form of the
/// command; `model_name` is only used in the report).
pub fn infer(
    model: &Model<'_>,
    model_name: &str,
    recordings: &[Recording],
    samples: usize,
    seed: u64,
    offset: Option<u64>,
    strict: bool,
) -> Result<InferReport> {
    // Checked before anything is allocated for the draws.
    let limit = cardiotwin_firmware::limits::MAX_SAMPLES;
    if samples == 0 || samples > limit {
        bail!("--samples must be 1 to {limit}, got {samples}");
    }
    let needed = model_signals(model);
    let missing: Vec<&str> = needed
        .iter()
        .filter(|k| !recordings.iter().any(|r| r.kind == **k))
        .map(|k| k.name())
        .collect();
    if !missing.is_empty() {
        bail!(
            "model {model_name} needs signal(s) {} (it takes {}); pass {}",
            missing.join(", "),
            needed
                .iter()
                .map(|k| k.name())
                .collect::<Vec<_>>()
                .join("+"),
            missing
                .iter()
                .map(|m| format!("--{m} FILE@HZ"))
                .collect::<Vec<_>>()
                .join(" ")
        );
    }
    let ignored: Vec<String> = recordings
        .iter()
        .filter(|r| !needed.contains(&r.kind))
        .map(|r| r.kind.name().to_string())
        .collect();
    if !ignored.is_empty() {
        let msg = format!(
            "model {model_name} does not use signal(s) {} (it takes {})",
            ignored.join(", "),
            needed
                .iter()
                .map(|k| k.name())
                .collect::<Vec<_>>()
                .join("+")
        );
        if strict {
            bail!("{msg}");
        }
        eprintln!("warning: {msg}; ignored");
    }
    let win = model.window_len();
    let mut pres = Vec::with_capacity(needed.len());
    for (i, &kind) in needed.iter().enumerate() {
        let rec = recordings
            .iter()
            .find(|r| r.kind == kind)
            .context("a needed signal vanished")?;
        let cfg = model.signal_config(i);
        let pre = Preprocessor::new(rec.rate_hz, &cfg)
            .map_err(|e| {
                anyhow::anyhow!(
                    "{} ({}) at {} Hz: {e}",
                    kind.name(),
                    rec.source,
                    rec.rate_hz
                )
            })?
            .with_conditioning(&model.conditioning(i));
        let max = pre
            .max_offset(rec.samples.len() as u64, win)
            .with_context(|| {
                format!(
                    "{} ({}): {} samples at {} Hz ({:.2} s) are shorter than one {:.3} s window",
                    kind.name(),
                    rec.source,
                    rec.samples.len(),
                    rec.rate_hz,
                    rec.samples.len() as f64 / f64::from(rec.rate_hz),
                    win as f64 / f64::from(cardiotwin_shared::MODEL_RATE_HZ)
                )
            })?;
        pres.push((rec, pre, max));
    }
    let latest = pres.iter().map(|(_, _, m)| *m).min().unwrap_or(0);
    let offset = match offset {
        Some(o) if o > latest => {
            bail!("--offset {o} is past the last full window ({latest}) of the shortest recording")
        }
        Some(o) => o,
        None => latest,
    };
    let mut windows = vec![vec![0.0f32; win]; needed.len()];
    // Context scalars of a format-4 model's inputs, in input order.
    let mut scalars = Vec::new();
    for ((rec, pre, _), w) in pres.iter().zip(windows.iter_mut()) {
        let report = pre.window(&rec.samples, offset, w).map_err(|e| {
            anyhow::anyhow!(
                "{} ({}) window at offset {offset}: {e}",
                rec.kind.name(),
                rec.source
            )
        })?;
        scalars.extend(report.scalar);
    }
    let refs: Vec<&[f32]> = windows.iter().map(|w| w.as_slice()).collect();
    let d = model.dim();
    let mut theta = vec![0.0f32; samples * d];
    let mut log_q = vec![0.0f32; samples];
    let mut scratch = Box::new(Scratch::new());
    let stats = model
        .posterior_scalars(
            &refs,
            &scalars,
            samples,
            seed,
            &mut scratch,
            &mut theta,
            &mut log_q,
        )
        .map_err(|e| anyhow::anyhow!("posterior sampling with {model_name}: {e}"))?;
    let summary = cardiotwin_firmware::summarize(&theta, &log_q, samples, d)
        .map_err(|e| anyhow::anyhow!("summaries: {e}"))?;
    let biomarkers = (0..d)
        .map(|j| {
            let (name, unit) = model.biomarker(j);
            let s = &summary[j];
            BiomarkerResult {
                name: name.to_string(),
                unit: unit.to_string(),
                mean: s.mean,
                median: s.median,
                q05: s.q05,
                q95: s.q95,
                mode: s.mode,
            }
        })
        .collect();
    let (quality, hr_agreement) = quality_of(&needed, &windows);
    let guard = match (
        model
            .context_distance(&scratch)
            .map_err(|e| anyhow::anyhow!("the guard of {model_name}: {e}"))?,
        model.guard(),
    ) {
        (Some(distance), Some(g)) => Some(GuardResult {
            distance,
            threshold: g.threshold,
            false_alarm: g.false_alarm,
            outside: distance > g.threshold,
        }),
        _ => None,
    };
    let suspect = !hr_agreement
        || quality.iter().any(|q| !q.flags.is_empty())
        || guard.as_ref().is_some_and(|g| g.outside);
    Ok(InferReport {
        model: model_name.to_string(),
        signals: needed.iter().map(|k| k.name().to_string()).collect(),
        ignored,
        offset,
        samples,
        seed,
        biomarkers,
        quality,
        hr_agreement,
        guard,
        acceptance: stats.samples as f64 / stats.drawn.max(1) as f64,
        verdict: if suspect { "suspect" } else { "ok" },
    })
}

/// The table of a report.
pub fn table(r: &InferReport) -> String {
    let mut s = format!(
        "{} on {} (offset {}, {} draws, seed {})\n",
        r.model,
        r.signals.join("+"),
        r.offset,
        r.samples,
        r.seed
    );
    s.push_str(&format!(
        "{:<9} {:>12} {:>11}   {:<25} {:>11}\n",
        "biomarker", "unit", "median", "90 % interval [q05, q95]", "mode"
    ));
    for b in &r.biomarkers {
        s.push_str(&format!(
            "{:<9} {:>12} {:>11.4}   {:<25} {:>11.4}\n",
            b.name,
            b.unit,
            b.median,
            format!("[{:.4}, {:.4}]", b.q05, b.q95),
            b.mode
        ));
    }
    s.push_str("signal quality:\n");
    for q in &r.quality {
        s.push_str(&format!(
            "  {:<4} HR {:>6.1} bpm  periodicity {:>5.2}  SNR {:>5.1} dB  {}\n",
            q.signal,
            q.hr_bpm,
            q.periodicity,
            q.snr_db,
            if q.flags.is_empty() {
                "ok".to_string()
            } else {
                q.flags.join(", ")
            }
        ));
    }
    if r.quality.len() > 1 {
        s.push_str(&format!(
            "  heart rates {}\n",
            if r.hr_agreement { "agree" } else { "DISAGREE" }
        ));
    }
    if let Some(g) = &r.guard {
        s.push_str(&format!(
            "guard: context distance {:.1} (threshold {:.1}, {:.0} % false alarms on held-out simulations): {}\n",
            g.distance,
            g.threshold,
            100.0 * g.false_alarm,
            if g.outside { "OUTSIDE the training windows" } else { "inside" }
        ));
    }
    if r.acceptance < 1.0 {
        s.push_str(&format!(
            "bounds: {:.1} % of the draws fell inside the model's bounds (the rest were drawn again)\n",
            100.0 * r.acceptance
        ));
    }
    s.push_str(&format!("verdict: {}\n", r.verdict));
    s
}
