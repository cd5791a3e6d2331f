//! The closed loop as a dataset simulator.

use super::model::Theta;
use super::preset::Preset;
use super::run::simulate;
use crate::dataset::simulator::{Failure, Simulation, Simulator};

/// Closed-loop 0D-1D simulation with a preset.
#[derive(Debug, Clone, Copy)]
pub struct ClosedLoopSimulator {
    /// Discretisation and periodicity settings.
    pub preset: Preset,
}

impl Simulator for ClosedLoopSimulator {
    fn version(&self) -> String {
        format!("closed-loop-0d1d 1 ({})", self.preset.name)
    }

    fn simulate(&self, theta: &[f64]) -> Result<Simulation, Failure> {
        let th = Theta::from_slice(theta).map_err(|e| Failure {
            kind: "other".into(),
            message: e.to_string(),
        })?;
        let run = simulate(&th, &self.preset, |_, _| {}).map_err(|e| Failure {
            kind: "numerical".into(),
            message: format!("{e:#}"),
        })?;
        if !run.converged {
            return Err(Failure {
                kind: "numerical".into(),
                message: format!(
                    "not periodic after {} cycles (APW change {:.3} mmHg, LV volume change {:.3} mL, PPG change {:.4} of its range, largest 0D cycle-mean volume change {:.3} mL)",
                    run.cycles,
                    run.last_change[0],
                    run.last_change[1],
                    run.last_change[2],
                    run.slow_change_ml
                ),
            });
        }
        Ok(Simulation {
            signals: run.signals,
            biomarkers: run.biomarkers,
        })
    }
}
