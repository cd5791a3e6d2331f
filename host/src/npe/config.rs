//! NPE configuration: the embedding CNN, the flow, training and data handling.
//!
//! Two presets ([`NpeConfig::paper`], [`NpeConfig::device`]) and TOML files
//! (`[embedding]`, `[flow]`, `[train]`, `[data]` tables; every field optional, missing
//! ones take the `paper` value). `XConfig::init(device, rng)` builds module `X`.

use super::contract::{Amplitude, ApwLevel, InputContract};
use super::measurement::{MeasurementConfig, MeasurementKind};
use anyhow::{Context, Result, bail};
use cardiotwin_shared::SignalKind;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// One signal combination (the model's inputs), in canonical order ppg, apw, bcg.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Combo {
    signals: Vec<SignalKind>,
}

/// Canonical rank of a signal inside a combination name (ppg, apw, bcg).
fn rank(kind: SignalKind) -> u8 {
    match kind {
        SignalKind::Ppg => 0,
        SignalKind::Apw => 1,
        SignalKind::Bcg => 2,
    }
}

impl Combo {
    /// The paper's seven combinations, in the paper's table order.
    pub const ALL_NAMES: [&'static str; 7] = [
        "ppg",
        "apw",
        "bcg",
        "apw+bcg",
        "ppg+apw",
        "ppg+bcg",
        "ppg+apw+bcg",
    ];

    /// All seven combinations.
    pub fn all() -> Vec<Combo> {
        Self::ALL_NAMES
            .iter()
            .filter_map(|n| Combo::parse(n).ok())
            .collect()
    }

    /// Parses `ppg+apw` (any order; duplicates and unknown names are errors).
    pub fn parse(name: &str) -> Result<Combo> {
        let mut signals = Vec::new();
        for part in name.split('+') {
            let part = part.trim();
            let Some(kind) = SignalKind::from_name(part) else {
                bail!("unknown signal '{part}' in combination '{name}' (expected ppg, apw, bcg)");
            };
            if signals.contains(&kind) {
                bail!("signal '{part}' appears twice in combination '{name}'");
            }
            signals.push(kind);
        }
        if signals.is_empty() {
            bail!("empty signal combination");
        }
        signals.sort_by_key(|k| rank(*k));
        Ok(Combo { signals })
    }

    /// Parses `all` or a comma-separated list of combinations.
    pub fn parse_list(spec: &str) -> Result<Vec<Combo>> {
        if spec.trim() == "all" {
            return Ok(Self::all());
        }
        let mut out: Vec<Combo> = Vec::new();
        for item in spec.split(',').filter(|s| !s.trim().is_empty()) {
            let c = Combo::parse(item)?;
            if !out.contains(&c) {
                out.push(c);
            }
        }
        if out.is_empty() {
            bail!("no signal combination in '{spec}'");
        }
        Ok(out)
    }

    /// The signals, in model input order.
    pub fn signals(&self) -> &[SignalKind] {
        &self.signals
    }

    /// Canonical name (`ppg+apw+bcg`), also the run sub-directory name.
    pub fn name(&self) -> String {
        self.signals
            .iter()
            .map(|k| k.name())
            .collect::<Vec<_>>()
            .join("+")
    }
}

impl std::fmt::Display for Combo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.name())
    }
}

impl Serialize for Combo {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.name())
    }
}

impl<'de> Deserialize<'de> for Combo {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        Combo::parse(&s).map_err(serde::de::Error::custom)
    }
}

/// Per-signal CNN (paper §II.G; `docs/design.md`): kernel-3, unpadded convolutions with ReLU,
/// a max-pool after `pool_after` convolutions, features flattened channel-major.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EmbeddingConfig {
    /// Output channels of each convolution.
    pub channels: Vec<usize>,
    /// Stride of each convolution.
    pub strides: Vec<usize>,
    /// Kernel size of every convolution.
    pub kernel: usize,
    /// The max-pool comes after this many convolutions.
    pub pool_after: usize,
    /// Max-pool kernel (stride = kernel, as PyTorch's default).
    pub pool_kernel: usize,
    /// Optional linear projection of the concatenated features to this context size.
    pub context: Option<usize>,
}

impl Default for EmbeddingConfig {
    fn default() -> Self {
        Self {
            channels: vec![40, 40, 40, 20, 10],
            strides: vec![2, 2, 2, 1, 1],
            kernel: 3,
            pool_after: 3,
            pool_kernel: 3,
            context: None,
        }
    }
}

impl EmbeddingConfig {
    /// Length of the feature map after every layer for an input of `len` samples.
    pub fn output_len(&self, len: usize) -> Result<usize> {
        let mut l = len;
        for (i, &s) in self.strides.iter().enumerate() {
            if i == self.pool_after {
                l /= self.pool_kernel.max(1);
            }
            if l < self.kernel {
                bail!("embedding: input of {len} samples is too short for layer {i}");
            }
            l = (l - self.kernel) / s + 1;
        }
        if self.pool_after >= self.strides.len() {
            l /= self.pool_kernel.max(1);
        }
        if l == 0 {
            bail!("embedding: input of {len} samples leaves no features");
        }
        Ok(l)
    }

    /// Features per signal (last channels × output length) for a window of `len`.
    pub fn features_per_signal(&self, len: usize) -> Result<usize> {
        Ok(self.channels.last().copied().unwrap_or(0) * self.output_len(len)?)
    }

    /// Checks the shapes.
    pub fn validate(&self) -> Result<()> {
        if self.channels.is_empty() || self.channels.len() != self.strides.len() {
            bail!("embedding: channels and strides must be non-empty and of equal length");
        }
        if self.kernel == 0 || self.strides.contains(&0) || self.channels.contains(&0) {
            bail!("embedding: kernel, strides and channels must be positive");
        }
        if self.pool_kernel == 0 {
            bail!("embedding: pool_kernel must be positive");
        }
        if self.context == Some(0) {
            bail!("embedding: context size must be positive");
        }
        self.output_len(cardiotwin_shared::WINDOW_LEN)?;
        Ok(())
    }
}

/// Hidden-layer non-linearity of the MADE conditioners.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Activation {
    /// max(0, x) (int8-friendly; nflows' default).
    Relu,
    /// tanh (sbi's MAF default).
    Tanh,
}

/// How the variables are reordered between autoregressive transforms.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Permutation {
    /// Reverse the order (Papamakarios et al. 2017).
    Reverse,
    /// A seeded random permutation per transform (sbi's default).
    Random,
}

/// Masked autoregressive flow (affine MADE transforms, standard-normal base).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FlowConfig {
    /// Number of autoregressive transforms.
    pub transforms: usize,
    /// Hidden layer widths of each MADE conditioner.
    pub hidden: Vec<usize>,
    /// Hidden non-linearity.
    pub activation: Activation,
    /// Bound B of the log-scale: α = B·tanh(a/B) (soft clamp; scale ∈ (e^−B, e^B)).
    pub log_scale_bound: f64,
    /// Reordering between transforms.
    pub permutation: Permutation,
    /// Zero-initialise each conditioner's output layer, so the untrained flow is the
    /// identity and its density the standard normal.
    pub zero_init_output: bool,
}

impl Default for FlowConfig {
    fn default() -> Self {
        Self {
            transforms: 5,
            hidden: vec![200, 200, 200],
            activation: Activation::Relu,
            log_scale_bound: 3.0,
            permutation: Permutation::Reverse,
            zero_init_output: true,
        }
    }
}

impl FlowConfig {
    /// Checks the shapes.
    pub fn validate(&self) -> Result<()> {
        if self.transforms == 0 {
            bail!("flow: at least one transform");
        }
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            bail!("flow: at least one hidden layer, all of positive width");
        }
        if !(self.log_scale_bound.is_finite() && self.log_scale_bound > 0.0) {
            bail!("flow: log_scale_bound must be positive");
        }
        Ok(())
    }
}

/// PyTorch's `ReduceLROnPlateau` threshold modes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ThresholdMode {
    /// Better means below best·(1 − threshold).
    Rel,
    /// Better means below best − threshold.
    Abs,
}

/// `ReduceLROnPlateau` on the validation loss (mode min), PyTorch semantics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlateauConfig {
    /// Multiplier on a plateau.
    pub factor: f64,
    /// Epochs without improvement tolerated before reducing.
    pub patience: usize,
    /// Improvement threshold.
    pub threshold: f64,
    /// `rel` or `abs`.
    pub threshold_mode: ThresholdMode,
    /// Epochs to wait after a reduction.
    pub cooldown: usize,
    /// Lower bound on the learning rate.
    pub min_lr: f64,
    /// Reductions smaller than this are ignored.
    pub eps: f64,
}

impl Default for PlateauConfig {
    fn default() -> Self {
        Self {
            factor: 0.5,
            patience: 8,
            threshold: 1e-4,
            threshold_mode: ThresholdMode::Rel,
            cooldown: 0,
            min_lr: 1e-6,
            eps: 1e-8,
        }
    }
}

/// Optimisation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// Initial learning rate (Adam).
    pub lr: f64,
    /// Adam β₁.
    pub beta1: f64,
    /// Adam β₂.
    pub beta2: f64,
    /// Adam ε (PyTorch's default 1e-8; burn's default is 1e-5).
    pub eps: f64,
    /// Mini-batch size.
    pub batch_size: usize,
    /// Upper bound on epochs.
    pub max_epochs: usize,
    /// Early stopping: epochs without a new best validation loss (sbi: 20).
    pub patience: usize,
    /// Global gradient-norm clipping (sbi: 5.0); `None` disables it.
    pub clip_max_norm: Option<f64>,
    /// Learning-rate schedule on plateaus.
    pub plateau: PlateauConfig,
    /// Write a resumable checkpoint every this many epochs.
    pub checkpoint_every: usize,
    /// Base seed; training seed k uses `seed + k`.
    pub seed: u64,
    /// Batch size for validation / inference passes.
    pub eval_batch_size: usize,
    /// Standard deviation of Gaussian jitter added to the standardised biomarkers of
    /// every training batch (0 = none, the paper). The 13 biomarkers are deterministic
    /// functions of 7 simulator parameters, so without jitter the flow can lower its
    /// loss without bound by collapsing onto that 7-dimensional manifold; the jitter
    /// (noise regularisation, Rothfuss et al. 2019) caps that and leaves the gradient
    /// to what the signals say. The learned posterior is the true one convolved with
    /// N(0, σ²) per standardised biomarker, so σ fades ([`Self::theta_noise_fade`]: with
    /// the rate as the plateau schedule lowers it, or over the epochs); validation uses
    /// clean targets.
    pub theta_noise: f64,
    /// The jitter never fades below this σ (0 = it fades all the way).
    pub theta_noise_min: f64,
    /// How the jitter fades: with the learning rate, or linearly over `max_epochs`.
    pub theta_noise_fade: NoiseFade,
}

/// How the biomarker jitter of [`TrainConfig::theta_noise`] fades.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum NoiseFade {
    /// σ = theta_noise · lr / lr₀: it falls with every plateau step of the rate.
    #[default]
    Rate,
    /// σ = theta_noise · (1 − (epoch − 1) / max_epochs): a fixed-budget anneal, strong
    /// while the embedding learns and small for the last epochs, whatever the rate does.
    Epochs,
}

impl TrainConfig {
    /// The jitter σ of epoch `epoch` (1-based) at learning rate `lr`.
    pub fn noise_at(&self, epoch: usize, lr: f64) -> f64 {
        let faded = match self.theta_noise_fade {
            NoiseFade::Rate => self.theta_noise * lr / self.lr,
            NoiseFade::Epochs => {
                let done = epoch.saturating_sub(1) as f64 / self.max_epochs.max(1) as f64;
                self.theta_noise * (1.0 - done).max(0.0)
            }
        };
        faded.max(self.theta_noise_min)
    }
}

impl TrainConfig {
    /// Optimisation for datasets of a few thousand simulations (`quick`, `device`):
    /// batch 32 (4× the steps per epoch of the paper's 128 — at 1,600 training records
    /// the paper's batch gives 13 steps an epoch and 80 epochs leave the CNN barely
    /// trained), lr 2e-3 with a plateau patience of 3, and biomarker jitter σ = 0.2
    /// fading linearly over the epochs to a floor of 0.05.
    ///
    /// The batch, the rate and the jitter schedule were chosen on the `quick` dataset;
    /// the floor and the exported model's 100 epochs on its validation split. The
    /// measurements are in `docs/notes/training-small-data.md`.
    pub fn small_data() -> Self {
        Self {
            lr: 2e-3,
            batch_size: 32,
            theta_noise: 0.2,
            theta_noise_min: 0.05,
            theta_noise_fade: NoiseFade::Epochs,
            plateau: PlateauConfig {
                patience: 3,
                ..PlateauConfig::default()
            },
            ..Self::default()
        }
    }
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            lr: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            batch_size: 128,
            max_epochs: 5000,
            patience: 20,
            clip_max_norm: Some(5.0),
            plateau: PlateauConfig::default(),
            checkpoint_every: 1,
            seed: 0,
            eval_batch_size: 512,
            theta_noise: 0.0,
            theta_noise_min: 0.0,
            theta_noise_fade: NoiseFade::Rate,
        }
    }
}

/// Which biomarkers are log-transformed before z-scoring.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LogMode {
    /// Positive columns whose skewness the log reduces (and is > 0.5 before).
    Auto,
    /// None.
    None,
    /// Exactly `log_list`.
    List,
}

/// Dataset handling.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DataConfig {
    /// Seed of the train/validation/test split (the same for every training seed
    /// and combination, so all models share one test set).
    pub split_seed: u64,
    /// Fraction of records for validation.
    pub val_fraction: f64,
    /// Fraction of records for the test set (never loaded by training).
    pub test_fraction: f64,
    /// Fixed window offset (model-rate samples) for validation/test; `None` = the
    /// largest offset the records allow (filters settled longest).
    pub eval_offset: Option<u64>,
    /// Biomarker log transform.
    pub log_mode: LogMode,
    /// Biomarker keys for `log_mode = "list"`.
    pub log_list: Vec<String>,
    /// Train on only this many of the split's training records: the first N of one
    /// shuffle seeded by `split_seed`, so smaller sizes are subsets of larger ones
    /// (a learning curve); validation and test records stay the same. `None`: all.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub train_limit: Option<usize>,
    /// How each signal's window enters the model (`[data.contract]`).
    #[serde(skip_serializing_if = "InputContract::is_default")]
    pub contract: InputContract,
}

impl Default for DataConfig {
    fn default() -> Self {
        Self {
            split_seed: 0,
            val_fraction: 0.1,
            test_fraction: 0.1,
            eval_offset: None,
            log_mode: LogMode::Auto,
            log_list: Vec::new(),
            train_limit: None,
            contract: InputContract::default(),
        }
    }
}

/// Everything that defines one NPE model and its training.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NpeConfig {
    /// Preset or file name, for reports.
    pub name: String,
    /// Per-signal CNN.
    pub embedding: EmbeddingConfig,
    /// Posterior flow.
    pub flow: FlowConfig,
    /// Optimisation.
    pub train: TrainConfig,
    /// Data handling.
    pub data: DataConfig,
    /// What a real sensor does to the windows during training (`off` by default).
    #[serde(skip_serializing_if = "MeasurementConfig::is_off")]
    pub measurement: MeasurementConfig,
}

impl Default for NpeConfig {
    fn default() -> Self {
        Self::paper()
    }
}

impl NpeConfig {
    /// The paper's setup: the CNN of §II.G, features concatenated without
    /// projection, 5 MADE transforms with three hidden layers of 200.
    pub fn paper() -> Self {
        Self {
            name: "paper".into(),
            embedding: EmbeddingConfig::default(),
            flow: FlowConfig::default(),
            train: TrainConfig::default(),
            data: DataConfig::default(),
            measurement: MeasurementConfig::default(),
        }
    }

    /// The paper's architecture with [`TrainConfig::small_data`] optimisation, for
    /// `reproduce --preset quick` (2000 simulations instead of 10,000).
    pub fn quick() -> Self {
        Self {
            name: "quick".into(),
            train: TrainConfig::small_data(),
            ..Self::paper()
        }
    }

    /// Wearable-sized: the same CNNs, a 48-wide linear context projection, 5 MADE
    /// transforms with two hidden layers of 64 (~142 k weights: ≤ 256 KB as int8),
    /// trained with [`TrainConfig::small_data`] for the sensors a wearable has: the
    /// input contract `docs/notes/input-contract.md` chose on the validation split
    /// (the APW's level to the flow's context, the PPG and BCG amplitude-normalised)
    /// and the measurement model on every training window
    /// (`docs/notes/measurement-model.md`).
    pub fn device() -> Self {
        Self {
            name: "device".into(),
            embedding: EmbeddingConfig {
                context: Some(48),
                ..EmbeddingConfig::default()
            },
            flow: FlowConfig {
                hidden: vec![64, 64],
                ..FlowConfig::default()
            },
            train: TrainConfig::small_data(),
            data: DataConfig {
                contract: InputContract {
                    apw_level: ApwLevel::Context,
                    amplitude: Amplitude::Normalised,
                    bcg_amplitude: None,
                },
                ..DataConfig::default()
            },
            measurement: MeasurementConfig {
                model: MeasurementKind::Sensor,
                ..MeasurementConfig::default()
            },
        }
    }

    /// [`Self::device`]'s network and optimisation trained on the clean simulated
    /// windows (measurement model off), as the paper trains and tests: the models
    /// `reproduce --preset paper` sets beside the paper's Tables 2 and 3. A model
    /// trained through the sensor model is rightly wider on clean windows than their
    /// errors, so only clean-trained models compare with the paper's calibration.
    ///
    /// Two settings differ from `device`, both chosen on the 10,000-simulation
    /// validation split (`docs/notes/paper-scale-plan.md`):
    /// - the PPG's amplitude goes to the context (`amplitude = "context"`): a
    ///   simulated signal's gain is known, as the paper's absolute windows assume,
    ///   and it carries the stroke volume (PPG alone: mean R² of the mode 0.744
    ///   instead of 0.435 with the amplitude discarded). The BCG's stays discarded
    ///   (`bcg_amplitude = "normalised"`): with it, BCG alone fell from 0.887 to 0.793
    ///   (MAP 0.92 → 0.67, SVR 0.69 → −0.09) at the same validation loss, one seed each;
    /// - the jitter fades to nothing (floor 0, where `device` keeps 0.05): the floor
    ///   only widened clean-trained posteriors (PPG alone: MACE 0.040 at 0.05, 0.013
    ///   at 0, R² 0.410 against 0.435).
    pub fn clean() -> Self {
        let mut cfg = Self::device();
        cfg.name = "clean".into();
        cfg.measurement = MeasurementConfig::default();
        cfg.data.contract.amplitude = Amplitude::Context;
        cfg.data.contract.bcg_amplitude = Some(Amplitude::Normalised);
        cfg.train.theta_noise_min = 0.0;
        cfg
    }

    /// `paper`, `quick`, `device`, `clean` or a TOML file.
    pub fn resolve(spec: &str) -> Result<Self> {
        match spec {
            "paper" => Ok(Self::paper()),
            "quick" => Ok(Self::quick()),
            "device" => Ok(Self::device()),
            "clean" => Ok(Self::clean()),
            path => Self::from_file(Path::new(path)),
        }
    }

    /// Reads a TOML file (missing fields take the `paper` values).
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read NPE config {}", path.display()))?;
        let mut cfg: NpeConfig = toml::from_str(&text)
            .with_context(|| format!("{} is not a valid NPE config", path.display()))?;
        if cfg.name.is_empty() || cfg.name == "paper" {
            cfg.name = path
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "custom".into());
        }
        cfg.validate()
            .with_context(|| format!("invalid NPE config {}", path.display()))?;
        Ok(cfg)
    }

    /// TOML text of this configuration.
    pub fn to_toml(&self) -> Result<String> {
        toml::to_string_pretty(self).context("cannot serialise the NPE config")
    }

    /// Checks every section.
    pub fn validate(&self) -> Result<()> {
        self.embedding.validate()?;
        self.flow.validate()?;
        let t = &self.train;
        if !(t.lr > 0.0 && t.lr.is_finite()) || t.batch_size == 0 || t.eval_batch_size == 0 {
            bail!("train: lr, batch_size and eval_batch_size must be positive");
        }
        if !(t.theta_noise >= 0.0 && t.theta_noise < 1.0) {
            bail!("train: theta_noise must be in [0, 1) (standardised units)");
        }
        if !(t.theta_noise_min >= 0.0 && t.theta_noise_min <= t.theta_noise) {
            bail!("train: theta_noise_min must be in [0, theta_noise]");
        }
        if t.max_epochs == 0 || t.checkpoint_every == 0 {
            bail!("train: max_epochs and checkpoint_every must be positive");
        }
        if self.data.train_limit == Some(0) {
            bail!("data.train_limit must be at least 1 (or absent for every training record)");
        }
        if !(0.0..1.0).contains(&t.plateau.factor) {
            bail!("train.plateau: factor must be in [0, 1)");
        }
        if let Some(c) = t.clip_max_norm
            && !(c > 0.0 && c.is_finite())
        {
            bail!("train: clip_max_norm must be positive");
        }
        self.measurement.validate()?;
        let d = &self.data;
        if !(0.0..1.0).contains(&d.val_fraction)
            || !(0.0..1.0).contains(&d.test_fraction)
            || d.val_fraction + d.test_fraction >= 1.0
        {
            bail!("data: val_fraction and test_fraction must be in [0, 1) and sum below 1");
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clean_is_device_on_clean_windows_with_amplitudes_and_no_jitter_floor() -> Result<()> {
        let (clean, device) = (NpeConfig::clean(), NpeConfig::device());
        clean.validate()?;
        assert!(clean.measurement.is_off() && !device.measurement.is_off());
        assert_eq!(clean.train.theta_noise_min, 0.0);
        let contract = clean.data.contract;
        assert_eq!(contract.amplitude_of(SignalKind::Ppg), Amplitude::Context);
        assert_eq!(
            contract.amplitude_of(SignalKind::Bcg),
            Amplitude::Normalised
        );
        assert_eq!(contract.total_scalars(&SignalKind::ALL), 2);
        // It round-trips through TOML; `device`'s text has no BCG override at all.
        assert_eq!(toml::from_str::<NpeConfig>(&clean.to_toml()?)?, clean);
        assert!(!device.to_toml()?.contains("bcg_amplitude"));
        // Nothing else differs: the network is the wearable's.
        let mut same = NpeConfig {
            name: device.name.clone(),
            measurement: device.measurement.clone(),
            train: TrainConfig {
                theta_noise_min: device.train.theta_noise_min,
                ..clean.train.clone()
            },
            ..clean.clone()
        };
        same.data.contract = device.data.contract;
        assert_eq!(same, device);
        assert_eq!(NpeConfig::resolve("clean")?, clean);
        Ok(())
    }

    #[test]
    fn combos_parse_and_canonicalise() {
        let all = Combo::all();
        assert_eq!(all.len(), 7);
        let names: Vec<String> = all.iter().map(|c| c.name()).collect();
        assert_eq!(names, Combo::ALL_NAMES.to_vec());
        assert_eq!(
            Combo::parse("bcg+ppg").map(|c| c.name()).ok(),
            Some("ppg+bcg".into())
        );
        assert!(Combo::parse("ppg+ppg").is_err());
        assert!(Combo::parse("ecg").is_err());
        assert_eq!(
            Combo::parse_list("ppg, apw+bcg").map(|v| v.len()).ok(),
            Some(2)
        );
    }

    #[test]
    fn paper_cnn_gives_380_features_and_toml_round_trips() {
        let e = EmbeddingConfig::default();
        assert_eq!(e.output_len(1024).ok(), Some(38));
        assert_eq!(e.features_per_signal(1024).ok(), Some(380));
        for cfg in [NpeConfig::paper(), NpeConfig::device()] {
            assert!(cfg.validate().is_ok());
            let text = cfg.to_toml().expect("serialise");
            let back: NpeConfig = toml::from_str(&text).expect("parse");
            assert_eq!(back, cfg);
        }
        // The device config trains for real sensors; its TOML says so.
        let sensor = NpeConfig::device();
        assert_eq!(sensor.measurement.model, MeasurementKind::Sensor);
        assert_eq!(sensor.data.contract.apw_level, ApwLevel::Context);
        let text = sensor.to_toml().expect("serialise");
        assert!(text.contains("[measurement.ranges]") && text.contains("[data.contract]"));
        assert_eq!(toml::from_str::<NpeConfig>(&text).ok(), Some(sensor));
        // The defaults write nothing new: configs of earlier runs read back the same.
        let plain = NpeConfig::paper().to_toml().expect("serialise");
        assert!(!plain.contains("measurement") && !plain.contains("contract"));
        let partial: NpeConfig = toml::from_str("[flow]\ntransforms = 2\n").expect("partial");
        assert_eq!(partial.flow.transforms, 2);
        assert_eq!(partial.flow.hidden, vec![200, 200, 200]);
    }
}
