//! Pulse wave speed: a small Gaussian flow pulse in a long uniform frictionless vessel
//! must travel at c = √(A/ρ·∂P/∂A) of the base state, for both tube laws. The arrival
//! time at each station is the pressure peak (quadratic fit around the maximum sample).
//! The inlet is a 0D model behind the `InletCoupling` trait, which this also exercises.

use cardiotwin_sim::sim::SimResult;
use cardiotwin_sim::sim::boundary::{InletCharacteristic, InletCoupling, InletValue};
use cardiotwin_sim::sim::junction::JunctionPressure;
use cardiotwin_sim::sim::network::{NetworkSpec, NetworkVessel, WindkesselSpec};
use cardiotwin_sim::sim::solver::{Network, TimeStep};
use cardiotwin_sim::sim::vessel::{Blood, Friction, TubeLaw, VesselSpec, WallThickness};

/// Base flow plus a Gaussian pulse, imposed as flow.
struct GaussianPulse {
    q0: f64,
    t0: f64,
    sigma: f64,
}

impl InletCoupling for GaussianPulse {
    fn couple(
        &mut self,
        t: f64,
        _dt: f64,
        _line: &InletCharacteristic<'_>,
    ) -> SimResult<InletValue> {
        Ok(InletValue::Flow(
            self.q0 * (-((t - self.t0) / self.sigma).powi(2)).exp(),
        ))
    }
    fn period(&self) -> f64 {
        1.0
    }
}

fn single_vessel(law: TubeLaw, length: f64, p0: f64) -> NetworkSpec {
    NetworkSpec {
        name: "pulse".into(),
        blood: Blood { rho: 1.06, mu: 0.0 },
        tube_law: law,
        friction: Friction::Profile,
        junction_pressure: JunctionPressure::Static,
        vessels: vec![NetworkVessel {
            spec: VesselSpec {
                label: "tube".into(),
                length,
                r_prox: 0.5,
                r_dist: 0.5,
                young: 4.0e6,
                h0: WallThickness::Given(0.05),
                p_ref: 0.0,
                gamma_profile: 2.0,
            },
            sn: 1,
            tn: 2,
            windkessel: Some(WindkesselSpec {
                r1: 100.0,
                r2: Some(1000.0),
                c: 1e-4,
                p_out: p0,
                impedance_matching: false,
            }),
        }],
        inlet: None,
        initial_pressure: Some(p0),
        courant: None,
        file_cycles: None,
        file_tolerance: None,
    }
}

fn peak_time(t: &[f64], p: &[f64]) -> f64 {
    let k = (1..p.len() - 1)
        .max_by(|&a, &b| p[a].total_cmp(&p[b]))
        .expect("samples");
    // Vertex of the parabola through the three samples around the maximum.
    let (t0, t1, t2) = (t[k - 1], t[k], t[k + 1]);
    let (y0, y1, y2) = (p[k - 1], p[k], p[k + 1]);
    let d = (t0 - t1) * (t0 - t2) * (t1 - t2);
    let a = (t2 * (y1 - y0) + t1 * (y0 - y2) + t0 * (y2 - y1)) / d;
    let b = (t2 * t2 * (y0 - y1) + t1 * t1 * (y2 - y0) + t0 * t0 * (y1 - y2)) / d;
    -b / (2.0 * a)
}

fn measure(law: TubeLaw) -> (f64, f64) {
    let (length, x1, x2, p0) = (200.0, 40.0, 120.0, 1.0e5);
    let spec = single_vessel(law, length, p0);
    let inlet = GaussianPulse {
        q0: 0.05,
        t0: 0.03,
        sigma: 0.008,
    };
    let mut net = Network::with_inlet(&spec, 0.05, Box::new(inlet)).expect("network");
    let v = &net.vessels[0];
    let a_base = v.area()[0];
    let c_theory = (a_base / v.rho() * v.dp_da(0, a_base)).sqrt();
    let (mut t, mut p1, mut p2) = (vec![], vec![], vec![]);
    // Stop before the pulse reaches the outlet (no reflection in the record).
    let t_end = 0.03 + (length - 20.0) / c_theory;
    while net.time < t_end {
        net.step(TimeStep::Cfl { courant: 0.9 }).expect("step");
        let v = &net.vessels[0];
        t.push(net.time);
        p1.push(v.sample_at(x1).0);
        p2.push(v.sample_at(x2).0);
    }
    let c_measured = (x2 - x1) / (peak_time(&t, &p2) - peak_time(&t, &p1));
    (c_measured, c_theory)
}

#[test]
fn benchmark_law_wave_speed() {
    let (c, c_th) = measure(TubeLaw::Benchmark);
    eprintln!(
        "benchmark law: c measured {c:.2} cm/s, theory {c_th:.2} cm/s, error {:.3} %",
        100.0 * (c / c_th - 1.0)
    );
    assert!((c / c_th - 1.0).abs() < 0.005, "wave speed {c} vs {c_th}");
}

#[test]
fn olufsen_law_wave_speed() {
    let (c, c_th) = measure(TubeLaw::Olufsen {
        k1: 2.0e7,
        k2: -22.53,
        k3: 8.65e5,
    });
    eprintln!(
        "Olufsen law: c measured {c:.2} cm/s, theory {c_th:.2} cm/s, error {:.3} %",
        100.0 * (c / c_th - 1.0)
    );
    assert!((c / c_th - 1.0).abs() < 0.005, "wave speed {c} vs {c_th}");
}
