//! The closed loop as a dataset simulator.

use super::model::{MMHG, Theta, ThetaError};
use super::preset::Preset;
use super::run::NonPhysiological;
use super::run::simulate;
use crate::anatomy::tree::{REFERENCE_PRESSURE_DYN_CM2, TERMINAL_RESISTANCE_MMHG_S_ML};
use crate::circulation::params::CirculationParams;
use crate::schema::FailureKind;
use crate::schema::{Failure, Simulation, Simulator};
use crate::sim::SimError;

/// The kind of a failed closed-loop simulation, from its typed error (the first cause
/// in its chain that is one of the simulator's error types).
pub fn failure_kind(e: &anyhow::Error) -> FailureKind {
    for cause in e.chain() {
        if let Some(s) = cause.downcast_ref::<SimError>() {
            return match s {
                SimError::Junction { .. } => FailureKind::Junction,
                SimError::Boundary { .. } => FailureKind::Boundary,
                SimError::Coupling { .. } => FailureKind::InletCoupling,
                SimError::NonFinite { .. }
                | SimError::NonPositiveArea { .. }
                | SimError::Exploding { .. } => FailureKind::NonFinite,
                SimError::Network(_) => FailureKind::InitialState,
                SimError::Cfl { .. } => FailureKind::Cfl,
                _ => FailureKind::Other,
            };
        }
        if cause
            .downcast_ref::<crate::circulation::CirculationError>()
            .is_some()
        {
            return FailureKind::Circulation;
        }
        if cause.is::<NonPhysiological>() {
            return FailureKind::NonPhysiological;
        }
        if cause.is::<ThetaError>() {
            return FailureKind::Parameters;
        }
    }
    FailureKind::Other
}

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
    /// `simulator/data/cardiovascular/README.md`, "Simulator version 3"), 2 the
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
            kind: FailureKind::Parameters,
            message: e.to_string(),
        })?;
        let run = simulate(&th, &self.preset, |_, _| {}).map_err(|e| Failure {
            kind: failure_kind(&e),
            message: format!("{e:#}"),
        })?;
        if !run.converged {
            return Err(Failure {
                kind: FailureKind::NotPeriodic,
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

    #[test]
    fn failures_are_named_by_their_typed_cause_and_stored_by_class() {
        let wrapped = |e: anyhow::Error| e.context("closed loop").context("simulation 7");
        let cfl = SimError::Cfl {
            vessel: "aorta".into(),
            time: 0.1,
            dt: 1e-4,
            limit: 5e-5,
        };
        let nonphys = NonPhysiological {
            biomarker: "lv_ef",
            value: 120.0,
            unit: "%",
            bounds: "(0, 100] %",
        };
        for (e, kind, status) in [
            (wrapped(cfl.into()), FailureKind::Cfl, 1),
            (wrapped(nonphys.into()), FailureKind::NonPhysiological, 2),
            (
                wrapped(anyhow::anyhow!("something else")),
                FailureKind::Other,
                5,
            ),
        ] {
            assert_eq!(failure_kind(&e), kind, "{e:#}");
            assert_eq!(kind.status_code(), status);
        }
        // Through the dataset interface: impossible or miscounted parameters.
        let sim = ClosedLoopSimulator {
            preset: Preset::named("quick").unwrap(),
        };
        assert_eq!(
            sim.simulate(&[1.0]).unwrap_err().kind,
            FailureKind::Parameters
        );
        let f = sim
            .simulate(&[75.0, 3.25e6, -10.0, 3.25e5, -1.0, 1.0, 1.0])
            .unwrap_err();
        assert_eq!(f.kind, FailureKind::Parameters);
        assert!(
            f.message.contains("lv_ees = -1 must be > 0"),
            "{}",
            f.message
        );
    }
}
