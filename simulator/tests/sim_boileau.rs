//! Boileau et al. 2015 Benchmarks 2 (common carotid) and 3 (upper thoracic aorta):
//! midpoint pressure and flow over the last periodic cycle against the 3D FSI reference
//! (Xiao, Alastruey & Figueroa 2014), after phase alignment.
//!
//! The reference's t = 0 is not the inlet cycle's start for the CCA: the data README
//! documents a 58 ms lag (UTA: 2–4 ms). The lag used is the one minimising the pressure
//! RMS within ±5 ms of the documented value, reported; the flow uses the same lag.

mod sim_common;

use cardiotwin_sim::sim::KPA;
use cardiotwin_sim::sim::network::read_openbf_yaml;
use cardiotwin_sim::sim::simulation::{RunOptions, run_periodic};
use cardiotwin_sim::sim::solver::Network;
use sim_common::{data, range, read_columns, rms_lag};

struct Accuracy {
    lag_ms: i64,
    p_rms_pct: f64,
    q_rms_pct: f64,
    cycles: usize,
}

fn benchmark(yaml: &str, vessel: &str, reference: &str, documented_lag_ms: i64) -> Accuracy {
    let spec = read_openbf_yaml(&data(yaml)).expect("network file");
    let mut net = Network::from_spec(&spec, 0.1).expect("network");
    let report = run_periodic(&mut net, &RunOptions::default(), |_, _| {}).expect("run");
    assert!(
        report.converged,
        "{yaml}: not periodic after {} cycles: {:?}",
        report.cycles, report.rms_history
    );
    let rec = &report.last_cycle;
    let v = rec.index(vessel).expect("vessel");
    let p: Vec<f64> = rec.channel(v, 1).iter().map(|x| x / KPA).collect();
    let q = rec.channel(v, 4);
    let cols = read_columns(reference);
    let p_ref: Vec<f64> = cols.iter().map(|r| r[1]).collect();
    let q_ref: Vec<f64> = cols.iter().map(|r| r[2]).collect();
    let lag = (documented_lag_ms - 5..=documented_lag_ms + 5)
        .min_by(|&a, &b| rms_lag(&p, &p_ref, a).total_cmp(&rms_lag(&p, &p_ref, b)))
        .expect("lags");
    let acc = Accuracy {
        lag_ms: lag,
        p_rms_pct: 100.0 * rms_lag(&p, &p_ref, lag) / range(&p_ref),
        q_rms_pct: 100.0 * rms_lag(&q, &q_ref, lag) / range(&q_ref),
        cycles: report.cycles,
    };
    eprintln!(
        "{yaml}: lag {} ms (documented {documented_lag_ms}), P RMS {:.2} % of range, Q RMS {:.2} % of range, {} cycles; P RMS at documented lag {:.2} %",
        acc.lag_ms,
        acc.p_rms_pct,
        acc.q_rms_pct,
        acc.cycles,
        100.0 * rms_lag(&p, &p_ref, documented_lag_ms) / range(&p_ref)
    );
    acc
}

#[test]
fn cca_matches_3d_reference() {
    let a = benchmark(
        "cca/cca.yaml",
        "common_carotid_artery",
        "cca/B3D_commoncarotid.txt",
        58,
    );
    assert!(
        a.p_rms_pct <= 3.0,
        "CCA midpoint pressure RMS {:.2} % > 3 %",
        a.p_rms_pct
    );
    assert!(
        a.q_rms_pct <= 3.0,
        "CCA midpoint flow RMS {:.2} % > 3 %",
        a.q_rms_pct
    );
}

#[test]
fn uta_matches_3d_reference() {
    let a = benchmark(
        "uta/uta.yaml",
        "upper_thoracic_aorta",
        "uta/B3D_aortic.txt",
        2,
    );
    assert!(
        a.p_rms_pct <= 3.0,
        "UTA midpoint pressure RMS {:.2} % > 3 %",
        a.p_rms_pct
    );
    assert!(
        a.q_rms_pct <= 3.0,
        "UTA midpoint flow RMS {:.2} % > 3 %",
        a.q_rms_pct
    );
}
