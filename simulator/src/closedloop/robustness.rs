//! Robustness over the prior (issue #4 item 10): every prior corner and seeded prior
//! samples through one preset; every run must end converged or in a typed error, never
//! NaN or a panic. `cardiotwin bench robustness` runs it and reports the failure rate by
//! kind, the cycles to convergence and the seconds per simulation, and the spread of
//! the converged runs' haemodynamic indices (how physiological the prior's
//! circulations are), judged against the acceptance ranges of
//! [`physiology`](super::physiology). `--pairs N` adds the paired sensitivities (N
//! prior samples at c_scale 0.5 and 2; the baseline with LV Ees 0.5 and with HR 150)
//! and the baseline's own checks.

use super::haemodynamics::{Haemodynamics, haemodynamics};
use super::model::Theta;
use super::physiology::{Check, Target, check_prior};
use super::preset::Preset;
use super::run::simulate;
use super::simulator::failure_kind;
use crate::schema::FailureKind;
use crate::schema::biomarker;
use crate::schema::prior::Prior;
use anyhow::Result;
use rayon::prelude::*;
use serde::Serialize;
use std::collections::BTreeMap;

/// What `cardiotwin bench robustness` runs (its arguments).
#[derive(Debug, Clone)]
pub struct RobustnessOptions {
    /// Preset under test.
    pub preset: String,
    /// Seeded prior samples (indices `first .. first + samples` of `seed`).
    pub samples: u64,
    /// First prior sample index.
    pub first: u64,
    /// Prior seed.
    pub seed: u64,
    /// Leave out the 128 corners of the prior box.
    pub no_corners: bool,
    /// Worker threads (default: all cores).
    pub jobs: Option<usize>,
    /// Paired sensitivities over this many prior samples (0 = none): each at c_scale 0.5
    /// and 2 (pulse pressures must fall, the PPG amplitude rise), plus the baseline, the
    /// baseline with LV Ees 0.5 (PCWP up, EF down) and with HR 150 (CO ratio).
    pub pairs: u64,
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
    /// `ok`, or the failure kind's name ([`FailureKind::name`], from [`failure_kind`]).
    pub kind: String,
    /// The error message (empty when ok).
    pub message: String,
    /// Cycles run before recording (0 on error).
    pub cycles: usize,
    /// Wall time, s.
    pub wall_s: f64,
    /// The run's haemodynamic indices (converged runs only).
    pub haemodynamics: Option<Haemodynamics>,
    /// The 13 biomarkers (converged runs only).
    pub biomarkers: Option<[f64; 13]>,
    /// PPG peak-to-peak over the record, mL (converged runs only).
    pub ppg_amplitude_ml: Option<f64>,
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
        let q = |p: f64| crate::util::quantile_sorted(&v, p);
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

/// Reads one index off a run's haemodynamics and biomarkers.
type IndexOf = fn(&Haemodynamics, &[f64; 13]) -> Option<f64>;

/// The haemodynamic indices of the spread (name → how to read it).
const INDICES: [(&str, IndexOf); 20] = [
    ("aortic_pulse_pressure_mmhg", |h, _| {
        Some(h.aortic_systolic_mmhg - h.aortic_diastolic_mmhg)
    }),
    ("radial_pulse_pressure_mmhg", |h, _| {
        Some(h.radial_systolic_mmhg - h.radial_diastolic_mmhg)
    }),
    ("pulse_amplification", |h, _| h.pulse_amplification),
    ("map_mmhg", |_, b| biomarker(b, "map")),
    ("co_l_min", |_, b| biomarker(b, "co")),
    ("cvp_mmhg", |_, b| biomarker(b, "cvp")),
    ("pcwp_mmhg", |_, b| biomarker(b, "pcwp")),
    ("mpap_mmhg", |_, b| biomarker(b, "mpap")),
    ("svr_dyn_s_cm5", |_, b| biomarker(b, "svr")),
    ("lv_ef_percent", |_, b| biomarker(b, "lv_ef")),
    ("peak_aortic_flow_ml_s", |h, _| {
        Some(h.peak_aortic_flow_ml_s)
    }),
    ("peak_flow_per_stroke_volume_1_s", |h, _| {
        h.peak_flow_per_stroke_volume
    }),
    ("aortic_pwv_m_s", |h, _| h.aortic_pwv_m_s),
    ("aortic_pwv_over_c0", |h, _| h.aortic_pwv_over_c0),
    ("tree_compliance_ml_mmhg", |h, _| {
        Some(h.tree_compliance_ml_mmhg)
    }),
    ("terminal_compliance_ml_mmhg", |h, _| {
        Some(h.terminal_compliance_ml_mmhg)
    }),
    ("peak_ejection_gradient_mmhg", |h, _| {
        h.peak_ejection_gradient_mmhg
    }),
    ("pre_ejection_ms", |h, _| h.pre_ejection_ms),
    ("ejection_time_ms", |h, _| h.ejection_time_ms),
    ("ejection_time_over_weissler", |h, _| {
        h.ejection_time_ms.map(|t| t / h.weissler_ejection_time_ms)
    }),
];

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
    /// The acceptance rows over the prior, judged ([`physiology`](super::physiology)).
    pub checks: Vec<Check>,
    /// The paired sensitivities and the baseline's checks (`--pairs`).
    pub sensitivities: Option<Sensitivities>,
    /// Every run that failed.
    pub failed: Vec<Outcome>,
    /// Every run (failed or not), in input order.
    pub outcomes: Vec<Outcome>,
}

fn run_one(label: String, theta: Theta, preset: &Preset) -> Outcome {
    let t0 = std::time::Instant::now();
    let th = theta.to_array();
    let r = std::panic::catch_unwind(|| simulate(&theta, preset, |_, _| {}));
    let (mut haemo, mut biomarkers, mut ppg_amplitude_ml) = (None, None, None);
    let (kind, message, cycles) = match r {
        Err(p) => {
            let m = p
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default();
            (FailureKind::Panic.name().to_string(), m, 0)
        }
        Ok(Err(e)) => (failure_kind(&e).name().to_string(), format!("{e:#}"), 0),
        Ok(Ok(run)) => {
            if !run.converged {
                (
                    FailureKind::NotPeriodic.name().to_string(),
                    run.not_periodic_message(),
                    run.cycles,
                )
            } else if !(run.biomarkers.iter().all(|v| v.is_finite())
                && run.signals.iter().all(|v| v.is_finite()))
            {
                (
                    FailureKind::NonFinite.name().to_string(),
                    "non-finite biomarkers or signals".to_string(),
                    run.cycles,
                )
            } else {
                haemo = Some(haemodynamics(&run, theta.hr));
                biomarkers = Some(run.biomarkers);
                let n = crate::schema::SIGNAL_SAMPLES;
                let ppg = &run.signals[n..2 * n];
                let (lo, hi) = ppg
                    .iter()
                    .fold((f32::INFINITY, f32::NEG_INFINITY), |(l, h), &v| {
                        (l.min(v), h.max(v))
                    });
                ppg_amplitude_ml = Some(f64::from(hi - lo));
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
        biomarkers,
        ppg_amplitude_ml,
    }
}

fn run_all(pool: &rayon::ThreadPool, cases: Vec<(String, Theta)>, preset: &Preset) -> Vec<Outcome> {
    pool.install(|| {
        cases
            .into_par_iter()
            .map(|(label, th)| {
                let o = run_one(label, th, preset);
                if o.kind != "ok" {
                    eprintln!("{}: {} ({})", o.label, o.kind, o.message);
                }
                o
            })
            .collect()
    })
}

/// Runs the corners (unless excluded) and the seeded samples and summarises.
pub fn run(args: &RobustnessOptions) -> Result<RobustnessReport> {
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
    let outcomes = run_all(&pool, cases, &preset);
    let mut report = summarise(&preset, outcomes);
    if args.pairs > 0 {
        report.sensitivities = Some(sensitivities(&pool, &preset, args.seed, args.pairs)?);
    }
    Ok(report)
}

/// The report over a set of outcomes.
pub fn summarise(preset: &Preset, outcomes: Vec<Outcome>) -> RobustnessReport {
    let mut by_kind = BTreeMap::new();
    for o in outcomes.iter().filter(|o| o.kind != "ok") {
        *by_kind.entry(o.kind.clone()).or_insert(0) += 1;
    }
    let ok: Vec<&Outcome> = outcomes.iter().filter(|o| o.kind == "ok").collect();
    let failures = outcomes.len() - ok.len();
    let hs: Vec<(&Haemodynamics, &[f64; 13])> = ok
        .iter()
        .filter_map(|o| o.haemodynamics.as_ref().zip(o.biomarkers.as_ref()))
        .collect();
    let values: BTreeMap<&'static str, Vec<f64>> = INDICES
        .iter()
        .map(|(name, f)| (*name, hs.iter().filter_map(|(h, b)| f(h, b)).collect()))
        .collect();
    let haemodynamics = values
        .iter()
        .filter_map(|(name, v)| Spread::of(v.iter().copied()).map(|s| (*name, s)))
        .collect();
    let checks = check_prior(&values, failures);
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
        checks,
        sensitivities: None,
        failed: outcomes
            .iter()
            .filter(|o| o.kind != "ok")
            .cloned()
            .collect(),
        outcomes,
    }
}

/// The paired sensitivities (acceptance row 10) and the baseline's checks (row 11).
#[derive(Debug, Clone, Serialize)]
pub struct Sensitivities {
    /// Prior samples moved from c_scale 0.5 to 2.
    pub pairs: u64,
    /// Judged rows 10 and 11.
    pub checks: Vec<Check>,
    /// The pairs' runs (c_scale 0.5 then 2 for each sample), then the baseline, the
    /// baseline at LV Ees 0.5 and at HR 150.
    pub outcomes: Vec<Outcome>,
}

/// Runs the paired sensitivities: samples `0 .. pairs` of `seed` at c_scale 0.5 and 2,
/// the baseline, and the baseline with LV Ees 0.5 and with HR 150. A failed run fails
/// every row it enters.
pub fn sensitivities(
    pool: &rayon::ThreadPool,
    preset: &Preset,
    seed: u64,
    pairs: u64,
) -> Result<Sensitivities> {
    let prior = Prior::paper();
    let mut cases = Vec::new();
    for i in 0..pairs {
        let theta = Theta::from_slice(&prior.sample(seed, i))?;
        for c_scale in [0.5, 2.0] {
            cases.push((
                format!("seed {seed}:{i} c_scale {c_scale}"),
                Theta { c_scale, ..theta },
            ));
        }
    }
    let base = Theta::baseline();
    cases.push(("baseline".into(), base));
    cases.push((
        "baseline lv_ees 0.5".into(),
        Theta {
            lv_ees: 0.5,
            ..base
        },
    ));
    cases.push(("baseline hr 150".into(), Theta { hr: 150.0, ..base }));
    let outcomes = run_all(pool, cases, preset);
    let k = 2 * pairs as usize;
    let pairs_of = |f: &dyn Fn(&Outcome) -> Option<f64>| -> Vec<f64> {
        (0..pairs as usize)
            .map(|i| match (f(&outcomes[2 * i]), f(&outcomes[2 * i + 1])) {
                (Some(a), Some(b)) => b - a,
                _ => f64::NAN,
            })
            .collect()
    };
    let pp = |aortic: bool| {
        move |o: &Outcome| {
            o.haemodynamics.as_ref().map(|h| {
                if aortic {
                    h.aortic_systolic_mmhg - h.aortic_diastolic_mmhg
                } else {
                    h.radial_systolic_mmhg - h.radial_diastolic_mmhg
                }
            })
        }
    };
    let falls = |d: Vec<f64>| d.into_iter().map(|x| -x).collect::<Vec<_>>();
    let pairs_agree = |row, q: &str, changes: Vec<f64>, at_least: f64| {
        Check::of(row, q, Target::PairsAgree { at_least }, &changes)
    };
    let bio = |o: &Outcome, key: &str| {
        o.biomarkers
            .as_ref()
            .and_then(|b| biomarker(b, key))
            .unwrap_or(f64::NAN)
    };
    let (b, ees, fast_hr) = (&outcomes[k], &outcomes[k + 1], &outcomes[k + 2]);
    let within =
        |row, q: &str, v: f64, lo: f64, hi: f64| Check::of(row, q, Target::Within { lo, hi }, &[v]);
    let h = b.haemodynamics.as_ref();
    let checks = vec![
        pairs_agree(
            10,
            "radial PP falls, c_scale 0.5 -> 2",
            falls(pairs_of(&pp(false))),
            0.9,
        ),
        pairs_agree(
            10,
            "aortic PP falls, c_scale 0.5 -> 2",
            falls(pairs_of(&pp(true))),
            0.9,
        ),
        pairs_agree(
            10,
            "PPG amplitude rises, c_scale 0.5 -> 2",
            pairs_of(&|o: &Outcome| o.ppg_amplitude_ml),
            1.0,
        ),
        within(
            10,
            "PCWP rise at LV Ees 0.5, mmHg",
            bio(ees, "pcwp") - bio(b, "pcwp"),
            5.0,
            f64::INFINITY,
        ),
        within(
            10,
            "LV EF at LV Ees 0.5, %",
            bio(ees, "lv_ef"),
            f64::NEG_INFINITY,
            35.0,
        ),
        within(
            10,
            "CO ratio HR 150 / 75",
            bio(fast_hr, "co") / bio(b, "co"),
            0.0,
            1.35,
        ),
        within(11, "baseline MAP, mmHg", bio(b, "map"), 87.0, 93.0),
        within(
            11,
            "baseline aortic PP, mmHg",
            h.map_or(f64::NAN, |h| {
                h.aortic_systolic_mmhg - h.aortic_diastolic_mmhg
            }),
            30.0,
            50.0,
        ),
        within(
            11,
            "baseline amplification",
            h.and_then(|h| h.pulse_amplification).unwrap_or(f64::NAN),
            1.2,
            1.6,
        ),
        within(
            11,
            "baseline peak aortic flow, mL/s",
            h.map_or(f64::NAN, |h| h.peak_aortic_flow_ml_s),
            0.0,
            600.0,
        ),
        within(11, "baseline CVP, mmHg", bio(b, "cvp"), 2.0, 8.0),
        within(11, "baseline PCWP, mmHg", bio(b, "pcwp"), 6.0, 12.0),
        within(11, "baseline CO, L/min", bio(b, "co"), 5.0, 6.5),
        within(11, "baseline LV EF, %", bio(b, "lv_ef"), 55.0, 70.0),
    ];
    Ok(Sensitivities {
        pairs,
        checks,
        outcomes,
    })
}

/// The report as text: the run counts, the spread and the pass/fail tables.
pub fn render(r: &RobustnessReport) -> String {
    let mut s = format!(
        "bench robustness, preset {}: {} runs, {} failed ({:.1} %); cycles mean {:.1}, max {}; {:.2} s per simulation on average, {:.2} s at most\n",
        r.preset,
        r.runs,
        r.failures,
        100.0 * r.failure_rate,
        r.cycles_mean,
        r.cycles_max,
        r.seconds_mean,
        r.seconds_max
    );
    for (kind, n) in &r.by_kind {
        s.push_str(&format!("  failed {kind}: {n}\n"));
    }
    s.push_str(&format!(
        "\n{:<34} {:>9} {:>9} {:>9} {:>9} {:>9} {:>5}\n",
        "index", "min", "5 %", "median", "95 %", "max", "n"
    ));
    for (name, sp) in &r.haemodynamics {
        s.push_str(&format!(
            "{name:<34} {:>9.3} {:>9.3} {:>9.3} {:>9.3} {:>9.3} {:>5}\n",
            sp.min, sp.p05, sp.median, sp.p95, sp.max, sp.n
        ));
    }
    s.push_str("\nacceptance over the prior\n");
    s.push_str(&super::physiology::table(&r.checks));
    if let Some(sens) = &r.sensitivities {
        s.push_str(&format!(
            "\npaired sensitivities ({} prior samples) and the baseline\n",
            sens.pairs
        ));
        s.push_str(&super::physiology::table(&sens.checks));
    }
    s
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
