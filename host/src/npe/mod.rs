//! Neural posterior estimation (paper §II.F–G; `docs/design.md` Inference) with
//! burn: a 1D CNN per signal, a masked autoregressive flow over the 13 standardised
//! biomarkers, trained by −log q(θ|x) for each signal combination.
//!
//! - [`config`]: [`NpeConfig`] (`paper`, `device`, TOML) and [`Combo`].
//! - [`contract`]: how each window enters the model (level and amplitude);
//!   [`measurement`]: what a real sensor does to it, applied during training.
//! - [`data`]: split, failure exclusion, shared-crate preprocessing, standardisation.
//! - [`embedding`], [`made`], [`maf`], [`model`]: the network, with plain-data weight
//!   views ([`model::ModelWeights`]) and explicit MADE degrees for export.
//! - [`scheduler`] (ReduceLROnPlateau), [`clip`] (global-norm clipping), [`train`].
//! - [`posterior`]: [`Posterior`] — sampling, densities, mode, MAP refinement.
//! - [`run`]: the run directory and [`run::train_run`] (`cardiotwin train`; the command is
//!   `crate::commands::train`).

pub mod clip;
pub mod config;
pub mod contract;
pub mod data;
pub mod embedding;
pub mod layers;
pub mod made;
pub mod maf;
pub mod measurement;
pub mod model;
pub mod plot;
pub mod posterior;
pub mod run;
pub mod scheduler;
pub mod train;

pub use config::{Combo, NpeConfig};
pub use model::{ModelWeights, NpeModel, ParamCounts};
pub use posterior::{MapOptions, Observations, Posterior, Samples};
pub use train::{ModelMeta, TrainData, TrainOutcome, load_model};
