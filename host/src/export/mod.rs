//! Export of a trained model to the wearable: `cardiotwin export-model` (issue 8).
//!
//! A trained burn model (`RUN/<combo>/seed<k>/`) becomes a `.ctm` file that the
//! firmware library loads, on the wearable and on the host alike:
//!
//! 1. [`convert`]: the burn weights ([`crate::npe::ModelWeights`]) plus the model's
//!    preprocessing constants and biomarker de-standardisation → the firmware's f32
//!    description ([`cardiotwin_firmware::export::FloatModel`]). Exact: no rounding.
//! 2. [`calibrate`]: calibration windows and standardised biomarkers drawn from the
//!    run's *training* split (never validation or test) at seeded offsets, for the
//!    int8 activation scales.
//! 3. `cardiotwin_firmware::export::quantize` (the firmware crate's `export` feature)
//!    turns both into the `.ctm` bytes.
//! 4. [`fidelity`]: on the run's held-out test set, the f32 reference posterior
//!    (`export::float_posterior`) against the quantised one (`load` + `Model::posterior`,
//!    the code path of the device), with common random numbers; per-biomarker MACE
//!    and R² of the mode, their differences and the tolerances.
//! 5. [`card`]: the model card JSON written beside the `.ctm`.
//!
//! [`bounds`] gives the bounds the posterior draws stay inside (the prior's support
//! for HR and LV Ees, the widened training range for the others), carried in the
//! `.ctm` (format 4) unless `--no-bounds`; [`guard`] fits the out-of-distribution
//! guard on the quantised model's contexts (unless `--no-guard`).
//!
//! [`pipeline::export_model`] runs them as four calls (open the trained model as f32,
//! calibrate, quantise, measure the fidelity) and writes the card; the command is
//! `crate::commands::export`.
//!
//! With `--context-rank R`, [`lowrank`] first replaces a full-width context map by a
//! rank-R factorisation fitted to the calibration features (steps 3–5 then run on
//! it; the fidelity reference stays the original f32 model).

pub mod bounds;
pub mod calibrate;
pub mod card;
pub mod convert;
pub mod fidelity;
pub mod guard;
pub mod lowrank;
pub mod pipeline;

pub use card::ModelCard;
pub use pipeline::{ExportOptions, export_model};
