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
    /// `closed-loop-0d1d N (preset, dx D cm)`. N counts changes of the model's
    /// outputs, so a dataset is never resumed or merged across them: 2 is the
    /// Weissler-timed contraction with Set B's valve resistances
    /// (`host/data/cardiovascular/README.md`), 1 the heart before it. The preset's grid
    /// spacing is named too, because changing it changes the outputs (`fast` went from
    /// 0.7 to 0.6 cm within version 2; datasets made before carry no spacing).
    fn version(&self) -> String {
        format!(
            "closed-loop-0d1d 2 ({}, dx {} cm)",
            self.preset.name, self.preset.dx
        )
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
                message: run.not_periodic_message(),
            });
        }
        Ok(Simulation {
            signals: run.signals,
            biomarkers: run.biomarkers,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn version_names_the_preset_and_its_grid() {
        let v = |name: &str| {
            ClosedLoopSimulator {
                preset: Preset::named(name).unwrap(),
            }
            .version()
        };
        assert_eq!(v("fast"), "closed-loop-0d1d 2 (fast, dx 0.6 cm)");
        assert_eq!(v("quick"), "closed-loop-0d1d 2 (quick, dx 1 cm)");
        assert_eq!(v("paper"), "closed-loop-0d1d 2 (paper, dx 0.1 cm)");
    }
}
