//! Per-cycle hemodynamic summaries (`docs/design.md` Biomarkers definitions, boundary units).
//!
//! A cycle is [k·RR, (k+1)·RR): it starts at the onset of ventricular contraction, so the
//! LV maximum (EDV) and minimum (ESV) fall inside one cycle. Means are time-weighted
//! over the samples of the cycle (each sample stands for the step that ended at it).

use super::MMHG;
use super::loop0d::{Circulation0d, Pressures, StateIndex};

/// One sample at the end of a step (CGS).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Sample {
    /// Time, s.
    pub t: f64,
    /// LV volume, cm³.
    pub v_lv: f64,
    /// RV volume, cm³.
    pub v_rv: f64,
    /// Aortic-valve flow, cm³/s.
    pub q_av: f64,
    /// Pulmonary-valve flow, cm³/s.
    pub q_pv: f64,
    /// Aortic-root pressure, dyn/cm².
    pub p_root: f64,
    /// LV pressure, dyn/cm².
    pub p_lv: f64,
    /// RA pressure, dyn/cm².
    pub p_ra: f64,
    /// PA pressure, dyn/cm².
    pub p_pa: f64,
    /// Pulmonary venous pressure, dyn/cm².
    pub p_pu: f64,
}

impl Sample {
    /// The sample of a model and its pressures at the model's current time.
    pub fn of(c: &Circulation0d, p: &Pressures) -> Self {
        let y = c.state();
        Self {
            t: c.time(),
            v_lv: y[StateIndex::V_LV],
            v_rv: y[StateIndex::V_RV],
            q_av: y[StateIndex::Q_AV],
            q_pv: y[StateIndex::Q_PV],
            p_root: p.p_root,
            p_lv: p.p_lv,
            p_ra: p.p_ra,
            p_pa: p.p_pa,
            p_pu: p.p_pu,
        }
    }
}

/// Summary of one cardiac cycle (mmHg, ml, L/min, %, bpm).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CycleSummary {
    /// Index of the cycle (0 = the first).
    pub index: u64,
    /// Heart rate, bpm.
    pub hr: f64,
    /// LV end-diastolic volume (cycle maximum), ml.
    pub lv_edv: f64,
    /// LV end-systolic volume (cycle minimum), ml.
    pub lv_esv: f64,
    /// LV ejection fraction, %.
    pub lv_ef: f64,
    /// RV end-diastolic volume, ml.
    pub rv_edv: f64,
    /// RV end-systolic volume, ml.
    pub rv_esv: f64,
    /// RV ejection fraction, %.
    pub rv_ef: f64,
    /// Cardiac output (mean aortic-valve flow), L/min.
    pub co: f64,
    /// Mean pulmonary-valve flow, L/min.
    pub co_right: f64,
    /// Mean aortic-root pressure, mmHg.
    pub map: f64,
    /// Systolic aortic-root pressure, mmHg.
    pub sbp: f64,
    /// Diastolic aortic-root pressure, mmHg.
    pub dbp: f64,
    /// Peak LV pressure, mmHg.
    pub lvp_max: f64,
    /// Mean RA pressure, mmHg.
    pub cvp: f64,
    /// Mean PA pressure, mmHg.
    pub mpap: f64,
    /// Systolic / diastolic PA pressure, mmHg.
    pub pap_sys: f64,
    /// Diastolic PA pressure, mmHg.
    pub pap_dia: f64,
    /// Mean pulmonary venous pressure (the model's PCWP), mmHg.
    pub pcwp: f64,
    /// Systemic vascular resistance 80·(MAP − CVP)/CO, dyn·s·cm⁻⁵.
    pub svr: f64,
    /// Pulmonary vascular resistance 80·(mPAP − PCWP)/CO, dyn·s·cm⁻⁵.
    pub pvr: f64,
}

impl CycleSummary {
    /// The quantities a periodic-steady-state test compares between cycles.
    pub fn key_values(&self) -> [f64; 8] {
        [
            self.lv_edv,
            self.lv_esv,
            self.co,
            self.map,
            self.cvp,
            self.mpap,
            self.pcwp,
            self.rv_edv,
        ]
    }

    /// Largest relative change of [`key_values`](Self::key_values) against `other`
    /// (relative to max(|value|, 1)).
    pub fn max_rel_change(&self, other: &Self) -> f64 {
        self.key_values()
            .iter()
            .zip(other.key_values())
            .map(|(a, b)| (a - b).abs() / a.abs().max(1.0))
            .fold(0.0, f64::max)
    }
}

#[derive(Clone, Copy, Debug)]
struct Acc {
    w: f64,
    v_lv: (f64, f64),
    v_rv: (f64, f64),
    p_root: (f64, f64),
    p_pa: (f64, f64),
    lvp_max: f64,
    q_av: f64,
    q_pv: f64,
    s_root: f64,
    s_ra: f64,
    s_pa: f64,
    s_pu: f64,
}

impl Acc {
    fn new() -> Self {
        let mm = (f64::INFINITY, f64::NEG_INFINITY);
        Self {
            w: 0.0,
            v_lv: mm,
            v_rv: mm,
            p_root: mm,
            p_pa: mm,
            lvp_max: f64::NEG_INFINITY,
            q_av: 0.0,
            q_pv: 0.0,
            s_root: 0.0,
            s_ra: 0.0,
            s_pa: 0.0,
            s_pu: 0.0,
        }
    }
}

fn minmax(m: &mut (f64, f64), x: f64) {
    m.0 = m.0.min(x);
    m.1 = m.1.max(x);
}

/// Accumulates samples and emits a [`CycleSummary`] at each cycle boundary.
#[derive(Clone, Debug)]
pub struct CycleRecorder {
    rr: f64,
    beat: Option<u64>,
    acc: Acc,
}

impl CycleRecorder {
    /// A recorder for period `rr` (s).
    pub fn new(rr: f64) -> Self {
        Self {
            rr,
            beat: None,
            acc: Acc::new(),
        }
    }

    /// Adds the sample that ends a step of length `dt`; returns the summary of the cycle
    /// that this sample closed, if any.
    pub fn record(&mut self, s: &Sample, dt: f64) -> Option<CycleSummary> {
        let beat = ((s.t - 0.5 * dt) / self.rr).floor().max(0.0) as u64;
        let mut out = None;
        match self.beat {
            Some(b) if b != beat => {
                out = Some(self.finish(b));
                self.acc = Acc::new();
            }
            _ => {}
        }
        self.beat = Some(beat);
        let a = &mut self.acc;
        a.w += dt;
        minmax(&mut a.v_lv, s.v_lv);
        minmax(&mut a.v_rv, s.v_rv);
        minmax(&mut a.p_root, s.p_root);
        minmax(&mut a.p_pa, s.p_pa);
        a.lvp_max = a.lvp_max.max(s.p_lv);
        a.q_av += s.q_av * dt;
        a.q_pv += s.q_pv * dt;
        a.s_root += s.p_root * dt;
        a.s_ra += s.p_ra * dt;
        a.s_pa += s.p_pa * dt;
        a.s_pu += s.p_pu * dt;
        out
    }

    fn finish(&self, index: u64) -> CycleSummary {
        let a = &self.acc;
        let w = a.w.max(f64::MIN_POSITIVE);
        let mean = |s: f64| s / w / MMHG;
        // cm³/s → L/min
        let co = a.q_av / w * 60.0 / 1000.0;
        let (map, cvp, mpap, pcwp) = (mean(a.s_root), mean(a.s_ra), mean(a.s_pa), mean(a.s_pu));
        CycleSummary {
            index,
            hr: 60.0 / self.rr,
            lv_edv: a.v_lv.1,
            lv_esv: a.v_lv.0,
            lv_ef: 100.0 * (a.v_lv.1 - a.v_lv.0) / a.v_lv.1,
            rv_edv: a.v_rv.1,
            rv_esv: a.v_rv.0,
            rv_ef: 100.0 * (a.v_rv.1 - a.v_rv.0) / a.v_rv.1,
            co,
            co_right: a.q_pv / w * 60.0 / 1000.0,
            map,
            sbp: a.p_root.1 / MMHG,
            dbp: a.p_root.0 / MMHG,
            lvp_max: a.lvp_max / MMHG,
            cvp,
            mpap,
            pap_sys: a.p_pa.1 / MMHG,
            pap_dia: a.p_pa.0 / MMHG,
            pcwp,
            svr: 80.0 * (map - cvp) / co,
            pvr: 80.0 * (mpap - pcwp) / co,
        }
    }
}
