//! The exported model's out-of-distribution guard (`.ctm` format 4,
//! `Record::Guard`): how far an observation's flow context lies from the contexts of
//! the training windows, as a Mahalanobis distance.
//!
//! - **Fitted** on the quantised model's int16 contexts of the calibration cases (the
//!   run's training split), so the device measures exactly what was fitted; for a
//!   measurement-model run the cases both through the measurement model and as
//!   simulated (a noise-free window is the limit of a good sensor, not an outlier:
//!   fitted on sensor windows alone, the guard fired on the clean baseline record).
//! - **Threshold** at the `1 − FALSE_ALARM` quantile of the distances of the
//!   run's **validation** records, one window per record at a seeded offset, as
//!   simulated and (for a measurement-model run) through a seeded sensor: genuine
//!   windows fire on [`FALSE_ALARM`] of them.
//! - The test split is never used here; `cardiotwin quality --model` reports the
//!   false-alarm and detection rates there.

use super::calibrate::{calibration_from_records_as, calibration_set_as};
use crate::npe::Posterior;
use crate::npe::data::{Split, load_records_with};
use anyhow::{Result, bail};
use cardiotwin_firmware::export::{self, Calibration, GuardSpec};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// False-alarm rate of the guard's threshold on the validation windows.
pub const FALSE_ALARM: f32 = 0.01;
/// Ridge on the context covariance, as a fraction of its mean variance.
pub const RIDGE: f64 = 1e-3;
/// Seed of the validation windows' offsets and sensors.
const VAL_SEED: u64 = 0x6A4D;

/// What the card says about the guard.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GuardInfo {
    /// Context values the distance covers.
    pub context: usize,
    /// Training cases it was fitted on.
    pub fit_cases: usize,
    /// Validation windows its threshold was set on.
    pub threshold_cases: usize,
    /// Whether half of those windows (and of the fitting cases) came through the
    /// measurement model, the other half as simulated.
    pub sensor: bool,
    /// Squared-distance threshold.
    pub threshold: f32,
    /// Its false-alarm rate on the validation windows (stated).
    pub false_alarm: f32,
    /// Median squared distance of the validation windows (about the context size
    /// for a well-fitted guard).
    pub median_distance: f32,
}

/// The int16 contexts of `cal`'s cases under the quantised model `ctm`, as numbers.
pub fn contexts(ctm: &[u8], cal: &Calibration) -> Result<Vec<Vec<f32>>> {
    let model = cardiotwin_firmware::load(ctm)
        .map_err(|e| anyhow::anyhow!("the quantised model does not load: {e}"))?;
    let mut scratch = Box::new(cardiotwin_firmware::Scratch::new());
    cal.windows
        .iter()
        .enumerate()
        .map(|(c, case)| {
            let w: Vec<&[f32]> = case.iter().map(|v| v.as_slice()).collect();
            let s = cal.scalars.get(c).map_or(&[][..], |v| v.as_slice());
            model
                .embed_scalars(&w, s, &mut scratch)
                .map_err(|e| anyhow::anyhow!("context of case {c}: {e}"))?;
            Ok(scratch
                .context(&model)
                .iter()
                .map(|&v| f32::from(v))
                .collect())
        })
        .collect()
}

/// Fits the guard of the quantised model `ctm` of `post` (see the module docs).
pub fn fit(
    post: &Posterior,
    ctm: &[u8],
    cal: &Calibration,
    dataset: &Path,
    split: &Split,
    cal_seed: u64,
) -> Result<(GuardSpec, GuardInfo)> {
    let sensor = !post.meta().config.measurement.is_off();
    let mut train = contexts(ctm, cal)?;
    if sensor {
        let clean = calibration_set_as(post, dataset, split, cal.windows.len(), cal_seed, false)?;
        train.extend(contexts(ctm, &clean.calibration)?);
    }
    let g = export::fit_guard(&train, RIDGE).map_err(|e| anyhow::anyhow!("{e}"))?;
    if split.val.is_empty() {
        bail!("the run's split has no validation records to set the guard's threshold on");
    }
    let kinds = super::calibrate::model_kinds(post)?;
    let records = load_records_with(dataset, &split.val, &kinds, sensor)?;
    let rows: Vec<usize> = (0..records.len()).collect();
    let mut held = Vec::new();
    for s in [false, true].into_iter().filter(|s| !*s || sensor) {
        let val = calibration_from_records_as(post, &records, &rows, VAL_SEED, s)?;
        held.extend(contexts(ctm, &val.calibration)?);
    }
    let mut d: Vec<f32> = held.iter().map(|x| export::guard_distance(&g, x)).collect();
    let g = export::with_threshold(g, &d, FALSE_ALARM).map_err(|e| anyhow::anyhow!("{e}"))?;
    d.sort_by(f32::total_cmp);
    let info = GuardInfo {
        context: g.mean.len(),
        fit_cases: train.len(),
        threshold_cases: held.len(),
        sensor,
        threshold: g.threshold,
        false_alarm: g.false_alarm,
        median_distance: d.get(d.len() / 2).copied().unwrap_or(f32::NAN),
    };
    Ok((g, info))
}
