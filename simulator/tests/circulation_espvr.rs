//! ESPVR / EDPVR of the LV in the closed loop: over a preload sweep (the mean filling
//! pressure of the initial state, i.e. the stressed blood volume) the end-systolic
//! pressure–volume points lie on a line. With ventricular interaction (septum) and the
//! pericardium the whole-LV slope is not exactly the free-wall Ees; it must be close.

use cardiotwin_sim::circulation::{Circulation0d, CirculationParams, MMHG, StateIndex as S};

const DT: f64 = 1e-4;

/// (ESV, ESP, EDV, EDP) of one steady beat, ml and mmHg. End-systole = max P/(V − Vd).
fn es_ed_point(params: CirculationParams) -> (f64, f64, f64, f64) {
    let vd = params.lvf.v_d;
    let mut c = Circulation0d::new(params).expect("valid parameters");
    let s = c.run_to_periodic_steady_state(DT, 400, 1e-5).expect("runs");
    assert!(s.converged);
    // Run to the next beat start, then sample one beat.
    while c.activation().phase(c.time()) > DT {
        c.step(DT).expect("step");
    }
    let (mut best, mut es) = (f64::NEG_INFINITY, (0.0, 0.0));
    let (mut edv, mut edp) = (0.0, 0.0);
    for n in 0..(c.period() / DT) as usize {
        let p = c.pressures().expect("pressures");
        let v = c.state()[S::V_LV];
        if n == 0 {
            (edv, edp) = (v, p.p_lv / MMHG);
        }
        let e = p.p_lv / (v - vd);
        if e > best {
            best = e;
            es = (v, p.p_lv / MMHG);
        }
        c.step(DT).expect("step");
    }
    (es.0, es.1, edv, edp)
}

fn fit(points: &[(f64, f64)]) -> (f64, f64, f64) {
    let n = points.len() as f64;
    let mx = points.iter().map(|p| p.0).sum::<f64>() / n;
    let my = points.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = points.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let syy: f64 = points.iter().map(|p| (p.1 - my).powi(2)).sum();
    let slope = sxy / sxx;
    (slope, my - slope * mx, sxy * sxy / (sxx * syy))
}

#[test]
fn end_systolic_points_lie_on_a_line_with_slope_near_ees() {
    for ees in [1.5, 2.8798, 4.5] {
        let mut es = Vec::new();
        println!("LV free-wall Ees {ees} mmHg/ml:");
        for p_fill in [4.0, 5.5, 7.0, 8.5, 10.0] {
            let params = CirculationParams::baseline()
                .with_lv_ees_mmhg_per_ml(ees)
                .with_filling_pressure_mmhg(p_fill);
            let (esv, esp, edv, edp) = es_ed_point(params);
            println!(
                "  P_fill {p_fill:4.1}: ES ({esv:6.1} ml, {esp:6.1} mmHg)  ED ({edv:6.1} ml, {edp:5.2} mmHg)"
            );
            es.push((esv, esp));
        }
        let (slope, intercept, r2) = fit(&es);
        println!(
            "  ESPVR slope {slope:.3} mmHg/ml (free-wall Ees {ees}), ratio {:.3}, V-intercept {:.1} ml, R^2 {r2:.5}",
            slope / ees,
            -intercept / slope
        );
        assert!(r2 > 0.995, "ES points not on a line: R^2 {r2}");
        assert!(
            (slope / ees - 1.0).abs() < 0.25,
            "slope {slope} vs Ees {ees}"
        );
    }
}
