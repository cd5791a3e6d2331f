//! RK4 convergence order of the 0D step on a short window where the right-hand side is
//! smooth (mid-diastole at 75 bpm: no valve opens or closes, no driver breakpoint), so
//! the classical order 4 must show: halving dt divides the error by ~16.

use cardiotwin_sim::circulation::{Circulation0d, CirculationParams, StateIndex as S};

fn run(start: &Circulation0d, dt: f64, steps: usize) -> (Vec<f64>, [bool; 4]) {
    let mut c = start.clone();
    let valves = [S::Q_MT, S::Q_AV, S::Q_TC, S::Q_PV];
    let open0 = valves.map(|i| c.state()[i] > 0.0);
    let mut same = [true; 4];
    for _ in 0..steps {
        c.step(dt).expect("step");
        for (k, &i) in valves.iter().enumerate() {
            same[k] &= (c.state()[i] > 0.0) == open0[k];
        }
    }
    (c.state().to_vec(), same)
}

fn err(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .take(S::AV_INT)
        .map(|(x, y)| (x - y).abs() / y.abs().max(1.0))
        .fold(0.0, f64::max)
}

#[test]
fn halving_dt_divides_the_error_by_sixteen() {
    let mut c = Circulation0d::new(CirculationParams::baseline()).expect("valid parameters");
    let dt0 = 1e-4;
    for _ in 0..(20.0 * c.period() / dt0) as usize {
        c.step(dt0).expect("step");
    }
    // Find a window with no valve event and no driver breakpoint: scan start phases.
    let window = 0.064;
    let mut found = None;
    while c.time() < 21.0 * c.period() && found.is_none() {
        c.step(dt0).expect("step");
        let a = *c.activation();
        let t0 = a.phase(c.time());
        let t1 = t0 + window;
        let smooth = t1 < a.rr && a.breakpoints().iter().all(|&b| b <= t0 || b >= t1);
        if smooth {
            let (reference, same) = run(&c, window / 4096.0, 4096);
            if same.iter().all(|&s| s) {
                println!("window [{t0:.4}, {t1:.4}] s of the {:.2} s beat", a.rr);
                found = Some(reference);
                break;
            }
        }
        // Skip ahead so the scan is coarse (every 10 ms).
        for _ in 0..99 {
            c.step(dt0).expect("step");
        }
    }
    let reference = found.expect("a smooth window exists in a beat");
    let mut errors = Vec::new();
    // dt from 2 ms down: the aortic valve's own time constant L/R (5e-4 / (0.018 + the
    // 0.09 ejection resistance) = 4.6 ms) must be resolved before the error is
    // asymptotic (at 4 ms the ratio is 22).
    for steps in [32usize, 64, 128, 256] {
        let (y, _) = run(&c, window / steps as f64, steps);
        errors.push((window / steps as f64, err(&y, &reference)));
    }
    for w in errors.windows(2) {
        let ratio = w[0].1 / w[1].1;
        println!(
            "dt {:.3e} -> {:.3e}: error {:.3e} -> {:.3e}, ratio {ratio:.2} (order {:.2})",
            w[0].0,
            w[1].0,
            w[0].1,
            w[1].1,
            ratio.log2()
        );
        assert!((12.0..=20.0).contains(&ratio), "ratio {ratio}");
    }
}
