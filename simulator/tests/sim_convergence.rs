//! Grid refinement on a smooth problem: a tapered vessel with friction (so the taper
//! and friction source terms are exercised), a smooth inflow and a Windkessel outlet,
//! run to the same final time with dx halved and dt halved (fixed Courant). The
//! observed order from three successive differences must be about 2.

use cardiotwin_sim::sim::SimResult;
use cardiotwin_sim::sim::boundary::{InletCharacteristic, InletCoupling, InletValue};
use cardiotwin_sim::sim::junction::JunctionPressure;
use cardiotwin_sim::sim::network::{NetworkSpec, NetworkVessel, WindkesselSpec};
use cardiotwin_sim::sim::solver::{Network, TimeStep};
use cardiotwin_sim::sim::vessel::{Blood, Friction, TubeLaw, VesselSpec, WallThickness};

struct SmoothInflow;

impl InletCoupling for SmoothInflow {
    fn couple(
        &mut self,
        t: f64,
        _dt: f64,
        _line: &InletCharacteristic<'_>,
    ) -> SimResult<InletValue> {
        // 0 → 20 mL/s and back with zero first three derivatives at t = 0, so the start
        // from rest is smooth (a corner between initial and boundary data would send a
        // weak discontinuity into the vessel and spoil the order).
        let s = (std::f64::consts::PI * t / 0.2).sin();
        Ok(InletValue::Flow(20.0 * s * s * s * s))
    }
    fn period(&self) -> f64 {
        0.2
    }
}

fn spec(law: TubeLaw, friction: Friction) -> NetworkSpec {
    NetworkSpec {
        name: "refine".into(),
        blood: Blood {
            rho: 1.06,
            mu: 0.04,
        },
        tube_law: law,
        friction,
        junction_pressure: JunctionPressure::Static,
        vessels: vec![NetworkVessel {
            spec: VesselSpec {
                label: "tapered".into(),
                length: 20.0,
                r_prox: 0.6,
                r_dist: 0.4,
                young: 4.0e6,
                h0: WallThickness::Given(0.06),
                p_ref: 0.0,
                gamma_profile: 9.0,
            },
            sn: 1,
            tn: 2,
            windkessel: Some(WindkesselSpec {
                r1: 500.0,
                r2: Some(5000.0),
                c: 1e-4,
                p_out: 1.0e5,
                impedance_matching: false,
            }),
        }],
        inlet: None,
        initial_pressure: Some(1.0e5),
        courant: None,
        file_cycles: None,
        file_tolerance: None,
    }
}

/// (A, Q) at the final time on the coarsest grid's nodes, for dx = 0.4·2^-level.
fn solve(s: &NetworkSpec, level: u32) -> (Vec<f64>, Vec<f64>) {
    let dx = 0.4 / f64::from(1u32 << level);
    let steps = 500u64 << level; // dt = 2e-4·2^-level: Courant ≈ 0.4–0.5
    let t_end = 0.1;
    let dt = t_end / steps as f64;
    let mut net = Network::with_inlet(s, dx, Box::new(SmoothInflow)).expect("network");
    for _ in 0..steps {
        net.step(TimeStep::Fixed(dt)).expect("step");
    }
    let v = &net.vessels[0];
    let stride = 1usize << level;
    let a = v.area().iter().step_by(stride).copied().collect();
    let q = v.flow().iter().step_by(stride).copied().collect();
    (a, q)
}

fn l2(x: &[f64], y: &[f64]) -> f64 {
    (x.iter().zip(y).map(|(a, b)| (a - b).powi(2)).sum::<f64>() / x.len() as f64).sqrt()
}

fn observed_orders(s: &NetworkSpec) -> Vec<(f64, f64)> {
    let sols: Vec<_> = (0..4).map(|l| solve(s, l)).collect();
    (0..2)
        .map(|l| {
            let ea1 = l2(&sols[l].0, &sols[l + 1].0);
            let ea2 = l2(&sols[l + 1].0, &sols[l + 2].0);
            let eq1 = l2(&sols[l].1, &sols[l + 1].1);
            let eq2 = l2(&sols[l + 1].1, &sols[l + 2].1);
            ((ea1 / ea2).log2(), (eq1 / eq2).log2())
        })
        .collect()
}

fn check(name: &str, s: &NetworkSpec) {
    let orders = observed_orders(s);
    eprintln!("{name}: observed orders (A, Q) for dx 0.4→0.2→0.1 and 0.2→0.1→0.05: {orders:.3?}");
    let (pa, pq) = orders[orders.len() - 1];
    for p in [pa, pq] {
        assert!(
            (1.7..=2.3).contains(&p),
            "{name}: observed order {p:.3} not ≈ 2 ({orders:?})"
        );
    }
}

#[test]
fn benchmark_law_second_order() {
    check(
        "benchmark law",
        &spec(TubeLaw::Benchmark, Friction::Profile),
    );
}

#[test]
fn olufsen_law_second_order() {
    check(
        "Olufsen law",
        &spec(
            TubeLaw::Olufsen {
                k1: 2.0e7,
                k2: -22.53,
                k3: 8.65e5,
            },
            Friction::BoundaryLayer { delta: 0.1 },
        ),
    );
}
