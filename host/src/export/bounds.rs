//! The bounds an exported model's posterior draws stay inside (`.ctm` format 4,
//! `Record::Bounds`; the firmware rejects a draw outside them and draws again).
//!
//! - A biomarker that *is* a prior parameter (HR, LV Ees: same key as a prior
//!   dimension of the dataset's manifest) gets the prior's support: the posterior of
//!   a parameter cannot put mass where the prior has none.
//! - Every other biomarker gets the range its values take over the run's training
//!   split, widened on each side by [`MARGIN`] of that range, measured in the
//!   biomarker's standardisation space (ln for a log-standardised one, so a positive
//!   quantity keeps a positive bound): outside it lies nothing the model has seen,
//!   and a draw there (an EF of 120 %, a negative pressure) is the estimator
//!   extrapolating, not the data speaking. The widening never crosses 0 for a
//!   quantity that is never negative over the training split, nor 100 for a
//!   percentage (an ejection fraction).

use crate::npe::ModelMeta;
use crate::npe::data::{Split, load_records};
use crate::schema::prior::Prior;
use anyhow::{Result, bail};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Widening of a training range on each side, as a fraction of the range.
pub const MARGIN: f64 = 0.25;

/// One biomarker's bound and where it came from (for the model card).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BoundEntry {
    /// Biomarker key.
    pub name: String,
    /// Lowest value a draw may take (physical units).
    pub lo: f32,
    /// Highest value a draw may take.
    pub hi: f32,
    /// `prior` (the prior's support) or `training range ± 25 %`.
    pub source: String,
}

/// The bounds of the model `meta` describes, from the dataset's `prior` and the
/// biomarkers of the training records `train` of `dataset`.
pub fn posterior_bounds(
    meta: &ModelMeta,
    prior: &Prior,
    dataset: &Path,
    split: &Split,
) -> Result<Vec<BoundEntry>> {
    let records = load_records(dataset, &split.train, &[])?;
    if records.is_empty() {
        bail!("no training records to take the biomarker ranges from");
    }
    let scaler = &meta.scaler;
    let d = scaler.dim();
    if records.n_biomarkers != d {
        bail!(
            "records hold {} biomarkers, the model {d}",
            records.n_biomarkers
        );
    }
    let mut out = Vec::with_capacity(d);
    for j in 0..d {
        let name = &scaler.names[j];
        if let Some(p) = prior.dims.iter().find(|p| &p.name == name) {
            out.push(BoundEntry {
                name: name.clone(),
                lo: p.low as f32,
                hi: p.high as f32,
                source: "prior".into(),
            });
            continue;
        }
        let g = |v: f64| if scaler.log[j] { v.ln() } else { v };
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for r in 0..records.len() {
            let v = g(records.theta(r)[j]);
            if v.is_finite() {
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
        if !(lo.is_finite() && hi.is_finite()) {
            bail!("biomarker '{name}' has no finite training value");
        }
        // A constant biomarker gets a margin of its magnitude instead of its range.
        let width = if hi > lo { hi - lo } else { lo.abs().max(1.0) };
        let inv = |v: f64| if scaler.log[j] { v.exp() } else { v };
        let (mut blo, mut bhi) = (inv(lo - MARGIN * width), inv(hi + MARGIN * width));
        if inv(lo) >= 0.0 {
            blo = blo.max(0.0);
        }
        if scaler.units[j] == "%" && inv(hi) <= 100.0 {
            bhi = bhi.min(100.0);
        }
        out.push(BoundEntry {
            name: name.clone(),
            lo: blo as f32,
            hi: bhi as f32,
            source: format!("training range ± {:.0} %", MARGIN * 100.0),
        });
    }
    Ok(out)
}
