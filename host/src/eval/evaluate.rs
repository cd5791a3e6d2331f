//! Evaluating every (combination, seed) model of a training run on its test set.
//!
//! The test records are the run's `split.json` test indices, preprocessed once for all
//! signals and windowed at each model's `eval_offset` (the validation offset). For each
//! model, `samples` draws per test case are taken in chunks of [`SAMPLE_CHUNK`] cases;
//! chunk k is sampled with seed `derive_seed([seed, k·SAMPLE_CHUNK])`, so the draws
//! depend only on (`seed`, the test set) and are the same for every combination (common
//! random numbers). A model's `metrics.json` is reused on rerun when its weights'
//! SHA-256, the sample count, the seed and the test set are unchanged.
//!
//! Prior variance for contraction: the variance of the test-set truths (the prior
//! predictive marginal of each biomarker).

use super::metrics::{self, ChiSquare, LEVELS, Tarp};
use super::nan;
use crate::npe::data::{Records, Split, load_records_with, read_manifest};
use crate::npe::measurement::{MeasurementConfig, MeasurementKind, SensorRanges, draw_all};
use crate::npe::run::{RunInfo, model_dir};
use crate::npe::{Combo, Posterior, Samples};
use crate::util::rng::derive_seed;
use anyhow::{Context, Result, bail};
use cardiotwin_shared::SignalKind;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Test cases per sampling call.
pub const SAMPLE_CHUNK: usize = 32;
/// Version of the per-model `metrics.json` (bumped when its content changes).
pub const METRICS_VERSION: u32 = 2;

/// Options of [`evaluate_run`].
#[derive(Debug, Clone)]
pub struct EvalOptions {
    /// Posterior draws per test case.
    pub samples: usize,
    /// Sampling seed (and TARP reference seed).
    pub seed: u64,
    /// SBC histogram bins.
    pub sbc_bins: usize,
    /// TARP credibility levels (including 0 and 1).
    pub tarp_levels: usize,
    /// Dataset directory (default: the one in `run.json`).
    pub dataset: Option<PathBuf>,
    /// Evaluate only the first N test cases (quick looks; the report says so).
    pub max_test: Option<usize>,
    /// Which held-out records are evaluated.
    pub split: EvalSplit,
    /// Progress bars.
    pub progress: bool,
    /// Evaluate every window as a sensor drawn from the measurement model's
    /// documented ranges ([`SensorRanges::default`], seeded by `seed` and the record)
    /// would give it, instead of the simulated signal itself.
    pub sensor: bool,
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

impl Default for EvalOptions {
    fn default() -> Self {
        Self {
            samples: 1000,
            seed: 0,
            sbc_bins: 20,
            tarp_levels: 51,
            dataset: None,
            max_test: None,
            split: EvalSplit::Test,
            progress: true,
            sensor: false,
        }
    }
}

/// Metrics of one set of posterior draws against truths (model-independent part).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// Biomarker keys.
    pub biomarkers: Vec<String>,
    /// Units.
    pub units: Vec<String>,
    /// Test cases.
    pub n_test: usize,
    /// Draws per case.
    pub n_samples: usize,
    /// Nominal levels.
    pub levels: Vec<f64>,
    /// Empirical coverage `[biomarker][level]`.
    #[serde(with = "nan::vec2")]
    pub coverage: Vec<Vec<f64>>,
    /// MACE per biomarker.
    #[serde(with = "nan::vec")]
    pub mace: Vec<f64>,
    /// sd of |Ĉ(c) − c| over the levels, per biomarker.
    #[serde(with = "nan::vec")]
    pub mace_level_sd: Vec<f64>,
    /// MACE of the coverage averaged over biomarkers (= mean of `mace` only when all
    /// errors have the same sign; we report the mean of per-biomarker MACE).
    #[serde(with = "nan")]
    pub mace_overall: f64,
    /// Signed mean coverage error per biomarker (mean of Ĉ(c) − c): < 0 over-confident.
    #[serde(with = "nan::vec")]
    pub coverage_bias: Vec<f64>,
    /// Coefficient of determination of the mode, per biomarker.
    #[serde(with = "nan::vec")]
    pub r2: Vec<f64>,
    /// Squared Pearson correlation of mode and truth.
    #[serde(with = "nan::vec")]
    pub r2_pearson: Vec<f64>,
    /// Coefficient of determination of the marginal posterior median, per biomarker:
    /// a diagnostic beside the paper's mode (the highest-density draw is a noisy point
    /// estimate where the flow's density is sharply peaked).
    #[serde(with = "nan::vec")]
    pub r2_median: Vec<f64>,
    /// Mean of the finite `r2`.
    #[serde(with = "nan")]
    pub r2_overall: f64,
    /// Mean 90 % interval width per biomarker (units of the biomarker).
    #[serde(with = "nan::vec")]
    pub width90_mean: Vec<f64>,
    /// Median 90 % interval width per biomarker.
    #[serde(with = "nan::vec")]
    pub width90_median: Vec<f64>,
    /// 90 % interval width per biomarker and case `[biomarker][case]`.
    #[serde(with = "nan::vec2")]
    pub width90: Vec<Vec<f64>>,
    /// Posterior mode per case `[case][biomarker]` flat.
    #[serde(with = "nan::vec")]
    pub mode: Vec<f64>,
    /// SBC rank histograms `[biomarker][bin]`.
    pub sbc_hist: Vec<Vec<u64>>,
    /// χ² uniformity test of each histogram.
    pub sbc_chi2: Vec<ChiSquare>,
    /// TARP expected coverage over all biomarkers jointly.
    pub tarp: Tarp,
    /// Posterior contraction per biomarker.
    #[serde(with = "nan::vec")]
    pub contraction: Vec<f64>,
    /// Sarle's bimodality coefficient of each marginal `[biomarker][case]`.
    #[serde(with = "nan::vec2")]
    pub bimodality: Vec<Vec<f64>>,
    /// Fraction of cases whose marginal has a bimodality coefficient above 5/9.
    #[serde(with = "nan::vec")]
    pub multimodal_fraction: Vec<f64>,
    /// Draws with a non-finite value (left out of the marginal quantiles).
    pub nonfinite_draws: u64,
}

/// Computes all metrics of `samples` against `truth` (`[obs][dim]`).
pub fn compute_metrics(
    samples: &Samples,
    truth: &[f64],
    prior_var: &[f64],
    names: &[String],
    units: &[String],
    opts: &EvalOptions,
) -> Metrics {
    let d = samples.dim;
    let n = samples.n_obs;
    let coverage = metrics::coverage(samples, truth, &LEVELS);
    // A biomarker constant over the test set (a toy simulator's) has no calibration
    // to speak of: its MACE is NaN and it is left out of the overall mean.
    let constant: Vec<bool> = prior_var.iter().map(|v| v.is_nan() || *v <= 0.0).collect();
    let mace: Vec<f64> = coverage
        .iter()
        .zip(&constant)
        .map(|(c, k)| {
            if *k {
                f64::NAN
            } else {
                metrics::mace(c, &LEVELS)
            }
        })
        .collect();
    let mace_level_sd = coverage
        .iter()
        .map(|c| metrics::mace_level_sd(c, &LEVELS))
        .collect();
    let coverage_bias = coverage
        .iter()
        .map(|c| c.iter().zip(&LEVELS).map(|(a, b)| a - b).sum::<f64>() / LEVELS.len() as f64)
        .collect();
    let mode = samples.mode();
    let r2 = metrics::r2(&mode, truth, d);
    let r2_pearson = metrics::r2_pearson(&mode, truth, d);
    let r2_median = metrics::r2(&metrics::posterior_median(samples), truth, d);
    let width90 = metrics::interval_widths(samples, 0.9);
    let ranks = metrics::sbc_ranks(samples, truth);
    let sbc_hist: Vec<Vec<u64>> = ranks
        .iter()
        .map(|r| metrics::rank_histogram(r, samples.n_samples, opts.sbc_bins))
        .collect();
    let sbc_chi2 = sbc_hist
        .iter()
        .map(|h| metrics::chi_square_uniform(h))
        .collect();
    let tarp = metrics::tarp(samples, truth, opts.tarp_levels, opts.seed);
    let contraction = metrics::contraction(samples, prior_var);
    let mut bimodality = vec![Vec::with_capacity(n); d];
    for i in 0..n {
        for (j, col) in bimodality.iter_mut().enumerate() {
            col.push(metrics::bimodality_coefficient(&metrics::sorted_marginal(
                samples, i, j,
            )));
        }
    }
    let multimodal_fraction = bimodality
        .iter()
        .map(|c| {
            c.iter()
                .filter(|v| **v > metrics::BIMODALITY_THRESHOLD)
                .count() as f64
                / n.max(1) as f64
        })
        .collect();
    let nonfinite_draws = samples
        .theta
        .chunks_exact(d)
        .filter(|r| r.iter().any(|v| !v.is_finite()))
        .count() as u64;
    Metrics {
        biomarkers: names.to_vec(),
        units: units.to_vec(),
        n_test: n,
        n_samples: samples.n_samples,
        levels: LEVELS.to_vec(),
        mace_overall: metrics::mean_sd(&mace).0,
        r2_overall: metrics::mean_sd(&r2).0,
        width90_mean: width90.iter().map(|w| metrics::mean_sd(w).0).collect(),
        width90_median: width90.iter().map(|w| metrics::median(w)).collect(),
        coverage,
        mace,
        mace_level_sd,
        coverage_bias,
        r2,
        r2_pearson,
        r2_median,
        width90,
        mode,
        sbc_hist,
        sbc_chi2,
        tarp,
        contraction,
        bimodality,
        multimodal_fraction,
        nonfinite_draws,
    }
}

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

/// Summary of one biomarker of one combination over seeds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BiomarkerSummary {
    /// Unit.
    pub unit: String,
    /// Mean MACE over seeds.
    #[serde(with = "nan")]
    pub mace_mean: f64,
    /// Standard deviation (n − 1) of MACE over seeds (null for one seed).
    #[serde(with = "nan")]
    pub mace_std: f64,
    /// Mean over seeds of the sd of |Ĉ(c) − c| over levels.
    #[serde(with = "nan")]
    pub mace_level_sd: f64,
    /// Mean signed coverage error.
    #[serde(with = "nan")]
    pub coverage_bias: f64,
    /// Mean R² over seeds.
    #[serde(with = "nan")]
    pub r2_mean: f64,
    /// sd of R² over seeds.
    #[serde(with = "nan")]
    pub r2_std: f64,
    /// Mean squared correlation.
    #[serde(with = "nan")]
    pub r2_pearson_mean: f64,
    /// Mean over seeds of the posterior median's R².
    #[serde(with = "nan")]
    pub r2_median_mean: f64,
    /// Mean over seeds of the mean 90 % width.
    #[serde(with = "nan")]
    pub width90_mean: f64,
    /// Mean over seeds of the median 90 % width.
    #[serde(with = "nan")]
    pub width90_median: f64,
    /// Mean contraction.
    #[serde(with = "nan")]
    pub contraction: f64,
    /// Median over seeds of the SBC χ² p-value.
    #[serde(with = "nan")]
    pub sbc_p: f64,
    /// Mean fraction of cases with a bimodality coefficient above 5/9.
    #[serde(with = "nan")]
    pub multimodal_fraction: f64,
    /// Mean coverage curve over seeds at the nine levels.
    #[serde(with = "nan::vec")]
    pub coverage: Vec<f64>,
}

/// Summary of one combination over its seeds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ComboSummary {
    /// Combination name.
    pub combo: String,
    /// Seeds evaluated.
    pub seeds: usize,
    /// Biomarker keys (order of `per_biomarker`).
    pub biomarkers: Vec<String>,
    /// Per biomarker.
    pub per_biomarker: Vec<BiomarkerSummary>,
    /// Mean over seeds of the mean MACE over biomarkers.
    #[serde(with = "nan")]
    pub mace_mean: f64,
    /// sd over seeds.
    #[serde(with = "nan")]
    pub mace_std: f64,
    /// Mean over seeds of the mean R² over biomarkers.
    #[serde(with = "nan")]
    pub r2_mean: f64,
    /// sd over seeds.
    #[serde(with = "nan")]
    pub r2_std: f64,
    /// Mean TARP |ECP − α|.
    #[serde(with = "nan")]
    pub tarp_mean: f64,
    /// sd over seeds.
    #[serde(with = "nan")]
    pub tarp_std: f64,
    /// Mean TARP max |ECP − α|.
    #[serde(with = "nan")]
    pub tarp_max: f64,
    /// Mean signed TARP deviation (< 0 over-confident).
    #[serde(with = "nan")]
    pub tarp_signed: f64,
    /// TARP levels.
    pub tarp_alpha: Vec<f64>,
    /// Mean TARP curve over seeds.
    #[serde(with = "nan::vec")]
    pub tarp_ecp: Vec<f64>,
    /// Mean contraction over biomarkers and seeds.
    #[serde(with = "nan")]
    pub contraction: f64,
    /// Fraction of cases with any of the figure biomarkers' marginals above 5/9.
    #[serde(with = "nan")]
    pub multimodal_any: f64,
    /// Pooled SBC histogram per biomarker over seeds.
    pub sbc_hist: Vec<Vec<u64>>,
    /// Mean sampling + metrics seconds per model.
    pub seconds: f64,
}

/// Summary of a run (`summary.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Run directory.
    pub run: String,
    /// Dataset directory.
    pub dataset: String,
    /// Dataset identity (simulator, preset, prior seed, records).
    pub dataset_identity: (String, String, u64, u64),
    /// Training configuration name.
    pub config: String,
    /// The held-out split evaluated (`test` unless chosen otherwise).
    #[serde(default)]
    pub split: EvalSplit,
    /// Test cases evaluated.
    pub n_test: usize,
    /// Test cases in the split (before `max_test` and preprocessing rejects).
    pub n_test_split: usize,
    /// Test records rejected by preprocessing.
    pub rejected_test: usize,
    /// Draws per case.
    pub samples: usize,
    /// Sampling seed.
    pub seed: u64,
    /// Per combination (the paper's table order).
    pub combos: Vec<ComboSummary>,
    /// Models listed in `run.json` but not found (not trained yet).
    pub missing: Vec<String>,
    /// Training epochs per model (`combo/seed<k>` → epochs, early-stopped).
    pub training: BTreeMap<String, (usize, bool)>,
}

/// Data of the Figure-5 pair plot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PairPlot {
    /// Position of the case in the evaluated test set.
    pub case: usize,
    /// Its dataset record index.
    pub record: u64,
    /// How it was chosen.
    pub criterion: String,
    /// Biomarker keys shown.
    pub biomarkers: Vec<String>,
    /// Truth of the shown biomarkers.
    pub truth: Vec<f64>,
    /// `(combo, draws [sample][shown] flat)`.
    pub draws: Vec<(String, Vec<f64>)>,
}

/// Everything an evaluation produced (for the figures and the report).
pub struct RunEvaluation {
    /// The summary.
    pub summary: Summary,
    /// Every model's metrics.
    pub models: Vec<ModelMetrics>,
    /// Truths of the evaluated test cases `[case][biomarker]`.
    pub truth: Vec<f64>,
    /// Figure 5 data (absent when no model of ppg, ppg+apw or ppg+apw+bcg exists).
    pub pair: Option<PairPlot>,
    /// Models whose metrics were reused from an earlier evaluation.
    pub reused_models: usize,
}

fn sha256_file(p: &Path) -> Result<String> {
    let bytes = std::fs::read(p).with_context(|| format!("cannot read {}", p.display()))?;
    Ok(crate::util::sha256_hex(&bytes))
}

/// An evaluation's `metrics.json`: combination → biomarker → summary over seeds.
pub type MetricsByCombo = BTreeMap<String, BTreeMap<String, BiomarkerSummary>>;

/// Reads the `metrics.json` of the evaluation directory `eval`.
pub fn read_metrics(eval: &Path) -> Result<MetricsByCombo> {
    read_json(&eval.join("metrics.json"))
        .with_context(|| format!("{} is not an evaluation", eval.display()))
}

fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{} is not valid", path.display()))
}

/// Writes pretty JSON with a trailing newline, naming the file on failure.
pub fn write_json<T: Serialize>(path: &Path, v: &T) -> Result<()> {
    let mut text = serde_json::to_string_pretty(v)?;
    text.push('\n');
    crate::util::atomic_write_path(path, text.as_bytes())
}

/// Reads `RUN/run.json`.
pub fn read_run_info(run: &Path) -> Result<RunInfo> {
    read_json(&run.join("run.json"))
        .with_context(|| format!("{} is not a training run", run.display()))
}

/// The dataset a run was trained on (`override_dir` if given, else the one in
/// `run.json`), checked to be that dataset by its manifest identity.
pub fn run_dataset(run: &Path, info: &RunInfo, override_dir: Option<&Path>) -> Result<PathBuf> {
    let dataset = override_dir
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from(&info.dataset));
    let m = read_manifest(&dataset).with_context(|| {
        format!(
            "dataset of run {} (pass --dataset if it moved)",
            run.display()
        )
    })?;
    let identity = (m.simulator.clone(), m.preset.clone(), m.seed, m.n);
    if identity != info.dataset_identity {
        bail!(
            "{} is not the dataset run {} was trained on ({:?} vs {:?})",
            dataset.display(),
            run.display(),
            identity,
            info.dataset_identity
        );
    }
    Ok(dataset)
}

/// Draws `n` samples per observation of `obs` in chunks (see the module docs).
pub fn sample_chunked(
    posterior: &Posterior,
    obs: &crate::npe::Observations,
    n: usize,
    seed: u64,
    bar: &indicatif::ProgressBar,
) -> Result<Samples> {
    let d = posterior.dim();
    let mut out = Samples {
        n_obs: obs.n,
        n_samples: n,
        dim: d,
        theta: Vec::with_capacity(obs.n * n * d),
        log_prob: Vec::with_capacity(obs.n * n),
    };
    for start in (0..obs.n).step_by(SAMPLE_CHUNK) {
        let rows: Vec<usize> = (start..(start + SAMPLE_CHUNK).min(obs.n)).collect();
        let s = posterior.sample(&obs.select(&rows), n, derive_seed(&[seed, start as u64]))?;
        out.theta.extend_from_slice(&s.theta);
        out.log_prob.extend_from_slice(&s.log_prob);
        bar.inc(rows.len() as u64);
    }
    Ok(out)
}

fn progress_bar(len: u64, show: bool) -> indicatif::ProgressBar {
    let bar = if show {
        indicatif::ProgressBar::new(len)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{prefix} [{bar:30}] {pos}/{len} cases {msg} ({elapsed}, eta {eta})",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    bar
}

/// Evaluates every trained model of `run`, writes the per-model and summary files
/// into `out`, and returns everything for the figures and the report.
pub fn evaluate_run(run: &Path, out: &Path, opts: &EvalOptions) -> Result<RunEvaluation> {
    let max = crate::arg_limits::MAX_DRAWS;
    if !(2..=max).contains(&(opts.samples as u64)) {
        bail!("--samples must be 2 to {max}, got {}", opts.samples);
    }
    let info = read_run_info(run)?;
    let dataset = run_dataset(run, &info, opts.dataset.as_deref())?;
    let split = Split::read(&run.join("split.json"))?;
    let held_out = match opts.split {
        EvalSplit::Test => &split.test,
        EvalSplit::Val => &split.val,
    };
    let mut wanted = held_out.clone();
    if let Some(k) = opts.max_test {
        wanted.truncate(k);
    }
    let kinds: Vec<SignalKind> = SignalKind::ALL
        .into_iter()
        .filter(|k| info.combos.iter().any(|c| c.signals().contains(k)))
        .collect();
    eprintln!(
        "evaluate: loading {} {} records of {}",
        wanted.len(),
        opts.split.name(),
        dataset.display()
    );
    let records = load_records_with(&dataset, &wanted, &kinds, opts.sensor)?;
    let sensor = MeasurementConfig {
        model: if opts.sensor {
            MeasurementKind::Sensor
        } else {
            MeasurementKind::Off
        },
        ranges: SensorRanges::default(),
    };
    if records.is_empty() {
        bail!("{}: no usable {} records", run.display(), opts.split.name());
    }
    let d = records.n_biomarkers;
    let n = records.len();
    let rows: Vec<usize> = (0..n).collect();
    let truth = records.biomarkers.clone();
    let prior_var: Vec<f64> = (0..d)
        .map(|j| {
            let col: Vec<f64> = (0..n).map(|i| truth[i * d + j]).collect();
            let s = metrics::mean_sd(&col).1;
            s * s
        })
        .collect();

    let mut models = Vec::new();
    let mut missing = Vec::new();
    let mut training = BTreeMap::new();
    let mut reused_models = 0usize;
    let mut jobs: Vec<(Combo, u64, PathBuf)> = Vec::new();
    for combo in &info.combos {
        for k in 0..info.seeds {
            let dir = model_dir(run, combo, k);
            if dir.join("model.json").is_file() && dir.join("model.bpk").is_file() {
                jobs.push((combo.clone(), k, dir));
            } else {
                missing.push(format!("{combo}/seed{k}"));
            }
        }
    }
    if jobs.is_empty() {
        bail!("{}: no trained model found", run.display());
    }
    let bar = progress_bar((jobs.len() * n) as u64, opts.progress);
    for (combo, k, dir) in &jobs {
        bar.set_prefix(format!("{combo} seed{k}"));
        if let Ok(o) =
            read_json::<crate::npe::TrainOutcome>(&dir.join(crate::npe::train::files::METRICS))
        {
            training.insert(format!("{combo}/seed{k}"), (o.epochs, o.early_stopped));
        }
        let sha = sha256_file(&dir.join("model.bpk"))?;
        let cache = out
            .join(combo.name())
            .join(format!("seed{k}"))
            .join("metrics.json");
        if let Ok(prev) = read_json::<ModelMetrics>(&cache)
            && prev.version == METRICS_VERSION
            && prev.model_sha256 == sha
            && prev.eval_seed == opts.seed
            && prev.metrics.n_samples == opts.samples
            && prev.test_index == records.index
            && prev.sensor == opts.sensor
        {
            bar.inc(n as u64);
            models.push(prev);
            reused_models += 1;
            continue;
        }
        let started = Instant::now();
        let post = Posterior::load(dir)?;
        if post.dim() != d {
            bail!(
                "{}: model has {} biomarkers, dataset {d}",
                dir.display(),
                post.dim()
            );
        }
        let offset = post.meta().eval_offset.min(records.max_offset);
        let kinds = post.combo().signals().to_vec();
        let obs = post.observations_as(&records, &rows, offset, |r| {
            opts.sensor
                .then(|| draw_all(&sensor, &kinds, opts.seed, records.index[r]))
        })?;
        let samples = sample_chunked(&post, &obs, opts.samples, opts.seed, &bar)?;
        let mm = compute_metrics(
            &samples,
            &truth,
            &prior_var,
            post.biomarker_names(),
            post.biomarker_units(),
            opts,
        );
        let result = ModelMetrics {
            version: METRICS_VERSION,
            combo: combo.name(),
            seed_index: *k,
            train_seed: post.meta().seed,
            model_sha256: sha,
            eval_seed: opts.seed,
            eval_offset: offset,
            test_index: records.index.clone(),
            seconds: started.elapsed().as_secs_f64(),
            sensor: opts.sensor,
            metrics: mm,
        };
        write_json(&cache, &result)?;
        models.push(result);
    }
    bar.finish_and_clear();
    let pair = pair_plot_data(run, &records, &models, opts)?;
    let summary = Summary {
        run: run.display().to_string(),
        dataset: dataset.display().to_string(),
        dataset_identity: info.dataset_identity.clone(),
        config: info.config.clone(),
        split: opts.split,
        n_test: n,
        n_test_split: held_out.len(),
        rejected_test: records.rejected.len(),
        samples: opts.samples,
        seed: opts.seed,
        combos: summarise(&models),
        missing,
        training,
    };
    let ev = RunEvaluation {
        summary,
        models,
        truth,
        pair,
        reused_models,
    };
    write_summary(out, &ev.summary)?;
    Ok(ev)
}

/// Per-combination summaries over seeds, in the paper's table order (other
/// combinations after).
pub fn summarise(models: &[ModelMetrics]) -> Vec<ComboSummary> {
    let mut names: Vec<String> = Vec::new();
    for n in Combo::ALL_NAMES {
        if models.iter().any(|m| m.combo == n) {
            names.push(n.to_string());
        }
    }
    for m in models {
        if !names.contains(&m.combo) {
            names.push(m.combo.clone());
        }
    }
    names
        .iter()
        .map(|name| {
            let ms: Vec<&Metrics> = models
                .iter()
                .filter(|m| &m.combo == name)
                .map(|m| &m.metrics)
                .collect();
            let first = ms[0];
            let d = first.biomarkers.len();
            let col =
                |f: &dyn Fn(&Metrics) -> f64| -> Vec<f64> { ms.iter().map(|m| f(m)).collect() };
            let fig: Vec<usize> = super::FIGURE_BIOMARKERS
                .iter()
                .filter_map(|k| first.biomarkers.iter().position(|b| b == k))
                .collect();
            let per_biomarker = (0..d)
                .map(|j| {
                    let (mace_mean, mace_std) = metrics::mean_sd(&col(&|m| m.mace[j]));
                    let (r2_mean, r2_std) = metrics::mean_sd(&col(&|m| m.r2[j]));
                    BiomarkerSummary {
                        unit: first.units[j].clone(),
                        mace_mean,
                        mace_std,
                        mace_level_sd: metrics::mean_sd(&col(&|m| m.mace_level_sd[j])).0,
                        coverage_bias: metrics::mean_sd(&col(&|m| m.coverage_bias[j])).0,
                        r2_mean,
                        r2_std,
                        r2_pearson_mean: metrics::mean_sd(&col(&|m| m.r2_pearson[j])).0,
                        r2_median_mean: metrics::mean_sd(&col(&|m| m.r2_median[j])).0,
                        width90_mean: metrics::mean_sd(&col(&|m| m.width90_mean[j])).0,
                        width90_median: metrics::mean_sd(&col(&|m| m.width90_median[j])).0,
                        contraction: metrics::mean_sd(&col(&|m| m.contraction[j])).0,
                        sbc_p: metrics::median(&col(&|m| m.sbc_chi2[j].p_value)),
                        multimodal_fraction: metrics::mean_sd(&col(&|m| m.multimodal_fraction[j]))
                            .0,
                        coverage: (0..LEVELS.len())
                            .map(|k| metrics::mean_sd(&col(&|m| m.coverage[j][k])).0)
                            .collect(),
                    }
                })
                .collect();
            let (mace_mean, mace_std) = metrics::mean_sd(&col(&|m| m.mace_overall));
            let (r2_mean, r2_std) = metrics::mean_sd(&col(&|m| m.r2_overall));
            let (tarp_mean, tarp_std) = metrics::mean_sd(&col(&|m| m.tarp.mean_abs_dev));
            let na = first.tarp.alpha.len();
            let mut sbc_hist = first.sbc_hist.clone();
            for m in &ms[1..] {
                for (a, b) in sbc_hist.iter_mut().zip(&m.sbc_hist) {
                    for (x, y) in a.iter_mut().zip(b) {
                        *x += y;
                    }
                }
            }
            let multimodal_any = metrics::mean_sd(&col(&|m| {
                (0..m.n_test)
                    .filter(|&i| {
                        fig.iter()
                            .any(|&j| m.bimodality[j][i] > metrics::BIMODALITY_THRESHOLD)
                    })
                    .count() as f64
                    / m.n_test.max(1) as f64
            }))
            .0;
            ComboSummary {
                combo: name.clone(),
                seeds: ms.len(),
                biomarkers: first.biomarkers.clone(),
                per_biomarker,
                mace_mean,
                mace_std,
                r2_mean,
                r2_std,
                tarp_mean,
                tarp_std,
                tarp_max: metrics::mean_sd(&col(&|m| m.tarp.max_abs_dev)).0,
                tarp_signed: metrics::mean_sd(&col(&|m| m.tarp.mean_signed_dev)).0,
                tarp_alpha: first.tarp.alpha.clone(),
                tarp_ecp: (0..na)
                    .map(|k| metrics::mean_sd(&col(&|m| m.tarp.ecp[k])).0)
                    .collect(),
                contraction: metrics::mean_sd(&col(&|m| metrics::mean_sd(&m.contraction).0)).0,
                multimodal_any,
                sbc_hist,
                seconds: metrics::mean_sd(
                    &models
                        .iter()
                        .filter(|m| &m.combo == name)
                        .map(|m| m.seconds)
                        .collect::<Vec<_>>(),
                )
                .0,
            }
        })
        .collect()
}

/// Writes `metrics.json` (combo → biomarker → summary), `summary.json`, `summary.csv`.
pub fn write_summary(out: &Path, s: &Summary) -> Result<()> {
    let mut by_combo = MetricsByCombo::new();
    for c in &s.combos {
        let e = by_combo.entry(c.combo.clone()).or_default();
        for (k, b) in c.biomarkers.iter().zip(&c.per_biomarker) {
            e.insert(k.clone(), b.clone());
        }
    }
    write_json(&out.join("metrics.json"), &by_combo)?;
    write_json(&out.join("summary.json"), s)?;
    let f = |v: f64| {
        if v.is_finite() {
            format!("{v:.6}")
        } else {
            String::new()
        }
    };
    let mut csv = String::from(
        "combo,biomarker,unit,seeds,mace_mean,mace_std,mace_level_sd,coverage_bias,r2_mean,r2_std,r2_pearson_mean,width90_mean,width90_median,contraction,sbc_p,multimodal_fraction,tarp_mean,tarp_std,r2_median_mean\n",
    );
    for c in &s.combos {
        for (k, b) in c.biomarkers.iter().zip(&c.per_biomarker) {
            csv.push_str(&format!(
                "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},,,{}\n",
                c.combo,
                k,
                b.unit,
                c.seeds,
                f(b.mace_mean),
                f(b.mace_std),
                f(b.mace_level_sd),
                f(b.coverage_bias),
                f(b.r2_mean),
                f(b.r2_std),
                f(b.r2_pearson_mean),
                f(b.width90_mean),
                f(b.width90_median),
                f(b.contraction),
                f(b.sbc_p),
                f(b.multimodal_fraction),
                f(b.r2_median_mean),
            ));
        }
        csv.push_str(&format!(
            "{},all,,{},{},{},,,{},{},,,,{},,{},{},{},\n",
            c.combo,
            c.seeds,
            f(c.mace_mean),
            f(c.mace_std),
            f(c.r2_mean),
            f(c.r2_std),
            f(c.contraction),
            f(c.multimodal_any),
            f(c.tarp_mean),
            f(c.tarp_std),
        ));
    }
    let p = out.join("summary.csv");
    std::fs::write(&p, csv).with_context(|| format!("cannot write {}", p.display()))
}

/// Chooses the Figure-5 case and draws its posteriors.
///
/// Criterion: among the test cases, the one whose ppg+apw (seed 0) posterior has the
/// largest bimodality coefficient over the five figure biomarkers (ties: lowest
/// index). Without a ppg+apw model, the first of ppg+apw+bcg, ppg present is used.
fn pair_plot_data(
    run: &Path,
    records: &Records,
    models: &[ModelMetrics],
    opts: &EvalOptions,
) -> Result<Option<PairPlot>> {
    let shown_combos = ["ppg", "ppg+apw", "ppg+apw+bcg"];
    let Some(pick) = ["ppg+apw", "ppg+apw+bcg", "ppg"]
        .iter()
        .find_map(|c| models.iter().find(|m| m.combo == *c && m.seed_index == 0))
    else {
        return Ok(None);
    };
    let names = &pick.metrics.biomarkers;
    let fig: Vec<usize> = super::FIGURE_BIOMARKERS
        .iter()
        .filter_map(|k| names.iter().position(|b| b == k))
        .collect();
    let mut best = (0usize, f64::NEG_INFINITY);
    for i in 0..pick.metrics.n_test {
        let v = fig
            .iter()
            .map(|&j| pick.metrics.bimodality[j][i])
            .filter(|v| v.is_finite())
            .fold(f64::NEG_INFINITY, f64::max);
        if v > best.1 {
            best = (i, v);
        }
    }
    let case = best.0;
    let d = records.n_biomarkers;
    let mut draws = Vec::new();
    for c in shown_combos {
        let Ok(combo) = Combo::parse(c) else { continue };
        let dir = model_dir(run, &combo, 0);
        if !dir.join("model.bpk").is_file() {
            continue;
        }
        let post = Posterior::load(&dir)?;
        let offset = post.meta().eval_offset.min(records.max_offset);
        let obs = post.observations(records, &[case], offset)?;
        let s = post.sample(&obs, opts.samples, derive_seed(&[opts.seed, 0xF165]))?;
        let v: Vec<f64> = s
            .of(0)
            .chunks_exact(d)
            .flat_map(|row| fig.iter().map(|&j| row[j]).collect::<Vec<_>>())
            .collect();
        draws.push((c.to_string(), v));
    }
    Ok(Some(PairPlot {
        case,
        record: records.index[case],
        criterion: format!(
            "largest bimodality coefficient (Sarle) over CO, HR, MAP, SVR, LV EF of the {} seed-0 posterior: {:.3} (> 5/9 suggests multimodality)",
            pick.combo, best.1
        ),
        biomarkers: fig.iter().map(|&j| names[j].clone()).collect(),
        truth: fig.iter().map(|&j| records.theta(case)[j]).collect(),
        draws,
    }))
}
