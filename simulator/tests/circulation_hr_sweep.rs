//! Heart-rate sweep 40–150 bpm with the lumped arterial stand-in: every rate reaches a
//! periodic steady state without error and stays physiological.

use cardiotwin_sim::circulation::{Circulation0d, CirculationParams};

const DT: f64 = 1e-4;

#[test]
fn hr_sweep_40_to_150() {
    let rates = [40.0, 60.0, 75.0, 100.0, 125.0, 150.0];
    println!("   hr  cycles   EDV   ESV    EF     CO   MAP  SBP/DBP   CVP  mPAP  PCWP  RV-EF");
    let mut prev_sv = f64::INFINITY;
    for hr in rates {
        let mut c = Circulation0d::new(CirculationParams::baseline().with_hr(hr))
            .expect("valid parameters");
        // With the slow volume-redistribution mode extrapolated away, as the closed loop
        // does: without it, 125 bpm passes the cycle-to-cycle test still moving 0.06 mL
        // per beat from the lungs to the body (left/right output 0.1 % apart).
        let (s, _) = c
            .run_to_periodic_steady_state_extrapolated(DT, 400, 1e-4)
            .unwrap_or_else(|e| panic!("hr {hr}: {e}"));
        let m = s.last;
        println!(
            "{hr:5.0} {:7} {:5.1} {:5.1} {:5.1} {:6.2} {:5.1} {:4.0}/{:<4.0} {:5.2} {:5.1} {:5.2} {:5.1}",
            s.cycles,
            m.lv_edv,
            m.lv_esv,
            m.lv_ef,
            m.co,
            m.map,
            m.sbp,
            m.dbp,
            m.cvp,
            m.mpap,
            m.pcwp,
            m.rv_ef
        );
        assert!(
            s.converged,
            "hr {hr}: not periodic after {} cycles",
            s.cycles
        );
        // The model has no baroreflex, so only broad human envelopes apply: CO between
        // severe heart failure (~2.5 L/min) and heavy exercise (~15 L/min), EF above the
        // "severely reduced" threshold (35 %) and below 80 %; both sides pump the same.
        assert!((2.5..=15.0).contains(&m.co), "hr {hr}: CO {} L/min", m.co);
        assert!(
            (35.0..=80.0).contains(&m.lv_ef),
            "hr {hr}: LV EF {} %",
            m.lv_ef
        );
        assert!(
            (35.0..=75.0).contains(&m.rv_ef),
            "hr {hr}: RV EF {} %",
            m.rv_ef
        );
        assert!(
            (m.co - m.co_right).abs() < 1e-3 * m.co,
            "hr {hr}: left/right output differ: {} vs {} L/min",
            m.co,
            m.co_right
        );
        // Stroke volume falls with rate (shorter diastole) while CO rises up to ~100 bpm.
        let sv = m.lv_edv - m.lv_esv;
        assert!(
            sv < prev_sv,
            "hr {hr}: stroke volume {sv} not below the slower rate's"
        );
        prev_sv = sv;
    }
}
