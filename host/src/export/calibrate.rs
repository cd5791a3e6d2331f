//! Calibration data for the int8 activation scales: windows and standardised
//! biomarkers of training cases, exactly as the float CNN and the flow see them in
//! training.
//!
//! Cases are `n` records of the run's **training** split (never validation or test),
//! chosen by a seeded shuffle and kept in ascending record order; each case gets one
//! window offset drawn uniformly from `0..=max_offset` by a generator derived from
//! (`seed`, record index) — training draws its offsets the same way (uniform), so the
//! activation ranges cover what the model was trained on. The same seed gives the same
//! cases and offsets on every machine.
//!
//! Biomarkers are standardised with the model's scaler; a biomarker constant over the
//! training set gets a standard-normal value per (record, biomarker), as the trainer
//! feeds it (see `npe::train::TrainData`).
//!
//! Windows are made under the model's input contract, with its context scalars. A
//! model trained through the measurement model (`[measurement] model = "sensor"`) is
//! calibrated on sensor windows too, one sensor per case drawn from (`seed`, record),
//! so the activation ranges cover the noise, gains and wander it was trained on.

use crate::npe::Posterior;
use crate::npe::data::{Records, Split, load_records_with};
use crate::npe::measurement::draw_all;
use crate::util::rng::Rng;
use anyhow::{Result, bail};
use cardiotwin_firmware::export::Calibration;
use cardiotwin_shared::{SignalKind, WINDOW_LEN};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Stream label of the case shuffle.
const CASE_STREAM: u64 = 0xCA11;
/// Stream label of the per-case offsets.
const OFFSET_STREAM: u64 = 0xCA12;
/// Stream label of the targets of constant biomarkers.
const CONSTANT_STREAM: u64 = 0xCA13;
/// Stream label of the calibration sensors (measurement-model runs).
const SENSOR_STREAM: u64 = 0xCA14;

/// What the calibration set is made of (for the model card).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CalibrationInfo {
    /// Requested cases.
    pub requested: usize,
    /// Cases used (fewer when the training split is smaller or records were rejected
    /// by a preprocessing check).
    pub cases: usize,
    /// Seed of the case choice and the offsets.
    pub seed: u64,
    /// Subset the cases come from (always `train`).
    pub subset: String,
    /// Dataset record index of each case.
    pub records: Vec<u64>,
    /// Window offset of each case (model-rate samples).
    pub offsets: Vec<u64>,
    /// Chosen records left out by a preprocessing check.
    pub rejected: usize,
}

/// The calibration data and where it came from.
#[derive(Debug, Clone)]
pub struct CalibrationSet {
    /// What `export::quantize` takes.
    pub calibration: Calibration,
    /// Provenance.
    pub info: CalibrationInfo,
}

/// Draws up to `n` calibration cases from the training records of `split` in
/// `dataset` for the model of `post` (see the module docs).
pub fn calibration_set(
    post: &Posterior,
    dataset: &Path,
    split: &Split,
    n: usize,
    seed: u64,
) -> Result<CalibrationSet> {
    let sensor = !post.meta().config.measurement.is_off();
    calibration_set_as(post, dataset, split, n, seed, sensor)
}

/// [`calibration_set`] with the windows through the measurement model (`sensor`,
/// when the model has one) or as simulated.
pub fn calibration_set_as(
    post: &Posterior,
    dataset: &Path,
    split: &Split,
    n: usize,
    seed: u64,
    sensor: bool,
) -> Result<CalibrationSet> {
    if n == 0 {
        bail!("--calibration-n must be at least 1");
    }
    if split.train.is_empty() {
        bail!("the run's split has no training records to calibrate on");
    }
    let mut chosen = split.train.clone();
    Rng::derived(&[seed, CASE_STREAM]).shuffle(&mut chosen);
    chosen.truncate(n);
    chosen.sort_unstable();
    let kinds = model_kinds(post)?;
    // A measurement-model run's sensors rotate the BCG axis: the other axes too.
    let records = load_records_with(dataset, &chosen, &kinds, sensor)?;
    let rows: Vec<usize> = (0..records.len()).collect();
    let mut set = calibration_from_records_as(post, &records, &rows, seed, sensor)?;
    set.info.requested = n;
    Ok(set)
}

/// The signals of the model of `post`, in model order.
pub fn model_kinds(post: &Posterior) -> Result<Vec<SignalKind>> {
    post.meta()
        .signals
        .iter()
        .map(|s| s.signal_kind())
        .collect()
}

/// Calibration cases from `rows` of already preprocessed `records` (which must hold
/// the model's signals, and the BCG's other axes for `sensor`); offsets are drawn as in
/// [`calibration_set`], windows through the model's measurement model (`sensor`) or as
/// simulated.
pub fn calibration_from_records_as(
    post: &Posterior,
    records: &Records,
    rows: &[usize],
    seed: u64,
    sensor: bool,
) -> Result<CalibrationSet> {
    if rows.is_empty() {
        bail!("no usable training records to calibrate on");
    }
    let meta = post.meta();
    let scaler = &meta.scaler;
    let d = scaler.dim();
    if records.n_biomarkers != d {
        bail!(
            "records hold {} biomarkers, the model {d}",
            records.n_biomarkers
        );
    }
    let slots = meta
        .signals
        .iter()
        .map(|s| records.slot(s.signal_kind()?))
        .collect::<Result<Vec<_>>>()?;
    let contract = meta.config.data.contract;
    let kinds = model_kinds(post)?;
    let sensor_seed = (sensor && !meta.config.measurement.is_off())
        .then(|| Rng::derived(&[seed, SENSOR_STREAM]).next_u64());
    let mut windows = Vec::with_capacity(rows.len());
    let mut scalars = Vec::with_capacity(rows.len());
    let mut theta_z = Vec::with_capacity(rows.len());
    let mut offsets = Vec::with_capacity(rows.len());
    let mut z = vec![0.0f64; d];
    for &r in rows {
        let index = records.index[r];
        let offset = Rng::derived(&[seed, OFFSET_STREAM, index]).below(records.max_offset + 1);
        let sensors = sensor_seed.map(|ss| draw_all(&meta.config.measurement, &kinds, ss, index));
        let mut case = Vec::with_capacity(slots.len());
        let mut case_scalars = Vec::new();
        for (j, (s, &slot)) in meta.signals.iter().zip(&slots).enumerate() {
            let mut w = vec![0.0f32; WINDOW_LEN];
            let v = records.window_as(
                slot,
                r,
                offset,
                &contract,
                s.affine.into(),
                s.scalar.map(Into::into),
                sensors.as_ref().map(|d| &d[j]),
                &mut w,
            )?;
            case_scalars.extend(v);
            case.push(w);
        }
        windows.push(case);
        scalars.push(case_scalars);
        scaler.to_z(records.theta(r), &mut z);
        theta_z.push(
            (0..d)
                .map(|j| {
                    if scaler.constant[j] {
                        Rng::derived(&[CONSTANT_STREAM, index, j as u64]).normal() as f32
                    } else {
                        z[j] as f32
                    }
                })
                .collect(),
        );
        offsets.push(offset);
    }
    Ok(CalibrationSet {
        calibration: Calibration {
            windows,
            scalars,
            theta_z,
        },
        info: CalibrationInfo {
            requested: rows.len(),
            cases: rows.len(),
            seed,
            subset: "train".into(),
            records: rows.iter().map(|&r| records.index[r]).collect(),
            offsets,
            rejected: records.rejected.len(),
        },
    })
}
