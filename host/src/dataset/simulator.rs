//! What a dataset is made of: the output check every simulation passes, and the toy
//! circulation that exercises the dataset machinery. The contract itself (channels,
//! rate, biomarkers, the `Simulator` trait) lives in [`crate::schema`] and is
//! re-exported here.

use std::f64::consts::PI;

pub use crate::schema::{
    BIOMARKERS, CHANNEL_UNITS, CHANNELS, Failure, SIGNAL_RATE_HZ, SIGNAL_SAMPLES, Simulation,
    Simulator, biomarker,
};

/// Checks a simulation's output shape and finiteness: a record either is complete
/// and finite or becomes a failure, never a silent garbage row.
pub fn check_output(sim: &Simulation) -> Result<(), Failure> {
    if sim.signals.len() != CHANNELS.len() * SIGNAL_SAMPLES {
        return Err(Failure {
            kind: crate::schema::FailureKind::Other,
            message: format!(
                "simulator returned {} signal values, expected {}",
                sim.signals.len(),
                CHANNELS.len() * SIGNAL_SAMPLES
            ),
        });
    }
    if let Some(i) = sim.signals.iter().position(|v| !v.is_finite()) {
        return Err(Failure {
            kind: crate::schema::FailureKind::NonFinite,
            message: format!(
                "channel {} sample {} is not finite",
                CHANNELS[i / SIGNAL_SAMPLES],
                i % SIGNAL_SAMPLES
            ),
        });
    }
    if let Some(k) = sim.biomarkers.iter().position(|v| !v.is_finite()) {
        return Err(Failure {
            kind: crate::schema::FailureKind::NonFinite,
            message: format!("biomarker {} is not finite", BIOMARKERS[k].0),
        });
    }
    Ok(())
}

/// A small closed-form circulation used to exercise the dataset machinery (sharding,
/// resume, merge, readers) in tests and demos, at ~1 ms per record. **Not the paper's
/// simulator**: a time-varying-elastance LV ejecting through a valve into a
/// three-element Windkessel (R1 = 0.05·R, R2 = r2_scale·R, C = c_scale·C0), integrated
/// with RK4 at 0.5 ms; PPG is the Windkessel volume, BCG components are scaled flow
/// derivatives. Parameters `k1..k3` set a pulse-wave delay of the APW. It fails, by
/// design, for hr > 145 bpm with c_scale < 0.6 (kind `non_physiological`), so the
/// failure path is exercised deterministically.
#[derive(Debug, Clone, Copy, Default)]
pub struct ToyCirculation;

impl Simulator for ToyCirculation {
    fn version(&self) -> String {
        "toy-circulation 1".into()
    }

    fn simulate(&self, theta: &[f64]) -> Result<Simulation, Failure> {
        let [hr, k1, k2, k3, ees, r2s, cs] = match theta {
            &[a, b, c, d, e, f, g] => [a, b, c, d, e, f, g],
            _ => {
                return Err(Failure {
                    kind: crate::schema::FailureKind::Parameters,
                    message: format!("expected 7 parameters, got {}", theta.len()),
                });
            }
        };
        if hr > 145.0 && cs < 0.6 {
            return Err(Failure {
                kind: crate::schema::FailureKind::NonPhysiological,
                message: format!(
                    "toy model: hr {hr:.1} bpm with c_scale {cs:.3} (designed failure region)"
                ),
            });
        }
        let period = 60.0 / hr;
        let (r_tot, c0) = (1.0, 1.5); // mmHg·s/mL, mL/mmHg
        let (r1, r2, c) = (0.05 * r_tot, r2s * r_tot, cs * c0);
        let (v0, e_min) = (10.0, 0.08); // mL, mmHg/mL
        let (p_ven, v_fill) = (5.0, 130.0); // mmHg, mL: LA side of the toy
        let r_mitral = 0.01;
        let ts = 0.3 * period.sqrt(); // systolic duration (Bazett-like)
        let elastance = |t: f64| {
            let ph = t.rem_euclid(period);
            let act = if ph < ts {
                (PI * ph / ts).sin().powi(2)
            } else {
                0.0
            };
            e_min + (ees - e_min) * act
        };
        // State: LV volume and Windkessel pressure; returns (dV/dt, dPc/dt, aortic flow).
        let deriv = |t: f64, v: f64, pc: f64| {
            let plv = elastance(t) * (v - v0);
            let q_ao = (plv - pc).max(0.0) / r1; // aortic valve: forward flow only
            let q_mv = ((p_ven - plv) / r_mitral)
                .max(0.0)
                .min((v_fill - v).max(0.0) * 50.0);
            (q_mv - q_ao, (q_ao - (pc - p_ven) / r2) / c, q_ao)
        };
        let dt = 5e-4;
        let settle = (8.0 * period / dt).ceil() as usize;
        let record_every = (1.0 / (SIGNAL_RATE_HZ as f64 * dt)).round() as usize; // 8
        let total = settle + SIGNAL_SAMPLES * record_every;
        let (mut v, mut pc) = (100.0, 80.0);
        let mut t = 0.0;
        // Pulse-wave delay from the wall law at r0 = 0.2 cm (stiffer → shorter delay).
        let eh_r0 = k1 * (k2 * 0.2).exp() + k3;
        let c_wave = (2.0 / 3.0 * eh_r0 / 1.06).sqrt(); // cm/s
        let delay = ((70.0 / c_wave) / dt).round() as usize;
        let mut p_hist = vec![80.0; delay + 1];
        let mut q_prev = 0.0;
        let mut signals = vec![0.0f32; CHANNELS.len() * SIGNAL_SAMPLES];
        let (mut v_max, mut v_min) = (f64::MIN, f64::MAX);
        let (mut sum_p, mut sum_q, mut n_rec) = (0.0, 0.0, 0usize);
        for step in 0..total {
            let (a1, b1, _) = deriv(t, v, pc);
            let (a2, b2, _) = deriv(t + dt / 2.0, v + dt / 2.0 * a1, pc + dt / 2.0 * b1);
            let (a3, b3, _) = deriv(t + dt / 2.0, v + dt / 2.0 * a2, pc + dt / 2.0 * b2);
            let (a4, b4, _) = deriv(t + dt, v + dt * a3, pc + dt * b3);
            v += dt / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4);
            pc += dt / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4);
            t += dt;
            let (_, _, q) = deriv(t, v, pc);
            let p_root = pc + r1 * q;
            p_hist[step % (delay + 1)] = p_root;
            if step >= settle {
                v_max = v_max.max(v);
                v_min = v_min.min(v);
                sum_p += p_root;
                sum_q += q;
                n_rec += 1;
                let k = step - settle;
                if k.is_multiple_of(record_every) {
                    let i = k / record_every;
                    let dq = (q - q_prev) / dt;
                    let delayed = p_hist[(step + 1) % (delay + 1)];
                    signals[i] = delayed as f32;
                    signals[SIGNAL_SAMPLES + i] = (c * (pc - p_ven)) as f32;
                    signals[2 * SIGNAL_SAMPLES + i] = (-1e-4 * dq) as f32;
                    signals[3 * SIGNAL_SAMPLES + i] = (2e-5 * dq) as f32;
                    signals[4 * SIGNAL_SAMPLES + i] = (-3e-5 * dq) as f32;
                }
            }
            q_prev = q;
        }
        let map = sum_p / n_rec as f64;
        let co = sum_q / n_rec as f64 * 60.0 / 1000.0; // L/min
        let ef = 100.0 * (v_max - v_min) / v_max;
        let cvp = p_ven - 2.0;
        let sim = Simulation {
            signals,
            biomarkers: [
                ees,
                co,
                hr,
                map,
                cvp,
                15.0 + 2.0 / cs,
                p_ven + 3.0,
                80.0 * (map - cvp) / co,
                80.0 * (15.0 + 2.0 / cs - p_ven - 3.0) / co,
                ef,
                ef - 5.0,
                v_max,
                v_min,
            ],
        };
        check_output(&sim)?;
        Ok(sim)
    }
}

/// The simulator behind a preset name: the registry every command that makes data
/// goes through (`dataset generate`, `reproduce`).
pub fn simulator_for(preset: &str) -> anyhow::Result<Box<dyn Simulator>> {
    match preset {
        "toy" => Ok(Box::new(ToyCirculation)),
        "quick" | "fast" | "paper" => Ok(Box::new(
            crate::closedloop::simulator::ClosedLoopSimulator {
                preset: crate::closedloop::preset::Preset::named(preset)?,
            },
        )),
        other => anyhow::bail!("unknown preset '{other}' (use toy, quick, fast or paper)"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::schema::prior::Prior;

    #[test]
    fn toy_records_are_finite_deterministic_and_respond_to_parameters() {
        let p = Prior::paper();
        let s = ToyCirculation;
        let a = s.simulate(&p.sample(1, 0)).unwrap();
        assert_eq!(a, s.simulate(&p.sample(1, 0)).unwrap());
        let mut theta = p.sample(1, 0);
        theta[4] = 4.5; // stronger LV
        let b = s.simulate(&theta).unwrap();
        theta[4] = 0.6;
        let w = s.simulate(&theta).unwrap();
        assert!(b.biomarkers[9] > w.biomarkers[9], "EF must rise with Ees");
        assert!(a.biomarkers.iter().all(|v| v.is_finite()));
    }

    #[test]
    fn designed_failures_are_failures() {
        let s = ToyCirculation;
        let e = s
            .simulate(&[148.0, 2e6, -10.0, 2e5, 2.0, 1.0, 0.55])
            .unwrap_err();
        assert_eq!(e.kind, crate::schema::FailureKind::NonPhysiological);
        assert_eq!(
            s.simulate(&[1.0]).unwrap_err().kind,
            crate::schema::FailureKind::Parameters
        );
    }
}
