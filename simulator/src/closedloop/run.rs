//! One closed-loop simulation: periodic steady state, then 10.24 s recorded at 250 Hz
//! (signals and traces), and the 13 biomarkers over the complete recorded cycles.

use super::model::{AorticPath, ClosedLoop, Observation, Theta};
use super::preset::Preset;
use crate::circulation::extrapolate::{SlowMode, SlowModeExtrapolator};
use crate::schema::{SIGNAL_RATE_HZ, SIGNAL_SAMPLES, biomarker};
use anyhow::Result;
use serde::Serialize;

/// The traces recorded beside the signals (name, unit).
pub const TRACES: [(&str, &str); 6] = [
    ("p_root", "mmHg"),
    ("q_av", "mL/s"),
    ("v_lv", "mL"),
    ("v_rv", "mL"),
    ("p_lv", "mmHg"),
    ("p_bif", "mmHg"),
];

/// Phase points per cycle compared by the periodicity test.
const PHASES: usize = 128;

/// Cycles on the preset's own grid after a coarse start before periodicity may be
/// declared (two cycle-to-cycle comparisons).
const FINE_CYCLES_MIN: usize = 3;

/// A finished simulation.
#[derive(Debug, Clone, Serialize)]
pub struct ClosedLoopRun {
    /// apw, ppg, bcg_hf, bcg_lat, bcg_dv at 250 Hz (channel-major, 5 × 2560).
    pub signals: Vec<f32>,
    /// Aortic-root pressure (mmHg), aortic-valve flow (mL/s), LV and RV volume (mL),
    /// LV pressure and aortic-bifurcation pressure (mmHg), at 250 Hz (`TRACES` order,
    /// 6 × 2560).
    pub traces: Vec<f32>,
    /// The aortic path of the pulse wave velocity (root → bifurcation).
    pub aortic_path: AorticPath,
    /// The arterial compliance at the mean arterial pressure, mL/mmHg: the 1D tree's
    /// own and the terminal Windkessels' ([`ClosedLoop::compliance_split`]; NaN when
    /// the MAP is outside a tube law).
    pub compliance_ml_mmhg: (f64, f64),
    /// The 13 biomarkers (`docs/design.md` Biomarkers order and units).
    pub biomarkers: [f64; 13],
    /// Cycles run before recording (with a coarse start, its cycles included).
    pub cycles: usize,
    /// Of those, cycles run on the coarse grid (`Preset::coarse_start_dx`).
    pub coarse_cycles: usize,
    /// Whether the periodicity test passed (always true for fixed-cycle presets).
    pub converged: bool,
    /// RMS change of the APW (mmHg) and LV volume (mL) over the last two cycles, and of
    /// the PPG as a fraction of its range.
    pub last_change: [f64; 3],
    /// Largest change of a cycle-mean 0D volume over the last two cycles, mL (∞ before
    /// two cycles were compared).
    pub slow_change_ml: f64,
    /// 1D steps in all.
    pub steps: u64,
    /// Grid nodes.
    pub nodes: usize,
    /// Wall time, s.
    pub wall_s: f64,
}

/// Periodic when the last cycle-to-cycle change is below the tolerances, or when it
/// has stopped falling at a level below 5× them: the valves' opening and closing on the
/// variable CFL step leave a small non-periodic floor (~0.03 mmHg) that more cycles do
/// not remove, so waiting for it is wasted time, not accuracy.
fn periodic(history: &[[f64; 3]], preset: &Preset) -> bool {
    let Some(last) = history.last() else {
        return false;
    };
    let tol = [preset.tol_mmhg, preset.tol_ml, preset.tol_ppg];
    if last.iter().zip(tol).all(|(c, t)| *c < t) {
        return true;
    }
    const WINDOW: usize = 5;
    if history.len() < 12 || last.iter().zip(tol).any(|(c, t)| *c >= 5.0 * t) {
        return false;
    }
    let recent = &history[history.len() - WINDOW..];
    let flat = |k: usize| {
        let (lo, hi) = recent.iter().fold((f64::INFINITY, 0.0f64), |(l, h), c| {
            (l.min(c[k]), h.max(c[k]))
        });
        hi <= 1.1 * lo
    };
    (0..3).all(|k| tol[k] == f64::INFINITY || flat(k))
}

fn rms(a: &[f64], b: &[f64]) -> f64 {
    (a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>() / a.len().max(1) as f64).sqrt()
}

/// With extrapolation, the slow mode counts as settled when no 0D compartment is
/// predicted to move by more than this many times the preset's LV-volume or
/// slow-volume tolerance, whichever is smaller.
const JUMP_MIN_PER_TOL: f64 = 10.0;

/// Jumps per approach at most: where the slow mode is not confined to the 0D
/// compartments (long peripheral time constants at high R2), the jumps stop helping and
/// plain cycles finish the approach.
const MAX_JUMPS: usize = 4;

/// Cycles without jumps at the end of a fixed-cycle run.
const QUIET_CYCLES: usize = 6;

/// Time-weighted mean of the slow volumes ([`ClosedLoop::slow_volumes`]) over one cycle.
#[derive(Default)]
struct VolumeMean {
    sum: [f64; 15],
    time: f64,
}

impl VolumeMean {
    fn add(&mut self, m: &ClosedLoop, dt: f64) -> Result<()> {
        for (a, v) in self.sum.iter_mut().zip(m.slow_volumes()?) {
            *a += v * dt;
        }
        self.time += dt;
        Ok(())
    }

    /// The mean so far, and a fresh start.
    fn take(&mut self) -> [f64; 15] {
        let t = self.time.max(f64::MIN_POSITIVE);
        let mean = self.sum.map(|a| a / t);
        *self = Self::default();
        mean
    }
}

/// How the approach to the periodic state ended.
struct Approach {
    /// Cycles simulated in all (the clock is at the end of the last one).
    cycles: usize,
    converged: bool,
    last_change: [f64; 3],
    slow_change_ml: f64,
}

/// Runs whole cycles from cycle `first` (the model's clock at its start) until the
/// periodicity test passes or `preset.cycles_max` more cycles are done.
fn approach(
    m: &mut ClosedLoop,
    preset: &Preset,
    first: usize,
    cycles_min: usize,
    progress: &mut impl FnMut(usize, f64),
) -> Result<Approach> {
    let rr = m.rr();
    // Phase-sampled APW and LV volume of the previous and current cycle.
    let mut prev: Option<[Vec<f64>; 3]> = None;
    let mut cycles = first;
    let mut converged = false;
    let mut last_change = [f64::NAN; 3];
    let mut history: Vec<[f64; 3]> = Vec::new();
    let mut extrapolator = preset.extrapolate.then(SlowModeExtrapolator::default);
    // Time-integrated slow volumes over the current cycle (the extrapolator's samples:
    // cycle means carry no jitter from where the last step meets the cycle end).
    let mut volumes = VolumeMean::default();
    // The previous cycle's means and the largest change of any of them since (after
    // the last jump only).
    let mut prev_mean: Option<[f64; 15]> = None;
    let mut slow_change = f64::INFINITY;
    // Cycles whose comparison counts: both after the last jump.
    let mut compared = 0usize;
    while cycles < first + preset.cycles_max {
        let start = cycles as f64 * rr;
        let mut probes: [Vec<f64>; 3] = std::array::from_fn(|_| Vec::with_capacity(PHASES));
        // Probes interpolated to exact phase times, so the variable CFL step adds no
        // jitter to the cycle-to-cycle comparison.
        let mut before = m.probe()?;
        while probes[0].len() < PHASES {
            let target = start + rr * probes[0].len() as f64 / PHASES as f64;
            while m.time() < target {
                before = m.probe()?;
                let dt = m.step()?;
                volumes.add(m, dt)?;
            }
            let after = m.probe()?;
            let w = if after.0 > before.0 {
                ((target - before.0) / (after.0 - before.0)).clamp(0.0, 1.0)
            } else {
                1.0
            };
            for (k, p) in probes.iter_mut().enumerate() {
                p.push(before.1[k] + w * (after.1[k] - before.1[k]));
            }
        }
        while m.time() < start + rr {
            let dt = m.step()?;
            volumes.add(m, dt)?;
        }
        m.restore_blood_volume()?;
        cycles += 1;
        if let Some(pp) = &prev {
            let range = |v: &[f64]| {
                let (lo, hi) = v
                    .iter()
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), x| {
                        (l.min(*x), h.max(*x))
                    });
                (hi - lo).max(f64::MIN_POSITIVE)
            };
            last_change = [
                rms(&probes[0], &pp[0]),
                rms(&probes[1], &pp[1]),
                rms(&probes[2], &pp[2]) / range(&probes[2]),
            ];
            compared += 1;
        }
        progress(cycles, last_change[0]);
        history.push(last_change);
        prev = Some(probes);
        // The slow mode first: a jump starts a new approach (compare only cycles after
        // it), and periodicity is declared only once it is settled — a small
        // cycle-to-cycle change alone can hide a slow mode still ~10× that far away.
        let mean = volumes.take();
        if let Some(pm) = &prev_mean {
            slow_change = mean
                .iter()
                .zip(pm)
                .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        }
        prev_mean = Some(mean);
        // A fixed-cycle run stops jumping for its last cycles, so that what the jump
        // excites has died out before the record.
        let quiet = preset.fixed_cycles && cycles + QUIET_CYCLES >= first + preset.cycles_max;
        let spent = extrapolator.as_ref().is_some_and(|e| e.jumps >= MAX_JUMPS);
        let slow_settled = match extrapolator.as_mut() {
            None => true,
            Some(_) if quiet || spent => true,
            Some(e) => match e.observe(
                &mean,
                JUMP_MIN_PER_TOL * preset.tol_ml.min(preset.tol_slow_ml),
            ) {
                SlowMode::Jump(c) => {
                    if m.apply_volume_jump(&c)? > 0.0 {
                        prev = None;
                        prev_mean = None;
                        slow_change = f64::INFINITY;
                        history.clear();
                        compared = 0;
                        last_change = [f64::NAN; 3];
                    } else {
                        e.reset();
                    }
                    false
                }
                SlowMode::Unknown => false,
                SlowMode::Settled => true,
            },
        };
        if !preset.fixed_cycles
            && slow_settled
            && cycles - first >= cycles_min
            && compared >= 2
            && periodic(&history, preset)
            && (preset.tol_slow_ml == f64::INFINITY || slow_change < preset.tol_slow_ml)
        {
            converged = true;
            break;
        }
    }
    Ok(Approach {
        cycles,
        converged,
        last_change,
        slow_change_ml: slow_change,
    })
}

/// The start of a preset with `start_from` (that preset's periodic state, reached its
/// own way) or `coarse_start_dx` (the same θ on the coarse grid, run to periodicity at
/// twice the tolerances). `None` when it fails or does not converge (the model then
/// starts from the usual initial state).
fn coarse_start(
    theta: &Theta,
    preset: &Preset,
    progress: &mut impl FnMut(usize, f64),
) -> Option<(ClosedLoop, usize)> {
    let start = match (preset.start_from, preset.coarse_start_dx) {
        (Some(name), _) => Preset::named(name).ok()?,
        (None, Some(dx)) => Preset {
            dx,
            tol_mmhg: 2.0 * preset.tol_mmhg,
            tol_ppg: 2.0 * preset.tol_ppg,
            tol_slow_ml: 2.0 * preset.tol_slow_ml,
            tol_ml: 2.0 * preset.tol_ml,
            coarse_start_dx: None,
            graded_grid: false,
            ..*preset
        },
        (None, None) => return None,
    };
    let (m, a, _) = settle(theta, &start, progress).ok()?;
    a.converged.then_some((m, a.cycles))
}

/// `theta` under `preset` from its start (if it has one, else the usual initial state)
/// to the end of its approach; also returns the cycles the start took.
fn settle(
    theta: &Theta,
    preset: &Preset,
    progress: &mut impl FnMut(usize, f64),
) -> Result<(ClosedLoop, Approach, usize)> {
    let mut m = ClosedLoop::new(theta, preset)?;
    let (first, cycles_min) = match coarse_start(theta, preset, progress) {
        // Near periodic already: two comparisons on this grid decide.
        Some((start, n)) => {
            m.adopt_state(&start)?;
            (n, FINE_CYCLES_MIN)
        }
        None => (0, preset.cycles_min),
    };
    let a = approach(&mut m, preset, first, cycles_min, progress)?;
    Ok((m, a, first))
}

impl ClosedLoopRun {
    /// Why this run is not periodic: the cycles run and the last changes.
    pub fn not_periodic_message(&self) -> String {
        format!(
            "not periodic after {} cycles (APW change {:.3} mmHg, LV volume change {:.3} mL, PPG change {:.4} of its range, largest 0D cycle-mean volume change {:.3} mL)",
            self.cycles,
            self.last_change[0],
            self.last_change[1],
            self.last_change[2],
            self.slow_change_ml
        )
    }
}

/// A run whose biomarkers no circulation can have (an ejection fraction outside 0–100 %,
/// a non-positive volume or cardiac output): a failure, never a converged result.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("non-physiological result: {biomarker} = {value:.4} {unit} outside {bounds}")]
pub struct NonPhysiological {
    /// Biomarker key.
    pub biomarker: &'static str,
    /// Its value.
    pub value: f64,
    /// Its unit.
    pub unit: &'static str,
    /// The physical bounds, in words.
    pub bounds: &'static str,
}

/// Checks the biomarkers against the bounds of any circulation ([`NonPhysiological`]).
pub fn check_physiological(b: &[f64; 13]) -> Result<(), NonPhysiological> {
    use crate::schema::BIOMARKERS;
    for (i, (key, unit)) in BIOMARKERS.iter().enumerate() {
        let v = b[i];
        let bounds = match *key {
            "lv_ef" | "rv_ef" if !(v > 0.0 && v <= 100.0) => "(0, 100] %",
            "lv_edv" | "lv_esv" | "co" if v <= 0.0 || !v.is_finite() => "> 0",
            _ if !v.is_finite() => "finite values",
            _ => continue,
        };
        return Err(NonPhysiological {
            biomarker: key,
            value: v,
            unit,
            bounds,
        });
    }
    Ok(())
}

/// Runs `theta` with `preset`; `progress(cycle, apw_change)` is called after each cycle.
pub fn simulate(
    theta: &Theta,
    preset: &Preset,
    mut progress: impl FnMut(usize, f64),
) -> Result<ClosedLoopRun> {
    let t0 = std::time::Instant::now();
    let (
        mut m,
        Approach {
            cycles,
            mut converged,
            last_change,
            slow_change_ml,
        },
        coarse_cycles,
    ) = settle(theta, preset, &mut progress)?;
    let rr = m.rr();
    if preset.fixed_cycles {
        converged = true;
    }
    // Record from the start of the next cycle.
    let t_rec = cycles as f64 * rr;
    while m.time() < t_rec {
        m.step()?;
    }
    let n = SIGNAL_SAMPLES;
    let fs = f64::from(SIGNAL_RATE_HZ);
    let mut signals = vec![0.0f32; 5 * n];
    let mut traces = vec![0.0f32; TRACES.len() * n];
    let mut acc = CycleAccumulator::new(t_rec, rr);
    let mut put = |k: usize, before: &Observation, after: &Observation, tk: f64| {
        let w = if after.t > before.t {
            ((tk - before.t) / (after.t - before.t)).clamp(0.0, 1.0)
        } else {
            1.0
        };
        let lerp = |a: f64, b: f64| (a + w * (b - a)) as f32;
        let s = [
            lerp(before.apw, after.apw),
            lerp(before.ppg, after.ppg),
            lerp(before.bcg[0], after.bcg[0]),
            lerp(before.bcg[1], after.bcg[1]),
            lerp(before.bcg[2], after.bcg[2]),
        ];
        for (c, v) in s.into_iter().enumerate() {
            signals[c * n + k] = v;
        }
        let t = [
            lerp(before.p_root, after.p_root),
            lerp(before.q_av, after.q_av),
            lerp(before.v_lv, after.v_lv),
            lerp(before.v_rv, after.v_rv),
            lerp(before.p_lv, after.p_lv),
            lerp(before.p_bif, after.p_bif),
        ];
        for (c, v) in t.into_iter().enumerate() {
            traces[c * n + k] = v;
        }
    };
    if preset.replicate_cycle {
        // Periodic steady state: simulate one more cycle at full time resolution and
        // lay it end to end on the 250 Hz clock (tests/closedloop.rs checks this
        // against simulating the whole record).
        let mut cycle = vec![m.observe()?];
        while m.time() < t_rec + rr {
            let dt = m.step()?;
            let o = m.observe()?;
            acc.add(&o, dt);
            cycle.push(o);
        }
        acc.close_single();
        for k in 0..n {
            let phase = (k as f64 / fs).rem_euclid(rr);
            let tk = t_rec + phase;
            let j = cycle
                .partition_point(|o| o.t < tk)
                .clamp(1, cycle.len() - 1);
            put(k, &cycle[j - 1], &cycle[j], tk);
        }
    } else {
        let mut before = m.observe()?;
        let mut k = 0usize;
        while k < n {
            let after_dt = m.step()?;
            let after = m.observe()?;
            acc.add(&after, after_dt);
            // Linear interpolation onto the 250 Hz clock.
            while k < n {
                let tk = t_rec + k as f64 / fs;
                if tk > after.t {
                    break;
                }
                put(k, &before, &after, tk);
                k += 1;
            }
            before = after;
        }
    }
    let biomarkers = acc.biomarkers(theta)?;
    check_physiological(&biomarkers)?;
    let compliance_ml_mmhg = m
        .compliance_split(biomarker(&biomarkers, "map").unwrap_or(f64::NAN))
        .unwrap_or((f64::NAN, f64::NAN));
    Ok(ClosedLoopRun {
        compliance_ml_mmhg,
        signals,
        traces,
        aortic_path: m.aortic_path(),
        biomarkers,
        cycles,
        coarse_cycles,
        converged,
        last_change,
        slow_change_ml,
        steps: m.steps(),
        nodes: m.nodes(),
        wall_s: t0.elapsed().as_secs_f64(),
    })
}

/// Time-weighted means and per-cycle extremes over the complete cycles of the record.
struct CycleAccumulator {
    t0: f64,
    rr: f64,
    current: usize,
    cur: CycleSums,
    done: Vec<CycleSums>,
}

#[derive(Debug, Clone, Copy)]
struct CycleSums {
    time: f64,
    p_root: f64,
    q_av: f64,
    p_ra: f64,
    p_pa: f64,
    p_pu: f64,
    lv: (f64, f64),
    rv: (f64, f64),
}

impl CycleSums {
    fn new() -> Self {
        Self {
            time: 0.0,
            p_root: 0.0,
            q_av: 0.0,
            p_ra: 0.0,
            p_pa: 0.0,
            p_pu: 0.0,
            lv: (f64::INFINITY, f64::NEG_INFINITY),
            rv: (f64::INFINITY, f64::NEG_INFINITY),
        }
    }
}

impl CycleAccumulator {
    fn new(t0: f64, rr: f64) -> Self {
        Self {
            t0,
            rr,
            current: 0,
            cur: CycleSums::new(),
            done: Vec::new(),
        }
    }

    /// Adds the step that ended at `o.t` and lasted `dt` (rectangle rule).
    fn add(&mut self, o: &Observation, dt: f64) {
        let cycle = ((o.t - self.t0) / self.rr).floor().max(0.0) as usize;
        if cycle != self.current {
            if self.cur.time > 0.0 {
                self.done.push(self.cur);
            }
            self.cur = CycleSums::new();
            self.current = cycle;
        }
        let c = &mut self.cur;
        c.time += dt;
        c.p_root += o.p_root * dt;
        c.q_av += o.q_av * dt;
        c.p_ra += o.p_ra * dt;
        c.p_pa += o.p_pa * dt;
        c.p_pu += o.p_pu * dt;
        c.lv = (c.lv.0.min(o.v_lv), c.lv.1.max(o.v_lv));
        c.rv = (c.rv.0.min(o.v_rv), c.rv.1.max(o.v_rv));
    }

    /// After exactly one recorded cycle: the step that crossed its end has already
    /// closed it (and opened a one-step partial cycle that does not count), unless
    /// rounding put that step a hair before the end.
    fn close_single(&mut self) {
        if self.done.is_empty() && self.cur.time > 0.0 {
            self.done.push(self.cur);
            self.cur = CycleSums::new();
        }
    }

    fn biomarkers(&self, theta: &Theta) -> Result<[f64; 13]> {
        let cycles = &self.done;
        if cycles.is_empty() {
            anyhow::bail!("the recording holds no complete cardiac cycle");
        }
        let time: f64 = cycles.iter().map(|c| c.time).sum();
        let mean = |f: fn(&CycleSums) -> f64| cycles.iter().map(f).sum::<f64>() / time;
        let per_cycle =
            |f: fn(&CycleSums) -> f64| cycles.iter().map(f).sum::<f64>() / cycles.len() as f64;
        let map = mean(|c| c.p_root);
        let co = mean(|c| c.q_av) * 60.0 / 1000.0; // mL/s → L/min
        let cvp = mean(|c| c.p_ra);
        let mpap = mean(|c| c.p_pa);
        let pcwp = mean(|c| c.p_pu);
        let lv_edv = per_cycle(|c| c.lv.1);
        let lv_esv = per_cycle(|c| c.lv.0);
        let rv_edv = per_cycle(|c| c.rv.1);
        let rv_esv = per_cycle(|c| c.rv.0);
        Ok([
            theta.lv_ees,
            co,
            theta.hr,
            map,
            cvp,
            mpap,
            pcwp,
            80.0 * (map - cvp) / co,
            80.0 * (mpap - pcwp) / co,
            100.0 * (lv_edv - lv_esv) / lv_edv,
            100.0 * (rv_edv - rv_esv) / rv_edv,
            lv_edv,
            lv_esv,
        ])
    }
}

#[cfg(test)]
mod tests {
    use super::check_physiological;

    #[test]
    fn impossible_biomarkers_are_a_failure_naming_the_biomarker() {
        let mut b = [
            2.88, 6.7, 75.0, 90.0, 5.5, 16.3, 6.3, 1012.0, 120.0, 67.2, 67.5, 132.4, 43.4,
        ];
        assert!(check_physiological(&b).is_ok());
        b[10] = 199.9;
        let e = check_physiological(&b).unwrap_err();
        assert_eq!(e.biomarker, "rv_ef");
        assert!(
            e.to_string()
                .contains("rv_ef = 199.9000 % outside (0, 100] %"),
            "{e}"
        );
        b[10] = 67.5;
        b[12] = -3.0;
        assert_eq!(check_physiological(&b).unwrap_err().biomarker, "lv_esv");
        b[12] = 43.4;
        b[6] = f64::NAN;
        assert_eq!(check_physiological(&b).unwrap_err().biomarker, "pcwp");
    }
}
