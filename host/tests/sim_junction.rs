//! Junctions: mass conservation to round-off and pressure continuity at every step,
//! on the Boileau Benchmark 4 bifurcation at its periodic state and on ADAN56.

mod sim_common;

use cardiotwin::sim::junction::JunctionPressure;
use cardiotwin::sim::network::read_openbf_yaml;
use cardiotwin::sim::simulation::{RunOptions, run_periodic};
use cardiotwin::sim::solver::{Network, TimeStep};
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
