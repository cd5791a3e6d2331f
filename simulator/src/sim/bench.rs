//! Throughput measurements behind `cardiotwin bench sim`: the vessel kernel alone
//! (node updates per second of prepare + Lax–Wendroff on one vessel, boundaries
//! excluded) and a whole network (wall time per simulated cardiac cycle).

use std::hint::black_box;
use std::time::Instant;

use serde::Serialize;

use super::error::SimResult;
use super::network::NetworkSpec;
use super::simulation::{RunOptions, run_periodic};
use super::solver::{Network, TimeStep};
use super::vessel::{Blood, Friction, TubeLaw, Vessel, VesselSpec, WallThickness};

/// Kernel measurement.
#[derive(Clone, Debug, Serialize)]
pub struct KernelBench {
    /// Tube law measured.
    pub law: String,
    /// Whether the vessel was tapered (per-node source terms).
    pub tapered: bool,
    /// Nodes in the vessel.
    pub nodes: usize,
    /// Steps timed.
    pub steps: u64,
    /// Wall time, s.
    pub wall_s: f64,
    /// Node updates per second.
    pub node_updates_per_s: f64,
}

/// Times `steps` interior updates of one vessel with `nodes` nodes.
pub fn kernel(law: TubeLaw, tapered: bool, nodes: usize, steps: u64) -> SimResult<KernelBench> {
    let blood = Blood {
        rho: 1.06,
        mu: 0.04,
    };
    let spec = VesselSpec {
        label: "bench".into(),
        length: 0.1 * (nodes - 1) as f64,
        r_prox: 0.5,
        r_dist: if tapered { 0.3 } else { 0.5 },
        young: 4e6,
        h0: WallThickness::Given(0.05),
        p_ref: 0.0,
        gamma_profile: 9.0,
    };
    let friction = match law {
        TubeLaw::Benchmark => Friction::Profile,
        TubeLaw::Olufsen { .. } => Friction::BoundaryLayer { delta: 0.1 },
    };
    let mut v = Vessel::new(&spec, law, friction, blood, 0.1)?;
    // A smooth pressure bump so the arithmetic is not on trivial values.
    let n = v.nodes();
    for i in 0..n {
        let x = i as f64 / n as f64;
        let p = 1.0e5 * (1.0 + 0.1 * (std::f64::consts::PI * x).sin());
        if let Some(a) = v.area_at_pressure(i, p) {
            v.a[i] = a;
        }
        v.q[i] = 10.0;
    }
    let probe = v.prepare();
    let dt = 0.5 * v.dx / (probe.umax + probe.c2max.sqrt());
    let run = |v: &mut Vessel, k: u64| {
        for _ in 0..k {
            let p = v.prepare();
            black_box(p);
            v.new_left = (v.a[0], v.q[0]);
            v.new_right = (v.a[n - 1], v.q[n - 1]);
            v.advance_interior(dt);
        }
    };
    run(&mut v, steps / 10 + 1);
    let start = Instant::now();
    run(&mut v, steps);
    let wall_s = start.elapsed().as_secs_f64();
    Ok(KernelBench {
        law: match law {
            TubeLaw::Benchmark => "benchmark".into(),
            TubeLaw::Olufsen { .. } => "olufsen".into(),
        },
        tapered,
        nodes: n,
        steps,
        wall_s,
        node_updates_per_s: (steps as f64 * n as f64) / wall_s,
    })
}

/// Network measurement.
#[derive(Clone, Debug, Serialize)]
pub struct NetworkBench {
    /// Network name.
    pub network: String,
    /// Requested dx, cm.
    pub dx_cm: f64,
    /// Courant number.
    pub courant: f64,
    /// Grid nodes.
    pub nodes: usize,
    /// Cycles timed.
    pub cycles: usize,
    /// Steps in the timed cycles.
    pub steps: u64,
    /// Wall time per simulated cardiac cycle, s.
    pub s_per_cycle: f64,
    /// Node updates per second over the whole step (boundaries, junctions, recording).
    pub node_updates_per_s: f64,
}

/// Times `cycles` cardiac cycles of a network (CFL-adaptive, recording as `sim-1d` does).
pub fn network(
    spec: &NetworkSpec,
    dx: f64,
    courant: f64,
    cycles: usize,
) -> SimResult<NetworkBench> {
    let mut net = Network::from_spec(spec, dx)?;
    let opts = RunOptions {
        time_step: TimeStep::Cfl { courant },
        cycles_max: cycles,
        cycles_min: cycles,
        tolerance_mmhg: 0.0,
        ..RunOptions::default()
    };
    let report = run_periodic(&mut net, &opts, |_, _| {})?;
    Ok(NetworkBench {
        network: spec.name.clone(),
        dx_cm: dx,
        courant,
        nodes: report.nodes,
        cycles: report.cycles,
        steps: report.steps,
        s_per_cycle: report.wall_s / report.cycles as f64,
        node_updates_per_s: report.node_updates as f64 / report.wall_s,
    })
}
