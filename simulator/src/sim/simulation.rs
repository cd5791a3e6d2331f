//! Cycle after cycle to the periodic steady state, recording every vessel at a fixed
//! sampling interval.
//!
//! Convergence criterion: after each cardiac cycle, for every vessel the RMS over the
//! cycle's samples of p_mid(cycle k) − p_mid(cycle k−1), in mmHg; the run has converged
//! when the maximum of that over vessels is below `tolerance_mmhg` (default 0.01 mmHg).
//! Samples are linear interpolations between the two time steps around each sample
//! time, so the record does not depend on where the (adaptive) steps fall.

use std::time::Instant;

use super::MMHG;
use super::error::{SimError, SimResult};
use super::solver::{Network, TimeStep, validate_time_step};
use super::vessel::Vessel;

/// Run options.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RunOptions {
    /// How dt is chosen.
    pub time_step: TimeStep,
    /// Most cardiac cycles to run.
    pub cycles_max: usize,
    /// Fewest cycles before convergence may be declared (≥ 2).
    pub cycles_min: usize,
    /// Periodicity tolerance on midpoint pressure, mmHg RMS.
    pub tolerance_mmhg: f64,
    /// Sampling interval of the record, s.
    pub sample_interval: f64,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self {
            time_step: TimeStep::Cfl { courant: 0.9 },
            cycles_max: 50,
            cycles_min: 2,
            tolerance_mmhg: 0.01,
            sample_interval: 1e-3,
        }
    }
}

/// Number of recorded quantities per vessel.
pub const CHANNELS: usize = 7;
/// Names (and CSV columns after `t_s`) of the recorded quantities.
pub const CHANNEL_NAMES: [&str; CHANNELS] = [
    "p_in_kpa",
    "p_mid_kpa",
    "p_out_kpa",
    "q_in_ml_s",
    "q_mid_ml_s",
    "q_out_ml_s",
    "r_mid_mm",
];

/// One cardiac cycle of every vessel, CGS: per vessel, samples × [p_in, p_mid, p_out
/// (dyn/cm²), q_in, q_mid, q_out (cm³/s), r_mid (cm)].
#[derive(Clone, Debug, PartialEq)]
pub struct CycleRecord {
    /// Sampling interval, s.
    pub dt: f64,
    /// Samples per cycle.
    pub samples: usize,
    /// Vessel labels, in network order.
    pub labels: Vec<String>,
    /// `data[v][k]` = channels of vessel `v` at sample `k` (t = k·dt from the cycle start).
    pub data: Vec<Vec<[f64; CHANNELS]>>,
}

impl CycleRecord {
    fn new(net: &Network, dt: f64, samples: usize) -> Self {
        Self {
            dt,
            samples,
            labels: net.vessels.iter().map(|v| v.label.clone()).collect(),
            data: vec![vec![[0.0; CHANNELS]; samples]; net.vessels.len()],
        }
    }

    /// One channel of one vessel as a series.
    pub fn channel(&self, vessel: usize, ch: usize) -> Vec<f64> {
        self.data[vessel].iter().map(|s| s[ch]).collect()
    }

    /// Index of a vessel by label.
    pub fn index(&self, label: &str) -> Option<usize> {
        self.labels.iter().position(|l| l == label)
    }
}

/// Result of a periodic run.
#[derive(Clone, Debug)]
pub struct RunReport {
    /// Cycles simulated.
    pub cycles: usize,
    /// Whether the tolerance was met.
    pub converged: bool,
    /// Max over vessels of the RMS midpoint-pressure change after each cycle (≥ 2), mmHg.
    pub rms_history: Vec<f64>,
    /// Time steps taken.
    pub steps: u64,
    /// Grid-node updates (steps × nodes).
    pub node_updates: u64,
    /// Nodes in the network.
    pub nodes: usize,
    /// Wall time of the stepping, s.
    pub wall_s: f64,
    /// The last simulated cycle.
    pub last_cycle: CycleRecord,
}

fn probe_vessel(v: &Vessel) -> [f64; CHANNELS] {
    v.channels(&v.raw_probe())
}

/// Runs cardiac cycles from t = 0 (the start of the inlet cycle) until the periodic
/// steady state or `cycles_max`; `progress(cycle, rms_mmhg)` is called after each cycle.
pub fn run_periodic(
    net: &mut Network,
    opts: &RunOptions,
    mut progress: impl FnMut(usize, Option<f64>),
) -> SimResult<RunReport> {
    validate_time_step(opts.time_step)?;
    let tol_ok = opts.tolerance_mmhg >= 0.0;
    let dt_ok = opts.sample_interval > 0.0 && opts.sample_interval.is_finite();
    if opts.cycles_max < 1 || !tol_ok || !dt_ok {
        return Err(SimError::Options(
            "cycles_max >= 1, tolerance >= 0 and sample interval > 0 are required".into(),
        ));
    }
    let period = net.period();
    let samples = ((period / opts.sample_interval) + 1e-6).floor() as usize;
    if samples < 2 {
        return Err(SimError::Options(
            "sample interval too coarse for the cycle".into(),
        ));
    }
    let mut cur = CycleRecord::new(net, opts.sample_interval, samples);
    let mut prev = cur.clone();
    // Raw end/midpoint states before and after each step; the channels are computed
    // only for steps that contain a sample time.
    let mut raw_before: Vec<[f64; 8]> = net.vessels.iter().map(Vessel::raw_probe).collect();
    let mut raw_after = raw_before.clone();
    let mut before: Vec<[f64; CHANNELS]> = net.vessels.iter().map(probe_vessel).collect();
    let mut after = before.clone();
    let t0 = net.time;
    let steps0 = net.steps;
    let start = Instant::now();
    let mut history = Vec::new();
    let mut converged = false;
    let mut cycles = 0usize;
    // Next sample: index k of cycle `cycles`, at t0 + cycles·T + k·Δ.
    let mut k = 0usize;
    let sample_time = |c: usize, k: usize| t0 + c as f64 * period + k as f64 * opts.sample_interval;
    // Sample 0 of the first cycle is the initial state.
    for (v, b) in before.iter().enumerate() {
        cur.data[v][0] = *b;
    }
    k += 1;
    'run: loop {
        let t_old = net.time;
        net.step(opts.time_step)?;
        let t_new = net.time;
        for (v, vessel) in net.vessels.iter().enumerate() {
            raw_after[v] = vessel.raw_probe();
        }
        if sample_time(cycles, k) <= t_new {
            for (v, vessel) in net.vessels.iter().enumerate() {
                before[v] = vessel.channels(&raw_before[v]);
                after[v] = vessel.channels(&raw_after[v]);
            }
        }
        while sample_time(cycles, k) <= t_new {
            let w = (sample_time(cycles, k) - t_old) / (t_new - t_old);
            for (v, row) in cur.data.iter_mut().enumerate() {
                row[k] = std::array::from_fn(|c| before[v][c] + w * (after[v][c] - before[v][c]));
            }
            k += 1;
            if k == samples {
                // Cycle complete.
                cycles += 1;
                net.check_state()?;
                let rms = (cycles >= 2).then(|| max_rms_pmid(&cur, &prev));
                if let Some(r) = rms {
                    history.push(r);
                }
                progress(cycles, rms);
                std::mem::swap(&mut cur, &mut prev);
                k = 0;
                if rms.is_some_and(|r| r < opts.tolerance_mmhg) && cycles >= opts.cycles_min.max(2)
                {
                    converged = true;
                    break 'run;
                }
                if cycles >= opts.cycles_max {
                    break 'run;
                }
            }
        }
        std::mem::swap(&mut raw_before, &mut raw_after);
    }
    let wall_s = start.elapsed().as_secs_f64();
    let steps = net.steps - steps0;
    for (k, series) in prev.data.iter().enumerate() {
        if series.iter().flatten().any(|x| !x.is_finite()) {
            return Err(SimError::NonFinite {
                vessel: prev.labels[k].clone(),
                node: 0,
                time: net.time,
            });
        }
    }
    Ok(RunReport {
        cycles,
        converged,
        rms_history: history,
        steps,
        node_updates: steps * net.node_count() as u64,
        nodes: net.node_count(),
        wall_s,
        last_cycle: prev,
    })
}

/// Max over vessels of the RMS difference of midpoint pressure between two cycles, mmHg.
pub fn max_rms_pmid(a: &CycleRecord, b: &CycleRecord) -> f64 {
    let mut worst: f64 = 0.0;
    for v in 0..a.data.len() {
        let s: f64 = a.data[v]
            .iter()
            .zip(&b.data[v])
            .map(|(x, y)| (x[1] - y[1]).powi(2))
            .sum();
        worst = worst.max((s / a.samples as f64).sqrt() / MMHG);
    }
    worst
}
