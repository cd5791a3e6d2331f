//! Robustness of the closed loop over the prior (issue #4 item 10): every run ends
//! converged with finite output or in a typed error, never NaN or a panic.
//!
//! The CI test runs a few seeded prior samples that used to fail (tube-law initial
//! pressure, junction and Windkessel Newton, not periodic after 60 cycles) and the
//! corners of the prior box that used to fail or converge slowest, under `quick`. The
//! ignored tests run the full 128 corners + 500 seeded samples for `quick` and `fast`
//! (`cardiotwin bench robustness` reports the same with timings).

use cardiotwin_sim::closedloop::model::Theta;
use cardiotwin_sim::closedloop::preset::Preset;
use cardiotwin_sim::closedloop::robustness::{self, RobustnessOptions, prior_corners};
use cardiotwin_sim::closedloop::run::simulate;
use cardiotwin_sim::schema::prior::Prior;

fn check(label: &str, theta: &Theta, preset: &Preset) {
    let r =
        simulate(theta, preset, |_, _| {}).unwrap_or_else(|e| panic!("{label} {theta:?}: {e:#}"));
    assert!(
        r.converged,
        "{label}: not periodic after {} cycles {:?}",
        r.cycles, r.last_change
    );
    assert!(
        r.biomarkers.iter().all(|v| v.is_finite()) && r.signals.iter().all(|v| v.is_finite()),
        "{label}: non-finite output {:?}",
        r.biomarkers
    );
    // A living circulation: the heart ejects (the former degenerate runs had
    // CO ≈ 0.25 L/min with the arteries ballooned against their tube-law ceiling).
    assert!(
        r.biomarkers[1] > 1.0,
        "{label}: CO {:.2} L/min",
        r.biomarkers[1]
    );
    println!(
        "{label}: {} cycles, {:.2} s, CO {:.2} L/min, MAP {:.1} mmHg",
        r.cycles, r.wall_s, r.biomarkers[1], r.biomarkers[3]
    );
}

#[test]
fn former_failures_and_worst_corners_converge() {
    let preset = Preset::named("quick").unwrap();
    let prior = Prior::paper();
    // Seed 0 (the 2000-sample quick dataset): 0 and 10 not periodic at 60 cycles (0 also
    // converged later to a collapsed state), 63 initial pressure outside the aorta's tube
    // law, 9 junction Newton, 711 Windkessel Newton at t ≈ 1 ms.
    for i in [0u64, 9, 10, 63, 711] {
        let th = Theta::from_slice(&prior.sample(0, i)).unwrap();
        check(&format!("seed 0:{i}"), &th, &preset);
    }
    // Corners: 17 and 55 failed with the initial pressure outside the tube law (soft
    // walls, high R2); 95 is the slowest to converge (150 bpm, stiff, Ees 5, C × 2).
    let corners = prior_corners();
    for c in [17usize, 55, 95] {
        check(&format!("corner {c}"), &corners[c], &preset);
    }
}

#[test]
fn the_report_spreads_the_haemodynamics_of_the_converged_runs() {
    let r = robustness::run(&RobustnessOptions {
        preset: "quick".into(),
        samples: 3,
        first: 0,
        seed: 3,
        no_corners: true,
        jobs: Some(2),
        pairs: 0,
    })
    .unwrap();
    assert_eq!((r.runs, r.failures), (3, 0), "{:?}", r.failed);
    assert_eq!(r.haemodynamics.len(), 20, "{:?}", r.haemodynamics.keys());
    // Every acceptance row is judged on these runs' values (row 1 passes: no failures).
    assert_eq!(r.checks.len(), 21);
    assert!(r.checks[0].pass);
    assert!(
        r.checks.iter().all(|c| c.measured.is_finite()),
        "{:?}",
        r.checks
    );
    let text = robustness::render(&r);
    assert!(text.contains("acceptance over the prior") && text.contains("aortic_pwv_m_s"));
    for (name, s) in &r.haemodynamics {
        assert_eq!(s.n, 3, "{name}");
        assert!(s.min <= s.p05 && s.p05 <= s.median && s.median <= s.p95 && s.p95 <= s.max);
    }
    // The spread is over the runs' own indices.
    let peaks: Vec<f64> = r
        .outcomes
        .iter()
        .map(|o| {
            o.haemodynamics
                .as_ref()
                .expect("converged")
                .peak_aortic_flow_ml_s
        })
        .collect();
    let s = &r.haemodynamics["peak_aortic_flow_ml_s"];
    assert_eq!(s.max, peaks.iter().copied().fold(f64::MIN, f64::max));
    assert_eq!(s.min, peaks.iter().copied().fold(f64::MAX, f64::min));
}

#[test]
fn corners_enumerate_the_prior_box() {
    let corners = prior_corners();
    assert_eq!(corners.len(), 128);
    let prior = Prior::paper();
    let first = &corners[0];
    assert_eq!(first.hr, prior.dims[0].low);
    assert_eq!(corners[127].c_scale, prior.dims[6].high);
    for (a, b) in corners.iter().zip(corners.iter().skip(1)) {
        assert_ne!(a, b);
    }
}

fn full(preset: &str) {
    let r = robustness::run(&RobustnessOptions {
        preset: preset.into(),
        samples: 500,
        first: 0,
        seed: 0,
        no_corners: false,
        jobs: None,
        pairs: 0,
    })
    .unwrap();
    println!(
        "{preset}: {} runs, {} failures ({:.2} %) {:?}; cycles mean {:.1} max {}; s/sim mean {:.2} max {:.2}",
        r.runs,
        r.failures,
        100.0 * r.failure_rate,
        r.by_kind,
        r.cycles_mean,
        r.cycles_max,
        r.seconds_mean,
        r.seconds_max
    );
    for f in &r.failed {
        println!("  {} {:?}: {} {}", f.label, f.theta, f.kind, f.message);
    }
    assert_eq!(r.failures, 0, "{:?}", r.by_kind);
}

#[test]
#[ignore = "628 simulations (~4 min on 1 core in release); cardiotwin bench robustness --preset quick"]
fn quick_all_corners_and_500_prior_samples() {
    full("quick");
}

#[test]
#[ignore = "628 simulations (~11 min on 1 core in release); cardiotwin bench robustness --preset fast"]
fn fast_all_corners_and_500_prior_samples() {
    full("fast");
}
