//! Dataset → model inputs: split, exclusion of failures, the shared crate's
//! preprocessing, window extraction, standardisation of windows and biomarkers.
//!
//! Windows. `Preprocessor::window(raw, k, out)` resamples to 125 Hz and runs the
//! causal band-limiting biquads from model-rate sample 0 up to `k + 1024`, keeps
//! `[k, k + 1024)`, then removes the baseline over that window and applies the affine
//! scaling. The filtered stream before baseline removal therefore does not depend on
//! `k`: it is computed once per record and channel (with baseline `None` and identity
//! scaling, which are exact no-ops), and the window at any offset is that stream's
//! slice followed by the same `remove_baseline` and `apply_affine` calls. A test checks
//! the result equals `Preprocessor::window` bit for bit.
//!
//! Quality checks (flat line, clipping) are applied as the device would at the first
//! and last offsets; a record failing them is excluded and counted.

use super::config::{DataConfig, LogMode};
use super::contract::InputContract;
use super::measurement::{self, SensorDraw, StreamView};
use crate::dataset::manifest::Manifest;
use crate::dataset::store::read_array;
use crate::util::npy::Dtype;
use crate::util::rng::Rng;
use anyhow::{Context, Result, bail};
use cardiotwin_shared::pipeline::Preprocessor;
use cardiotwin_shared::{Affine, Baseline, SignalConfig, SignalKind, WINDOW_LEN};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// Dataset channel ([`crate::schema::CHANNELS`]) carrying a signal kind: the BCG
/// model input is the head–foot component.
pub fn channel_index(kind: SignalKind) -> usize {
    let name = match kind {
        SignalKind::Apw => "apw",
        SignalKind::Ppg => "ppg",
        SignalKind::Bcg => "bcg_hf",
    };
    crate::schema::CHANNELS
        .iter()
        .position(|c| *c == name)
        .unwrap_or_default()
}

/// Reads the manifest of `dir` or fails naming the directory.
pub fn read_manifest(dir: &Path) -> Result<Manifest> {
    match Manifest::read(dir)? {
        Some(m) => Ok(m),
        None => bail!(
            "{} has no manifest.json: not a cardiotwin dataset",
            dir.display()
        ),
    }
}

/// The held-out records an evaluation uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EvalSplit {
    /// The test split: the records reported as results.
    #[default]
    Test,
    /// The validation split, for choosing training settings without looking at the
    /// test set. Training saw it (early stopping, the rate plateau), so its metrics
    /// are slightly optimistic and are not results.
    Val,
}

impl EvalSplit {
    /// Its name in files and messages.
    pub fn name(self) -> &'static str {
        match self {
            EvalSplit::Test => "test",
            EvalSplit::Val => "val",
        }
    }
}

/// Deterministic train/validation/test split of record indices.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Split {
    /// The split seed.
    pub seed: u64,
    /// Records in the dataset.
    pub n_records: u64,
    /// Training records (usable ones), ascending.
    pub train: Vec<u64>,
    /// Validation records (usable ones), ascending.
    pub val: Vec<u64>,
    /// Test records (usable ones), ascending; never read by training.
    pub test: Vec<u64>,
    /// Failed simulations per subset and failure kind (excluded).
    pub failed: BTreeMap<String, BTreeMap<String, u64>>,
}

impl Split {
    /// The held-out records `which` names, ascending.
    pub fn held_out(&self, which: EvalSplit) -> &[u64] {
        match which {
            EvalSplit::Test => &self.test,
            EvalSplit::Val => &self.val,
        }
    }

    /// Shuffles all record indices with `cfg.split_seed` and cuts test, validation and
    /// training sets (sizes from the fractions, over all records, so the split does not
    /// move when a failure is fixed); then drops failed simulations (status ≠ 0 or
    /// non-finite biomarkers) and counts them.
    pub fn make(dir: &Path, cfg: &DataConfig) -> Result<Split> {
        let m = read_manifest(dir)?;
        let n = m.n;
        let mut order: Vec<u64> = (0..n).collect();
        Rng::derived(&[cfg.split_seed, 0x0005_9117]).shuffle(&mut order);
        let n_test = (cfg.test_fraction * n as f64).round() as usize;
        let n_val = (cfg.val_fraction * n as f64).round() as usize;
        let mut subset = vec![0u8; n as usize]; // 0 train, 1 val, 2 test
        for (pos, &i) in order.iter().enumerate() {
            subset[i as usize] = if pos < n_test {
                2
            } else if pos < n_test + n_val {
                1
            } else {
                0
            };
        }
        let codes: BTreeMap<i32, String> = m
            .status_codes
            .iter()
            .map(|(k, v)| (*v, k.clone()))
            .collect();
        let names = ["train", "val", "test"];
        let mut sets: [Vec<u64>; 3] = [Vec::new(), Vec::new(), Vec::new()];
        let mut failed: BTreeMap<String, BTreeMap<String, u64>> = BTreeMap::new();
        let mut seen = 0u64;
        for s in &m.shards {
            let status = read_array(dir, s, "status")?.to_f64();
            let bio = read_array(dir, s, "biomarkers")?.to_f64();
            let nb = m.biomarkers.len();
            if status.len() as u64 != s.count || bio.len() != status.len() * nb {
                bail!(
                    "shard {}: status/biomarkers arrays do not match its count",
                    s.index
                );
            }
            for (row, &st) in status.iter().enumerate() {
                let idx = s.first + row as u64;
                if idx >= n {
                    bail!("shard {} holds record {idx} beyond n = {n}", s.index);
                }
                seen += 1;
                let which = subset[idx as usize] as usize;
                let kind = if st != 0.0 {
                    Some(
                        codes
                            .get(&(st as i32))
                            .cloned()
                            .unwrap_or_else(|| format!("status {st}")),
                    )
                } else if bio[row * nb..(row + 1) * nb].iter().any(|v| !v.is_finite()) {
                    Some("non_finite_biomarkers".to_string())
                } else {
                    None
                };
                match kind {
                    Some(k) => {
                        *failed
                            .entry(names[which].to_string())
                            .or_default()
                            .entry(k)
                            .or_default() += 1
                    }
                    None => sets[which].push(idx),
                }
            }
        }
        if seen != n {
            bail!(
                "{}: manifest lists {n} records but its shards hold {seen}",
                dir.display()
            );
        }
        let [mut train, mut val, mut test] = sets;
        train.sort_unstable();
        val.sort_unstable();
        test.sort_unstable();
        Ok(Split {
            seed: cfg.split_seed,
            n_records: n,
            train,
            val,
            test,
            failed,
        })
    }

    /// The first `n` training records of one shuffle seeded by `seed` (sorted), so that
    /// smaller limits give subsets of larger ones; validation and test unchanged.
    /// Applying it to a split it already limited leaves that split as it is.
    pub fn with_train_limit(mut self, n: usize, seed: u64) -> Split {
        if self.train.len() > n {
            let mut order = self.train.clone();
            Rng::derived(&[seed, 0x7124_1e55]).shuffle(&mut order);
            order.truncate(n);
            order.sort_unstable();
            self.train = order;
        }
        self
    }

    /// Failed simulations in one subset.
    pub fn failed_in(&self, subset: &str) -> u64 {
        self.failed
            .get(subset)
            .map(|m| m.values().sum())
            .unwrap_or(0)
    }

    /// Writes `split.json`.
    pub fn write(&self, path: &Path) -> Result<()> {
        let text = serde_json::to_string(self)?;
        crate::util::atomic_write_path(path, text.as_bytes())
    }

    /// Reads `split.json`.
    pub fn read(path: &Path) -> Result<Split> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        serde_json::from_str(&text).with_context(|| {
            format!(
                "{} is not a split file (damaged?): delete it only together with the run's models, or use a new run directory",
                path.display()
            )
        })
    }
}

/// Preprocessed records: the filtered 125 Hz stream of each requested signal.
#[derive(Debug, Clone)]
pub struct Records {
    /// Global record index per row.
    pub index: Vec<u64>,
    /// Biomarkers per row, physical units, `[row][13]` flat.
    pub biomarkers: Vec<f64>,
    /// Biomarkers per row.
    pub n_biomarkers: usize,
    /// Signals held, in `streams` order.
    pub kinds: Vec<SignalKind>,
    /// Per kind: `[row][stream_len]` flat, band-limited, before baseline removal.
    pub streams: Vec<Vec<f32>>,
    /// Model-rate samples per stream (`max_offset + 1024`).
    pub stream_len: usize,
    /// Largest window offset.
    pub max_offset: u64,
    /// BCG lateral and dorso-ventral streams `[row][stream_len]`, when loaded for a
    /// measurement model that rotates the BCG sensor's axis.
    pub bcg_axes: Option<(Vec<f32>, Vec<f32>)>,
    /// Records dropped because a preprocessing check failed: `(index, kind, reason)`.
    pub rejected: Vec<(u64, String, String)>,
}

impl Records {
    /// Rows.
    pub fn len(&self) -> usize {
        self.index.len()
    }

    /// No rows.
    pub fn is_empty(&self) -> bool {
        self.index.is_empty()
    }

    /// Position of `kind` in `streams`.
    pub fn slot(&self, kind: SignalKind) -> Result<usize> {
        self.kinds
            .iter()
            .position(|k| *k == kind)
            .with_context(|| format!("signal {} was not loaded", kind.name()))
    }

    /// The window at `offset` of row `row`, exactly as
    /// `Preprocessor::window(raw, offset, out)` with `SignalConfig::default_for(kind)`
    /// and `affine` returns it.
    pub fn window(
        &self,
        slot: usize,
        row: usize,
        offset: u64,
        affine: Affine,
        out: &mut [f32],
    ) -> Result<()> {
        self.window_as(
            slot,
            row,
            offset,
            &InputContract::default(),
            affine,
            None,
            None,
            out,
        )
        .map(|_| ())
    }

    /// The band-limited stream of one row (before baseline removal), with the BCG's
    /// other axes where loaded.
    pub fn view(&self, slot: usize, row: usize) -> StreamView<'_> {
        let range = row * self.stream_len..(row + 1) * self.stream_len;
        let bcg_axes = match (&self.bcg_axes, self.kinds.get(slot)) {
            (Some((lat, dv)), Some(SignalKind::Bcg)) => {
                Some((&lat[range.clone()], &dv[range.clone()]))
            }
            _ => None,
        };
        StreamView {
            main: &self.streams[slot][range],
            bcg_axes,
        }
    }

    /// The model's window at `offset` of row `row` under `contract`, as a sensor
    /// described by `sensor` would give it (`None`: the simulated signal itself);
    /// returns the scaled context scalar, if the contract hands one.
    #[allow(clippy::too_many_arguments)] // the window's full recipe, each part named
    pub fn window_as(
        &self,
        slot: usize,
        row: usize,
        offset: u64,
        contract: &InputContract,
        affine: Affine,
        scalar_affine: Option<Affine>,
        sensor: Option<&SensorDraw>,
        out: &mut [f32],
    ) -> Result<Option<f32>> {
        let kind = self.kinds[slot];
        if offset > self.max_offset || out.len() != WINDOW_LEN {
            bail!(
                "{} window at offset {offset} (max {}) of length {}",
                kind.name(),
                self.max_offset,
                out.len()
            );
        }
        match sensor {
            None => {
                let start = row * self.stream_len + offset as usize;
                out.copy_from_slice(&self.streams[slot][start..start + WINDOW_LEN]);
            }
            Some(d) => measurement::apply(d, kind, &self.view(slot, row), offset, out)?,
        }
        contract.finish(kind, out, affine, scalar_affine)
    }

    /// Biomarkers of one row.
    pub fn theta(&self, row: usize) -> &[f64] {
        &self.biomarkers[row * self.n_biomarkers..(row + 1) * self.n_biomarkers]
    }
}

/// The preprocessing config a model with `affine` runs on the device.
pub fn device_config(kind: SignalKind, affine: Affine) -> SignalConfig {
    SignalConfig {
        affine,
        ..SignalConfig::default_for(kind)
    }
}

/// The band-limited stream of one raw channel with `kind`'s band, no checks (the BCG's
/// lateral and dorso-ventral axes, which are never a model input on their own).
fn filtered_stream(
    raw: &[f32],
    rate: u32,
    kind: SignalKind,
) -> std::result::Result<Vec<f32>, String> {
    // The preprocessor's own loop without its input checks (a lateral axis can be
    // flat in the simulator): resample, then the signal's biquads from sample 0.
    let resampler = cardiotwin_shared::Resampler::new(rate).map_err(|e| format!("{e:?}"))?;
    let max = resampler
        .output_len(raw.len() as u64)
        .checked_sub(WINDOW_LEN as u64)
        .ok_or_else(|| format!("record of {} samples is shorter than one window", raw.len()))?;
    let mut cascade =
        cardiotwin_shared::biquad::Cascade::new(&SignalConfig::default_for(kind).band);
    (0..max + WINDOW_LEN as u64)
        .map(|k| {
            resampler
                .output_at(raw, k)
                .map(|y| cascade.step(y))
                .ok_or_else(|| format!("resampler output {k} needs more raw samples"))
        })
        .collect()
}

/// Filtered stream of one raw channel plus the device's window checks at both ends.
fn preprocess_channel(
    raw: &[f32],
    rate: u32,
    kind: SignalKind,
) -> std::result::Result<Vec<f32>, String> {
    let cfg = SignalConfig::default_for(kind);
    let stream_cfg = SignalConfig {
        baseline: Baseline::None,
        affine: Affine::IDENTITY,
        ..cfg
    };
    let pre = Preprocessor::new(rate, &cfg).map_err(|e| format!("{e:?}"))?;
    let max = pre
        .max_offset(raw.len() as u64, WINDOW_LEN)
        .ok_or_else(|| format!("record of {} samples is shorter than one window", raw.len()))?;
    let mut w = vec![0.0f32; WINDOW_LEN];
    pre.window(raw, 0, &mut w).map_err(|e| format!("{e:?}"))?;
    pre.window(raw, max, &mut w).map_err(|e| format!("{e:?}"))?;
    let stream_pre = Preprocessor::new(rate, &stream_cfg).map_err(|e| format!("{e:?}"))?;
    let mut s = vec![0.0f32; max as usize + WINDOW_LEN];
    stream_pre
        .window(raw, 0, &mut s)
        .map_err(|e| format!("{e:?}"))?;
    Ok(s)
}

/// Loads and preprocesses the records `wanted` (ascending or not) for `kinds`.
/// Records that fail a preprocessing check are left out and listed in `rejected`;
/// records with a failed simulation must not be asked for (use a [`Split`]).
pub fn load_records(dir: &Path, wanted: &[u64], kinds: &[SignalKind]) -> Result<Records> {
    load_records_with(dir, wanted, kinds, false)
}

/// [`load_records`], and with `bcg_axes` (and the BCG among `kinds`) the lateral and
/// dorso-ventral BCG streams too, band-limited like the head–foot one.
pub fn load_records_with(
    dir: &Path,
    wanted: &[u64],
    kinds: &[SignalKind],
    bcg_axes: bool,
) -> Result<Records> {
    let bcg_axes = bcg_axes && kinds.contains(&SignalKind::Bcg);
    let m = read_manifest(dir)?;
    let nb = m.biomarkers.len();
    let nc = m.channels.len();
    let ns = m.signal_samples;
    let rate = m.signal_rate_hz;
    for k in kinds {
        let want = ["apw", "ppg", "bcg_hf"][channel_index(*k)];
        if m.channels.get(channel_index(*k)).map(|c| c.name.as_str()) != Some(want) {
            bail!(
                "{}: channel {} is not '{want}'",
                dir.display(),
                channel_index(*k)
            );
        }
    }
    let axis_index = |name: &str| -> Result<usize> {
        m.channels
            .iter()
            .position(|c| c.name == name)
            .with_context(|| format!("{}: no '{name}' channel for the BCG axes", dir.display()))
    };
    let (lateral, dorso_ventral) = if bcg_axes {
        (axis_index("bcg_lat")?, axis_index("bcg_dv")?)
    } else {
        (0, 0)
    };
    let mut wanted_sorted = wanted.to_vec();
    wanted_sorted.sort_unstable();
    wanted_sorted.dedup();
    let pre = Preprocessor::new(rate, &SignalConfig::default_for(SignalKind::Ppg))
        .map_err(|e| anyhow::anyhow!("preprocessor for {rate} Hz: {e:?}"))?;
    let max_offset = pre.max_offset(ns as u64, WINDOW_LEN).with_context(|| {
        format!("records of {ns} samples at {rate} Hz are shorter than a window")
    })?;
    let stream_len = max_offset as usize + WINDOW_LEN;

    struct Row {
        index: u64,
        theta: Vec<f64>,
        streams: std::result::Result<Vec<Vec<f32>>, (String, String)>,
        axes: Option<(Vec<f32>, Vec<f32>)>,
    }
    let mut rows: Vec<Row> = Vec::with_capacity(wanted_sorted.len());
    for s in &m.shards {
        let lo = wanted_sorted.partition_point(|&i| i < s.first);
        let hi = wanted_sorted.partition_point(|&i| i < s.first + s.count);
        if lo == hi {
            continue;
        }
        let status = read_array(dir, s, "status")?.to_f64();
        let bio = read_array(dir, s, "biomarkers")?.to_f64();
        let sig = read_array(dir, s, "signals")?;
        if sig.dtype != Dtype::F32 || sig.shape != [s.count as usize, nc, ns] {
            bail!(
                "shard {}: signals are {:?} {:?}, expected f32 [{}, {nc}, {ns}]",
                s.index,
                sig.dtype,
                sig.shape,
                s.count
            );
        }
        let idx = &wanted_sorted[lo..hi];
        let mut part: Vec<Row> = idx
            .par_iter()
            .map(|&i| {
                let r = (i - s.first) as usize;
                let theta = bio[r * nb..(r + 1) * nb].to_vec();
                if status[r] != 0.0 {
                    return Row {
                        index: i,
                        theta,
                        streams: Err((
                            "-".into(),
                            format!("simulation failed (status {})", status[r]),
                        )),
                        axes: None,
                    };
                }
                let channel = |c: usize| -> Vec<f32> {
                    let off = ((r * nc) + c) * ns * 4;
                    sig.data[off..off + ns * 4]
                        .chunks_exact(4)
                        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                        .collect()
                };
                let axes = if bcg_axes {
                    let band = |c: usize| filtered_stream(&channel(c), rate, SignalKind::Bcg);
                    match (band(lateral), band(dorso_ventral)) {
                        (Ok(a), Ok(b)) => Some((a, b)),
                        (Err(e), _) | (_, Err(e)) => {
                            return Row {
                                index: i,
                                theta,
                                streams: Err(("bcg".into(), e)),
                                axes: None,
                            };
                        }
                    }
                } else {
                    None
                };
                let mut streams = Vec::with_capacity(kinds.len());
                for &k in kinds {
                    let raw = channel(channel_index(k));
                    match preprocess_channel(&raw, rate, k) {
                        Ok(v) => streams.push(v),
                        Err(e) => {
                            return Row {
                                index: i,
                                theta,
                                streams: Err((k.name().to_string(), e)),
                                axes: None,
                            };
                        }
                    }
                }
                Row {
                    index: i,
                    theta,
                    streams: Ok(streams),
                    axes,
                }
            })
            .collect();
        rows.append(&mut part);
    }
    if rows.len() != wanted_sorted.len() {
        bail!(
            "{}: {} of the requested records are not in any shard",
            dir.display(),
            wanted_sorted.len() - rows.len()
        );
    }
    let mut out = Records {
        index: Vec::new(),
        biomarkers: Vec::new(),
        n_biomarkers: nb,
        kinds: kinds.to_vec(),
        streams: vec![Vec::new(); kinds.len()],
        stream_len,
        max_offset,
        bcg_axes: bcg_axes.then(|| (Vec::new(), Vec::new())),
        rejected: Vec::new(),
    };
    for row in rows {
        match row.streams {
            Ok(streams) => {
                if let (Some((lat, dv)), Some((a, b))) = (out.bcg_axes.as_mut(), row.axes) {
                    if a.len() != stream_len || b.len() != stream_len {
                        bail!("record {}: BCG axis streams of the wrong length", row.index);
                    }
                    lat.extend_from_slice(&a);
                    dv.extend_from_slice(&b);
                }
                out.index.push(row.index);
                out.biomarkers.extend_from_slice(&row.theta);
                for (dst, s) in out.streams.iter_mut().zip(streams) {
                    if s.len() != stream_len {
                        bail!(
                            "record {}: stream of {} samples, expected {stream_len}",
                            row.index,
                            s.len()
                        );
                    }
                    dst.extend_from_slice(&s);
                }
            }
            Err((kind, reason)) => out.rejected.push((row.index, kind, reason)),
        }
    }
    Ok(out)
}

/// Per-channel standardisation `Affine { shift: mean, scale: 1/std }` over the
/// windows at `offset` of `rows` (after baseline removal), accumulated in f64.
pub fn fit_affine(records: &Records, slot: usize, rows: &[usize], offset: u64) -> Result<Affine> {
    Ok(fit_input(records, slot, rows, offset, &InputContract::default())?.0)
}

/// The standardisations of one input under `contract`: of its window samples, and of
/// its context scalar if it hands one, over the clean windows at `offset` of `rows`.
pub fn fit_input(
    records: &Records,
    slot: usize,
    rows: &[usize],
    offset: u64,
    contract: &InputContract,
) -> Result<(Affine, Option<Affine>)> {
    let mut w = vec![0.0f32; WINDOW_LEN];
    let mut samples = Moments::default();
    let mut scalars = Moments::default();
    for &r in rows {
        let s = records.window_as(
            slot,
            r,
            offset,
            contract,
            Affine::IDENTITY,
            Some(Affine::IDENTITY),
            None,
            &mut w,
        )?;
        for &v in &w {
            samples.push(v as f64);
        }
        if let Some(v) = s {
            scalars.push(v as f64);
        }
    }
    let kind = records.kinds[slot];
    let affine = samples
        .standardise()
        .with_context(|| format!("no training windows to standardise {}", kind.name()))?;
    let scalar = (contract.scalars(kind) == 1)
        .then(|| scalars.standardise())
        .flatten();
    Ok((affine, scalar))
}

/// Running sums for a mean and standard deviation, in f64.
#[derive(Default)]
struct Moments {
    s1: f64,
    s2: f64,
    n: f64,
}

impl Moments {
    fn push(&mut self, v: f64) {
        self.s1 += v;
        self.s2 += v * v;
        self.n += 1.0;
    }

    /// `Affine { shift: mean, scale: 1/std }` (scale 1 for a constant), `None` if empty.
    fn standardise(&self) -> Option<Affine> {
        if self.n == 0.0 {
            return None;
        }
        let mean = self.s1 / self.n;
        let var = (self.s2 / self.n - mean * mean).max(0.0);
        let std = var.sqrt();
        let scale = if std > 1e-12 * (1.0 + mean.abs()) {
            1.0 / std
        } else {
            1.0
        };
        Some(Affine {
            shift: mean as f32,
            scale: scale as f32,
        })
    }
}

/// Biomarker standardisation: optional log, then z-score. Constants saved with the
/// model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BiomarkerScaler {
    /// Keys (e.g. `co`).
    pub names: Vec<String>,
    /// Units at the boundary.
    pub units: Vec<String>,
    /// Log-transformed before z-scoring.
    pub log: Vec<bool>,
    /// Mean of the (log-)values over the training set.
    pub mean: Vec<f64>,
    /// Standard deviation (`1e-6·(1 + |mean|)` for a constant column).
    pub std: Vec<f64>,
    /// Constant over the training set.
    pub constant: Vec<bool>,
}

/// Relative standard deviation given to a biomarker that is constant in training.
pub const CONSTANT_STD: f64 = 1e-6;

fn skewness(v: &[f64]) -> f64 {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let m2 = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n;
    let m3 = v.iter().map(|x| (x - m).powi(3)).sum::<f64>() / n;
    if m2 <= 0.0 { 0.0 } else { m3 / m2.powf(1.5) }
}

#[allow(clippy::needless_range_loop)] // parallel arrays indexed by biomarker
impl BiomarkerScaler {
    /// Fits on the rows of `theta` (`[row][names.len()]` flat).
    pub fn fit(
        theta: &[f64],
        names: &[String],
        units: &[String],
        cfg: &DataConfig,
    ) -> Result<Self> {
        let d = names.len();
        if d == 0 || theta.is_empty() || !theta.len().is_multiple_of(d) {
            bail!("biomarker scaler: no training rows");
        }
        let n = theta.len() / d;
        for key in &cfg.log_list {
            if cfg.log_mode == LogMode::List && !names.contains(key) {
                bail!("data.log_list names unknown biomarker '{key}'");
            }
        }
        let mut s = BiomarkerScaler {
            names: names.to_vec(),
            units: units.to_vec(),
            log: vec![false; d],
            mean: vec![0.0; d],
            std: vec![1.0; d],
            constant: vec![false; d],
        };
        for j in 0..d {
            let col: Vec<f64> = (0..n).map(|r| theta[r * d + j]).collect();
            let positive = col.iter().all(|&v| v > 0.0);
            let use_log = match cfg.log_mode {
                LogMode::None => false,
                LogMode::List => cfg.log_list.contains(&names[j]),
                LogMode::Auto => {
                    positive && {
                        let raw = skewness(&col);
                        let logged: Vec<f64> = col.iter().map(|v| v.ln()).collect();
                        raw > 0.5 && skewness(&logged).abs() < raw.abs()
                    }
                }
            };
            if use_log && !positive {
                bail!(
                    "biomarker '{}' has non-positive values and cannot be log-transformed",
                    names[j]
                );
            }
            let vals: Vec<f64> = if use_log {
                col.iter().map(|v| v.ln()).collect()
            } else {
                col
            };
            let mean = vals.iter().sum::<f64>() / n as f64;
            let var = vals.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n as f64;
            let std = var.sqrt();
            s.log[j] = use_log;
            s.mean[j] = mean;
            if std > 1e-9 * (1.0 + mean.abs()) {
                s.std[j] = std;
            } else {
                // A constant column is modelled as N(mean, (1e-6·(1 + |mean|))²): the
                // trainer feeds standard-normal targets for it (see `TrainData`), so the
                // flow learns N(0, 1) there instead of collapsing onto a point mass
                // (which, with a bounded log-scale, makes the loss explode).
                s.constant[j] = true;
                s.std[j] = CONSTANT_STD * (1.0 + mean.abs());
            }
        }
        Ok(s)
    }

    /// Variables.
    pub fn dim(&self) -> usize {
        self.names.len()
    }

    /// Physical → standardised.
    pub fn to_z(&self, phys: &[f64], out: &mut [f64]) {
        for j in 0..self.dim() {
            let v = if self.log[j] { phys[j].ln() } else { phys[j] };
            out[j] = (v - self.mean[j]) / self.std[j];
        }
    }

    /// Standardised → physical.
    pub fn from_z(&self, z: &[f64], out: &mut [f64]) {
        for j in 0..self.dim() {
            let v = z[j] * self.std[j] + self.mean[j];
            out[j] = if self.log[j] { v.exp() } else { v };
        }
    }

    /// `log|det ∂z/∂θ|` at physical θ: add it to a density over z to get the density
    /// over physical units.
    pub fn log_jacobian(&self, phys: &[f64]) -> f64 {
        let mut s = 0.0;
        for j in 0..self.dim() {
            s -= self.std[j].ln();
            if self.log[j] {
                s -= phys[j].ln();
            }
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_signal_kind_reads_its_own_dataset_channel() {
        for kind in SignalKind::ALL {
            let channel = crate::schema::CHANNELS[channel_index(kind)];
            assert!(
                channel.starts_with(kind.name()),
                "{} reads {channel}",
                kind.name()
            );
        }
    }

    #[test]
    fn scaler_round_trips_and_logs_skewed_columns() {
        let mut rng = Rng::new(3);
        let n = 2000;
        let mut theta = Vec::new();
        for _ in 0..n {
            theta.push(rng.normal() * 2.0 + 5.0);
            theta.push((rng.normal() * 0.8).exp() * 100.0);
            theta.push(3.0);
        }
        let names: Vec<String> = ["a", "b", "c"].iter().map(|s| s.to_string()).collect();
        let s = BiomarkerScaler::fit(&theta, &names, &names, &DataConfig::default()).expect("fit");
        assert_eq!(s.log, vec![false, true, false]);
        assert_eq!(s.constant, vec![false, false, true]);
        let mut z = [0.0; 3];
        let mut back = [0.0; 3];
        s.to_z(&theta[3..6], &mut z);
        s.from_z(&z, &mut back);
        for j in 0..3 {
            assert!((back[j] - theta[3 + j]).abs() < 1e-9 * theta[3 + j].abs().max(1.0));
        }
    }
}
