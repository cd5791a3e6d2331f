//! openBF network files: all five benchmark networks parse, SI → CGS conversion, clear
//! errors for unknown keys and missing fields, typed run-time errors, and the CLI.

mod sim_common;

use std::path::Path;

use cardiotwin_sim::sim::SimError;
use cardiotwin_sim::sim::network::{parse_openbf_yaml, read_openbf_yaml};
use cardiotwin_sim::sim::simulation::{RunOptions, run_periodic};
use cardiotwin_sim::sim::solver::{Network, TimeStep};
use sim_common::data;

const NETWORKS: [&str; 5] = [
    "cca/cca.yaml",
    "uta/uta.yaml",
    "ibif/ibif.yaml",
    "adan56/adan56.yaml",
    "matthys2007_37artery/invitro_model.yaml",
];

#[test]
fn all_benchmark_networks_parse_and_build() {
    for (file, vessels, outlets) in NETWORKS
        .iter()
        .zip([1, 1, 3, 77, 37])
        .zip([1, 1, 2, 31, 16])
        .map(|((f, v), o)| (f, v, o))
    {
        let spec = read_openbf_yaml(&data(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
        assert_eq!(spec.vessels.len(), vessels, "{file}");
        let net = Network::from_spec(&spec, 0.1).unwrap_or_else(|e| panic!("{file}: {e}"));
        assert_eq!(net.windkessels.len(), outlets, "{file}");
    }
}

#[test]
fn si_to_cgs_conversion() {
    let spec = read_openbf_yaml(&data("cca/cca.yaml")).expect("cca");
    let v = &spec.vessels[0];
    assert!((v.spec.length - 12.6).abs() < 1e-12);
    assert!((v.spec.r_prox - 0.26485).abs() < 1e-12);
    assert!((v.spec.young - 7.0e6).abs() < 1e-6);
    assert!((spec.blood.rho - 1.06).abs() < 1e-12 && (spec.blood.mu - 0.04).abs() < 1e-12);
    let wk = v.windkessel.as_ref().expect("windkessel");
    assert!((wk.r1 - 2487.5).abs() < 1e-9, "R1 = {}", wk.r1);
    assert!((wk.r2.expect("R2") - 18697.0).abs() < 1e-8);
    assert!((wk.c - 1.7529e-5).abs() < 1e-15);
    let inlet = spec.inlet.expect("inlet");
    assert!((inlet.period() - 1.1).abs() < 1e-12);
}

fn parse(text: &str) -> Result<cardiotwin_sim::sim::network::NetworkSpec, SimError> {
    parse_openbf_yaml(text, Path::new("test.yaml"), &data("cca"))
}

const GOOD: &str = "project_name: t\ninlet_file: cca_inlet.dat\nblood:\n  rho: 1060.0\n  mu: 4.0e-3\nnetwork:\n  - label: only\n    sn: 1\n    tn: 2\n    L: 0.1\n    E: 700.0e3\n    R0: 2.6e-3\n    h0: 0.3e-3\n    R1: 2.4875e8\n    R2: 1.8697e9\n    Cc: 1.7529e-10\n";

#[test]
fn good_minimal_file_parses() {
    parse(GOOD).expect("minimal network");
}

#[test]
fn unknown_vessel_key_names_key_and_vessel() {
    let text = GOOD.replace("    h0: 0.3e-3\n", "    h0: 0.3e-3\n    stifness: 3\n");
    let msg = parse(&text).expect_err("unknown key").to_string();
    assert!(msg.contains("only") && msg.contains("stifness"), "{msg}");
}

#[test]
fn missing_field_names_field_and_vessel() {
    let msg = parse(&GOOD.replace("    L: 0.1\n", ""))
        .expect_err("missing L")
        .to_string();
    assert!(msg.contains("only") && msg.contains("`L`"), "{msg}");
    let msg = parse(&GOOD.replace("    R0: 2.6e-3\n", ""))
        .expect_err("missing R0")
        .to_string();
    assert!(msg.contains("only") && msg.contains("R0"), "{msg}");
    let msg = parse(&GOOD.replace("    Cc: 1.7529e-10\n", ""))
        .expect_err("missing Cc")
        .to_string();
    assert!(msg.contains("only") && msg.contains("Cc"), "{msg}");
}

#[test]
fn unknown_top_level_key_is_an_error() {
    let msg = parse(&GOOD.replace("project_name: t\n", "project_name: t\nsolvr: 1\n"))
        .expect_err("key")
        .to_string();
    assert!(msg.contains("solvr"), "{msg}");
}

#[test]
fn terminal_without_windkessel_is_an_error() {
    let text = GOOD.replace(
        "    R1: 2.4875e8\n    R2: 1.8697e9\n    Cc: 1.7529e-10\n",
        "",
    );
    let msg = parse(&text).expect_err("no outlet").to_string();
    assert!(msg.contains("only") && msg.contains("Windkessel"), "{msg}");
}

#[test]
fn missing_inlet_file_is_an_io_error() {
    let err = parse(&GOOD.replace("cca_inlet.dat", "nope.dat")).expect_err("inlet");
    assert!(matches!(err, SimError::Io { .. }), "{err}");
}

#[test]
fn fixed_dt_above_cfl_is_a_typed_error() {
    let spec = read_openbf_yaml(&data("cca/cca.yaml")).expect("cca");
    let mut net = Network::from_spec(&spec, 0.1).expect("net");
    match net.step(TimeStep::Fixed(1e-3)) {
        Err(SimError::Cfl { vessel, .. }) => assert_eq!(vessel, "common_carotid_artery"),
        other => panic!("expected a CFL error, got {other:?}"),
    }
}

#[test]
fn blow_up_is_a_typed_error_not_a_panic() {
    // An absurd inflow (1000× the carotid's) drives the state out of range.
    let mut spec = read_openbf_yaml(&data("cca/cca.yaml")).expect("cca");
    let t: Vec<f64> = (0..=10).map(|k| 0.11 * k as f64).collect();
    let q: Vec<f64> = t.iter().map(|_| 1.0e4).collect();
    spec.inlet = Some(cardiotwin_sim::sim::boundary::FlowTable::new(t, q).expect("table"));
    let mut net = Network::from_spec(&spec, 0.1).expect("net");
    let err = run_periodic(
        &mut net,
        &RunOptions {
            cycles_max: 3,
            ..RunOptions::default()
        },
        |_, _| {},
    )
    .expect_err("must fail");
    assert!(
        matches!(
            err,
            SimError::Exploding { .. }
                | SimError::NonFinite { .. }
                | SimError::NonPositiveArea { .. }
                | SimError::Boundary { .. }
        ),
        "{err}"
    );
    eprintln!("blow-up reported as: {err}");
}
