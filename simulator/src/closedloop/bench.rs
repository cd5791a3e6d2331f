//! `cardiotwin bench closed-loop`: the same prior samples under two presets, side by
//! side: wall time, biomarker differences, normalised RMS differences of the signals.

use super::model::Theta;
use super::preset::Preset;
use super::run::{ClosedLoopRun, simulate};
use crate::schema::prior::Prior;
use crate::schema::{BIOMARKERS, CHANNELS, SIGNAL_SAMPLES};
use anyhow::{Context, Result};
use rayon::prelude::*;
use serde::Serialize;

/// What `cardiotwin bench closed-loop` compares (its arguments).
#[derive(Debug, Clone)]
pub struct BenchOptions {
    /// Prior samples to compare (sample 0 is replaced by the baseline).
    pub samples: u64,
    /// Prior seed.
    pub seed: u64,
    /// Reference preset.
    pub reference: String,
    /// Preset under test.
    pub candidate: String,
    /// Worker threads.
    pub jobs: Option<usize>,
    /// Instead of `--reference`: the candidate preset itself run for exactly this many
    /// cycles with no convergence test, no coarse start and no cycle replication (a long
    /// plain run, the reference for what stopping at periodicity loses).
    pub reference_cycles: Option<usize>,
    /// Also append each sample's comparison to this file as one JSON line as soon as
    /// it is done (a long `paper` run cut short keeps what it finished).
    pub jsonl: Option<std::path::PathBuf>,
}

/// One sample's comparison.
#[derive(Debug, Clone, Serialize)]
pub struct SampleComparison {
    /// Parameters.
    pub theta: Vec<f64>,
    /// Wall time of the reference and the candidate, s.
    pub seconds: [f64; 2],
    /// Cycles run before recording by each.
    pub cycles: [usize; 2],
    /// |Δ| / |reference| per biomarker.
    pub biomarker_rel_error: Vec<f64>,
    /// |Δ| per biomarker, in its unit (for values near zero, such as a CVP of a few
    /// tenths of a mmHg, where the relative error says little).
    pub biomarker_abs_error: Vec<f64>,
    /// RMS(Δ) / range(reference) per channel; the PPG's mean is removed from both
    /// first (`docs/design.md` Signals: the PPG is a relative volume, and the preprocessing removes
    /// its level).
    pub signal_nrms: Vec<f64>,
    /// The PPG's NRMS with its level kept (for comparison with earlier runs).
    pub ppg_level_nrms: f64,
}

/// The summary.
#[derive(Debug, Clone, Serialize)]
pub struct Comparison {
    /// Reference preset.
    pub reference: String,
    /// Candidate preset.
    pub candidate: String,
    /// Per sample.
    pub samples: Vec<SampleComparison>,
    /// Mean reference time / mean candidate time.
    pub speedup: f64,
    /// Mean candidate seconds per simulation (one core each).
    pub candidate_seconds_mean: f64,
    /// Largest biomarker relative error over samples, per biomarker.
    pub max_biomarker_rel_error: Vec<(String, f64)>,
    /// Largest signal NRMS over samples, per channel.
    pub max_signal_nrms: Vec<(String, f64)>,
}

/// Index of the PPG in [`CHANNELS`].
const PPG: usize = 1;

/// RMS(x − r) / range(r) over one channel; with `relative`, the two means removed
/// first.
fn nrms(r: &[f32], x: &[f32], relative: bool) -> f64 {
    let mean = |v: &[f32]| v.iter().map(|&p| f64::from(p)).sum::<f64>() / v.len().max(1) as f64;
    let shift = if relative { mean(x) - mean(r) } else { 0.0 };
    let (lo, hi) = r
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(l, h), &v| {
            (l.min(v), h.max(v))
        });
    let mse = r
        .iter()
        .zip(x)
        .map(|(p, q)| (f64::from(q - p) - shift).powi(2))
        .sum::<f64>()
        / r.len().max(1) as f64;
    mse.sqrt() / f64::from(hi - lo).max(1e-12)
}

/// The PPG's NRMS with its level kept (see [`SampleComparison::ppg_level_nrms`]).
pub fn ppg_level_nrms(a: &ClosedLoopRun, b: &ClosedLoopRun) -> f64 {
    let n = SIGNAL_SAMPLES;
    let ch = PPG * n..(PPG + 1) * n;
    nrms(&a.signals[ch.clone()], &b.signals[ch], false)
}

/// Relative biomarker errors and normalised RMS signal differences of `b` against the
/// reference `a` (the benchmark's measures; the PPG without its level, see
/// [`SampleComparison::signal_nrms`]).
pub fn compare(a: &ClosedLoopRun, b: &ClosedLoopRun) -> (Vec<f64>, Vec<f64>) {
    let rel = a
        .biomarkers
        .iter()
        .zip(&b.biomarkers)
        .map(|(r, c)| (c - r).abs() / r.abs().max(1e-12))
        .collect();
    let n = SIGNAL_SAMPLES;
    let nrms = (0..CHANNELS.len())
        .map(|c| {
            let ch = c * n..(c + 1) * n;
            nrms(&a.signals[ch.clone()], &b.signals[ch], c == PPG)
        })
        .collect();
    (rel, nrms)
}

/// Runs the comparison.
pub fn run(args: &BenchOptions) -> Result<Comparison> {
    let pc = Preset::named(&args.candidate)?;
    let pr = match args.reference_cycles {
        Some(n) => Preset {
            cycles_max: n.max(1),
            fixed_cycles: true,
            replicate_cycle: false,
            coarse_start_dx: None,
            start_from: None,
            extrapolate: false,
            ..pc
        },
        None => Preset::named(&args.reference)?,
    };
    let prior = Prior::paper();
    let thetas: Vec<Theta> = (0..args.samples)
        .map(|i| {
            if i == 0 {
                Ok(Theta::baseline())
            } else {
                Theta::from_slice(&prior.sample(args.seed, i))
            }
        })
        .collect::<Result<_>>()?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.jobs.unwrap_or(0))
        .build()?;
    let jsonl = match &args.jsonl {
        Some(p) => Some(std::sync::Mutex::new(
            std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(p)
                .with_context(|| format!("opening {}", p.display()))?,
        )),
        None => None,
    };
    let samples: Vec<SampleComparison> = pool.install(|| {
        thetas
            .par_iter()
            .map(|th| -> Result<SampleComparison> {
                let a = simulate(th, &pr, |_, _| {})?;
                let b = simulate(th, &pc, |_, _| {})?;
                let (rel, nrms) = compare(&a, &b);
                eprintln!(
                    "sample {:?}: {} {:.1} s, {} {:.2} s, max biomarker error {:.3} %, max NRMS {:.3} %",
                    [th.hr, th.lv_ees, th.r2_scale, th.c_scale],
                    pr.name,
                    a.wall_s,
                    pc.name,
                    b.wall_s,
                    100.0 * rel.iter().copied().fold(0.0, f64::max),
                    100.0 * nrms.iter().copied().fold(0.0, f64::max)
                );
                let sc = SampleComparison {
                    theta: vec![th.hr, th.k1, th.k2, th.k3, th.lv_ees, th.r2_scale, th.c_scale],
                    seconds: [a.wall_s, b.wall_s],
                    cycles: [a.cycles, b.cycles],
                    biomarker_rel_error: rel,
                    biomarker_abs_error: a
                        .biomarkers
                        .iter()
                        .zip(&b.biomarkers)
                        .map(|(r, c)| (c - r).abs())
                        .collect(),
                    signal_nrms: nrms,
                    ppg_level_nrms: ppg_level_nrms(&a, &b),
                };
                if let Some(f) = &jsonl {
                    use std::io::Write;
                    let line = serde_json::to_string(&sc)?;
                    let mut f = f
                        .lock()
                        .map_err(|_| anyhow::anyhow!("the JSON-lines file lock is poisoned"))?;
                    writeln!(f, "{line}").context("writing the JSON-lines file")?;
                }
                Ok(sc)
            })
            .collect::<Result<Vec<_>>>()
    })?;
    let mean =
        |k: usize| samples.iter().map(|s| s.seconds[k]).sum::<f64>() / samples.len().max(1) as f64;
    let max_over = |f: &dyn Fn(&SampleComparison) -> &Vec<f64>, i: usize| {
        samples.iter().map(|s| f(s)[i]).fold(0.0, f64::max)
    };
    Ok(Comparison {
        reference: match args.reference_cycles {
            Some(n) => format!("{} ({n} cycles, not replicated)", pr.name),
            None => pr.name.into(),
        },
        candidate: pc.name.into(),
        speedup: mean(0) / mean(1).max(1e-12),
        candidate_seconds_mean: mean(1),
        max_biomarker_rel_error: BIOMARKERS
            .iter()
            .enumerate()
            .map(|(i, (k, _))| (k.to_string(), max_over(&|s| &s.biomarker_rel_error, i)))
            .collect(),
        max_signal_nrms: CHANNELS
            .iter()
            .enumerate()
            .map(|(i, c)| (c.to_string(), max_over(&|s| &s.signal_nrms, i)))
            .collect(),
        samples,
    })
}
