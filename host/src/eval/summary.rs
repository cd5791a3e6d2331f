//! Summaries over seeds: per combination and biomarker, the means and spreads of every
//! metric across the models of a run, written as `metrics.json` (combination →
//! biomarker → summary), `summary.json` and `summary.csv`.

use super::cache::ModelMetrics;
use super::metrics::{self, LEVELS, Metrics};
use super::nan;
use crate::npe::Combo;
use crate::npe::data::EvalSplit;
use crate::util::write_json;
use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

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

/// An evaluation's `metrics.json`: combination → biomarker → summary over seeds.
pub type MetricsByCombo = BTreeMap<String, BTreeMap<String, BiomarkerSummary>>;

/// Reads the `metrics.json` of the evaluation directory `eval`.
pub fn read_metrics(eval: &Path) -> Result<MetricsByCombo> {
    crate::util::read_json(&eval.join("metrics.json"))
        .with_context(|| format!("{} is not an evaluation", eval.display()))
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
