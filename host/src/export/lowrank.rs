//! Data-aware low-rank factorisation of the flow's context map
//! (`export-model --context-rank R`): an exporter-only way to make a model without a
//! context projection (the `paper` configuration: every MADE reads the whole
//! concatenated CNN feature vector) small enough for the wearable, using the
//! projection slot that the `.ctm` format and the firmware already have (the `device`
//! model's 1140 → 48 layer). No firmware or format change: the result is an ordinary
//! model with a projection.
//!
//! Method (reduced-rank regression). Stack the context weights of the T transforms,
//! `Y = [W_1; …; W_T]` (`m × p`, m = Σ H₁, p = feature width). From the float CNN
//! features `f` of the calibration windows take their mean μ and (population)
//! covariance Σ, and the eigendecomposition of `M = Y Σ Yᵀ` (the covariance of the
//! stacked context terms `Y f`): eigenvalues λ₁ ≥ λ₂ ≥ … and eigenvectors `U`. The
//! best rank-r approximation of `Y (f − μ)` in mean squared error over the calibration
//! set is `U_r U_rᵀ Y (f − μ)`; it is written as `A z` with
//!
//! - `z = B (f − μ)`, `B = diag(λ^{−β/2}) U_rᵀ Y` (`r × p`): the projection, weight
//!   `B`, bias `−B μ`;
//! - `A = U_r diag(λ^{β/2})` (`m × r`): transform k's new context weights are its H₁
//!   rows of A, and its context bias becomes `b_k + W_k μ` (exact).
//!
//! `A B = U_r U_rᵀ Y` for every split β (`--context-balance`). β = 1 makes every z
//! component unit-variance over the calibration set, which looks natural for the
//! per-tensor int16 scale of the projection output, but it puts the eigenvalue spread
//! (√λ₁/√λ_r is ~700 on the paper model) into the rows of A, whose int8 scale is per
//! row: the small components of a row round to a few levels or to zero, so the tail
//! directions are lost again and the error stops falling with the rank (measured: the
//! same per-draw error at rank 64 and 128). β = 0 (the default) keeps A orthonormal
//! (entries of one magnitude, int8-friendly) and gives z the variances λ; int16 has
//! the resolution for that spread (see `firmware/README.md` for the measurements).
//!
//! Over the calibration set the mean squared error of the stacked context terms is the
//! sum of the dropped eigenvalues, and the rank keeps the fraction
//! `Σ_{i≤r} λ_i / Σ λ_i` of their variance ([`LowRank::retained`]); on other windows
//! [`Factorisation::retained_on`] measures the same fraction. The int8 quantisation and
//! calibration then run on the factorised float model as for the `device` model. The
//! result approximates the trained model; the exporter's fidelity table (quantised
//! factorised model against the *original* f32 model) is the judge.

use super::fidelity::Fidelity;
use anyhow::{Result, bail};
use cardiotwin_firmware::export::{FloatDense, FloatModel};
use cardiotwin_firmware::limits::MAX_CONTEXT;
use nalgebra::{DMatrix, DVector, SymmetricEigen};
use serde::{Deserialize, Serialize};

/// Eigenvalues below this fraction of the largest count as zero (the rank cannot use
/// directions the calibration features do not span).
pub const RELATIVE_EIGEN_FLOOR: f64 = 1e-9;

/// What the factorisation did (for the model card).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LowRank {
    /// Rank r: outputs of the new projection.
    pub rank: usize,
    /// Eigenvalue split β (`B = diag(λ^{−β/2}) U_rᵀ Y`, `A = U_r diag(λ^{β/2})`).
    pub balance: f64,
    /// Feature width p (inputs of the projection).
    pub features: usize,
    /// Stacked context rows m = Σ H₁.
    pub context_rows: usize,
    /// Calibration cases the mean and covariance come from.
    pub calibration_cases: usize,
    /// Fraction of the calibration variance of the stacked context terms `Y f` that
    /// the rank keeps: `Σ_{i≤r} λ_i / Σ λ_i`.
    pub retained: f64,
    /// The same fraction on held-out windows (`1 − Σ‖(I − U_r U_rᵀ) Y (f − μ)‖² /
    /// Σ‖Y (f − μ)‖²`, μ the calibration mean), if measured.
    pub held_out_retained: Option<f64>,
    /// Windows `held_out_retained` was measured on.
    pub held_out_cases: usize,
    /// Where the held-out windows come from.
    pub held_out_subset: String,
    /// Total calibration variance of `Y f` (Σ λ).
    pub total_variance: f64,
    /// The kept eigenvalues λ₁ … λ_r.
    pub eigenvalues: Vec<f64>,
    /// The factorised f32 model against the original f32 model on the fidelity test
    /// set (same draws; no quantisation): the factorisation's share of the error.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub float_fidelity: Option<Fidelity>,
}

/// The factorised float model and what measures it.
#[derive(Debug, Clone)]
pub struct Factorisation {
    /// The model with a rank-r projection and r-wide MADE context layers.
    pub model: FloatModel,
    /// For the card.
    pub info: LowRank,
    y: DMatrix<f64>,
    mu: DVector<f64>,
    u_r: DMatrix<f64>,
}

/// Factorises the context map of `fm` (which must have no projection) at rank `rank`
/// from the float CNN `features` of calibration windows (each `p` long, the float
/// model's layout, as `export::float_features` gives them), with the eigenvalue split
/// `balance` = β ∈ [0, 1]: `B = diag(λ^{−β/2}) U_rᵀ Y`, `A = U_r diag(λ^{β/2})`.
/// β = 1 gives unit-variance projection outputs; β = 0 an orthonormal A. See the
/// module docs.
pub fn factorise(
    fm: &FloatModel,
    features: &[Vec<f32>],
    rank: usize,
    balance: f64,
) -> Result<Factorisation> {
    if !(0.0..=1.0).contains(&balance) {
        bail!("--context-balance {balance} must be within 0..=1");
    }
    if fm.projection.is_some() {
        bail!(
            "--context-rank: the model already has a context projection ({} → {}); the factorisation replaces a model's full-width context map and needs a model without one",
            fm.projection.as_ref().map_or(0, |p| p.d_in),
            fm.projection.as_ref().map_or(0, |p| p.d_out),
        );
    }
    let transforms = &fm.flow.transforms;
    let Some(first) = transforms.first() else {
        bail!("--context-rank: the model has no flow transforms");
    };
    let p = first.context.d_in;
    for (t, m) in transforms.iter().enumerate() {
        let c = &m.context;
        if c.d_in != p || c.weight.len() != c.d_in * c.d_out || c.bias.len() != c.d_out {
            bail!(
                "--context-rank: flow transform {t}'s context layer is {}×{} with {} weights, expected {}×{p}",
                c.d_out,
                c.d_in,
                c.weight.len(),
                c.d_out
            );
        }
    }
    if rank == 0 {
        bail!("--context-rank must be at least 1");
    }
    if rank > MAX_CONTEXT {
        bail!(
            "--context-rank {rank} exceeds the firmware's context limit MAX_CONTEXT = {MAX_CONTEXT}"
        );
    }
    if rank > p {
        bail!("--context-rank {rank} exceeds the feature width {p}");
    }
    let n = features.len();
    if n < 2 {
        bail!("--context-rank needs at least 2 calibration cases, got {n}");
    }
    if let Some(i) = features.iter().position(|f| f.len() != p) {
        bail!(
            "calibration case {i} has {} features, the context map {p}",
            features[i].len()
        );
    }
    let m: usize = transforms.iter().map(|t| t.context.d_out).sum();
    let y = DMatrix::<f64>::from_row_iterator(
        m,
        p,
        transforms
            .iter()
            .flat_map(|t| t.context.weight.iter().map(|&v| v as f64)),
    );
    let f = DMatrix::<f64>::from_row_iterator(
        n,
        p,
        features.iter().flat_map(|r| r.iter().map(|&v| v as f64)),
    );
    let mu = DVector::<f64>::from_iterator(p, (0..p).map(|j| f.column(j).mean()));
    let mut c = f;
    for mut row in c.row_iter_mut() {
        row -= mu.transpose();
    }
    // G = C Yᵀ (n × m): the centred context terms; M = Gᵀ G / n = Y Σ Yᵀ.
    let g = &c * y.transpose();
    let big_m = (g.transpose() * &g) / n as f64;
    let eig = SymmetricEigen::new(big_m);
    let mut order: Vec<usize> = (0..m).collect();
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let lambdas: Vec<f64> = order.iter().map(|&i| eig.eigenvalues[i].max(0.0)).collect();
    let total: f64 = lambdas.iter().sum();
    let top = lambdas[0];
    if top <= 0.0 || !total.is_finite() {
        bail!("--context-rank: the calibration features do not vary along the context map");
    }
    let usable = lambdas
        .iter()
        .take_while(|&&l| l > RELATIVE_EIGEN_FLOOR * top)
        .count();
    if rank > usable {
        bail!(
            "--context-rank {rank} exceeds the rank of the calibration context terms ({usable} eigenvalues above {RELATIVE_EIGEN_FLOOR:e} of the largest, from {n} cases); use a smaller rank or more calibration cases"
        );
    }
    let kept = &lambdas[..rank];
    let u_r = DMatrix::<f64>::from_fn(m, rank, |i, j| eig.eigenvectors[(i, order[j])]);
    // B = diag(λ^{−β/2}) U_rᵀ Y, A = U_r diag(λ^{β/2}).
    let mut b = u_r.transpose() * &y;
    let mut a = u_r.clone();
    for (j, &l) in kept.iter().enumerate() {
        let s = l.powf(0.5 * balance);
        b.row_mut(j).scale_mut(1.0 / s);
        a.column_mut(j).scale_mut(s);
    }
    let b_mu = &b * &mu;
    let y_mu = &y * &mu;
    let row_major = |mat: &DMatrix<f64>, rows: std::ops::Range<usize>| -> Vec<f32> {
        rows.flat_map(|i| (0..mat.ncols()).map(move |j| mat[(i, j)] as f32))
            .collect()
    };
    let mut model = fm.clone();
    model.projection = Some(FloatDense {
        d_in: p,
        d_out: rank,
        weight: row_major(&b, 0..rank),
        bias: b_mu.iter().map(|&v| -v as f32).collect(),
    });
    let mut off = 0;
    for t in &mut model.flow.transforms {
        let h = t.context.d_out;
        t.context = FloatDense {
            d_in: rank,
            d_out: h,
            weight: row_major(&a, off..off + h),
            bias: t
                .context
                .bias
                .iter()
                .enumerate()
                .map(|(o, &bb)| (bb as f64 + y_mu[off + o]) as f32)
                .collect(),
        };
        off += h;
    }
    let info = LowRank {
        rank,
        balance,
        features: p,
        context_rows: m,
        calibration_cases: n,
        retained: kept.iter().sum::<f64>() / total,
        held_out_retained: None,
        held_out_cases: 0,
        held_out_subset: String::new(),
        total_variance: total,
        eigenvalues: kept.to_vec(),
        float_fidelity: None,
    };
    Ok(Factorisation {
        model,
        info,
        y,
        mu,
        u_r,
    })
}

impl Factorisation {
    /// The fraction of the variance (about the calibration mean) of the stacked
    /// context terms `Y f` of `features` that the rank keeps: `1 − Σ‖(I − U_r U_rᵀ)
    /// Y (f − μ)‖² / Σ‖Y (f − μ)‖²`. On the calibration features it equals
    /// [`LowRank::retained`].
    pub fn retained_on(&self, features: &[Vec<f32>]) -> Result<f64> {
        let p = self.mu.len();
        if let Some(i) = features.iter().position(|f| f.len() != p) {
            bail!(
                "case {i} has {} features, the context map {p}",
                features[i].len()
            );
        }
        if features.is_empty() {
            bail!("no cases to measure the retained variance on");
        }
        let mut c = DMatrix::<f64>::from_row_iterator(
            features.len(),
            p,
            features.iter().flat_map(|r| r.iter().map(|&v| v as f64)),
        );
        for mut row in c.row_iter_mut() {
            row -= self.mu.transpose();
        }
        let g = c * self.y.transpose();
        let kept = &g * &self.u_r;
        let total = g.norm_squared();
        if total <= 0.0 {
            bail!("the cases do not vary along the context map");
        }
        Ok(kept.norm_squared() / total)
    }
}
