//! `report.md`: our tables beside the paper's reported numbers, the figures, and
//! findings computed from the numbers.
//!
//! The paper's numbers are `host/data/paper_results.toml` (Tables 2 and 3 of the seed
//! text, §III), compiled into the binary.

use super::evaluate::{EvalOptions, RunEvaluation, evaluate_run};
use super::figures::{self, BarMetric, FIG3_PAIRS};
use super::metrics::{BIMODALITY_THRESHOLD, mean_sd};
use super::summary::{ComboSummary, Summary};
use super::{FIGURE_BIOMARKERS, display_name};
use crate::npe::data::EvalSplit;
use anyhow::{Context, Result};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// `host/data/paper_results.toml`, as compiled in.
pub const PAPER_RESULTS_TOML: &str = include_str!("../../data/paper_results.toml");

/// Where the paper's numbers come from.
#[derive(Debug, Clone, Deserialize)]
pub struct PaperSource {
    /// The seed text.
    pub file: String,
    /// Combinations in table order.
    pub combos: Vec<String>,
    /// Biomarker keys in table order.
    pub biomarkers: Vec<String>,
}

/// The paper's Tables 2 (MACE) and 3 (R²): combo → biomarker → [mean, sd].
#[derive(Debug, Clone, Deserialize)]
pub struct PaperResults {
    /// Provenance.
    pub source: PaperSource,
    /// Table 2.
    pub mace: BTreeMap<String, BTreeMap<String, [f64; 2]>>,
    /// Table 3.
    pub r2: BTreeMap<String, BTreeMap<String, [f64; 2]>>,
    /// Bold (best) combinations per row of Table 2.
    pub mace_bold: BTreeMap<String, Vec<String>>,
    /// Bold combinations per row of Table 3.
    pub r2_bold: BTreeMap<String, Vec<String>>,
}

impl PaperResults {
    /// Parses the compiled-in table file.
    pub fn load() -> Result<Self> {
        toml::from_str(PAPER_RESULTS_TOML).context("host/data/paper_results.toml is not valid")
    }

    /// Table 2 entry.
    pub fn mace_of(&self, combo: &str, key: &str) -> Option<[f64; 2]> {
        self.mace.get(combo)?.get(key).copied()
    }

    /// Table 3 entry.
    pub fn r2_of(&self, combo: &str, key: &str) -> Option<[f64; 2]> {
        self.r2.get(combo)?.get(key).copied()
    }
}

/// One pipeline stage's wall time (from `reproduce`).
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct StageTime {
    /// Stage name.
    pub stage: String,
    /// Wall seconds in the invocation that ran it.
    pub seconds: f64,
    /// Reused from an earlier invocation (outputs were complete).
    pub reused: bool,
    /// What it did.
    pub detail: String,
}

/// Extra context for the report.
#[derive(Debug, Clone, Default)]
pub struct ReportContext {
    /// Title line.
    pub title: String,
    /// Notes listed under the header (e.g. the quick preset's reductions).
    pub notes: Vec<String>,
    /// Stage times (reproduce).
    pub stages: Vec<StageTime>,
}

fn fmt(v: f64, prec: usize) -> String {
    if v.is_finite() {
        format!("{v:.prec$}")
    } else {
        "—".into()
    }
}

fn pm(m: f64, sd: f64, prec: usize) -> String {
    if sd.is_finite() {
        format!("{}±{}", fmt(m, prec), fmt(sd, prec))
    } else {
        fmt(m, prec)
    }
}

/// Writes every figure of `ev` into `out`; returns the file names written.
pub fn write_figures(out: &Path, ev: &RunEvaluation) -> Result<Vec<String>> {
    let s = &ev.summary;
    let mut written = Vec::new();
    figures::coverage_curves(&out.join("fig3_coverage.png"), s, &FIGURE_BIOMARKERS)?;
    written.push("fig3_coverage.png".to_string());
    if let Some(first) = s.combos.first() {
        let all: Vec<&str> = first.biomarkers.iter().map(|b| b.as_str()).collect();
        figures::coverage_curves(&out.join("fig3_coverage_all.png"), s, &all)?;
        written.push("fig3_coverage_all.png".into());
    }
    figures::coverage_by_combo(&out.join("coverage_by_combo.png"), s)?;
    written.push("coverage_by_combo.png".into());
    let combos: Vec<String> = s.combos.iter().map(|c| c.combo.clone()).collect();
    figures::width_boxes(
        &out.join("fig4_widths.png"),
        &ev.models,
        &combos,
        &FIGURE_BIOMARKERS,
    )?;
    written.push("fig4_widths.png".into());
    if let Some(p) = &ev.pair {
        figures::pair_plot(&out.join("fig5_pairplot.png"), p)?;
        written.push("fig5_pairplot.png".into());
    }
    figures::metric_bars(&out.join("mace_bars.png"), s, BarMetric::Mace)?;
    figures::metric_bars(&out.join("r2_bars.png"), s, BarMetric::R2)?;
    figures::tarp_curves(&out.join("tarp.png"), s)?;
    figures::sbc_histograms(&out.join("sbc.png"), s, &FIGURE_BIOMARKERS)?;
    written.extend(["mace_bars.png", "r2_bars.png", "tarp.png", "sbc.png"].map(String::from));
    Ok(written)
}

fn combo<'a>(s: &'a Summary, name: &str) -> Option<&'a ComboSummary> {
    s.combos.iter().find(|c| c.combo == name)
}

/// Which table a comparison is about.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Table {
    Mace,
    R2,
}

fn ours(c: &ComboSummary, j: usize, t: Table) -> (f64, f64) {
    let b = &c.per_biomarker[j];
    match t {
        Table::Mace => (b.mace_mean, b.mace_std),
        Table::R2 => (b.r2_mean, b.r2_std),
    }
}

fn side_by_side(out: &mut String, s: &Summary, paper: &PaperResults, t: Table) {
    let (prec, better_low) = match t {
        Table::Mace => (4, true),
        Table::R2 => (3, false),
    };
    let Some(first) = s.combos.first() else {
        return;
    };
    let _ = write!(out, "| biomarker |");
    for c in &s.combos {
        let _ = write!(out, " {} |", c.combo);
    }
    out.push('\n');
    let _ = write!(out, "|---|");
    for _ in &s.combos {
        out.push_str("---|");
    }
    out.push('\n');
    for (j, key) in first.biomarkers.iter().enumerate() {
        let vals: Vec<f64> = s.combos.iter().map(|c| ours(c, j, t).0).collect();
        let best =
            vals.iter()
                .copied()
                .filter(|v| v.is_finite())
                .fold(None, |b: Option<f64>, v| {
                    Some(match b {
                        None => v,
                        Some(b) if better_low => b.min(v),
                        Some(b) => b.max(v),
                    })
                });
        let _ = write!(out, "| {} |", display_name(key));
        for (c, v) in s.combos.iter().zip(&vals) {
            let (m, sd) = ours(c, j, t);
            let mut cell = pm(m, sd, prec);
            if Some(*v) == best {
                cell = format!("**{cell}**");
            }
            let p = match t {
                Table::Mace => paper.mace_of(&c.combo, key),
                Table::R2 => paper.r2_of(&c.combo, key),
            };
            let bold = match t {
                Table::Mace => paper.mace_bold.get(key),
                Table::R2 => paper.r2_bold.get(key),
            }
            .is_some_and(|b| b.contains(&c.combo));
            if let Some([pmu, psd]) = p {
                let pcell = pm(pmu, psd, prec);
                let delta = if m.is_finite() {
                    format!("{:+.prec$}", m - pmu)
                } else {
                    "—".into()
                };
                let _ = write!(
                    out,
                    " {cell}<br>paper {}{}{}<br>Δ {delta} |",
                    if bold { "**" } else { "" },
                    pcell,
                    if bold { "**" } else { "" },
                );
            } else {
                let _ = write!(out, " {cell} |");
            }
        }
        out.push('\n');
    }
}

/// Agreement of one table with the paper: cells compared, cells within the paper's
/// ± (or within 2×), mean |Δ|, and the sign balance of Δ.
struct Agreement {
    cells: usize,
    within1: usize,
    within2: usize,
    mean_abs: f64,
    ours_better: usize,
}

fn agreement(s: &Summary, paper: &PaperResults, t: Table) -> Agreement {
    let mut a = Agreement {
        cells: 0,
        within1: 0,
        within2: 0,
        mean_abs: 0.0,
        ours_better: 0,
    };
    let mut diffs = Vec::new();
    for c in &s.combos {
        for (j, key) in c.biomarkers.iter().enumerate() {
            let p = match t {
                Table::Mace => paper.mace_of(&c.combo, key),
                Table::R2 => paper.r2_of(&c.combo, key),
            };
            let (m, _) = ours(c, j, t);
            if let Some([pmu, psd]) = p
                && m.is_finite()
            {
                let d = m - pmu;
                a.cells += 1;
                let tol = psd.max(match t {
                    Table::Mace => 1e-4,
                    Table::R2 => 1e-3,
                });
                if d.abs() <= tol {
                    a.within1 += 1;
                }
                if d.abs() <= 2.0 * tol {
                    a.within2 += 1;
                }
                if (t == Table::Mace && d < 0.0) || (t == Table::R2 && d > 0.0) {
                    a.ours_better += 1;
                }
                diffs.push(d.abs());
            }
        }
    }
    a.mean_abs = mean_sd(&diffs).0;
    a
}

/// The posterior median's R² beside the mode's, per combination: how much of the
/// R² gap is the point estimate rather than the posterior.
fn median_vs_mode(r: &mut String, s: &Summary) {
    r.push_str("### R² of the posterior median (a diagnostic the paper lacks)\n\nThe mode above is the paper's point estimate: the draw with the highest model density. Where the flow's density is sharply peaked, which draw that is depends on the peaks more than on the bulk of the posterior, so the mode scatters more than the posterior's centre. The marginal median of the same draws:\n\n| combo | mean R² (mode) | mean R² (median) | R² ≥ 0.9 (mode) | R² ≥ 0.9 (median) | median higher on |\n|---|---|---|---|---|---|\n");
    for c in &s.combos {
        let pairs: Vec<(f64, f64)> = c
            .per_biomarker
            .iter()
            .map(|b| (b.r2_mean, b.r2_median_mean))
            .filter(|(a, b)| a.is_finite() && b.is_finite())
            .collect();
        if pairs.is_empty() {
            continue;
        }
        let n = pairs.len() as f64;
        let _ = writeln!(
            r,
            "| {} | {:.3} | {:.3} | {} | {} | {} of {} |",
            c.combo,
            pairs.iter().map(|p| p.0).sum::<f64>() / n,
            pairs.iter().map(|p| p.1).sum::<f64>() / n,
            pairs.iter().filter(|p| p.0 >= 0.9).count(),
            pairs.iter().filter(|p| p.1 >= 0.9).count(),
            pairs.iter().filter(|p| p.1 > p.0).count(),
            pairs.len()
        );
    }
    r.push_str("\nPer biomarker: `r2_median_mean` in `summary.csv` and `summary.json`.\n\n");
}

fn findings(out: &mut String, ev: &RunEvaluation, paper: &PaperResults) {
    let s = &ev.summary;
    let Some(first) = s.combos.first() else {
        return;
    };
    let keys = &first.biomarkers;
    out.push_str("## Findings (computed from the numbers above)\n\n");
    // BCG effect per pair.
    for (a, b) in FIG3_PAIRS {
        let (Some(ca), Some(cb)) = (combo(s, a), combo(s, b)) else {
            continue;
        };
        let (mut r2_up, mut mace_down, mut width_down, mut n) = (0, 0, 0, 0);
        let mut r2_worse = Vec::new();
        let mut mace_worse = Vec::new();
        for (j, key) in keys.iter().enumerate() {
            let (pa, pb) = (&ca.per_biomarker[j], &cb.per_biomarker[j]);
            if !(pa.r2_mean.is_finite() && pb.r2_mean.is_finite()) {
                continue;
            }
            n += 1;
            if pb.r2_mean > pa.r2_mean {
                r2_up += 1;
            } else {
                r2_worse.push(display_name(key));
            }
            if pb.mace_mean < pa.mace_mean {
                mace_down += 1;
            } else {
                mace_worse.push(display_name(key));
            }
            if pb.width90_median < pa.width90_median {
                width_down += 1;
            }
        }
        let _ = writeln!(
            out,
            "- **{a} → {b}** (adding BCG): R² higher for {r2_up}/{n} biomarkers{}; MACE lower for {mace_down}/{n}{}; median 90 % width smaller for {width_down}/{n}. Overall MACE {} → {}, mean R² {} → {}.",
            if r2_worse.is_empty() {
                String::new()
            } else {
                format!(" (not: {})", r2_worse.join(", "))
            },
            if mace_worse.is_empty() {
                String::new()
            } else {
                format!(" (not: {})", mace_worse.join(", "))
            },
            fmt(ca.mace_mean, 4),
            fmt(cb.mace_mean, 4),
            fmt(ca.r2_mean, 3),
            fmt(cb.r2_mean, 3),
        );
    }
    // Best combination per biomarker vs the paper's bold.
    let mut same_r2 = 0;
    let mut same_mace = 0;
    let mut best_r2_counts: BTreeMap<String, usize> = BTreeMap::new();
    let mut best_mace_counts: BTreeMap<String, usize> = BTreeMap::new();
    for (j, key) in keys.iter().enumerate() {
        let best_r2 = s
            .combos
            .iter()
            .filter(|c| c.per_biomarker[j].r2_mean.is_finite())
            .max_by(|x, y| {
                x.per_biomarker[j]
                    .r2_mean
                    .total_cmp(&y.per_biomarker[j].r2_mean)
            });
        let best_mace = s
            .combos
            .iter()
            .filter(|c| c.per_biomarker[j].mace_mean.is_finite())
            .min_by(|x, y| {
                x.per_biomarker[j]
                    .mace_mean
                    .total_cmp(&y.per_biomarker[j].mace_mean)
            });
        if let Some(c) = best_r2 {
            *best_r2_counts.entry(c.combo.clone()).or_default() += 1;
            if paper.r2_bold.get(key).is_some_and(|b| b.contains(&c.combo)) {
                same_r2 += 1;
            }
        }
        if let Some(c) = best_mace {
            *best_mace_counts.entry(c.combo.clone()).or_default() += 1;
            if paper
                .mace_bold
                .get(key)
                .is_some_and(|b| b.contains(&c.combo))
            {
                same_mace += 1;
            }
        }
    }
    let counts = |m: &BTreeMap<String, usize>| {
        let mut v: Vec<_> = m.iter().collect();
        v.sort_by(|a, b| b.1.cmp(a.1));
        v.iter()
            .map(|(c, n)| format!("{c} {n}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let _ = writeln!(
        out,
        "- Best R² per biomarker: {} (the paper's bold combination for {same_r2}/{} rows). Best MACE: {} (paper's bold for {same_mace}/{}).",
        counts(&best_r2_counts),
        keys.len(),
        counts(&best_mace_counts),
        keys.len()
    );
    // Over/under-confidence.
    for c in &s.combos {
        let over = c
            .per_biomarker
            .iter()
            .filter(|b| b.coverage_bias < -0.01)
            .count();
        let under = c
            .per_biomarker
            .iter()
            .filter(|b| b.coverage_bias > 0.01)
            .count();
        let _ = write!(
            out,
            "{}",
            if c.combo == s.combos[0].combo {
                "- Calibration direction (mean Ĉ(c) − c beyond ±0.01; < 0 over-confident): "
            } else {
                "; "
            }
        );
        let _ = write!(
            out,
            "{} {over} over / {under} under-confident, TARP signed {}",
            c.combo,
            fmt(c.tarp_signed, 3)
        );
    }
    out.push_str(".\n");
    // Multimodality.
    let mm: Vec<String> = s
        .combos
        .iter()
        .map(|c| format!("{} {:.0} %", c.combo, 100.0 * c.multimodal_any))
        .collect();
    let _ = writeln!(
        out,
        "- Multimodality: fraction of test cases with a bimodality coefficient > {:.3} in any of CO, HR, MAP, SVR, LV EF: {}. (A coarse indicator: strongly skewed unimodal marginals can exceed it, and two modes that are not well separated, or of very unequal weight, stay below it.)",
        BIMODALITY_THRESHOLD,
        mm.join(", ")
    );
    // Widths claim of the paper (Fig. 4).
    if let Some(full) = combo(s, "ppg+apw+bcg") {
        let mut smallest = 0;
        let mut n = 0;
        for key in FIGURE_BIOMARKERS {
            let Some(j) = keys.iter().position(|k| k == key) else {
                continue;
            };
            n += 1;
            let w = full.per_biomarker[j].width90_median;
            if s.combos.iter().all(|c| {
                c.per_biomarker[j].width90_median.is_nan() || c.per_biomarker[j].width90_median >= w
            }) {
                smallest += 1;
            }
        }
        let _ = writeln!(
            out,
            "- Fig. 4 claim (ppg+apw+bcg has the smallest widths for the five biomarkers): smallest median 90 % width for {smallest}/{n} here."
        );
    }
    // Agreement with the paper.
    for (t, name) in [(Table::Mace, "Table 2 (MACE)"), (Table::R2, "Table 3 (R²)")] {
        let a = agreement(s, paper, t);
        if a.cells == 0 {
            continue;
        }
        let _ = writeln!(
            out,
            "- {name} vs the paper: {} cells; within the paper's ± in {} and within 2× ± in {}; mean |Δ| {}; ours better in {}/{}.",
            a.cells,
            a.within1,
            a.within2,
            fmt(a.mean_abs, 4),
            a.ours_better,
            a.cells
        );
    }
    // The paper's Table-2 ±.
    let ours_level_sd: Vec<f64> = s
        .combos
        .iter()
        .flat_map(|c| c.per_biomarker.iter().map(|b| b.mace_level_sd))
        .collect();
    let ours_seed_sd: Vec<f64> = s
        .combos
        .iter()
        .flat_map(|c| c.per_biomarker.iter().map(|b| b.mace_std))
        .collect();
    let paper_sd: Vec<f64> = paper
        .mace
        .values()
        .flat_map(|m| m.values().map(|v| v[1]))
        .collect();
    let paper_mean: Vec<f64> = paper
        .mace
        .values()
        .flat_map(|m| m.values().map(|v| v[0]))
        .collect();
    let our_mean = mean_sd(
        &s.combos
            .iter()
            .flat_map(|c| c.per_biomarker.iter().map(|b| b.mace_mean))
            .collect::<Vec<_>>(),
    )
    .0;
    let r_paper = mean_sd(&paper_sd).0 / mean_sd(&paper_mean).0;
    let r_level = mean_sd(&ours_level_sd).0 / our_mean;
    let r_seed = mean_sd(&ours_seed_sd).0 / our_mean;
    let verdict = if !r_seed.is_finite() {
        format!(
            "with one seed there is no spread over seeds to compare; the spread over levels gives {}",
            fmt(r_level, 2)
        )
    } else if (r_paper - r_level).abs() < (r_paper - r_seed).abs() {
        format!(
            "the paper's ratio is closer to our spread over levels ({}) than over seeds ({})",
            fmt(r_level, 2),
            fmt(r_seed, 2)
        )
    } else {
        format!(
            "the paper's ratio is closer to our spread over seeds ({}) than over levels ({})",
            fmt(r_seed, 2),
            fmt(r_level, 2)
        )
    };
    let _ = writeln!(
        out,
        "- What is the paper's Table-2 \"±\"? It is not defined in the paper. Paper: mean sd {} for mean MACE {} (sd/mean {}). Ours: sd over seeds {}, sd of |Ĉ(c) − c| over the 9 levels {}, for mean MACE {}; {verdict}.",
        fmt(mean_sd(&paper_sd).0, 4),
        fmt(mean_sd(&paper_mean).0, 4),
        fmt(r_paper, 2),
        fmt(mean_sd(&ours_seed_sd).0, 4),
        fmt(mean_sd(&ours_level_sd).0, 4),
        fmt(our_mean, 4),
    );
    out.push('\n');
}

/// Writes `out/report.md` (figures must already be written) and returns its path.
pub fn write_report(out: &Path, ev: &RunEvaluation, ctx: &ReportContext) -> Result<PathBuf> {
    let paper = PaperResults::load()?;
    let s = &ev.summary;
    let mut r = String::new();
    let _ = writeln!(
        r,
        "# {}\n",
        if ctx.title.is_empty() {
            "cardiotwin evaluation"
        } else {
            &ctx.title
        }
    );
    let (sim, preset, pseed, n) = &s.dataset_identity;
    let seeds = s.combos.iter().map(|c| c.seeds).max().unwrap_or(0);
    let _ = writeln!(
        r,
        "- Run `{}`, dataset `{}` ({sim}, preset `{preset}`, prior seed {pseed}, {n} simulations), training config `{}`.",
        s.run, s.dataset, s.config
    );
    let set = match s.split {
        EvalSplit::Test => "Test set",
        EvalSplit::Val => {
            "**Validation set** (training used it for early stopping and the rate plateau: these numbers are for choosing settings, not results)"
        }
    };
    let _ = writeln!(
        r,
        "- {set}: {} cases evaluated ({} in the split, {} rejected by preprocessing); {} posterior draws per case, sampling seed {}; {} seed(s) per combination.",
        s.n_test, s.n_test_split, s.rejected_test, s.samples, s.seed, seeds
    );
    if !s.training.is_empty() {
        let epochs: Vec<f64> = s.training.values().map(|(e, _)| *e as f64).collect();
        let stopped = s.training.values().filter(|(_, e)| *e).count();
        let _ = writeln!(
            r,
            "- Training: {} models, {}–{} epochs (mean {}), {} early-stopped.",
            s.training.len(),
            epochs.iter().copied().fold(f64::INFINITY, f64::min),
            epochs.iter().copied().fold(0.0, f64::max),
            fmt(mean_sd(&epochs).0, 1),
            stopped
        );
    }
    if !s.missing.is_empty() {
        let _ = writeln!(
            r,
            "- **Missing models** (not trained): {}.",
            s.missing.join(", ")
        );
    }
    for n in &ctx.notes {
        let _ = writeln!(r, "- {n}");
    }
    let _ = writeln!(
        r,
        "- Paper numbers: `host/data/paper_results.toml`, transcribed from Tables 2 and 3 of `{}` (§III). The paper's Figures 3–5 have no data in the text, so they are compared qualitatively only.\n",
        paper.source.file
    );
    if !ctx.stages.is_empty() {
        r.push_str("## Stage times\n\n| stage | wall s | reused | what |\n|---|---:|---|---|\n");
        for st in &ctx.stages {
            let _ = writeln!(
                r,
                "| {} | {:.1} | {} | {} |",
                st.stage,
                st.seconds,
                if st.reused { "yes" } else { "no" },
                st.detail
            );
        }
        let total: f64 = ctx.stages.iter().map(|s| s.seconds).sum();
        let _ = writeln!(r, "| total | {total:.1} | | |\n");
    }
    r.push_str("## Overview (mean ± sd over seeds)\n\n| combo | seeds | MACE (mean over biomarkers) | R² (mean over biomarkers) | TARP mean abs dev | TARP max dev | contraction | multimodal cases | s/model |\n|---|---:|---|---|---|---|---|---|---:|\n");
    for c in &s.combos {
        let _ = writeln!(
            r,
            "| {} | {} | {} | {} | {} | {} | {} | {:.0} % | {:.1} |",
            c.combo,
            c.seeds,
            pm(c.mace_mean, c.mace_std, 4),
            pm(c.r2_mean, c.r2_std, 3),
            pm(c.tarp_mean, c.tarp_std, 3),
            fmt(c.tarp_max, 3),
            fmt(c.contraction, 3),
            100.0 * c.multimodal_any,
            c.seconds
        );
    }
    r.push_str("\n## Table 2 — MACE (ours, bold = best of row; paper below, its bold = its best; Δ = ours − paper)\n\n");
    side_by_side(&mut r, s, &paper, Table::Mace);
    r.push_str("\n![MACE](mace_bars.png)\n\n## Table 3 — R² of the posterior mode (highest-density draw) vs truth\n\n");
    side_by_side(&mut r, s, &paper, Table::R2);
    r.push_str("\nR² here is the coefficient of determination 1 − SS_res/SS_tot. The squared correlation (what a regression line gives) is in `summary.csv` (`r2_pearson_mean`); it is never lower.\n\n![R²](r2_bars.png)\n\n");
    median_vs_mode(&mut r, s);
    r.push_str("## Figure 3 — coverage curves\n\n![Fig. 3](fig3_coverage.png)\n\nAll 13 biomarkers in the same layout: [fig3_coverage_all.png](fig3_coverage_all.png); every combination (bcg alone included) per biomarker: [coverage_by_combo.png](coverage_by_combo.png).\n\n");
    r.push_str("## Figure 4 — 90 % credible-interval widths\n\n![Fig. 4](fig4_widths.png)\n\n| biomarker | unit |");
    for c in &s.combos {
        let _ = write!(r, " {} |", c.combo);
    }
    r.push_str("\n|---|---|");
    for _ in &s.combos {
        r.push_str("---|");
    }
    r.push('\n');
    if let Some(first) = s.combos.first() {
        for (j, key) in first.biomarkers.iter().enumerate() {
            let _ = write!(
                r,
                "| {} | {} |",
                display_name(key),
                first.per_biomarker[j].unit
            );
            for c in &s.combos {
                let _ = write!(r, " {} |", fmt(c.per_biomarker[j].width90_median, 3));
            }
            r.push('\n');
        }
    }
    r.push_str(
        "\n(median over test cases of the 90 % equal-tailed interval width, mean over seeds)\n\n",
    );
    r.push_str("## Figure 5 — pair plot of one test case\n\n");
    match &ev.pair {
        Some(p) => {
            let _ = writeln!(
                r,
                "Test record {} (position {} in the test set). Chosen by: {}.\n\n![Fig. 5](fig5_pairplot.png)\n",
                p.record, p.case, p.criterion
            );
        }
        None => r.push_str("No ppg / ppg+apw / ppg+apw+bcg model in this run.\n\n"),
    }
    r.push_str("## Joint calibration and SBC\n\n![TARP](tarp.png)\n\n![SBC](sbc.png)\n\n| combo | SBC χ² p (median over biomarkers) | biomarkers with p < 0.01 | contraction (mean) |\n|---|---|---|---|\n");
    for c in &s.combos {
        let ps: Vec<f64> = c.per_biomarker.iter().map(|b| b.sbc_p).collect();
        let low = ps.iter().filter(|p| **p < 0.01).count();
        let _ = writeln!(
            r,
            "| {} | {} | {}/{} | {} |",
            c.combo,
            fmt(super::metrics::median(&ps), 3),
            low,
            ps.len(),
            fmt(c.contraction, 3)
        );
    }
    r.push('\n');
    findings(&mut r, ev, &paper);
    r.push_str("## Definitions\n\n- Coverage Ĉ(c): fraction of test cases whose truth lies in the central equal-tailed c-interval of the marginal draws (linear-interpolated quantiles), c = 0.1 … 0.9; MACE = mean over the 9 levels of |Ĉ(c) − c| (paper §II.H).\n- Mode: the draw with the highest model density among the draws of a case (paper §II.H).\n- SBC: rank of the truth among the draws, 20 bins, χ² test against uniform (Talts et al. 2018); with a few hundred cases it detects only gross miscalibration.\n- TARP: Lemos et al. 2023, one uniform random reference point per case in the [0, 1]-normalised space (min/max of the test truths), Euclidean distance over all biomarkers; ECP(α) = fraction of cases whose truth is closer than a fraction α of the draws.\n- Contraction: 1 − Var_post/Var_prior per case, averaged; Var_prior is the variance of the test truths.\n- Test cases are the run's held-out split; training never read them.\n");
    let p = out.join("report.md");
    std::fs::write(&p, r).with_context(|| format!("cannot write {}", p.display()))?;
    Ok(p)
}

/// Evaluates, writes figures and the report; returns the evaluation and report path.
pub fn evaluate_and_report(
    run: &Path,
    out: &Path,
    opts: &EvalOptions,
    ctx: &ReportContext,
) -> Result<(RunEvaluation, PathBuf)> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let ev = evaluate_run(run, out, opts)?;
    write_figures(out, &ev)?;
    let report = write_report(out, &ev, ctx)?;
    Ok((ev, report))
}

/// The summary as a plain-text table (stdout of `evaluate`).
pub fn table(s: &Summary) -> String {
    let mut t = format!(
        "{:<14} {:>5} {:>17} {:>15} {:>13} {:>11}\n",
        "combo", "seeds", "MACE", "R2 (mean)", "TARP |dev|", "contraction"
    );
    let pm = |m: f64, sd: f64, p: usize| {
        if sd.is_finite() {
            format!("{m:.p$}±{sd:.p$}")
        } else {
            format!("{m:.p$}")
        }
    };
    for c in &s.combos {
        t.push_str(&format!(
            "{:<14} {:>5} {:>17} {:>15} {:>13} {:>11.3}\n",
            c.combo,
            c.seeds,
            pm(c.mace_mean, c.mace_std, 4),
            pm(c.r2_mean, c.r2_std, 3),
            pm(c.tarp_mean, c.tarp_std, 3),
            c.contraction
        ));
    }
    if let Some(first) = s.combos.first() {
        t.push_str("\nMACE / R2 per biomarker (mean over seeds)\n");
        t.push_str(&format!("{:<8}", "marker"));
        for c in &s.combos {
            t.push_str(&format!(" {:>14}", c.combo));
        }
        t.push('\n');
        for (j, key) in first.biomarkers.iter().enumerate() {
            t.push_str(&format!("{:<8}", display_name(key)));
            for c in &s.combos {
                let b = &c.per_biomarker[j];
                t.push_str(&format!(" {:>6.4}/{:>7.3}", b.mace_mean, b.r2_mean));
            }
            t.push('\n');
        }
    }
    t
}
