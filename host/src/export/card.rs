//! The model card: `NAME.card.json` beside `NAME.ctm`, everything needed to know what
//! the file is, where it came from and how close it is to the trained model.

use super::bounds::BoundEntry;
use super::calibrate::CalibrationInfo;
use super::fidelity::Fidelity;
use super::guard::GuardInfo;
use super::lowrank::LowRank;
use crate::npe::ParamCounts;
use crate::npe::train::DatasetRef;
use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Format tag of the card.
pub const CARD_FORMAT: &str = "cardiotwin-model-card";
/// Version of the card layout.
pub const CARD_VERSION: u32 = 1;

/// Sizes of the exported model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sizes {
    /// Bytes of the `.ctm` file (header included).
    pub file_bytes: usize,
    /// Bytes of the weights and biases as stored in the `.ctm` (int8 weights, MADE
    /// layers as their unmasked prefix rows only; int32 biases).
    pub weight_bytes: usize,
    /// Parameter counts of the trained model.
    pub params: ParamCounts,
}

/// One biomarker the model outputs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BiomarkerEntry {
    /// Key.
    pub name: String,
    /// Unit.
    pub unit: String,
    /// Modelled on the log scale.
    pub log: bool,
}

/// The model card.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelCard {
    /// [`CARD_FORMAT`].
    pub format: String,
    /// [`CARD_VERSION`].
    pub version: u32,
    /// The `.ctm` file name (beside the card).
    pub model_file: String,
    /// SHA-256 of the `.ctm` bytes.
    pub model_sha256: String,
    /// cardiotwin version that exported it.
    pub code_version: String,
    /// Source training run.
    pub run: String,
    /// Signal combination (model input order).
    pub combo: String,
    /// Seed index k in the run (`RUN/<combo>/seed<k>`).
    pub seed_index: u64,
    /// Training seed.
    pub train_seed: u64,
    /// SHA-256 of the source `model.bpk`.
    pub source_weights_sha256: String,
    /// Training configuration name.
    pub config: String,
    /// Source dataset.
    pub dataset: DatasetRef,
    /// Inputs: signal, preprocessing as the device runs it.
    pub signals: Vec<serde_json::Value>,
    /// Outputs, in order.
    pub biomarkers: Vec<BiomarkerEntry>,
    /// Sizes.
    pub sizes: Sizes,
    /// Quantisation options given to `export::quantize`.
    pub quantisation: serde_json::Value,
    /// Calibration set.
    pub calibration: CalibrationInfo,
    /// The low-rank factorisation of the context map (`--context-rank`), if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub low_rank: Option<LowRank>,
    /// The bounds every posterior draw stays inside (`export::bounds`; empty: none,
    /// a version-3 model).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub bounds: Vec<BoundEntry>,
    /// The out-of-distribution guard (`export::guard`), if the model has one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub guard: Option<GuardInfo>,
    /// Fraction of the quantised model's draws on the fidelity test cases that fell
    /// inside the bounds (the rest were drawn again); absent without bounds.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub acceptance: Option<f64>,
    /// Float vs quantised on the held-out test set.
    pub fidelity: Fidelity,
    /// Wall seconds of the export (conversion, calibration, quantisation, fidelity).
    pub export_seconds: f64,
    /// The command that regenerates this file.
    pub command: String,
}

/// The card path of a `.ctm` path: `models/NAME.ctm` → `models/NAME.card.json`.
pub fn card_path(ctm: &Path) -> PathBuf {
    let stem = ctm
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "model".into());
    ctm.with_file_name(format!("{stem}.card.json"))
}

impl ModelCard {
    /// Writes the card as pretty JSON (via a temporary file, then renamed).
    pub fn write(&self, path: &Path) -> Result<()> {
        let mut text = serde_json::to_string_pretty(self)?;
        text.push('\n');
        write_atomic(path, text.as_bytes())
    }

    /// Reads a card.
    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read model card {}", path.display()))?;
        serde_json::from_str(&text)
            .with_context(|| format!("{} is not a model card", path.display()))
    }
}

/// Writes `bytes` to `path` through `path.tmp` and a rename, creating the parent
/// directory; names the file on failure.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("cannot create {}", parent.display()))?;
    }
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    std::fs::write(&tmp, bytes).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, path)
        .with_context(|| format!("cannot rename {} to {}", tmp.display(), path.display()))
}
