//! `cardiotwin bench closed-loop`: the same prior samples under two presets, side by
//! side: wall time, biomarker differences, normalised RMS differences of the signals.

use super::model::Theta;
use super::preset::Preset;
use super::run::{ClosedLoopRun, simulate};
use crate::dataset::prior::Prior;
use crate::dataset::simulator::{BIOMARKERS, CHANNELS, SIGNAL_SAMPLES};
use anyhow::Result;
use rayon::prelude::*;
use serde::Serialize;

/// Arguments of `cardiotwin bench closed-loop`.
#[derive(clap::Args, Debug, Clone)]
pub struct ClosedLoopBenchArgs {
    /// Prior samples to compare (sample 0 is replaced by the baseline).
    #[arg(long, default_value_t = 3)]
    pub samples: u64,
    /// Prior seed.
    #[arg(long, default_value_t = 2026)]
    pub seed: u64,
    /// Reference preset.
    #[arg(long, default_value = "paper")]
    pub reference: String,
    /// Preset under test.
    #[arg(long, default_value = "fast")]
    pub candidate: String,
    /// Worker threads.
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Instead of `--reference`: the candidate preset itself run for exactly this many
    /// cycles with no convergence test, no coarse start and no cycle replication (a long
    /// plain run, the reference for what stopping at periodicity loses).
    #[arg(long)]
    pub reference_cycles: Option<usize>,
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
    /// RMS(Δ) / range(reference) per channel.
    pub signal_nrms: Vec<f64>,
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

/// Relative biomarker errors and normalised RMS signal differences of `b` against the reference `a` (the benchmark's measures).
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
            let (r, x) = (
                &a.signals[c * n..(c + 1) * n],
                &b.signals[c * n..(c + 1) * n],
            );
            let (lo, hi) = r
                .iter()
                .fold((f32::INFINITY, f32::NEG_INFINITY), |(l, h), &v| {
                    (l.min(v), h.max(v))
                });
            let mse = r
                .iter()
                .zip(x)
                .map(|(p, q)| ((p - q) as f64).powi(2))
                .sum::<f64>()
                / n as f64;
            mse.sqrt() / f64::from(hi - lo).max(1e-12)
        })
        .collect();
    (rel, nrms)
}

/// Runs the comparison.
pub fn run(args: &ClosedLoopBenchArgs) -> Result<Comparison> {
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
                Ok(SampleComparison {
                    theta: vec![th.hr, th.k1, th.k2, th.k3, th.lv_ees, th.r2_scale, th.c_scale],
                    seconds: [a.wall_s, b.wall_s],
                    cycles: [a.cycles, b.cycles],
                    biomarker_rel_error: rel,
                    signal_nrms: nrms,
                })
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
