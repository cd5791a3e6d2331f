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
//!
//! The per-model cache is [`super::cache`], the summaries over seeds [`super::summary`].

use super::cache::{CacheKey, METRICS_VERSION, ModelMetrics, cache_path, reuse};
use super::metrics::{self, MetricOptions, compute_metrics};
use super::summary::{Summary, summarise, write_summary};
use crate::npe::data::{EvalSplit, Records, Split, load_records_with};
use crate::npe::measurement::{MeasurementConfig, MeasurementKind, SensorRanges, draw_all};
use crate::npe::run::{model_dir, read_run_info, run_dataset};
use crate::npe::{Combo, Posterior, Samples};
use crate::util::rng::derive_seed;
use crate::util::{sha256_file, write_json};
use anyhow::{Result, bail};
use cardiotwin_shared::SignalKind;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Test cases per sampling call.
pub const SAMPLE_CHUNK: usize = 32;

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

impl EvalOptions {
    /// What [`compute_metrics`] takes from these options.
    pub fn metric_options(&self) -> MetricOptions {
        MetricOptions {
            sbc_bins: self.sbc_bins,
            tarp_levels: self.tarp_levels,
            seed: self.seed,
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
    let held_out = split.held_out(opts.split);
    let mut wanted = held_out.to_vec();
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
        if let Ok(o) = crate::util::read_json::<crate::npe::TrainOutcome>(
            &dir.join(crate::npe::train::files::METRICS),
        ) {
            training.insert(format!("{combo}/seed{k}"), (o.epochs, o.early_stopped));
        }
        let sha = sha256_file(&dir.join("model.bpk"))?;
        let cache = cache_path(out, combo, *k);
        let key = CacheKey {
            model_sha256: &sha,
            eval_seed: opts.seed,
            n_samples: opts.samples,
            test_index: &records.index,
            sensor: opts.sensor,
        };
        if let Some(prev) = reuse(&cache, &key) {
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
            &opts.metric_options(),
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
