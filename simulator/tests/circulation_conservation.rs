//! Invariants of the 0D loop over many cycles (lumped arteries, baseline, 75 bpm):
//! total blood volume, septum convergence, valves without backflow or leak.

use cardiotwin_sim::circulation::{Circulation0d, CirculationParams, StateIndex as S};

const DT: f64 = 1e-4;

#[test]
fn fifty_cycles_conserve_volume_and_keep_valves_closed() {
    let mut c = Circulation0d::new(CirculationParams::baseline()).expect("valid parameters");
    let steps = (50.0 * c.period() / DT).round() as usize;
    let v0 = c.total_volume();
    let mut max_drift: f64 = 0.0;
    let valves = [S::Q_MT, S::Q_AV, S::Q_TC, S::Q_PV];
    // Steps in the last cycle with each valve closed / open.
    let mut closed = [0usize; 4];
    let mut open = [0usize; 4];
    let mut isovolumic_steps = 0usize;
    let mut max_isovolumic_dv: f64 = 0.0;
    let last_cycle = steps - (c.period() / DT) as usize;
    for n in 0..steps {
        let before = *c.state();
        // Every step must succeed: a septum failure is an error, not a silent fallback.
        c.step(DT).unwrap_or_else(|e| panic!("step {n}: {e}"));
        let y = c.state();
        max_drift = max_drift.max((c.total_volume() - v0).abs() / v0);
        for (k, &i) in valves.iter().enumerate() {
            assert!(y[i] >= 0.0, "step {n}: {} = {} < 0", S::name(i), y[i]);
            if n >= last_cycle {
                if y[i] == 0.0 {
                    closed[k] += 1;
                } else {
                    open[k] += 1;
                }
            }
        }
        // Both LV valves closed over the whole step: the LV volume must not move at all.
        if before[S::Q_MT] == 0.0
            && before[S::Q_AV] == 0.0
            && y[S::Q_MT] == 0.0
            && y[S::Q_AV] == 0.0
        {
            isovolumic_steps += 1;
            max_isovolumic_dv = max_isovolumic_dv.max((y[S::V_LV] - before[S::V_LV]).abs());
        }
    }
    println!(
        "50 cycles, {steps} steps: relative volume drift {max_drift:.3e} (V = {v0:.3} ml), \
         septum max iterations {}, isovolumic steps {isovolumic_steps} (max |dV_lv| {max_isovolumic_dv:e}), \
         last cycle closed/open steps {closed:?}/{open:?}",
        c.septum_max_iterations()
    );
    assert!(max_drift < 1e-10, "volume drift {max_drift:e}");
    assert!(c.septum_max_iterations() < 20);
    assert!(isovolumic_steps > 0 && max_isovolumic_dv == 0.0);
    // Every valve both opens and closes within a cycle (no valve stuck open or shut).
    for k in 0..4 {
        assert!(
            closed[k] > 100 && open[k] > 100,
            "valve {k}: closed {} open {}",
            closed[k],
            open[k]
        );
    }
}

#[test]
fn open_valves_only_pass_forward_flow_down_a_gradient_or_while_decelerating() {
    // With inertance a valve may carry forward flow briefly against an adverse gradient
    // (decelerating) but never accelerates flow against it.
    let mut c = Circulation0d::new(CirculationParams::baseline()).expect("valid parameters");
    for _ in 0..(20.0 * c.period() / DT) as usize {
        c.step(DT).expect("step");
    }
    for _ in 0..(c.period() / DT) as usize {
        let p = c.pressures().expect("pressures");
        let y = *c.state();
        c.step(DT).expect("step");
        let yn = *c.state();
        let pn = c.pressures().expect("pressures");
        let grad = |q: &cardiotwin_sim::circulation::Pressures| {
            [
                (S::Q_MT, q.p_la - q.p_lv),
                (S::Q_AV, q.p_lv - q.p_root),
                (S::Q_TC, q.p_ra - q.p_rv),
                (S::Q_PV, q.p_rv - q.p_pa),
            ]
        };
        // Only steps whose gradient is adverse at both ends are judged.
        for ((i, dp0), (_, dp1)) in grad(&p).into_iter().zip(grad(&pn)) {
            if dp0 < 0.0 && dp1 < 0.0 {
                if y[i] > 0.0 {
                    assert!(
                        yn[i] <= y[i],
                        "{} accelerates against dP = {dp0}",
                        S::name(i)
                    );
                } else {
                    assert_eq!(yn[i], 0.0, "{} opened against dP = {dp0}", S::name(i));
                }
            }
        }
    }
}

#[test]
fn rk4_step_cost() {
    // Prints (does not assert) the cost of one lumped RK4 step; release build.
    let mut c = Circulation0d::new(CirculationParams::baseline()).expect("valid parameters");
    let n = 200_000;
    for _ in 0..n / 10 {
        c.step(DT).expect("step");
    }
    let t0 = std::time::Instant::now();
    for _ in 0..n {
        c.step(DT).expect("step");
    }
    let ns = t0.elapsed().as_nanos() as f64 / n as f64;
    println!("RK4 step (4 right-hand sides, 4 septum solves): {ns:.0} ns/step");
    std::hint::black_box(c.state());
}
