//! Haemodynamic indices of a recorded run, beside the 13 biomarkers: what a
//! physiologist checks a simulator against — pressures at the aortic root and the
//! radial artery, pulse-pressure amplification, and the systolic time intervals of
//! ejection (Weissler et al., Circulation 37:149, 1968).
//!
//! Computed from the 250 Hz record, which starts at a ventricular contraction onset
//! (`run::simulate` records from the start of a cycle), over its complete beats.
//! Ejection times resolve to one sample (4 ms); ejection is aortic-valve flow above
//! [`EJECTION_FLOW_ML_S`]. The aortic pulse wave velocity is foot-to-foot from the
//! aortic root to the bifurcation, each foot by the intersecting-tangent method (the
//! diastolic minimum's level met by the tangent at the steepest upstroke), which is
//! sub-sample: the clinical carotid–femoral method (Laurent et al., Eur Heart J
//! 27:2588, 2006) on the aortic path itself.

use super::run::ClosedLoopRun;
use crate::schema::{SIGNAL_RATE_HZ, SIGNAL_SAMPLES};
use serde::Serialize;

/// Aortic-valve flow (mL/s) above which the valve counts as ejecting.
pub const EJECTION_FLOW_ML_S: f32 = 1.0;

/// Haemodynamic indices of one run. Ejection fields are `None` when no complete beat
/// of the record ejects.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Haemodynamics {
    /// Aortic-root systolic pressure (record maximum), mmHg.
    pub aortic_systolic_mmhg: f64,
    /// Aortic-root diastolic pressure (record minimum), mmHg.
    pub aortic_diastolic_mmhg: f64,
    /// Radial (APW) systolic pressure, mmHg.
    pub radial_systolic_mmhg: f64,
    /// Radial (APW) diastolic pressure, mmHg.
    pub radial_diastolic_mmhg: f64,
    /// Radial over aortic pulse pressure (1.2–1.6 in resting adults); `None` for a
    /// flat aortic pressure.
    pub pulse_amplification: Option<f64>,
    /// Peak aortic-valve flow, mL/s.
    pub peak_aortic_flow_ml_s: f64,
    /// Largest LV-minus-aortic-root pressure while ejecting, mmHg.
    pub peak_ejection_gradient_mmhg: Option<f64>,
    /// Contraction onset to aortic-valve opening, mean over beats, ms.
    pub pre_ejection_ms: Option<f64>,
    /// Left-ventricular ejection time (LVET), mean over beats, ms.
    pub ejection_time_ms: Option<f64>,
    /// Weissler's resting LVET at this heart rate, 413 − 1.7·HR ms, for comparison.
    pub weissler_ejection_time_ms: f64,
    /// Aortic-valve flow integrated over a beat, mean over beats, mL.
    pub stroke_volume_ml: Option<f64>,
    /// Peak aortic flow over stroke volume, 1/s (≈ 5 in resting adults: ADAN56's
    /// inflow 573 mL/s for 117 mL).
    pub peak_flow_per_stroke_volume: Option<f64>,
    /// Aortic foot-to-foot pulse wave velocity, root → bifurcation, m/s (mean transit
    /// over the beats whose both feet are found).
    pub aortic_pwv_m_s: Option<f64>,
    /// That velocity over the wall law's own wave speed c0 along the same path (the
    /// speed at the reference area, P = P0; path length over ∫dx/c0).
    pub aortic_pwv_over_c0: Option<f64>,
    /// The 1D tree's own compliance at the mean arterial pressure, mL/mmHg.
    pub tree_compliance_ml_mmhg: f64,
    /// The terminal Windkessels' compliance (Σ C), mL/mmHg.
    pub terminal_compliance_ml_mmhg: f64,
    /// Complete beats the ejection means are over.
    pub beats: usize,
}

/// The indices of `run`, recorded at `hr_bpm`.
pub fn haemodynamics(run: &ClosedLoopRun, hr_bpm: f64) -> Haemodynamics {
    let n = SIGNAL_SAMPLES;
    let fs = f64::from(SIGNAL_RATE_HZ);
    let trace = |c: usize| &run.traces[c * n..(c + 1) * n];
    let (p_root, q, p_lv, p_bif) = (trace(0), trace(1), trace(4), trace(5));
    let apw = &run.signals[..n];
    let range = |v: &[f32]| {
        v.iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &x| {
                (lo.min(f64::from(x)), hi.max(f64::from(x)))
            })
    };
    let (ao_dia, ao_sys) = range(p_root);
    let (ra_dia, ra_sys) = range(apw);
    let rr = 60.0 / hr_bpm;
    let beats = (n as f64 / fs / rr).floor() as usize;
    let (mut pre, mut lvet, mut sv, mut ejecting_beats) = (0.0, 0.0, 0.0, 0usize);
    let mut gradient: Option<f64> = None;
    for b in 0..beats {
        let lo = ((b as f64 * rr) * fs).ceil() as usize;
        let hi = ((((b + 1) as f64) * rr * fs).ceil() as usize).min(n);
        let (mut first, mut count) = (None, 0usize);
        for k in (lo..hi).filter(|&k| q[k] > EJECTION_FLOW_ML_S) {
            first.get_or_insert(k);
            count += 1;
            let g = f64::from(p_lv[k] - p_root[k]);
            gradient = Some(gradient.map_or(g, |m| m.max(g)));
        }
        let Some(first) = first else { continue };
        ejecting_beats += 1;
        pre += (first as f64 / fs - b as f64 * rr) * 1e3;
        lvet += count as f64 / fs * 1e3;
        sv += q[lo..hi]
            .iter()
            .map(|&v| f64::from(v.max(0.0)))
            .sum::<f64>()
            / fs;
    }
    let mean = |s: f64| (ejecting_beats > 0).then(|| s / ejecting_beats as f64);
    let peak = q.iter().fold(0.0f32, |a, &v| a.max(v));
    let stroke_volume_ml = mean(sv);
    let transit_s = aortic_transit_s(p_root, p_bif, fs, rr, beats);
    let path = run.aortic_path;
    let aortic_pwv_m_s = transit_s.map(|t| path.length_cm / t / 100.0);
    Haemodynamics {
        aortic_systolic_mmhg: ao_sys,
        aortic_diastolic_mmhg: ao_dia,
        radial_systolic_mmhg: ra_sys,
        radial_diastolic_mmhg: ra_dia,
        pulse_amplification: (ao_sys > ao_dia).then(|| (ra_sys - ra_dia) / (ao_sys - ao_dia)),
        peak_aortic_flow_ml_s: f64::from(peak),
        peak_ejection_gradient_mmhg: gradient,
        pre_ejection_ms: mean(pre),
        ejection_time_ms: mean(lvet),
        weissler_ejection_time_ms: 413.0 - 1.7 * hr_bpm,
        stroke_volume_ml,
        peak_flow_per_stroke_volume: stroke_volume_ml
            .filter(|&v| v > 0.0)
            .map(|v| f64::from(peak) / v),
        aortic_pwv_m_s,
        aortic_pwv_over_c0: transit_s.map(|t| path.c0_transit_s / t),
        tree_compliance_ml_mmhg: run.compliance_ml_mmhg.0,
        terminal_compliance_ml_mmhg: run.compliance_ml_mmhg.1,
        beats: ejecting_beats,
    }
}

/// The foot of the upstroke in `p[lo..hi]`, s from the record start: the tangent at the
/// steepest rise (central difference) meets the level of the minimum before it. `None`
/// when the window holds no rise.
fn foot_s(p: &[f32], lo: usize, hi: usize, fs: f64) -> Option<f64> {
    let hi = hi.min(p.len() - 1);
    let lo = lo.max(1);
    if hi <= lo + 2 {
        return None;
    }
    let slope = |k: usize| f64::from(p[k + 1] - p[k - 1]) * fs / 2.0;
    let steepest = (lo..hi).max_by(|&a, &b| slope(a).total_cmp(&slope(b)))?;
    let s = slope(steepest);
    if s <= 0.0 {
        return None;
    }
    let floor = p[lo..=steepest]
        .iter()
        .fold(f64::INFINITY, |m, &v| m.min(f64::from(v)));
    Some(steepest as f64 / fs - (f64::from(p[steepest]) - floor) / s)
}

/// Mean foot-to-foot transit time from `near` to `far`, s, over the complete beats
/// whose both feet are found. Each beat's near foot is looked for in the beat, the far
/// one in the half period after it (a positive transit below RR/2).
fn aortic_transit_s(near: &[f32], far: &[f32], fs: f64, rr: f64, beats: usize) -> Option<f64> {
    let n = near.len();
    let (mut sum, mut count) = (0.0, 0usize);
    for b in 0..beats {
        let lo = ((b as f64 * rr) * fs).ceil() as usize;
        let hi = (((b + 1) as f64 * rr) * fs).ceil() as usize;
        let Some(t_near) = foot_s(near, lo, hi.min(n), fs) else {
            continue;
        };
        let from = (t_near * fs).floor().max(0.0) as usize;
        let to = ((t_near + 0.5 * rr) * fs).ceil() as usize;
        if to >= n {
            continue;
        }
        if let Some(t_far) = foot_s(far, from, to, fs)
            && t_far > t_near
        {
            sum += t_far - t_near;
            count += 1;
        }
    }
    (count > 0).then(|| sum / count as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::closedloop::model::AorticPath;

    /// The bifurcation trace of [`synthetic`] is the root's, this much later, s.
    const SYNTHETIC_TRANSIT_S: f64 = 0.0837;

    /// A run whose traces are built from functions of time (s).
    fn synthetic(
        q: impl Fn(f64) -> f64,
        p_root: impl Fn(f64) -> f64,
        p_lv: impl Fn(f64) -> f64,
        apw: impl Fn(f64) -> f64,
    ) -> ClosedLoopRun {
        let n = SIGNAL_SAMPLES;
        let fs = f64::from(SIGNAL_RATE_HZ);
        let mut traces = vec![0.0f32; 6 * n];
        let mut signals = vec![0.0f32; 5 * n];
        for k in 0..n {
            let t = k as f64 / fs;
            traces[k] = p_root(t) as f32;
            traces[n + k] = q(t) as f32;
            traces[4 * n + k] = p_lv(t) as f32;
            traces[5 * n + k] = p_root(t - SYNTHETIC_TRANSIT_S) as f32;
            signals[k] = apw(t) as f32;
        }
        ClosedLoopRun {
            signals,
            traces,
            aortic_path: AorticPath {
                length_cm: 50.0,
                c0_transit_s: 0.125,
            },
            compliance_ml_mmhg: (1.0, 0.75),
            biomarkers: [0.0; 13],
            cycles: 0,
            coarse_cycles: 0,
            converged: true,
            last_change: [0.0; 3],
            slow_change_ml: 0.0,
            steps: 0,
            nodes: 0,
            wall_s: 0.0,
        }
    }

    #[test]
    fn a_half_sine_ejection_gives_its_own_intervals() {
        // HR 60: ejection from 0.1 to 0.4 s of every beat, half-sine of peak 400 mL/s
        // (stroke volume 400 · 0.3 · 2/π = 76.4 mL); LV 5 mmHg above the root then.
        let ejecting = |t: f64| {
            let u = t.rem_euclid(1.0);
            (0.1..0.4).contains(&u).then_some(u)
        };
        let q = |t: f64| {
            ejecting(t).map_or(0.0, |u| {
                400.0 * (std::f64::consts::PI * (u - 0.1) / 0.3).sin()
            })
        };
        let root = |t: f64| 100.0 + 20.0 * (2.0 * std::f64::consts::PI * t).sin();
        let lv = |t: f64| {
            if ejecting(t).is_some() {
                root(t) + 5.0
            } else {
                0.0
            }
        };
        let apw = |t: f64| 95.0 + 30.0 * (2.0 * std::f64::consts::PI * t).sin();
        let h = haemodynamics(&synthetic(q, root, lv, apw), 60.0);
        assert_eq!(h.beats, 10);
        let lvet = h.ejection_time_ms.expect("ejects");
        assert!((lvet - 300.0).abs() <= 8.0, "LVET {lvet}");
        let pre = h.pre_ejection_ms.expect("ejects");
        // The first sample (t = 0.1 s) has zero flow: one sample later.
        assert!((pre - 104.0).abs() <= 0.5, "pre-ejection {pre}");
        let sv = h.stroke_volume_ml.expect("ejects");
        let want = 400.0 * 0.3 * 2.0 / std::f64::consts::PI;
        assert!(
            (sv - want).abs() <= 0.01 * want,
            "stroke volume {sv} vs {want}"
        );
        assert!((h.peak_aortic_flow_ml_s - 400.0).abs() <= 1.0);
        assert!((h.peak_ejection_gradient_mmhg.expect("ejects") - 5.0).abs() < 1e-3);
        assert!((h.aortic_systolic_mmhg - 120.0).abs() < 0.01);
        assert!((h.aortic_diastolic_mmhg - 80.0).abs() < 0.01);
        assert!((h.pulse_amplification.expect("pulsatile") - 1.5).abs() < 1e-3);
        assert!((h.weissler_ejection_time_ms - 311.0).abs() < 1e-9);
        let ratio = h.peak_flow_per_stroke_volume.expect("ejects");
        assert!(
            (ratio - 400.0 / want).abs() < 0.02 * ratio,
            "peak/SV {ratio}"
        );
    }

    #[test]
    fn the_foot_to_foot_velocity_is_the_path_over_the_delay() {
        // A pressure pulse with a flat diastole and a sharp foot at 0.12 s of every
        // beat (HR 72), seen at the bifurcation 83.7 ms later over a 50 cm path.
        let rr = 60.0 / 72.0;
        let pulse = |t: f64| {
            let u = t.rem_euclid(rr) - 0.12;
            if (0.0..0.35).contains(&u) {
                80.0 + 40.0 * (std::f64::consts::PI * u / 0.35).sin()
            } else {
                80.0
            }
        };
        let h = haemodynamics(&synthetic(|_| 0.0, pulse, |_| 0.0, pulse), 72.0);
        let pwv = h.aortic_pwv_m_s.expect("feet found");
        let want = 0.5 / SYNTHETIC_TRANSIT_S;
        assert!((pwv - want).abs() < 0.01 * want, "PWV {pwv} vs {want}");
        let ratio = h.aortic_pwv_over_c0.expect("feet found");
        let want = 0.125 / SYNTHETIC_TRANSIT_S;
        assert!(
            (ratio - want).abs() < 0.01 * want,
            "PWV/c0 {ratio} vs {want}"
        );
    }

    #[test]
    fn no_ejection_leaves_the_intervals_empty() {
        let h = haemodynamics(&synthetic(|_| 0.0, |_| 80.0, |_| 10.0, |t| 80.0 + t), 75.0);
        assert_eq!(h.beats, 0);
        assert!(h.ejection_time_ms.is_none() && h.stroke_volume_ml.is_none());
        assert!(h.pre_ejection_ms.is_none() && h.peak_ejection_gradient_mmhg.is_none());
        assert_eq!(h.peak_aortic_flow_ml_s, 0.0);
        assert!(h.pulse_amplification.is_none());
        assert!(h.peak_flow_per_stroke_volume.is_none() && h.aortic_pwv_m_s.is_none());
    }
}
