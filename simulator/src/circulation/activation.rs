//! Liang cosine activation drivers e_v(t) (ventricles) and e_a(t) (atria).
//!
//! Shapes (Liang et al. 2009; `heart_parameters.toml` Set A), with tm = t mod RR and the
//! ventricular contraction starting at tm = 0:
//! - e_v = ½(1 − cos(π tm/T_vc)) on [0, T_vc], ½(1 + cos(π (tm − T_vc)/T_vr)) on
//!   (T_vc, T_vc + T_vr], 0 after;
//! - e_a = ½(1 − cos(π u/T_ac)) on [0, T_ac], ½(1 + cos(π (u − T_ac)/T_ar)) on
//!   (T_ac, T_ac + T_ar], 0 after, with u = (tm − t_ac) mod RR (the source's piecewise form
//!   with the relaxation wrapping into the next beat).
//!
//! Heart-rate scaling (`circulation_0d.toml` `[timing]`):
//! - **Contraction** ("weissler_qs2"): T_vc = QS2(HR) − 28 ms, with Weissler's QS2 =
//!   546 − 2.1·HR ms (Weissler et al., Circulation 37:149, 1968; Q wave to aortic
//!   closure). The driver onset stands for the Q wave (the model has no
//!   electromechanical delay) and the elastance peaks shortly before the aortic valve
//!   closes, so the valve closes near QS2. T_vc is 434 / 361 / 203 ms at 40 / 75 / 150
//!   bpm.
//! - **Everything else** (relaxation T_vr, the atrial durations and the lead of the
//!   atrial onset before the next ventricular onset) scales with s = sqrt(RR / RR_ref),
//!   Bazett's QT law (Bazett, Heart 7:353, 1920: QT ∝ sqrt(RR)). The reference durations
//!   are Set A's at RR_ref = 1 s. The rule "bazett_sqrt_rr" scales T_vc in the same way
//!   (the model before this calibration).
//!
//! The whole driver systole T_vc + T_vr is 618 ms at 40 bpm, 495 at 75 and 298 at 150:
//! it shortens with RR, diastole more (882, 305, 102 ms), and never fills the beat in
//! the prior's 40–150 bpm.
//!
//! Systolic time intervals, measured on the `quick` baseline of simulator version 3 (Set
//! B's valve resistances and the LV ejection resistance of `circulation_0d.toml`
//! [valves]; `simulate --baseline --params hr=H`, its `haemodynamics`; one-sample
//! resolution, 4 ms), at 40 / 75 / 100 / 150 bpm:
//! - the aortic valve opens 80 / 104 / 104 / 80 ms after the driver onset (Weissler's PEP
//!   131 − 0.4·HR: 115 / 101 / 91 / 71);
//! - LVET is 392 / 288 / 236 / 160 ms (Weissler's 413 − 1.7·HR: 345 / 286 / 243 / 158);
//! - so the valve closes at 472 / 392 / 340 / 240 ms (QS2 462 / 388 / 336 / 231);
//! - peak aortic flow is 478 / 521 / 504 / 520 mL/s for stroke volumes of 101 / 89 / 74 /
//!   53 mL.
//!
//! Without the ejection resistance (version 2) LVET was 368 / 264 / 184 / 128 ms and the
//! peak flow 646–762 mL/s: a time-varying elastance without an internal (ejection)
//! resistance empties into the aortic impedance as soon as the valve opens. Set A's own
//! T_vc (0.30 s at 60 bpm, scaled by sqrt(RR)) with Set A's valves gave LVET 316 / 164 /
//! 140 / 116 ms and peak flows of 824–1285 mL/s.

use std::f64::consts::PI;

use super::error::{CircResult, CirculationError};

/// Driver durations at the reference RR (all in s) and the scaling reference.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ActivationTiming {
    /// Ventricular contraction duration at RR_ref (Set A's; used by
    /// [`ContractionRule::SqrtRr`] only).
    pub t_vc: f64,
    /// Ventricular relaxation duration at RR_ref.
    pub t_vr: f64,
    /// Lead of the atrial contraction onset before the next ventricular onset, at RR_ref.
    pub atrial_lead: f64,
    /// Atrial contraction duration at RR_ref.
    pub t_ac: f64,
    /// Atrial relaxation duration at RR_ref.
    pub t_ar: f64,
    /// Reference RR interval, s.
    pub rr_ref: f64,
    /// How the contraction duration T_vc follows the heart rate.
    pub contraction: ContractionRule,
}

/// The heart-rate law of the ventricular contraction duration T_vc (the time to the
/// elastance peak, end-systole).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ContractionRule {
    /// T_vc scales with sqrt(RR / RR_ref), like every other duration (Bazett).
    SqrtRr,
    /// T_vc = QS2(HR) − `peak_before_qs2_s`, with Weissler's linear QS2(HR) =
    /// `qs2_intercept_s` − `qs2_slope_s_per_bpm`·HR (Q wave to aortic closure).
    WeisslerQs2 {
        /// QS2 at 0 bpm (Weissler: 0.546 s).
        qs2_intercept_s: f64,
        /// Shortening of QS2 per bpm (Weissler: 0.0021 s).
        qs2_slope_s_per_bpm: f64,
        /// How long before QS2 the elastance peaks, s.
        peak_before_qs2_s: f64,
    },
}

impl ContractionRule {
    /// T_vc at `hr_bpm`, given the Bazett scale factor `s` = sqrt(RR/RR_ref) and the
    /// reference duration `t_vc_ref`.
    fn t_vc(&self, t_vc_ref: f64, s: f64, hr_bpm: f64) -> f64 {
        match *self {
            Self::SqrtRr => t_vc_ref * s,
            Self::WeisslerQs2 {
                qs2_intercept_s,
                qs2_slope_s_per_bpm,
                peak_before_qs2_s,
            } => qs2_intercept_s - qs2_slope_s_per_bpm * hr_bpm - peak_before_qs2_s,
        }
    }
}

impl ActivationTiming {
    /// From the source's absolute times at its period `t_s` (onsets t_ac, t_ar; durations
    /// T_vc, T_vr, T_ac, T_ar), scaled by sqrt(RR/`rr_ref`); T_vc follows `contraction`.
    #[allow(clippy::too_many_arguments)]
    pub fn from_source(
        t_vc: f64,
        t_vr: f64,
        t_ac_onset: f64,
        t_ac: f64,
        t_ar_onset: f64,
        t_ar: f64,
        t_s: f64,
        rr_ref: f64,
        contraction: ContractionRule,
    ) -> Result<Self, String> {
        // The source states t_ar = t_ac + T_ac; a file that breaks it is not Set A.
        if (t_ar_onset - (t_ac_onset + t_ac)).abs() > 1e-9 * t_s {
            return Err(format!(
                "t_ar ({t_ar_onset}) must equal t_ac + T_ac ({})",
                t_ac_onset + t_ac
            ));
        }
        if t_ac_onset >= t_s || t_vc + t_vr >= t_s || t_ac + t_ar >= t_s {
            return Err("durations must fit in the source period T_s".into());
        }
        let scale = (rr_ref / t_s).sqrt();
        Ok(Self {
            t_vc: t_vc * scale,
            t_vr: t_vr * scale,
            atrial_lead: (t_s - t_ac_onset) * scale,
            t_ac: t_ac * scale,
            t_ar: t_ar * scale,
            rr_ref,
            contraction,
        })
    }
}

/// The drivers at one heart rate (durations already scaled).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Activation {
    /// RR interval (cardiac period), s.
    pub rr: f64,
    /// Ventricular contraction duration, s (e_v peaks at tm = t_vc: end-systole).
    pub t_vc: f64,
    /// Ventricular relaxation duration, s.
    pub t_vr: f64,
    /// Atrial contraction onset within the beat, s.
    pub t_ac_onset: f64,
    /// Atrial contraction duration, s.
    pub t_ac: f64,
    /// Atrial relaxation duration, s.
    pub t_ar: f64,
}

/// The heart-rate range the timing rule is documented for (the prior's 40–150 bpm, with
/// a margin).
pub const HR_RANGE_BPM: (f64, f64) = (30.0, 200.0);

impl Activation {
    /// The drivers at `hr_bpm`.
    pub fn new(timing: &ActivationTiming, hr_bpm: f64) -> CircResult<Self> {
        if !(HR_RANGE_BPM.0..=HR_RANGE_BPM.1).contains(&hr_bpm) {
            return Err(CirculationError::Setting(format!(
                "heart rate {hr_bpm} bpm outside {:?}",
                HR_RANGE_BPM
            )));
        }
        let rr = 60.0 / hr_bpm;
        let s = (rr / timing.rr_ref).sqrt();
        let a = Self {
            rr,
            t_vc: timing.contraction.t_vc(timing.t_vc, s, hr_bpm),
            t_vr: timing.t_vr * s,
            t_ac_onset: rr - timing.atrial_lead * s,
            t_ac: timing.t_ac * s,
            t_ar: timing.t_ar * s,
        };
        if a.t_vc.is_nan()
            || a.t_vc <= 0.0
            || a.t_vc + a.t_vr >= rr
            || a.t_ac + a.t_ar >= rr
            || a.t_ac_onset <= a.t_vc
        {
            return Err(CirculationError::Setting(format!(
                "driver timing does not fit RR = {rr:.4} s: {a:?}"
            )));
        }
        Ok(a)
    }

    /// Time within the beat, [0, RR).
    #[inline]
    pub fn phase(&self, t: f64) -> f64 {
        t.rem_euclid(self.rr)
    }

    /// Ventricular driver e_v(t) ∈ [0, 1].
    #[inline]
    pub fn ventricular(&self, t: f64) -> f64 {
        let tm = self.phase(t);
        if tm <= self.t_vc {
            0.5 * (1.0 - (PI * tm / self.t_vc).cos())
        } else if tm <= self.t_vc + self.t_vr {
            0.5 * (1.0 + (PI * (tm - self.t_vc) / self.t_vr).cos())
        } else {
            0.0
        }
    }

    /// Atrial driver e_a(t) ∈ [0, 1].
    #[inline]
    pub fn atrial(&self, t: f64) -> f64 {
        let u = (t - self.t_ac_onset).rem_euclid(self.rr);
        if u <= self.t_ac {
            0.5 * (1.0 - (PI * u / self.t_ac).cos())
        } else if u <= self.t_ac + self.t_ar {
            0.5 * (1.0 + (PI * (u - self.t_ac) / self.t_ar).cos())
        } else {
            0.0
        }
    }

    /// Time of the atrial activation peak within the beat, s.
    pub fn atrial_peak(&self) -> f64 {
        self.t_ac_onset + self.t_ac
    }

    /// Times within the beat where a driver's second derivative jumps (for step control
    /// and for tests that need smooth windows).
    pub fn breakpoints(&self) -> [f64; 5] {
        let wrap = |x: f64| x.rem_euclid(self.rr);
        [
            0.0,
            self.t_vc,
            self.t_vc + self.t_vr,
            self.t_ac_onset,
            wrap(self.t_ac_onset + self.t_ac + self.t_ar),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::circulation::params::CirculationParams;

    fn act(hr: f64) -> Activation {
        Activation::new(&CirculationParams::baseline().timing, hr).expect("valid hr")
    }

    #[test]
    fn reference_rr_reproduces_source() {
        let a = act(60.0);
        assert!((a.t_vr - 0.15).abs() < 1e-12);
        assert!((a.t_ac_onset - 0.80).abs() < 1e-12 && (a.atrial_peak() - 0.97).abs() < 1e-12);
        // Under the sqrt rule T_vc is Set A's too.
        let bazett = ActivationTiming {
            contraction: ContractionRule::SqrtRr,
            ..CirculationParams::baseline().timing
        };
        let b = Activation::new(&bazett, 60.0).expect("valid hr");
        assert!((b.t_vc - 0.30).abs() < 1e-12);
        assert!(
            (b.t_vc * (0.8f64).sqrt() - Activation::new(&bazett, 75.0).unwrap().t_vc).abs() < 1e-12
        );
    }

    #[test]
    fn contraction_follows_weissler_qs2() {
        // T_vc = 546 - 2.1 HR - 28 ms (circulation_0d.toml [timing]).
        for (hr, t_vc_ms) in [(40.0, 434.0), (75.0, 360.5), (150.0, 203.0)] {
            let a = act(hr);
            assert!((a.t_vc * 1e3 - t_vc_ms).abs() < 1e-9, "hr {hr}: {}", a.t_vc);
        }
        // A rule that leaves no contraction is an error, not a negative duration.
        let steep = ActivationTiming {
            contraction: ContractionRule::WeisslerQs2 {
                qs2_intercept_s: 0.3,
                qs2_slope_s_per_bpm: 0.0021,
                peak_before_qs2_s: 0.0,
            },
            ..CirculationParams::baseline().timing
        };
        let err = Activation::new(&steep, 150.0).expect_err("T_vc < 0");
        assert!(err.to_string().contains("does not fit"), "{err}");
    }

    #[test]
    fn timing_at_40_75_150() {
        let mut prev_systole = f64::INFINITY;
        for hr in [40.0, 75.0, 150.0] {
            let a = act(hr);
            let systole = a.t_vc + a.t_vr;
            assert!(systole < a.rr, "hr {hr}: systole {systole} >= RR {}", a.rr);
            assert!(systole < prev_systole, "systole shortens with HR");
            // Diastole (RR minus systole) shortens faster than systole.
            let sys_frac = systole / a.rr;
            assert!(
                sys_frac > 0.3 && sys_frac < 0.75,
                "hr {hr}: systolic fraction {sys_frac}"
            );
            // Atria contract during ventricular diastole and peak before the next onset.
            assert!(a.t_ac_onset > a.t_vc, "hr {hr}");
            assert!(a.atrial_peak() < a.rr, "hr {hr}");
            prev_systole = systole;
        }
        let (a40, a150) = (act(40.0), act(150.0));
        assert!((a40.rr - a40.t_vc - a40.t_vr) / (a150.rr - a150.t_vc - a150.t_vr) > 3.0);
    }

    #[test]
    fn driver_shapes() {
        let a = act(75.0);
        assert!(a.ventricular(0.0).abs() < 1e-15);
        assert!((a.ventricular(a.t_vc) - 1.0).abs() < 1e-15);
        assert_eq!(a.ventricular(a.t_vc + a.t_vr + 1e-6), 0.0);
        assert!((a.atrial(a.atrial_peak()) - 1.0).abs() < 1e-12);
        // Periodic, and atrial relaxation wraps into the next beat.
        assert!((a.ventricular(0.1) - a.ventricular(0.1 + 3.0 * a.rr)).abs() < 1e-12);
        assert!(a.atrial(0.02) > 0.0);
        for k in 0..1000 {
            let t = k as f64 * a.rr / 1000.0;
            let (ev, ea) = (a.ventricular(t), a.atrial(t));
            assert!((0.0..=1.0).contains(&ev) && (0.0..=1.0).contains(&ea));
        }
    }

    #[test]
    fn out_of_range_hr_is_an_error() {
        let timing = CirculationParams::baseline().timing;
        assert!(Activation::new(&timing, 10.0).is_err());
        assert!(Activation::new(&timing, f64::NAN).is_err());
    }
}
