//! `cardiotwin learning-curve` (issue #23, item 2): R² and MACE per biomarker against
//! the number of training simulations, on one fixed test set.
//!
//! ```text
//! OUT/
//!   n<N>/               cardiotwin train with data.train_limit = N (resumable)
//!   n<N>/eval/          cardiotwin evaluate of that run (test split)
//!   learning_curve.json size → combo → biomarker → {r2_mode, r2_median, mace}
//!   learning_curve.md   the table
//!   learning_curve.png  R² of the mode against N, one panel per combination
//! ```
//!
//! Every size uses the same split (same seed, same validation and test records); the
//! training records of size N are the first N of one seeded shuffle of the split's
//! training list, so the sizes are nested (500 ⊂ 1000 ⊂ …). It answers whether more
//! simulations would help: a curve still rising at the largest size is data-limited, a
//! flat one is limited by the estimator or by what the signal holds.

use super::evaluate::{EvalOptions, evaluate_run};
use crate::npe::run::{RunModels, train_run};
use crate::npe::{Combo, NpeConfig};
use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// One cell of the curve.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct CurvePoint {
    /// R² of the posterior mode (the paper's Table 3).
    pub r2_mode: Option<f64>,
    /// R² of the posterior median.
    pub r2_median: Option<f64>,
    /// Mean absolute calibration error.
    pub mace: Option<f64>,
}

/// The whole curve: per training size, combination, biomarker.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct LearningCurve {
    /// Dataset.
    pub dataset: String,
    /// Training configuration.
    pub config: String,
    /// Training records actually used, per size asked for.
    pub n_train: BTreeMap<usize, usize>,
    /// size → combo → biomarker → point.
    pub points: BTreeMap<usize, BTreeMap<String, BTreeMap<String, CurvePoint>>>,
}

impl LearningCurve {
    /// Training sizes, ascending.
    pub fn sizes(&self) -> Vec<usize> {
        self.points.keys().copied().collect()
    }

    /// Every combination at any size, sorted.
    pub fn combos(&self) -> Vec<String> {
        let set: std::collections::BTreeSet<String> = self
            .points
            .values()
            .flat_map(|m| m.keys().cloned())
            .collect();
        set.into_iter().collect()
    }

    /// Every biomarker of `combo` at any size, sorted.
    pub fn biomarkers(&self, combo: &str) -> Vec<String> {
        let set: std::collections::BTreeSet<String> = self
            .points
            .values()
            .filter_map(|m| m.get(combo))
            .flat_map(|b| b.keys().cloned())
            .collect();
        set.into_iter().collect()
    }
}

/// What to run.
#[derive(Debug, Clone)]
pub struct CurveOptions {
    /// Dataset directory.
    pub dataset: PathBuf,
    /// Training configuration (its `data.train_limit` is set per size).
    pub config: NpeConfig,
    /// Training sizes, ascending.
    pub sizes: Vec<usize>,
    /// Combinations.
    pub combos: Vec<Combo>,
    /// Seeds per combination.
    pub seeds: u64,
    /// Models trained at once.
    pub jobs: usize,
    /// Evaluation settings (test split).
    pub eval: EvalOptions,
    /// Output directory.
    pub out: PathBuf,
}

fn read_points(eval: &Path) -> Result<BTreeMap<String, BTreeMap<String, CurvePoint>>> {
    let finite = |v: f64| v.is_finite().then_some(v);
    Ok(super::summary::read_metrics(eval)?
        .into_iter()
        .map(|(combo, bios)| {
            let points = bios
                .into_iter()
                .map(|(b, m)| {
                    let p = CurvePoint {
                        r2_mode: finite(m.r2_mean),
                        r2_median: finite(m.r2_median_mean),
                        mace: finite(m.mace_mean),
                    };
                    (b, p)
                })
                .collect();
            (combo, points)
        })
        .collect())
}

/// Trains and evaluates every size (resumable: each stage skips what is done).
pub fn learning_curve(opts: &CurveOptions) -> Result<LearningCurve> {
    if opts.sizes.is_empty() {
        bail!("--sizes: give at least one training size");
    }
    if opts.sizes.windows(2).any(|w| w[0] >= w[1]) || opts.sizes[0] == 0 {
        bail!(
            "--sizes must be positive and ascending, got {:?}",
            opts.sizes
        );
    }
    let mut curve = LearningCurve {
        dataset: opts.dataset.display().to_string(),
        config: opts.config.name.clone(),
        n_train: BTreeMap::new(),
        points: BTreeMap::new(),
    };
    let no_caps = BTreeMap::new();
    for &n in &opts.sizes {
        let mut cfg = opts.config.clone();
        cfg.data.train_limit = Some(n);
        cfg.validate()?;
        let run = opts.out.join(format!("n{n}"));
        eprintln!(
            "learning-curve: {n} training simulations → {}",
            run.display()
        );
        train_run(
            &opts.dataset,
            &RunModels {
                combos: &opts.combos,
                seeds: opts.seeds,
                combo_epochs: &no_caps,
            },
            &cfg,
            &run,
            opts.eval.progress,
            opts.jobs,
        )
        .with_context(|| format!("training at {n} simulations"))?;
        let info = crate::npe::run::read_run_info(&run)?;
        let eval = run.join("eval");
        std::fs::create_dir_all(&eval)
            .with_context(|| format!("cannot create {}", eval.display()))?;
        evaluate_run(&run, &eval, &opts.eval)
            .with_context(|| format!("evaluating the run at {n} simulations"))?;
        curve.n_train.insert(n, info.n_train);
        curve.points.insert(n, read_points(&eval)?);
    }
    let json = serde_json::to_string_pretty(&curve)? + "\n";
    crate::util::atomic_write_path(&opts.out.join("learning_curve.json"), json.as_bytes())?;
    crate::util::atomic_write_path(
        &opts.out.join("learning_curve.md"),
        markdown(&curve).as_bytes(),
    )?;
    figure(&curve, &opts.out.join("learning_curve.png"))?;
    Ok(curve)
}

/// The curve as Markdown: one table per combination, biomarkers by row, sizes by
/// column, each cell `mode R² / median R² / MACE`.
pub fn markdown(c: &LearningCurve) -> String {
    let sizes = c.sizes();
    let combos = c.combos();
    let f = |v: Option<f64>, p: usize| v.map_or("–".to_string(), |x| format!("{x:.p$}"));
    let mut s = format!(
        "# Learning curve\n\n{} (`{}` configuration); the same validation and test records at every size. Cell: R² of the mode / R² of the median / MACE.\n",
        c.dataset, c.config
    );
    for combo in &combos {
        s.push_str(&format!("\n## {combo}\n\n| biomarker |"));
        for n in &sizes {
            s.push_str(&format!(" {} |", c.n_train.get(n).copied().unwrap_or(*n)));
        }
        s.push_str("\n|---|");
        s.push_str(&"---|".repeat(sizes.len()));
        s.push('\n');
        for key in &c.biomarkers(combo) {
            s.push_str(&format!("| {key} |"));
            for n in &sizes {
                let p = c.points[n].get(combo).and_then(|b| b.get(key));
                s.push_str(&format!(
                    " {} / {} / {} |",
                    f(p.and_then(|p| p.r2_mode), 2),
                    f(p.and_then(|p| p.r2_median), 2),
                    f(p.and_then(|p| p.mace), 3)
                ));
            }
            s.push('\n');
        }
    }
    s
}

/// R² of the mode against training size (log axis), one panel per combination, one
/// line per biomarker.
fn figure(c: &LearningCurve, path: &Path) -> Result<()> {
    use plotters::prelude::*;
    crate::util::register_font()?;
    let combos = c.combos();
    let sizes = c.sizes();
    if sizes.is_empty() {
        bail!("learning curve without sizes");
    }
    let (lo, hi) = (sizes[0] as f64, *sizes.last().unwrap_or(&sizes[0]) as f64);
    let (lo, hi) = if hi > lo {
        (lo, hi)
    } else {
        (lo * 0.5, lo * 2.0)
    };
    let panels = combos.len().max(1);
    let root = BitMapBackend::new(path, (420 * panels as u32, 420)).into_drawing_area();
    root.fill(&WHITE)?;
    for (area, combo) in root.split_evenly((1, panels)).iter().zip(&combos) {
        let mut chart = ChartBuilder::on(area)
            .caption(combo, ("sans-serif", 20))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(45)
            .build_cartesian_2d((lo..hi).log_scale(), -0.5f64..1.0)?;
        chart
            .configure_mesh()
            .x_desc("training simulations")
            .x_label_formatter(&|x| format!("{x:.0}"))
            .y_desc("R² (mode)")
            .draw()?;
        for (i, key) in c.biomarkers(combo).iter().enumerate() {
            let color = Palette99::pick(i).to_rgba();
            let pts: Vec<(f64, f64)> = sizes
                .iter()
                .filter_map(|n| {
                    let r = c.points[n].get(combo)?.get(key)?.r2_mode?;
                    Some((*n as f64, r.max(-0.5)))
                })
                .collect();
            if pts.is_empty() {
                continue;
            }
            chart
                .draw_series(LineSeries::new(pts.clone(), color.stroke_width(2)))?
                .label(super::display_name(key))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 15, y)], color.stroke_width(2))
                });
            chart.draw_series(pts.into_iter().map(|p| Circle::new(p, 3, color.filled())))?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .label_font(("sans-serif", 11))
            .background_style(WHITE.mix(0.8))
            .draw()?;
    }
    root.present()
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}
