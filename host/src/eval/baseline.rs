//! A plain regression baseline on a run's own windows and split (issue #23, item 3):
//! is a weak (biomarker, combination) cell the signal's information or the estimator?
//!
//! For every record the shared crate's [`pulse_features`] are computed on each
//! signal's window at the run's evaluation offset (the same preprocessing and the same
//! windows the posterior sees, before its affine scaling, which ridge regression does
//! not need). For every combination the features of its signals, and their squares,
//! are standardised on the training records and each biomarker is fitted by ridge
//! regression; the penalty is chosen per biomarker on the **validation** records and
//! the R² is measured on the test records. Beside it: the neural posterior's R² of the
//! mode and of the median from an evaluation of the same run, when given.
//!
//! If ridge on a handful of physiological features gets a biomarker from a signal and
//! the posterior does not, the information is in the window and the estimator (or its
//! training) leaves it there.

use super::summary::MetricsByCombo;
use crate::npe::Combo;
use crate::npe::data::{Split, load_records};
use crate::npe::run::{read_run_info, run_dataset};
use anyhow::{Result, bail};
use cardiotwin_shared::features::{N_FEATURES, pulse_features};
use cardiotwin_shared::{Affine, SignalKind, WINDOW_LEN};
use nalgebra::{DMatrix, DVector, SymmetricEigen};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Ridge penalties tried, relative to the number of training records.
pub const LAMBDAS: [f64; 9] = [1e-5, 1e-4, 1e-3, 1e-2, 3e-2, 0.1, 0.3, 1.0, 10.0];

/// One (combination, biomarker) cell.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Cell {
    /// Biomarker key.
    pub biomarker: String,
    /// Ridge regression's R² on the test records.
    pub ridge_r2: f64,
    /// Its R² on the validation records (where the penalty was chosen).
    pub ridge_val_r2: f64,
    /// The penalty chosen, relative to the training records.
    pub lambda: f64,
    /// The posterior mode's R² on the test set (from `--eval`).
    pub npe_mode_r2: Option<f64>,
    /// The posterior median's R² on the test set (from `--eval`).
    pub npe_median_r2: Option<f64>,
}

/// One combination.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ComboBaseline {
    /// Combination name.
    pub combo: String,
    /// Regressors: features of its signals and their squares.
    pub regressors: usize,
    /// Per biomarker.
    pub cells: Vec<Cell>,
}

/// The whole comparison.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BaselineReport {
    /// Run directory.
    pub run: String,
    /// Evaluation directory the posterior's R² came from, if any.
    pub eval: Option<String>,
    /// Window offset used (the run's evaluation offset).
    pub offset: u64,
    /// Records: train, validation, test (after preprocessing checks).
    pub records: [usize; 3],
    /// Records whose window gave no features (flat or too short), per subset.
    pub no_features: [usize; 3],
    /// Features per signal.
    pub features_per_signal: usize,
    /// Per combination.
    pub combos: Vec<ComboBaseline>,
}

/// The metrics of `eval` (for the posterior's mode and median R²), after checking that it evaluated `test` (the run's test records): an evaluation of another
/// run or split would be compared silently.
fn read_npe_r2(eval: &Path, test: &[u64]) -> Result<MetricsByCombo> {
    let metrics = super::summary::read_metrics(eval)?;
    for combo in metrics.keys() {
        let per_model = eval.join(combo).join("seed0").join("metrics.json");
        let evaluated: Option<Vec<u64>> = std::fs::read_to_string(&per_model)
            .ok()
            .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
            .and_then(|j| serde_json::from_value(j["test_index"].clone()).ok());
        match evaluated {
            Some(idx) if idx == test => {}
            Some(_) => bail!(
                "{}: evaluated other records than this run's test set (another run, or --split val / --max-test); evaluate the run on its test set first",
                per_model.display()
            ),
            None => bail!(
                "{}: missing or unreadable; --eval must be a complete `cardiotwin evaluate` directory",
                per_model.display()
            ),
        }
    }
    Ok(metrics)
}

/// A NaN metric (JSON null) as `None`.
fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

/// Features of every row of `wanted` for `kinds`: `[row][kind][feature]` flat, and the
/// rows that have them all (the others are counted, not fitted).
fn features_of(
    dataset: &Path,
    wanted: &[u64],
    kinds: &[SignalKind],
    offset: u64,
) -> Result<(Vec<f64>, Vec<f64>, usize, usize)> {
    let records = load_records(dataset, wanted, kinds)?;
    let nb = records.n_biomarkers;
    let mut feats = Vec::new();
    let mut bio = Vec::new();
    let mut missing = 0;
    let mut w = vec![0.0f32; WINDOW_LEN];
    'rows: for row in 0..records.len() {
        let mut f = Vec::with_capacity(kinds.len() * N_FEATURES);
        for slot in 0..kinds.len() {
            records.window(slot, row, offset, Affine::IDENTITY, &mut w)?;
            match pulse_features(&w) {
                Ok(p) => f.extend(p.to_array().iter().map(|v| *v as f64)),
                Err(_) => {
                    missing += 1;
                    continue 'rows;
                }
            }
        }
        feats.extend(f);
        bio.extend_from_slice(records.theta(row));
    }
    let rows = bio.len() / nb.max(1);
    Ok((feats, bio, rows, missing))
}

/// The design matrix of `combo`: its signals' features and their squares.
fn design(feats: &[f64], rows: usize, kinds: &[SignalKind], combo: &Combo) -> DMatrix<f64> {
    let slots: Vec<usize> = combo
        .signals()
        .iter()
        .filter_map(|k| kinds.iter().position(|x| x == k))
        .collect();
    let p = slots.len() * N_FEATURES;
    DMatrix::from_fn(rows, 2 * p, |i, j| {
        let (jj, square) = (j % p, j >= p);
        let v = feats
            [i * kinds.len() * N_FEATURES + slots[jj / N_FEATURES] * N_FEATURES + jj % N_FEATURES];
        if square { v * v } else { v }
    })
}

/// Column means and standard deviations of the training design (constant columns get
/// sd 1, so they standardise to zero).
fn standardiser(x: &DMatrix<f64>) -> (Vec<f64>, Vec<f64>) {
    let n = x.nrows() as f64;
    (0..x.ncols())
        .map(|j| {
            let c = x.column(j);
            let m = c.sum() / n;
            let sd = (c.iter().map(|v| (v - m).powi(2)).sum::<f64>() / n).sqrt();
            (
                m,
                if sd > 1e-12 * (1.0 + m.abs()) {
                    sd
                } else {
                    1.0
                },
            )
        })
        .unzip()
}

fn standardise(x: &mut DMatrix<f64>, mean: &[f64], sd: &[f64]) {
    for j in 0..x.ncols() {
        for v in x.column_mut(j).iter_mut() {
            *v = (*v - mean[j]) / sd[j];
        }
    }
}

/// R² of `pred` against `truth` (the evaluation's definition).
fn r2(pred: &DVector<f64>, truth: &DVector<f64>) -> f64 {
    super::metrics::r2(pred.as_slice(), truth.as_slice(), 1)[0]
}

/// Fits the baseline on `run` (see the module docs); `eval`, if given, is an
/// evaluation of the same run whose posterior R² is put beside it.
pub fn regression_baseline(
    run: &Path,
    eval: Option<&Path>,
    dataset_override: Option<&Path>,
) -> Result<BaselineReport> {
    let info = read_run_info(run)?;
    let dataset = run_dataset(run, &info, dataset_override)?;
    let split = Split::read(&run.join("split.json"))?;
    let npe = eval.map(|e| read_npe_r2(e, &split.test)).transpose()?;
    let kinds = SignalKind::ALL.to_vec();
    let offset = info.eval_offset;
    let mut subsets = Vec::new();
    for (name, wanted) in [
        ("train", &split.train),
        ("val", &split.val),
        ("test", &split.test),
    ] {
        eprintln!("baseline: features of {} {name} records", wanted.len());
        subsets.push(features_of(&dataset, wanted, &kinds, offset)?);
    }
    let m = crate::npe::data::read_manifest(&dataset)?;
    let keys: Vec<String> = m.biomarkers.iter().map(|c| c.name.clone()).collect();
    let nb = keys.len();
    let [(ft, bt, nt, mt), (fv, bv, nv, mv), (fs, bs, ns, ms)] =
        <[_; 3]>::try_from(subsets).map_err(|_| anyhow::anyhow!("three subsets"))?;
    if nt < 10 || nv < 2 || ns < 2 {
        bail!(
            "{}: too few records with features ({nt} train, {nv} val, {ns} test)",
            run.display()
        );
    }
    let mut combos = Vec::new();
    for combo in Combo::all() {
        let mut xt = design(&ft, nt, &kinds, &combo);
        let mut xv = design(&fv, nv, &kinds, &combo);
        let mut xs = design(&fs, ns, &kinds, &combo);
        let (mean, sd) = standardiser(&xt);
        for x in [&mut xt, &mut xv, &mut xs] {
            standardise(x, &mean, &sd);
        }
        // One eigendecomposition of XᵀX serves every penalty and biomarker.
        let eig = SymmetricEigen::new(xt.transpose() * &xt);
        let v = &eig.eigenvectors;
        let mut cells = Vec::new();
        for (j, key) in keys.iter().enumerate() {
            let col = |b: &[f64], n: usize| DVector::from_fn(n, |i, _| b[i * nb + j]);
            let (yt, yv, ys) = (col(&bt, nt), col(&bv, nv), col(&bs, ns));
            let y_mean = yt.mean();
            let vty = v.transpose() * (xt.transpose() * yt.add_scalar(-y_mean));
            let fit = |lam: f64| {
                let l = lam * nt as f64;
                let scaled =
                    DVector::from_fn(vty.len(), |i, _| vty[i] / (eig.eigenvalues[i].max(0.0) + l));
                v * scaled
            };
            let (mut best, mut best_val) = (LAMBDAS[0], f64::NEG_INFINITY);
            for lam in LAMBDAS {
                let val = r2(&(&xv * fit(lam)).add_scalar(y_mean), &yv);
                if val > best_val {
                    best = lam;
                    best_val = val;
                }
            }
            let ridge_r2 = r2(&(&xs * fit(best)).add_scalar(y_mean), &ys);
            let summary = npe
                .as_ref()
                .and_then(|n| n.get(&combo.name()))
                .and_then(|b| b.get(key));
            let npe_mode_r2 = summary.and_then(|m| finite(m.r2_mean));
            let npe_median_r2 = summary.and_then(|m| finite(m.r2_median_mean));
            cells.push(Cell {
                biomarker: key.clone(),
                ridge_r2,
                ridge_val_r2: best_val,
                lambda: best,
                npe_mode_r2,
                npe_median_r2,
            });
        }
        combos.push(ComboBaseline {
            combo: combo.name(),
            regressors: xt.ncols(),
            cells,
        });
    }
    Ok(BaselineReport {
        run: run.display().to_string(),
        eval: eval.map(|e| e.display().to_string()),
        offset,
        records: [nt, nv, ns],
        no_features: [mt, mv, ms],
        features_per_signal: N_FEATURES,
        combos,
    })
}

/// The report as a text table: per biomarker and combination, ridge R² and (when an
/// evaluation was given) the posterior mode's and median's.
pub fn table(r: &BaselineReport) -> String {
    let mut s = format!(
        "ridge regression on {} pulse features per signal (+ squares), penalty chosen on {} validation records, R² on {} test records{}\n",
        r.features_per_signal,
        r.records[1],
        r.records[2],
        if r.eval.is_some() {
            "; each cell: ridge / NPE mode / NPE median"
        } else {
            ""
        }
    );
    s.push_str(&format!("{:<8}", "marker"));
    for c in &r.combos {
        s.push_str(&format!(" {:>20}", c.combo));
    }
    s.push('\n');
    let cell = |c: &Cell| {
        let f = |v: Option<f64>| v.map_or("–".to_string(), |x| format!("{x:.2}"));
        if r.eval.is_some() {
            format!(
                "{:.2}/{}/{}",
                c.ridge_r2,
                f(c.npe_mode_r2),
                f(c.npe_median_r2)
            )
        } else {
            format!("{:.3}", c.ridge_r2)
        }
    };
    let nb = r.combos.first().map_or(0, |c| c.cells.len());
    for j in 0..nb {
        s.push_str(&format!("{:<8}", r.combos[0].cells[j].biomarker));
        for c in &r.combos {
            s.push_str(&format!(" {:>20}", cell(&c.cells[j])));
        }
        s.push('\n');
    }
    s.push_str(&format!("{:<8}", "mean"));
    for c in &r.combos {
        let n = c.cells.len() as f64;
        let mean = |f: &dyn Fn(&Cell) -> Option<f64>| {
            let v: Vec<f64> = c.cells.iter().filter_map(f).collect();
            (v.len() == c.cells.len()).then(|| v.iter().sum::<f64>() / n)
        };
        let m = Cell {
            biomarker: String::new(),
            ridge_r2: mean(&|x| Some(x.ridge_r2)).unwrap_or(f64::NAN),
            ridge_val_r2: f64::NAN,
            lambda: f64::NAN,
            npe_mode_r2: mean(&|x| x.npe_mode_r2),
            npe_median_r2: mean(&|x| x.npe_median_r2),
        };
        s.push_str(&format!(" {:>20}", cell(&m)));
    }
    s.push('\n');
    s
}
