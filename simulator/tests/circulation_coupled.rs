//! The 1D-coupling entry point (`step_coupled`) driven by a stand-in for the tree: a
//! linear inlet characteristic Q = (P − P_c)/Zc onto a compliance C that drains through
//! the same two resistances as the lumped arteries. The coupled loop must conserve the
//! total (0D + stand-in) volume to round-off and reproduce the fully-RK4 lumped loop.

use cardiotwin_sim::circulation::coupling::LinearInlet;
use cardiotwin_sim::circulation::metrics::{CycleRecorder, Sample};
use cardiotwin_sim::circulation::{Circulation0d, CirculationParams};

const DT: f64 = 1e-4;

#[test]
fn coupled_step_matches_lumped_loop_and_conserves_volume() {
    let params = CirculationParams::baseline();
    let la = params.lumped;
    let mut lumped = Circulation0d::new(params.clone()).expect("valid parameters");
    let reference = lumped
        .run_to_periodic_steady_state(DT, 400, 1e-6)
        .expect("runs");

    let mut heart = Circulation0d::new_coupled(params.clone()).expect("valid parameters");
    // The stand-in tree starts at the filling pressure, like the lumped arteries.
    let mut p_c = params.initial.mean_filling_pressure;
    let v0 = heart.total_volume() + la.c * p_c;
    let mut rec = CycleRecorder::new(heart.period());
    let mut last = None;
    let mut max_drift: f64 = 0.0;
    let mut q_prev = 0.0;
    let steps = (reference.cycles as f64 * heart.period() / DT).round() as usize;
    for _ in 0..steps {
        let (p_sup, p_inf) = heart.venous_outlet_pressures();
        let (q_s, q_i) = ((p_c - p_sup) / la.r_superior, (p_c - p_inf) / la.r_inferior);
        heart.set_terminal_outflows(q_s, q_i);
        let inlet = LinearInlet {
            p0: p_c,
            q0: 0.0,
            z: la.zc,
            p_prev: heart.aortic_root_pressure(),
        };
        let q = heart.step_coupled(DT, &inlet).expect("coupled step");
        assert!(q >= 0.0);
        // The tree receives the trapezoidal volume the LV was charged.
        p_c += DT / la.c * (0.5 * (q_prev + q) - q_s - q_i);
        q_prev = q;
        let v = heart.total_volume() + la.c * p_c;
        max_drift = max_drift.max((v - v0).abs() / v0);
        let p = heart.pressures().expect("pressures");
        if let Some(s) = rec.record(&Sample::of(&heart, &p), DT) {
            last = Some(s);
        }
    }
    let (a, b) = (last.expect("cycles recorded"), reference.last);
    println!(
        "coupled vs lumped after {} cycles: CO {:.3} / {:.3} L/min, MAP {:.2} / {:.2}, \
         EDV {:.2} / {:.2}, ESV {:.2} / {:.2}, CVP {:.3} / {:.3}; volume drift {max_drift:.2e}",
        reference.cycles,
        a.co,
        b.co,
        a.map,
        b.map,
        a.lv_edv,
        b.lv_edv,
        a.lv_esv,
        b.lv_esv,
        a.cvp,
        b.cvp
    );
    assert!(max_drift < 1e-10, "coupled volume drift {max_drift:e}");
    for (x, y, what) in [
        (a.co, b.co, "CO"),
        (a.map, b.map, "MAP"),
        (a.lv_edv, b.lv_edv, "EDV"),
        (a.lv_esv, b.lv_esv, "ESV"),
        (a.cvp, b.cvp, "CVP"),
    ] {
        assert!(
            (x - y).abs() < 0.01 * y.abs(),
            "{what}: coupled {x} vs lumped {y}"
        );
    }
}

#[test]
fn lumped_and_coupled_entry_points_are_not_interchangeable() {
    let p = CirculationParams::baseline();
    let mut lumped = Circulation0d::new(p.clone()).expect("valid");
    let mut coupled = Circulation0d::new_coupled(p).expect("valid");
    let inlet = LinearInlet {
        p0: 0.0,
        q0: 0.0,
        z: 100.0,
        p_prev: 0.0,
    };
    assert!(lumped.step_coupled(1e-4, &inlet).is_err());
    assert!(coupled.step(1e-4).is_err());
    assert!(lumped.step(f64::NAN).is_err());
}
