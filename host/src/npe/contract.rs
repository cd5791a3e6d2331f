//! The input contract: how each signal's band-limited window enters the model, and
//! which scalars (a level, an amplitude) go to the flow's context beside the CNN
//! features (`[data.contract]` in the training configuration).
//!
//! The default (`apw_level = "window"`, `amplitude = "window"`) is the contract every
//! model before it used and the only one `.ctm` format 3 carries: the APW keeps its
//! absolute level in the window, the PPG and BCG keep their amplitude. The other
//! choices exist because of two measurements (`docs/notes/input-contract.md`):
//!
//! - with its mean removed, the APW alone reads heart rate at R² 1.00 instead of
//!   −0.53, but loses MAP; `apw_level = "context"` removes the mean from the window
//!   and hands it (mmHg) to the flow's context, so the CNN sees the pulse shape and
//!   the flow still sees the level;
//! - a real PPG or BCG has an unknown gain, so its absolute amplitude carries no
//!   information a device can trust; `amplitude = "normalised"` divides the
//!   (mean-removed) window by its RMS, and `"context"` also hands ln RMS to the
//!   context (useful only where the gain is known).
//!
//! Every operation is the shared crate's ([`cardiotwin_shared::window`]), in the
//! order baseline removal → centring or normalisation ([`Condition`]) → affine
//! scaling, so a device can run it bit for bit: a `.ctm` of format 4 carries each
//! input's [`Conditioning`] ([`InputContract::conditioning`]) and the device's
//! preprocessing applies it.

use anyhow::{Result, bail};
use cardiotwin_shared::window::{apply_affine, remove_baseline};
use cardiotwin_shared::{Affine, Baseline, Condition, Conditioning, SignalConfig, SignalKind};
use serde::{Deserialize, Serialize};

/// Where the APW's level (window mean, mmHg) goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ApwLevel {
    /// Kept in the window (the paper's input; `.ctm` format 3).
    #[default]
    Window,
    /// Removed from the window and handed to the flow's context.
    Context,
}

/// What happens to the PPG's and BCG's amplitude.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Amplitude {
    /// Kept in the window (absolute signal units).
    #[default]
    Window,
    /// The window is divided by its RMS; the amplitude is discarded.
    Normalised,
    /// The window is divided by its RMS and ln RMS goes to the flow's context.
    Context,
}

/// How every signal enters the model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct InputContract {
    /// The APW's level.
    pub apw_level: ApwLevel,
    /// The PPG's and BCG's amplitude.
    pub amplitude: Amplitude,
    /// The BCG's amplitude where it differs from the PPG's (`amplitude`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bcg_amplitude: Option<Amplitude>,
}

impl InputContract {
    /// What happens to the amplitude of `kind` (the PPG or the BCG).
    pub fn amplitude_of(&self, kind: SignalKind) -> Amplitude {
        match kind {
            SignalKind::Bcg => self.bcg_amplitude.unwrap_or(self.amplitude),
            _ => self.amplitude,
        }
    }

    /// The contract of `.ctm` format 3 (windows only, no context scalars).
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }

    /// Scalars `kind` hands to the context (0 or 1).
    pub fn scalars(&self, kind: SignalKind) -> usize {
        match kind {
            SignalKind::Apw => usize::from(self.apw_level == ApwLevel::Context),
            SignalKind::Ppg | SignalKind::Bcg => {
                usize::from(self.amplitude_of(kind) == Amplitude::Context)
            }
        }
    }

    /// Context scalars of a combination's inputs, in input order.
    pub fn total_scalars(&self, kinds: &[SignalKind]) -> usize {
        kinds.iter().map(|k| self.scalars(*k)).sum()
    }

    /// Name of `kind`'s scalar, for reports (`None` if it has none).
    pub fn scalar_name(&self, kind: SignalKind) -> Option<&'static str> {
        (self.scalars(kind) == 1).then_some(match kind {
            SignalKind::Apw => "apw level (mmHg)",
            SignalKind::Ppg => "ln ppg rms",
            SignalKind::Bcg => "ln bcg rms",
        })
    }

    /// The shared crate's condition for `kind` under this contract.
    pub fn condition_of(&self, kind: SignalKind) -> Condition {
        match kind {
            SignalKind::Apw => match self.apw_level {
                ApwLevel::Window => Condition::Keep,
                ApwLevel::Context => Condition::Centre,
            },
            SignalKind::Ppg | SignalKind::Bcg => match self.amplitude_of(kind) {
                Amplitude::Window => Condition::Keep,
                Amplitude::Normalised => Condition::Normalise,
                Amplitude::Context => Condition::NormaliseLn,
            },
        }
    }

    /// `kind`'s conditioning as the device runs it: the condition and the model's
    /// standardisation of its scalar (identity when it hands none).
    pub fn conditioning(&self, kind: SignalKind, scalar_affine: Option<Affine>) -> Conditioning {
        Conditioning {
            condition: self.condition_of(kind),
            scalar: scalar_affine.unwrap_or(Affine::IDENTITY),
        }
    }

    /// Conditions a band-limited window of `kind` in place, before the affine scaling:
    /// the signal's baseline removal, then centring or RMS normalisation. Returns the
    /// scalar for the context (unscaled), or `None` if `kind` hands none.
    pub fn condition(&self, kind: SignalKind, w: &mut [f32]) -> Option<f32> {
        let baseline = SignalConfig::default_for(kind).baseline;
        remove_baseline(w, baseline);
        let c = self.condition_of(kind);
        // The PPG and BCG defaults remove the mean already; normalising assumes a
        // centred window.
        debug_assert!(
            !matches!(c, Condition::Normalise | Condition::NormaliseLn)
                || baseline != Baseline::None
        );
        c.apply(w)
    }

    /// [`Self::condition`] then the affine scaling: the model's window, and the scalar
    /// scaled by `scalar_affine` (which must be given when `kind` hands a scalar).
    pub fn finish(
        &self,
        kind: SignalKind,
        w: &mut [f32],
        affine: Affine,
        scalar_affine: Option<Affine>,
    ) -> Result<Option<f32>> {
        let s = self.condition(kind, w);
        apply_affine(w, affine);
        match (s, scalar_affine) {
            (None, _) => Ok(None),
            (Some(v), Some(a)) => Ok(Some((v - a.shift) * a.scale)),
            (Some(_), None) => bail!(
                "the {} input hands a context scalar but the model holds no scaling for it",
                kind.name()
            ),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cardiotwin_shared::window::mean;

    fn pulse(level: f32, amp: f32) -> Vec<f32> {
        (0..1024)
            .map(|i| level + amp * (i as f32 * 0.061).sin())
            .collect()
    }

    #[test]
    fn the_default_contract_is_baseline_removal_then_affine() {
        let c = InputContract::default();
        let a = Affine {
            shift: 90.0,
            scale: 0.1,
        };
        for kind in SignalKind::ALL {
            let mut got = pulse(90.0, 20.0);
            let mut want = got.clone();
            assert_eq!(c.finish(kind, &mut got, a, None).ok(), Some(None));
            remove_baseline(&mut want, SignalConfig::default_for(kind).baseline);
            apply_affine(&mut want, a);
            assert_eq!(got, want, "{}", kind.name());
            assert_eq!(c.scalars(kind), 0);
        }
    }

    #[test]
    fn apw_level_in_the_context_centres_the_window_and_returns_the_mean() {
        let c = InputContract {
            apw_level: ApwLevel::Context,
            ..Default::default()
        };
        let mut w = pulse(93.0, 20.0);
        let level = c.condition(SignalKind::Apw, &mut w);
        let level = level.unwrap_or(f32::NAN);
        assert!((level - 93.0).abs() < 0.05, "level {level}");
        assert!(mean(&w).abs() < 1e-3);
        assert_eq!(c.total_scalars(&[SignalKind::Ppg, SignalKind::Apw]), 1);
    }

    #[test]
    fn a_normalised_window_does_not_depend_on_the_gain() {
        for amplitude in [Amplitude::Normalised, Amplitude::Context] {
            let c = InputContract {
                amplitude,
                ..Default::default()
            };
            let mut small = pulse(0.0, 0.5);
            let mut large = pulse(0.0, 400.0);
            let s = c.condition(SignalKind::Ppg, &mut small);
            let l = c.condition(SignalKind::Ppg, &mut large);
            for (a, b) in small.iter().zip(&large) {
                assert!((a - b).abs() < 1e-5);
            }
            if amplitude == Amplitude::Context {
                let d = l.unwrap_or(f32::NAN) - s.unwrap_or(f32::NAN);
                assert!((d - 800f32.ln()).abs() < 1e-4, "ln ratio {d}");
            } else {
                assert_eq!((s, l), (None, None));
            }
        }
    }

    #[test]
    fn a_scalar_without_its_scaling_is_an_error() {
        let c = InputContract {
            apw_level: ApwLevel::Context,
            ..Default::default()
        };
        let mut w = pulse(90.0, 10.0);
        let e = c.finish(SignalKind::Apw, &mut w, Affine::IDENTITY, None);
        assert!(e.is_err());
    }
}
