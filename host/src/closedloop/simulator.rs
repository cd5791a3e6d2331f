//! The closed loop as a dataset simulator.

use super::model::{MMHG, Theta, ThetaError};
use super::preset::Preset;
use super::run::NonPhysiological;
use super::run::simulate;
use crate::anatomy::tree::{REFERENCE_PRESSURE_DYN_CM2, TERMINAL_RESISTANCE_MMHG_S_ML};
use crate::circulation::params::CirculationParams;
use crate::dataset::simulator::{Failure, Simulation, Simulator};

/// Closed-loop 0D-1D simulation with a preset.
#[derive(Debug, Clone, Copy)]
pub struct ClosedLoopSimulator {
    /// Discretisation and periodicity settings.
    pub preset: Preset,
}

impl Simulator for ClosedLoopSimulator {
    /// `closed-loop-0d1d N (preset, dx D cm; the model's settings)`. N counts changes
    /// of the model's outputs, so a dataset is never resumed or merged across them: 3
    /// is the physiological circulation (tube-law reference pressure P0, terminal R1 =
    /// Zc, the total terminal resistance calibrated for a baseline MAP of 90 mmHg,
    /// ADAN-86's pulmonary-vein compliance, the LV ejection resistance;
    /// `host/data/cardiovascular/README.md`, "Simulator version 3"), 2 the
    /// Weissler-timed contraction with Set B's valve resistances, 1 the heart before it.
    /// The preset's grid spacing is named too, because changing it changes the outputs.
    /// The settings that version 3 introduced are spelled out, so the manifest records
    /// them.
    fn version(&self) -> String {
        let heart = CirculationParams::baseline();
        format!(
            "closed-loop-0d1d 3 ({}, dx {} cm; P0 {:.1} kPa, terminal R1 = Zc at the prior centre, R_T {:.3} mmHg s/mL, C_pv {:.1} mL/mmHg, R_ej {:.3} mmHg s/mL)",
            self.preset.name,
            self.preset.dx,
            REFERENCE_PRESSURE_DYN_CM2 / 1e4,
            TERMINAL_RESISTANCE_MMHG_S_ML,
            MMHG / heart.pulmonary.e_pu,
            heart.valves.ejection_resistance / MMHG,
        )
    }

    fn simulate(&self, theta: &[f64]) -> Result<Simulation, Failure> {
        let th = Theta::from_slice(theta).map_err(|e| Failure {
            kind: "other".into(),
            message: e.to_string(),
        })?;
        let run = simulate(&th, &self.preset, |_, _| {}).map_err(|e| Failure {
            kind: if e.chain().any(|c| c.is::<NonPhysiological>()) {
                "non_physiological"
            } else if e.chain().any(|c| c.is::<ThetaError>()) {
                "other"
            } else {
                "numerical"
            }
            .into(),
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
        let model = "P0 10.0 kPa, terminal R1 = Zc at the prior centre, R_T 0.710 mmHg s/mL, C_pv 20.5 mL/mmHg, R_ej 0.090 mmHg s/mL";
        assert_eq!(
            v("fast"),
            format!("closed-loop-0d1d 3 (fast, dx 0.6 cm; {model})")
        );
        assert_eq!(
            v("quick"),
            format!("closed-loop-0d1d 3 (quick, dx 1 cm; {model})")
        );
        assert_eq!(
            v("paper"),
            format!("closed-loop-0d1d 3 (paper, dx 0.1 cm; {model})")
        );
    }
}
