//! Robustness over the prior (issue #4 item 10): every prior corner and seeded prior
//! samples through one preset; every run must end converged or in a typed error, never
//! NaN or a panic. `cardiotwin bench robustness` runs it and reports the failure rate by
//! kind, the cycles to convergence and the seconds per simulation, and the spread of
//! the converged runs' haemodynamic indices (how physiological the prior's
//! circulations are).

use super::haemodynamics::{Haemodynamics, haemodynamics};
use super::model::Theta;
use super::preset::Preset;
use super::run::simulate;
use crate::dataset::prior::Prior;
use crate::sim::SimError;
use anyhow::Result;
use rayon::prelude::*;
use serde::Serialize;
use std::collections::BTreeMap;

/// Arguments of `cardiotwin bench robustness`.
#[derive(clap::Args, Debug, Clone)]
pub struct RobustnessArgs {
    /// Preset under test.
    #[arg(long, default_value = "quick")]
    pub preset: String,
    /// Seeded prior samples (indices `first .. first + samples` of `seed`).
    #[arg(long, default_value_t = 500)]
    pub samples: u64,
    /// First prior sample index.
    #[arg(long, default_value_t = 0)]
    pub first: u64,
    /// Prior seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Leave out the 128 corners of the prior box.
    #[arg(long)]
    pub no_corners: bool,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub jobs: Option<usize>,
}

/// The 128 corners of the prior box (bit d of the corner index picks dimension d's upper
/// bound), in prior order.
pub fn prior_corners() -> Vec<Theta> {
    let prior = Prior::paper();
    (0u32..128)
        .map(|c| {
            let v: Vec<f64> = prior
                .dims
                .iter()
                .enumerate()
                .map(|(d, dim)| if c >> d & 1 == 1 { dim.high } else { dim.low })
                .collect();
            Theta::from_slice(&v).expect("7 prior dimensions")
        })
        .collect()
}

/// One run's outcome.
#[derive(Debug, Clone, Serialize)]
pub struct Outcome {
    /// Where the parameters came from: `corner N` or `seed S:I`.
    pub label: String,
    /// Parameters (prior order).
    pub theta: [f64; 7],
    /// `ok`, or the failure kind (see [`failure_kind`]).
    pub kind: String,
    /// The error message (empty when ok).
    pub message: String,
    /// Cycles run before recording (0 on error).
    pub cycles: usize,
    /// Wall time, s.
    pub wall_s: f64,
    /// The run's haemodynamic indices (converged runs only).
    pub haemodynamics: Option<Haemodynamics>,
}

/// The spread of one haemodynamic index over the converged runs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Spread {
    /// Smallest value.
    pub min: f64,
    /// 5th percentile.
    pub p05: f64,
    /// Median.
    pub median: f64,
    /// 95th percentile.
    pub p95: f64,
    /// Largest value.
    pub max: f64,
    /// Runs with a value.
    pub n: usize,
}

impl Spread {
    /// The spread of the finite `values` (`None` for none).
    pub fn of(values: impl IntoIterator<Item = f64>) -> Option<Self> {
        let mut v: Vec<f64> = values.into_iter().filter(|x| x.is_finite()).collect();
        v.sort_by(f64::total_cmp);
        let q = |p: f64| crate::eval::metrics::quantile_sorted(&v, p);
        (!v.is_empty()).then(|| Spread {
            min: v[0],
            p05: q(0.05),
            median: q(0.5),
            p95: q(0.95),
            max: v[v.len() - 1],
            n: v.len(),
        })
    }
}

/// Reads one index off a run's haemodynamics.
type IndexOf = fn(&Haemodynamics) -> Option<f64>;

/// The summary of `bench robustness`.
#[derive(Debug, Clone, Serialize)]
pub struct RobustnessReport {
    /// Preset.
    pub preset: String,
    /// Runs in all.
    pub runs: usize,
    /// Runs that did not end converged.
    pub failures: usize,
    /// failures / runs.
    pub failure_rate: f64,
    /// Failures per kind.
    pub by_kind: BTreeMap<String, usize>,
    /// Mean and largest cycles before recording over the converged runs.
    pub cycles_mean: f64,
    /// Largest cycles before recording.
    pub cycles_max: usize,
    /// Mean wall time per simulation, s (each on one core).
    pub seconds_mean: f64,
    /// Largest wall time, s.
    pub seconds_max: f64,
    /// Spread of the haemodynamic indices over the converged runs (index name →
    /// spread): how physiological the prior's circulations are, beside the biomarkers.
    pub haemodynamics: BTreeMap<&'static str, Spread>,
    /// Every run that failed.
    pub failed: Vec<Outcome>,
    /// Every run (failed or not), in input order.
    pub outcomes: Vec<Outcome>,
}

/// Kind of a failed simulation, from its typed error: `not-periodic`, `non-finite`,
/// `junction`, `boundary`, `inlet-coupling`, `initial-state`, `cfl`, `panic`, `other`.
pub fn failure_kind(e: &anyhow::Error) -> &'static str {
    for cause in e.chain() {
        if let Some(s) = cause.downcast_ref::<SimError>() {
            return match s {
                SimError::Junction { .. } => "junction",
                SimError::Boundary { .. } => "boundary",
                SimError::Coupling { .. } => "inlet-coupling",
                SimError::NonFinite { .. }
                | SimError::NonPositiveArea { .. }
                | SimError::Exploding { .. } => "non-finite",
                SimError::Network(_) => "initial-state",
                SimError::Cfl { .. } => "cfl",
                _ => "other",
            };
        }
        if cause
            .downcast_ref::<crate::circulation::CirculationError>()
            .is_some()
        {
            return "circulation";
        }
    }
    "other"
}

fn run_one(label: String, theta: Theta, preset: &Preset) -> Outcome {
    let t0 = std::time::Instant::now();
    let th = [
        theta.hr,
        theta.k1,
        theta.k2,
        theta.k3,
        theta.lv_ees,
        theta.r2_scale,
        theta.c_scale,
    ];
    let r = std::panic::catch_unwind(|| simulate(&theta, preset, |_, _| {}));
    let mut haemo = None;
    let (kind, message, cycles) = match r {
        Err(p) => {
            let m = p
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default();
            ("panic".to_string(), m, 0)
        }
        Ok(Err(e)) => (failure_kind(&e).to_string(), format!("{e:#}"), 0),
        Ok(Ok(run)) => {
            if !run.converged {
                (
                    "not-periodic".to_string(),
                    run.not_periodic_message(),
                    run.cycles,
                )
            } else if !(run.biomarkers.iter().all(|v| v.is_finite())
                && run.signals.iter().all(|v| v.is_finite()))
            {
                (
                    "non-finite".to_string(),
                    "non-finite biomarkers or signals".to_string(),
                    run.cycles,
                )
            } else {
                haemo = Some(haemodynamics(&run, theta.hr));
                ("ok".to_string(), String::new(), run.cycles)
            }
        }
    };
    Outcome {
        label,
        theta: th,
        kind,
        message,
        cycles,
        wall_s: t0.elapsed().as_secs_f64(),
        haemodynamics: haemo,
    }
}

/// Runs the corners (unless excluded) and the seeded samples and summarises.
pub fn run(args: &RobustnessArgs) -> Result<RobustnessReport> {
    let preset = Preset::named(&args.preset)?;
    let prior = Prior::paper();
    let mut cases: Vec<(String, Theta)> = Vec::new();
    if !args.no_corners {
        for (k, t) in prior_corners().into_iter().enumerate() {
            cases.push((format!("corner {k}"), t));
        }
    }
    for i in args.first..args.first + args.samples {
        cases.push((
            format!("seed {}:{i}", args.seed),
            Theta::from_slice(&prior.sample(args.seed, i))?,
        ));
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.jobs.unwrap_or(0))
        .build()?;
    let outcomes: Vec<Outcome> = pool.install(|| {
        cases
            .into_par_iter()
            .map(|(label, th)| {
                let o = run_one(label, th, &preset);
                if o.kind != "ok" {
                    eprintln!("{}: {} ({})", o.label, o.kind, o.message);
                }
                o
            })
            .collect()
    });
    Ok(summarise(&preset, outcomes))
}

/// The report over a set of outcomes.
pub fn summarise(preset: &Preset, outcomes: Vec<Outcome>) -> RobustnessReport {
    let mut by_kind = BTreeMap::new();
    for o in outcomes.iter().filter(|o| o.kind != "ok") {
        *by_kind.entry(o.kind.clone()).or_insert(0) += 1;
    }
    let ok: Vec<&Outcome> = outcomes.iter().filter(|o| o.kind == "ok").collect();
    let failures = outcomes.len() - ok.len();
    let hs: Vec<&Haemodynamics> = ok.iter().filter_map(|o| o.haemodynamics.as_ref()).collect();
    let index: [(&'static str, IndexOf); 8] = [
        ("aortic_pulse_pressure_mmhg", |h| {
            Some(h.aortic_systolic_mmhg - h.aortic_diastolic_mmhg)
        }),
        ("radial_pulse_pressure_mmhg", |h| {
            Some(h.radial_systolic_mmhg - h.radial_diastolic_mmhg)
        }),
        ("pulse_amplification", |h| h.pulse_amplification),
        ("peak_aortic_flow_ml_s", |h| Some(h.peak_aortic_flow_ml_s)),
        ("peak_ejection_gradient_mmhg", |h| {
            h.peak_ejection_gradient_mmhg
        }),
        ("pre_ejection_ms", |h| h.pre_ejection_ms),
        ("ejection_time_ms", |h| h.ejection_time_ms),
        ("ejection_time_over_weissler", |h| {
            h.ejection_time_ms.map(|t| t / h.weissler_ejection_time_ms)
        }),
    ];
    let haemodynamics = index
        .iter()
        .filter_map(|(name, f)| Spread::of(hs.iter().filter_map(|h| f(h))).map(|s| (*name, s)))
        .collect();
    RobustnessReport {
        preset: preset.name.into(),
        runs: outcomes.len(),
        failures,
        failure_rate: failures as f64 / outcomes.len().max(1) as f64,
        by_kind,
        cycles_mean: ok.iter().map(|o| o.cycles as f64).sum::<f64>() / ok.len().max(1) as f64,
        cycles_max: ok.iter().map(|o| o.cycles).max().unwrap_or(0),
        seconds_mean: outcomes.iter().map(|o| o.wall_s).sum::<f64>() / outcomes.len().max(1) as f64,
        seconds_max: outcomes.iter().map(|o| o.wall_s).fold(0.0, f64::max),
        haemodynamics,
        failed: outcomes
            .iter()
            .filter(|o| o.kind != "ok")
            .cloned()
            .collect(),
        outcomes,
    }
}

#[cfg(test)]
mod tests {
    use super::Spread;

    #[test]
    fn spread_takes_quantiles_of_the_finite_values() {
        let s = Spread::of((0..=100).map(f64::from).chain([f64::NAN])).expect("values");
        assert_eq!(
            (s.min, s.p05, s.median, s.p95, s.max, s.n),
            (0.0, 5.0, 50.0, 95.0, 100.0, 101)
        );
        assert!(Spread::of([f64::NAN]).is_none());
        assert!(Spread::of(std::iter::empty()).is_none());
    }
}
