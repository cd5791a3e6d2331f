//! The per-model metrics cache: `DIR/<combo>/seed<k>/metrics.json` holds one model's
//! evaluation with what it was computed from, and a rerun reuses it while the model's
//! weights (SHA-256), the draw count, the sampling seed, the evaluated records and the
//! sensor setting are unchanged.

use super::metrics::Metrics;
use crate::npe::Combo;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Version of the per-model `metrics.json` (bumped when its content changes).
pub const METRICS_VERSION: u32 = 2;

/// One model's evaluation (`DIR/<combo>/seed<k>/metrics.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelMetrics {
    /// [`METRICS_VERSION`].
    pub version: u32,
    /// Combination.
    pub combo: String,
    /// Seed index k in the run.
    pub seed_index: u64,
    /// Training seed.
    pub train_seed: u64,
    /// SHA-256 of `model.bpk`.
    pub model_sha256: String,
    /// Sampling seed.
    pub eval_seed: u64,
    /// Window offset of the test windows.
    pub eval_offset: u64,
    /// Dataset record index of each evaluated case (the test split's, or the
    /// validation split's under [`EvalSplit::Val`]).
    pub test_index: Vec<u64>,
    /// Wall seconds of sampling and metrics.
    pub seconds: f64,
    /// The windows were a simulated sensor's ([`EvalOptions::sensor`]).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub sensor: bool,
    /// The metrics.
    pub metrics: Metrics,
}

/// What a cached evaluation must match to be reused.
#[derive(Debug, Clone, Copy)]
pub struct CacheKey<'a> {
    /// SHA-256 of the model's `model.bpk`.
    pub model_sha256: &'a str,
    /// Sampling seed.
    pub eval_seed: u64,
    /// Draws per case.
    pub n_samples: usize,
    /// Dataset record index of each evaluated case.
    pub test_index: &'a [u64],
    /// Sensor windows instead of simulated ones.
    pub sensor: bool,
}

/// Where the evaluation in `out` keeps seed `k` of `combo`.
pub fn cache_path(out: &Path, combo: &Combo, k: u64) -> PathBuf {
    out.join(combo.name())
        .join(format!("seed{k}"))
        .join("metrics.json")
}

/// The cached evaluation at `path` if it is of this version and matches `key`.
pub fn reuse(path: &Path, key: &CacheKey) -> Option<ModelMetrics> {
    let prev: ModelMetrics = crate::util::read_json(path).ok()?;
    (prev.version == METRICS_VERSION
        && prev.model_sha256 == key.model_sha256
        && prev.eval_seed == key.eval_seed
        && prev.metrics.n_samples == key.n_samples
        && prev.test_index == key.test_index
        && prev.sensor == key.sensor)
        .then_some(prev)
}
