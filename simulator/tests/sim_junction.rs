//! Junctions: mass conservation to round-off and pressure continuity at every step,
//! on the Boileau Benchmark 4 bifurcation at its periodic state and on ADAN56.

mod sim_common;

use cardiotwin_sim::sim::junction::JunctionPressure;
use cardiotwin_sim::sim::network::read_openbf_yaml;
use cardiotwin_sim::sim::simulation::{RunOptions, run_periodic};
use cardiotwin_sim::sim::solver::{GRID_MIN_FRACTION, Grid, Network, TimeStep};
use sim_common::data;

/// Steps `net` over `seconds` and returns the worst relative mass imbalance
/// |Σ Q_in − Σ Q_out| / max(|Q|, A·c) and the worst pressure jump (dyn/cm², static or total)
/// seen at any junction.
fn worst_over(net: &mut Network, seconds: f64, total: bool) -> (f64, f64) {
    let (mut mass, mut jump): (f64, f64) = (0.0, 0.0);
    let t_end = net.time + seconds;
    while net.time < t_end {
        net.step(TimeStep::Cfl { courant: 0.9 }).expect("step");
        for j in &net.junctions {
            let (net_q, qmax) = j.mass_imbalance(&net.vessels);
            mass = mass.max(net_q.abs() / qmax.max(1e-12));
            let p: Vec<f64> = j
                .members
                .iter()
                .map(|m| {
                    let v = &net.vessels[m.vessel];
                    let i = if m.ends_here { v.nodes() - 1 } else { 0 };
                    let (a, q) = (v.area()[i], v.flow()[i]);
                    v.pressure(i, a)
                        + if total {
                            0.5 * v.rho() * (q / a).powi(2)
                        } else {
                            0.0
                        }
                })
                .collect();
            let spread = p.iter().cloned().fold(f64::MIN, f64::max)
                - p.iter().cloned().fold(f64::MAX, f64::min);
            jump = jump.max(spread);
        }
    }
    (mass, jump)
}

#[test]
fn ibif_junction_conserves_mass_at_periodic_state() {
    let spec = read_openbf_yaml(&data("ibif/ibif.yaml")).expect("ibif");
    let mut net = Network::from_spec(&spec, 0.1).expect("network");
    let report = run_periodic(&mut net, &RunOptions::default(), |_, _| {}).expect("run");
    assert!(
        report.converged,
        "ibif not periodic: {:?}",
        report.rms_history
    );
    eprintln!("ibif: {} cycles to periodic state", report.cycles);
    let period = net.period();
    let (mass, jump) = worst_over(&mut net, period, false);
    eprintln!(
        "ibif over one periodic cycle: max relative mass imbalance {mass:.2e}, max pressure jump {jump:.2e} dyn/cm^2"
    );
    assert!(mass < 1e-12, "mass imbalance {mass:e}");
    // Round-off relative to ~1e5 dyn/cm² pressures.
    assert!(jump < 1e-6, "pressure jump {jump:e} dyn/cm^2");
}

#[test]
fn total_pressure_junction_option() {
    let mut spec = read_openbf_yaml(&data("ibif/ibif.yaml")).expect("ibif");
    spec.junction_pressure = JunctionPressure::Total;
    let mut net = Network::from_spec(&spec, 0.2).expect("network");
    let opts = RunOptions {
        cycles_max: 2,
        ..RunOptions::default()
    };
    run_periodic(&mut net, &opts, |_, _| {}).expect("run");
    let (mass, jump) = worst_over(&mut net, 0.3, true);
    assert!(mass < 1e-12, "mass imbalance {mass:e}");
    assert!(jump < 1e-6, "total-pressure jump {jump:e}");
}

#[test]
fn adan56_junctions_conserve_mass() {
    let spec = read_openbf_yaml(&data("adan56/adan56.yaml")).expect("adan56");
    let mut net = Network::from_spec(&spec, 0.1).expect("network");
    assert!(
        net.junctions.len() > 40,
        "ADAN56 should have its ~46 junctions"
    );
    let (mass, jump) = worst_over(&mut net, 0.6, false);
    eprintln!(
        "adan56 first 0.6 s: max relative mass imbalance {mass:.2e}, max pressure jump {jump:.2e}"
    );
    assert!(mass < 1e-12, "mass imbalance {mass:e}");
    assert!(jump < 1e-6, "pressure jump {jump:e}");
}

/// A grid graded by wave speed: the stiffest vessel keeps the spacing, every other one
/// gets dx · c₀/c₀,max (never coarser, at most one cell's rounding finer), the CFL step is
/// the uniform grid's, and the junctions still conserve mass.
#[test]
fn a_grid_graded_by_wave_speed_keeps_the_time_step_and_conserves_mass() {
    let spec = read_openbf_yaml(&data("adan56/adan56.yaml")).expect("adan56");
    let dx = 0.5;
    let uniform = Network::from_spec(&spec, dx).expect("uniform network");
    let inlet = spec.inlet.clone().expect("inlet table");
    let mut graded =
        Network::with_grid(&spec, Grid::WaveSpeed(dx), Box::new(inlet)).expect("graded network");
    let c0 = |v: &cardiotwin_sim::sim::vessel::Vessel| {
        (0..v.nodes())
            .map(|i| v.wave_speed(i, v.a0(i)))
            .fold(0.0, f64::max)
    };
    let c_max = uniform.vessels.iter().map(c0).fold(0.0, f64::max);
    let (mut finer, mut nodes) = (0, [0usize; 2]);
    for (u, g) in uniform.vessels.iter().zip(&graded.vessels) {
        let target = dx * (c0(u) / c_max).max(GRID_MIN_FRACTION);
        // L / max(⌈L / target⌉, 4): a vessel has at least 4 cells.
        let length = g.dx * (g.nodes() - 1) as f64;
        let cells = ((length / target - 1e-9).ceil() as usize).max(4);
        assert!(
            (g.dx - length / cells as f64).abs() < 1e-9 * length && g.dx <= target * (1.0 + 1e-12),
            "{}: dx {} for target {target}",
            g.label,
            g.dx
        );
        finer += usize::from(g.nodes() > u.nodes());
        nodes[0] += u.nodes();
        nodes[1] += g.nodes();
    }
    eprintln!(
        "adan56 graded by wave speed: {} of {} vessels finer, {} → {} nodes",
        finer,
        uniform.vessels.len(),
        nodes[0],
        nodes[1]
    );
    assert!(finer > 0, "no vessel got a finer grid");
    let mut u = uniform;
    let dt_u = u
        .step(TimeStep::Cfl { courant: 0.9 })
        .expect("uniform step");
    let dt_g = graded
        .step(TimeStep::Cfl { courant: 0.9 })
        .expect("graded step");
    assert!(
        (dt_g / dt_u - 1.0).abs() < 0.05,
        "graded dt {dt_g} vs uniform {dt_u}"
    );
    let (mass, _) = worst_over(&mut graded, 0.6, false);
    assert!(
        mass < 1e-12,
        "graded grid: relative mass imbalance {mass:.2e}"
    );
}
