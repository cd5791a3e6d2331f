//! Training one (combination, seed) model: NPE loss −log q(θ|x), Adam (PyTorch ε),
//! global-norm clipping, ReduceLROnPlateau on the validation loss, early stopping with
//! best-state restore, a random window offset per record and epoch (fixed offset for
//! validation), resumable checkpoints, CSV log and loss-curve PNG.
//!
//! Reproducibility: weights are initialised from the seed, and each epoch's shuffle
//! and offsets come from a generator derived from (seed, epoch), so a resumed run
//! draws exactly what an uninterrupted one would.

use super::clip::clip_global_norm;
use super::config::{Combo, NpeConfig};
use super::contract::InputContract;
use super::data::{BiomarkerScaler, Records, Split, fit_input, load_records_with};
use super::measurement::{self, MeasurementConfig};
use super::model::{NpeModel, ParamCounts};
use super::scheduler::ReduceLrOnPlateau;
use crate::util::rng::{Rng, derive_seed};
use anyhow::{Context, Result, bail};
use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use cardiotwin_shared::{Affine, SignalKind, WINDOW_LEN};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Format tag of `model.json`.
pub const MODEL_FORMAT: &str = "cardiotwin-npe";
/// Version of `model.json`.
pub const MODEL_FORMAT_VERSION: u32 = 1;

const OFFSET_STREAM: u64 = 0x0FF5;
const CONSTANT_STREAM: u64 = 0xC057;
/// Sensor seed of the validation windows: one fixed sensor per record.
const VALIDATION_SENSORS: u64 = 0x7A11_D5E5;

/// The compute device: burn's default (a GPU backend if one was compiled in,
/// otherwise the pure-Rust `flex` CPU backend).
pub fn default_device() -> Device {
    Device::default()
}

/// A window standardisation, as the shared crate's `Affine` (serialisable mirror).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AffineConst {
    /// Subtracted first.
    pub shift: f32,
    /// Multiplied after.
    pub scale: f32,
}

impl From<Affine> for AffineConst {
    fn from(a: Affine) -> Self {
        Self {
            shift: a.shift,
            scale: a.scale,
        }
    }
}

impl From<AffineConst> for Affine {
    fn from(a: AffineConst) -> Self {
        Affine {
            shift: a.shift,
            scale: a.scale,
        }
    }
}

/// One model input: the signal and the affine its windows get on the device
/// (`SignalConfig { affine, ..SignalConfig::default_for(kind) }`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SignalInput {
    /// `apw`, `ppg` or `bcg`.
    pub kind: String,
    /// Standardisation (mean/std over training windows).
    pub affine: AffineConst,
    /// Standardisation of the input's context scalar, if the contract hands one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scalar: Option<AffineConst>,
}

impl SignalInput {
    /// The signal kind.
    pub fn signal_kind(&self) -> Result<SignalKind> {
        SignalKind::from_name(&self.kind).with_context(|| format!("unknown signal '{}'", self.kind))
    }
}

/// Where the training data came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetRef {
    /// Path as given.
    pub path: String,
    /// Simulator id.
    pub simulator: String,
    /// Preset.
    pub preset: String,
    /// Prior seed.
    pub seed: u64,
    /// Records.
    pub n: u64,
    /// Code version that wrote it.
    pub code_version: String,
}

/// Everything besides the weights needed to use a trained model (`model.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelMeta {
    /// [`MODEL_FORMAT`].
    pub format: String,
    /// [`MODEL_FORMAT_VERSION`].
    pub format_version: u32,
    /// Signal combination.
    pub combo: Combo,
    /// Training seed.
    pub seed: u64,
    /// Full configuration.
    pub config: NpeConfig,
    /// Inputs in model order.
    pub signals: Vec<SignalInput>,
    /// Biomarker standardisation.
    pub scaler: BiomarkerScaler,
    /// Window offset used for validation (and meant for test).
    pub eval_offset: u64,
    /// Largest offset the training records allow.
    pub max_offset: u64,
    /// Window length (1024).
    pub window_len: usize,
    /// Model rate (125 Hz).
    pub model_rate_hz: u32,
    /// Source dataset.
    pub dataset: DatasetRef,
    /// Parameter counts.
    pub params: ParamCounts,
}

impl ModelMeta {
    /// Context scalars the model takes (inputs whose contract hands one).
    pub fn n_scalars(&self) -> usize {
        self.signals.iter().filter(|s| s.scalar.is_some()).count()
    }
}

/// Everything the models of one run share: preprocessed train/validation records,
/// standardisation constants fitted on the training rows.
pub struct TrainData {
    /// Train + validation records for all requested signals.
    pub records: Records,
    /// Rows of `records` in the training set.
    pub train_rows: Vec<usize>,
    /// Rows of `records` in the validation set.
    pub val_rows: Vec<usize>,
    /// Fitted on the training rows.
    pub scaler: BiomarkerScaler,
    /// Standardised biomarkers per row `[row][D]`.
    pub theta_z: Vec<f32>,
    /// Per signal kind held (same order as `records.kinds`).
    pub affines: Vec<Affine>,
    /// Per signal kind held: the context scalar's standardisation, if any.
    pub scalar_affines: Vec<Option<Affine>>,
    /// How windows enter the model.
    pub contract: InputContract,
    /// What a sensor does to the windows (`off`: nothing).
    pub measurement: MeasurementConfig,
    /// Validation offset.
    pub eval_offset: u64,
    /// Source dataset.
    pub dataset: DatasetRef,
}

impl TrainData {
    /// Loads the training and validation records of `split` (never the test set),
    /// preprocesses `kinds`, and fits the standardisations on the training rows.
    pub fn prepare(
        dir: &Path,
        split: &Split,
        kinds: &[SignalKind],
        cfg: &NpeConfig,
    ) -> Result<Self> {
        let m = super::data::read_manifest(dir)?;
        let mut wanted = split.train.clone();
        wanted.extend_from_slice(&split.val);
        let rotate = !cfg.measurement.is_off() && cfg.measurement.ranges.bcg_rotation_deg > 0.0;
        let records = load_records_with(dir, &wanted, kinds, rotate)?;
        let is_train: std::collections::HashSet<u64> = split.train.iter().copied().collect();
        let mut train_rows = Vec::new();
        let mut val_rows = Vec::new();
        for (row, idx) in records.index.iter().enumerate() {
            if is_train.contains(idx) {
                train_rows.push(row);
            } else {
                val_rows.push(row);
            }
        }
        if train_rows.is_empty() || val_rows.is_empty() {
            bail!(
                "{}: {} training and {} validation records usable; need at least one of each",
                dir.display(),
                train_rows.len(),
                val_rows.len()
            );
        }
        let eval_offset = match cfg.data.eval_offset {
            Some(o) if o > records.max_offset => bail!(
                "data.eval_offset {o} exceeds the largest offset {} of these records",
                records.max_offset
            ),
            Some(o) => o,
            None => records.max_offset,
        };
        let names: Vec<String> = m.biomarkers.iter().map(|c| c.name.clone()).collect();
        let units: Vec<String> = m.biomarkers.iter().map(|c| c.unit.clone()).collect();
        let d = names.len();
        let train_theta: Vec<f64> = train_rows
            .iter()
            .flat_map(|&r| records.theta(r).iter().copied())
            .collect();
        let scaler = BiomarkerScaler::fit(&train_theta, &names, &units, &cfg.data)?;
        let mut theta_z = vec![0.0f32; records.len() * d];
        let mut z = vec![0.0f64; d];
        for r in 0..records.len() {
            scaler.to_z(records.theta(r), &mut z);
            for j in 0..d {
                theta_z[r * d + j] = if scaler.constant[j] {
                    // Fixed per record: a standard-normal target the signals cannot
                    // predict, so the flow learns N(0, 1) for a constant biomarker.
                    Rng::derived(&[CONSTANT_STREAM, records.index[r], j as u64]).normal() as f32
                } else {
                    z[j] as f32
                };
            }
        }
        let contract = cfg.data.contract;
        let (affines, scalar_affines): (Vec<Affine>, Vec<Option<Affine>>) = (0..kinds.len())
            .map(|slot| fit_input(&records, slot, &train_rows, eval_offset, &contract))
            .collect::<Result<Vec<_>>>()?
            .into_iter()
            .unzip();
        Ok(Self {
            records,
            train_rows,
            val_rows,
            scaler,
            theta_z,
            affines,
            scalar_affines,
            contract,
            measurement: cfg.measurement.clone(),
            eval_offset,
            dataset: DatasetRef {
                path: dir.display().to_string(),
                simulator: m.simulator.clone(),
                preset: m.preset.clone(),
                seed: m.seed,
                n: m.n,
                code_version: m.code_version.clone(),
            },
        })
    }

    /// Model inputs of `combo`.
    pub fn inputs(&self, combo: &Combo) -> Result<Vec<SignalInput>> {
        combo
            .signals()
            .iter()
            .map(|&k| {
                let slot = self.records.slot(k)?;
                Ok(SignalInput {
                    kind: k.name().to_string(),
                    affine: self.affines[slot].into(),
                    scalar: self.scalar_affines[slot].map(Into::into),
                })
            })
            .collect()
    }

    /// One batch: a `[b, 1, 1024]` tensor per combo signal, the context scalars
    /// `[b, S]` if the contract hands any, and `θ_z` `[b, D]`. With the measurement
    /// model on and a `sensor_seed`, every window is what a sensor drawn from
    /// (`sensor_seed`, record) gives; without a seed, the clean simulated windows.
    pub fn batch(
        &self,
        combo: &Combo,
        rows: &[usize],
        offsets: &[u64],
        sensor_seed: Option<u64>,
        device: &Device,
    ) -> Result<(Vec<Tensor<3>>, Option<Tensor<2>>, Tensor<2>)> {
        let b = rows.len();
        let d = self.scaler.dim();
        let kinds = combo.signals();
        let slots = kinds
            .iter()
            .map(|&k| self.records.slot(k))
            .collect::<Result<Vec<_>>>()?;
        let n_scalars = self.contract.total_scalars(kinds);
        let mut bufs = vec![vec![0.0f32; b * WINDOW_LEN]; kinds.len()];
        let mut scalars = Vec::with_capacity(b * n_scalars);
        for (i, (&r, &o)) in rows.iter().zip(offsets).enumerate() {
            let sensors = match sensor_seed {
                Some(seed) if !self.measurement.is_off() => Some(measurement::draw_all(
                    &self.measurement,
                    kinds,
                    seed,
                    self.records.index[r],
                )),
                _ => None,
            };
            for (j, &slot) in slots.iter().enumerate() {
                let s = self.records.window_as(
                    slot,
                    r,
                    o,
                    &self.contract,
                    self.affines[slot],
                    self.scalar_affines[slot],
                    sensors.as_ref().map(|v| &v[j]),
                    &mut bufs[j][i * WINDOW_LEN..(i + 1) * WINDOW_LEN],
                )?;
                scalars.extend(s);
            }
        }
        let signals = bufs
            .into_iter()
            .map(|buf| Tensor::from_data(TensorData::new(buf, [b, 1, WINDOW_LEN]), device))
            .collect();
        let scalars = (n_scalars > 0)
            .then(|| Tensor::from_data(TensorData::new(scalars, [b, n_scalars]), device));
        let mut th = Vec::with_capacity(b * d);
        for &r in rows {
            th.extend_from_slice(&self.theta_z[r * d..(r + 1) * d]);
        }
        Ok((
            signals,
            scalars,
            Tensor::from_data(TensorData::new(th, [b, d]), device),
        ))
    }
}

/// One epoch of the training log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochLog {
    /// 1-based epoch.
    pub epoch: usize,
    /// Mean training loss (−log q in standardised units).
    pub train_loss: f64,
    /// Validation loss.
    pub val_loss: f64,
    /// Learning rate used in this epoch.
    pub lr: f64,
    /// Mean global gradient norm before clipping.
    pub grad_norm: f64,
    /// Wall seconds of the epoch (training + validation).
    pub seconds: f64,
}

/// Checkpoint state (`checkpoint/state.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
struct TrainState {
    combo: Combo,
    seed: u64,
    config: NpeConfig,
    history: Vec<EpochLog>,
    scheduler: ReduceLrOnPlateau,
    best_val: f64,
    best_epoch: usize,
    bad_epochs: usize,
    finished: bool,
}

/// Result of training one model (`metrics.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainOutcome {
    /// Combination.
    pub combo: Combo,
    /// Seed.
    pub seed: u64,
    /// Best validation loss (the restored state's).
    pub best_val_loss: f64,
    /// Epoch of the best validation loss.
    pub best_epoch: usize,
    /// Epochs run.
    pub epochs: usize,
    /// Stopped by early stopping (not by the epoch limit).
    pub early_stopped: bool,
    /// Training loss of the best epoch.
    pub train_loss_at_best: f64,
    /// Mean wall seconds per epoch.
    pub seconds_per_epoch: f64,
    /// Total wall seconds of all sessions.
    pub seconds_total: f64,
    /// Training / validation records.
    pub n_train: usize,
    /// Validation records.
    pub n_val: usize,
    /// Learning-rate reductions.
    pub lr_reductions: usize,
    /// Final learning rate.
    pub final_lr: f64,
    /// Parameter counts.
    pub params: ParamCounts,
}

/// Options beyond the configuration.
#[derive(Debug, Clone)]
pub struct TrainOptions {
    /// Overrides `train.max_epochs`.
    pub max_epochs: Option<usize>,
    /// Show a progress bar (hidden anyway when stderr is not a terminal).
    pub progress: bool,
    /// Stop after this many epochs in this session (tests of resumption).
    pub stop_after: Option<usize>,
    /// Draw the progress bar in this group (several models training at once).
    pub bars: Option<indicatif::MultiProgress>,
}

impl Default for TrainOptions {
    fn default() -> Self {
        Self {
            max_epochs: None,
            progress: true,
            stop_after: None,
            bars: None,
        }
    }
}

/// Files of a model directory.
pub mod files {
    /// Best weights (burnpack).
    pub const WEIGHTS: &str = "model.bpk";
    /// [`super::ModelMeta`].
    pub const META: &str = "model.json";
    /// [`super::TrainOutcome`].
    pub const METRICS: &str = "metrics.json";
    /// Resolved configuration.
    pub const CONFIG: &str = "config.toml";
    /// Per-epoch log.
    pub const LOG: &str = "train_log.csv";
    /// Loss curve.
    pub const PLOT: &str = "loss.png";
    /// Checkpoint directory.
    pub const CHECKPOINT: &str = "checkpoint";
}

/// [`crate::util::read_json`]'s reader with the advice a damaged run file needs.
fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| {
        format!(
            "{} is not valid JSON (left by a run of an older version or damaged by hand): delete it to redo that step, or use a new run directory",
            path.display()
        )
    })
}

fn record_err(what: &Path) -> impl FnOnce(burn::store::RecordError) -> anyhow::Error + '_ {
    move |e| anyhow::anyhow!("{}: {e}", what.display())
}

fn write_log_csv(path: &Path, history: &[EpochLog]) -> Result<()> {
    let mut s = String::from("epoch,train_loss,val_loss,lr,grad_norm,seconds\n");
    for h in history {
        s.push_str(&format!(
            "{},{:.6},{:.6},{:.3e},{:.4},{:.3}\n",
            h.epoch, h.train_loss, h.val_loss, h.lr, h.grad_norm, h.seconds
        ));
    }
    std::fs::write(path, s).with_context(|| format!("cannot write {}", path.display()))
}

/// Mean validation loss of `model` (non-autodiff) on `rows` at the fixed offset.
pub fn evaluate_loss(
    model: &NpeModel,
    data: &TrainData,
    combo: &Combo,
    rows: &[usize],
    batch: usize,
    device: &Device,
) -> Result<f64> {
    let mut total = 0.0f64;
    for chunk in rows.chunks(batch.max(1)) {
        let offsets = vec![data.eval_offset; chunk.len()];
        // One fixed sensor per validation record, so epochs compare like with like.
        let (x, s, th) = data.batch(combo, chunk, &offsets, Some(VALIDATION_SENSORS), device)?;
        let lp: f32 = model.log_prob(x, s, th).sum().into_scalar();
        total -= lp as f64;
    }
    Ok(total / rows.len().max(1) as f64)
}

struct Checkpoint {
    dir: PathBuf,
}

impl Checkpoint {
    fn live(&self) -> PathBuf {
        self.dir.join(files::CHECKPOINT)
    }
    fn tmp(&self) -> PathBuf {
        self.dir.join("checkpoint.tmp")
    }
    fn old(&self) -> PathBuf {
        self.dir.join("checkpoint.old")
    }

    /// The newest complete checkpoint directory, if any.
    fn find(&self) -> Option<PathBuf> {
        [self.live(), self.old()]
            .into_iter()
            .find(|d| d.join("state.json").is_file())
    }

    fn save(
        &self,
        state: &TrainState,
        model: &NpeModel,
        best: &NpeModel,
        optim: &ModuleOptimizer,
    ) -> Result<()> {
        let tmp = self.tmp();
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp)
                .with_context(|| format!("cannot clear {}", tmp.display()))?;
        }
        std::fs::create_dir_all(&tmp)
            .with_context(|| format!("cannot create {}", tmp.display()))?;
        let p = tmp.join("model.bpk");
        model.clone().save_file(&p).map_err(record_err(&p))?;
        let p = tmp.join("best.bpk");
        best.clone().save_file(&p).map_err(record_err(&p))?;
        let p = tmp.join("optim.bpk");
        optim.save(&p).map_err(record_err(&p))?;
        crate::util::write_json(&tmp.join("state.json"), state)?;
        let (live, old) = (self.live(), self.old());
        if old.exists() {
            std::fs::remove_dir_all(&old)
                .with_context(|| format!("cannot remove {}", old.display()))?;
        }
        if live.exists() {
            std::fs::rename(&live, &old)
                .with_context(|| format!("cannot move {}", live.display()))?;
        }
        std::fs::rename(&tmp, &live).with_context(|| format!("cannot move {}", tmp.display()))?;
        if old.exists() {
            std::fs::remove_dir_all(&old)
                .with_context(|| format!("cannot remove {}", old.display()))?;
        }
        Ok(())
    }
}

/// Loads a model directory's best weights onto `device` (needs `model.json`).
pub fn load_model(dir: &Path, device: &Device) -> Result<(NpeModel, ModelMeta)> {
    let meta: ModelMeta = read_json(&dir.join(files::META))?;
    if meta.format != MODEL_FORMAT || meta.format_version != MODEL_FORMAT_VERSION {
        bail!(
            "{}: format {} v{} is not {MODEL_FORMAT} v{MODEL_FORMAT_VERSION}",
            dir.display(),
            meta.format,
            meta.format_version
        );
    }
    let model = NpeModel::init(
        &meta.config,
        meta.signals.len(),
        meta.n_scalars(),
        meta.scaler.dim(),
        meta.seed,
        device,
    )?;
    let p = dir.join(files::WEIGHTS);
    let model = model.try_load_file(&p).map_err(record_err(&p))?;
    Ok((model, meta))
}

/// Trains (or resumes, or skips if finished) the model of `combo` and `seed` in `dir`.
pub fn train_model(
    data: &TrainData,
    combo: &Combo,
    cfg: &NpeConfig,
    seed: u64,
    dir: &Path,
    opts: &TrainOptions,
) -> Result<TrainOutcome> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let mut cfg = cfg.clone();
    if let Some(e) = opts.max_epochs {
        cfg.train.max_epochs = e;
    }
    cfg.validate()?;
    // A model (finished or checkpointed) is only reused or resumed under the
    // configuration it was started with: another epoch cap or jitter floor is another
    // model, not a continuation.
    let config_path = dir.join(files::CONFIG);
    let config = cfg.to_toml()?;
    if config_path.is_file() {
        let before = std::fs::read_to_string(&config_path)
            .with_context(|| format!("cannot read {}", config_path.display()))?;
        if before != config {
            bail!(
                "{} was trained with another configuration than this run asks for ({}); use a new run directory",
                dir.display(),
                config_path.display()
            );
        }
    }
    let metrics_path = dir.join(files::METRICS);
    if metrics_path.is_file() && dir.join(files::WEIGHTS).is_file() {
        let done: TrainOutcome = read_json(&metrics_path)?;
        if done.combo == *combo && done.seed == seed {
            return Ok(done);
        }
    }
    std::fs::write(&config_path, config)
        .with_context(|| format!("cannot write {}", config_path.display()))?;
    let device = default_device().autodiff();
    let plain = default_device();
    let d = data.scaler.dim();
    let t = &cfg.train;
    if cfg.data.contract != data.contract || cfg.measurement != data.measurement {
        bail!(
            "{combo} seed {seed}: the training data were prepared under another input contract or measurement model than this configuration's"
        );
    }
    let n_scalars = data.contract.total_scalars(combo.signals());
    let fresh = NpeModel::init(&cfg, combo.signals().len(), n_scalars, d, seed, &device)?;
    let params = fresh.param_counts();
    let adam = AdamConfig::new()
        .with_beta_1(t.beta1 as f32)
        .with_beta_2(t.beta2 as f32)
        .with_epsilon(t.eps as f32);
    let ckpt = Checkpoint {
        dir: dir.to_path_buf(),
    };

    let (mut model, mut best, mut optim, mut state) = match ckpt.find() {
        Some(cd) => {
            let st: TrainState = read_json(&cd.join("state.json"))?;
            if st.combo != *combo
                || st.seed != seed
                || st.config.flow != cfg.flow
                || st.config.embedding != cfg.embedding
            {
                bail!(
                    "{}: checkpoint is for {} seed {} with another architecture; remove it to start over",
                    dir.display(),
                    st.combo,
                    st.seed
                );
            }
            let p = cd.join("model.bpk");
            let m = NpeModel::init(&cfg, combo.signals().len(), n_scalars, d, seed, &device)?
                .try_load_file(&p)
                .map_err(record_err(&p))?;
            let p = cd.join("best.bpk");
            let b = NpeModel::init(&cfg, combo.signals().len(), n_scalars, d, seed, &plain)?
                .try_load_file(&p)
                .map_err(record_err(&p))?;
            let p = cd.join("optim.bpk");
            let o = adam.init().load(&p).map_err(record_err(&p))?;
            (m, b, o, st)
        }
        None => {
            let best = fresh.valid();
            let st = TrainState {
                combo: combo.clone(),
                seed,
                config: cfg.clone(),
                history: Vec::new(),
                scheduler: ReduceLrOnPlateau::new(t.plateau.clone(), t.lr),
                best_val: f64::INFINITY,
                best_epoch: 0,
                bad_epochs: 0,
                finished: false,
            };
            (fresh, best, adam.init(), st)
        }
    };

    let n_train = data.train_rows.len();
    let bar = if opts.progress {
        let bar = indicatif::ProgressBar::new(t.max_epochs as u64);
        match &opts.bars {
            Some(group) => group.add(bar),
            None => bar,
        }
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{prefix} [{bar:30}] {pos}/{len} {msg} ({elapsed})",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    bar.set_prefix(format!("{combo} seed {seed}"));
    bar.set_position(state.history.len() as u64);
    let mut session_epochs = 0usize;
    while !state.finished && state.history.len() < t.max_epochs {
        if let Some(stop) = opts.stop_after
            && session_epochs >= stop
        {
            break;
        }
        let epoch = state.history.len() + 1;
        let started = Instant::now();
        let lr = state.scheduler.lr();
        let mut rng = Rng::derived(&[seed, epoch as u64, OFFSET_STREAM]);
        let mut order = data.train_rows.clone();
        rng.shuffle(&mut order);
        let offsets: Vec<u64> = order
            .iter()
            .map(|_| rng.below(data.records.max_offset + 1))
            .collect();
        let (mut loss_sum, mut norm_sum, mut batches) = (0.0f64, 0.0f64, 0usize);
        for (rows, offs) in order.chunks(t.batch_size).zip(offsets.chunks(t.batch_size)) {
            let sensors = derive_seed(&[seed, epoch as u64]);
            let (x, sc, mut th) = data.batch(combo, rows, offs, Some(sensors), &device)?;
            // The jitter fades (with the rate or over the epochs): it shapes the early
            // fit and leaves the late epochs to sharpen the calibration.
            let noise = t.noise_at(epoch, lr);
            if noise > 0.0 {
                let jitter: Vec<f32> = (0..rows.len() * data.scaler.dim())
                    .map(|_| (rng.normal() * noise) as f32)
                    .collect();
                let shape = th.shape();
                th = th + Tensor::from_data(TensorData::new(jitter, shape), &device);
            }
            let loss = model.log_prob(x, sc, th).mean().neg();
            let loss_value: f32 = loss.clone().into_scalar();
            if !loss_value.is_finite() {
                bail!("{combo} seed {seed}: non-finite training loss at epoch {epoch}");
            }
            let mut grads = GradientsParams::from_grads(loss.backward(), &model);
            let norm = match t.clip_max_norm {
                Some(max) => clip_global_norm(&model, &mut grads, max),
                None => super::clip::global_norm(&model, &grads),
            };
            model = optim.step(lr, model, grads);
            loss_sum += loss_value as f64 * rows.len() as f64;
            norm_sum += norm;
            batches += 1;
        }
        let train_loss = loss_sum / n_train as f64;
        let valid = model.valid();
        let val_loss = evaluate_loss(
            &valid,
            data,
            combo,
            &data.val_rows,
            t.eval_batch_size,
            &plain,
        )?;
        if val_loss.is_finite() && val_loss < state.best_val {
            state.best_val = val_loss;
            state.best_epoch = epoch;
            state.bad_epochs = 0;
            best = valid;
        } else {
            state.bad_epochs += 1;
        }
        state.scheduler.step(val_loss);
        state.history.push(EpochLog {
            epoch,
            train_loss,
            val_loss,
            lr,
            grad_norm: norm_sum / batches.max(1) as f64,
            seconds: started.elapsed().as_secs_f64(),
        });
        if state.bad_epochs >= t.patience {
            state.finished = true;
        }
        session_epochs += 1;
        bar.set_position(epoch as u64);
        bar.set_message(format!(
            "epoch {epoch} train {train_loss:.4} val {val_loss:.4} (best {:.4} @ {}) lr {lr:.1e}",
            state.best_val, state.best_epoch
        ));
        if epoch % t.checkpoint_every == 0 || state.finished || epoch == t.max_epochs {
            ckpt.save(&state, &model, &best, &optim)?;
            write_log_csv(&dir.join(files::LOG), &state.history)?;
        }
    }
    bar.finish_and_clear();
    let done = state.finished || state.history.len() >= t.max_epochs;
    if !done {
        // Interrupted on purpose (`stop_after`): leave the checkpoint for resumption.
        ckpt.save(&state, &model, &best, &optim)?;
        write_log_csv(&dir.join(files::LOG), &state.history)?;
        bail!(
            "{combo} seed {seed}: stopped after {} epochs, checkpoint kept",
            state.history.len()
        );
    }
    let outcome = finish(data, combo, &cfg, seed, dir, &state, &best, params)?;
    Ok(outcome)
}

#[allow(clippy::too_many_arguments)]
fn finish(
    data: &TrainData,
    combo: &Combo,
    cfg: &NpeConfig,
    seed: u64,
    dir: &Path,
    state: &TrainState,
    best: &NpeModel,
    params: ParamCounts,
) -> Result<TrainOutcome> {
    let p = dir.join(files::WEIGHTS);
    best.clone().save_file(&p).map_err(record_err(&p))?;
    let meta = ModelMeta {
        format: MODEL_FORMAT.into(),
        format_version: MODEL_FORMAT_VERSION,
        combo: combo.clone(),
        seed,
        config: cfg.clone(),
        signals: data.inputs(combo)?,
        scaler: data.scaler.clone(),
        eval_offset: data.eval_offset,
        max_offset: data.records.max_offset,
        window_len: WINDOW_LEN,
        model_rate_hz: cardiotwin_shared::MODEL_RATE_HZ,
        dataset: data.dataset.clone(),
        params,
    };
    crate::util::write_json(&dir.join(files::META), &meta)?;
    write_log_csv(&dir.join(files::LOG), &state.history)?;
    super::plot::loss_curve(
        &dir.join(files::PLOT),
        &format!("{combo} seed {seed}"),
        &state.history,
    )?;
    let best_row = state.history.iter().find(|h| h.epoch == state.best_epoch);
    let secs: f64 = state.history.iter().map(|h| h.seconds).sum();
    let outcome = TrainOutcome {
        combo: combo.clone(),
        seed,
        best_val_loss: state.best_val,
        best_epoch: state.best_epoch,
        epochs: state.history.len(),
        early_stopped: state.finished,
        train_loss_at_best: best_row.map(|h| h.train_loss).unwrap_or(f64::NAN),
        seconds_per_epoch: secs / state.history.len().max(1) as f64,
        seconds_total: secs,
        n_train: data.train_rows.len(),
        n_val: data.val_rows.len(),
        lr_reductions: state.scheduler.reductions(),
        final_lr: state.scheduler.lr(),
        params,
    };
    crate::util::write_json(&dir.join(files::METRICS), &outcome)?;
    let ck = dir.join(files::CHECKPOINT);
    if ck.exists() {
        std::fs::remove_dir_all(&ck).with_context(|| format!("cannot remove {}", ck.display()))?;
    }
    Ok(outcome)
}
