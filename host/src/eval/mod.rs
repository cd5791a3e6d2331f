//! Evaluation of trained runs on the held-out test set (paper §II.H, §III; issue 7):
//! coverage and MACE, R² of the posterior mode, credible-interval widths, SBC, TARP,
//! posterior contraction; summaries over seeds; the paper's Figures 3–5 and Tables
//! 2–3 as PNG and Markdown beside the paper's reported numbers.
//!
//! ```text
//! DIR/
//!   metrics.json       combo → biomarker → {mace_mean, mace_std, r2_mean, r2_std, width90_median, …}
//!   summary.json       the full summary (overall rows, TARP, SBC, coverage curves)
//!   summary.csv        one row per (combo, biomarker), plus `all` rows
//!   report.md          tables beside the paper's, figures, findings
//!   fig3_coverage.png  fig3_coverage_all.png  coverage_by_combo.png
//!   fig4_widths.png  fig5_pairplot.png
//!   mace_bars.png  r2_bars.png  tarp.png  sbc.png
//!   <combo>/seed<k>/metrics.json   one model's metrics (reused when still valid)
//! ```
//!
//! - [`metrics`]: the metric functions on posterior draws.
//! - [`evaluate`]: one model's metrics and a whole run's evaluation;
//! - [`cache`]: the per-model `metrics.json` and when it is reused;
//! - [`summary`]: summaries over seeds (`metrics.json`, `summary.json`, `summary.csv`).
//! - [`figures`]: the PNG figures.
//! - [`report`]: `report.md` and the paper's numbers ([`report::PaperResults`]).
//! - [`baseline`]: ridge regression on pulse features beside the posterior (`cardiotwin baseline`).
//! - [`learning_curve`]: R² and MACE against the number of training simulations.
//! - [`sensor_sweep`]: R², MACE and widths against one sensor perturbation at a time.
//! - [`peer`]: sbi's draws scored beside ours on the same windows (`cardiotwin peer`).
//! - [`quality`]: how often the signal-quality checks reject simulated windows.
//!
//! The commands (`evaluate`, `baseline`, `peer`, `learning-curve`, `sensor-sweep`,
//! `quality`) are in [`crate::commands`].

pub mod baseline;
pub mod cache;
pub mod evaluate;
pub mod figures;
pub mod learning_curve;
pub mod metrics;
pub mod peer;
pub mod quality;
pub mod report;
pub mod sensor_sweep;
pub mod summary;

pub use cache::ModelMetrics;
pub use evaluate::{EvalOptions, RunEvaluation, evaluate_run};
pub use summary::Summary;

/// The five biomarkers of the paper's Figures 3–5.
pub const FIGURE_BIOMARKERS: [&str; 5] = ["co", "hr", "map", "svr", "lv_ef"];

pub use crate::schema::display_name;

/// Serde for `f64` that writes NaN as `null` and reads `null` back as NaN (JSON has
/// no NaN; an R² of a constant biomarker or an sd over one seed is NaN).
pub mod nan {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    /// Serialises NaN/∞ as `null`.
    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        if v.is_finite() {
            v.serialize(s)
        } else {
            s.serialize_none()
        }
    }

    /// Reads `null` as NaN.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }

    /// The same for `Vec<f64>`.
    pub mod vec {
        use serde::{Deserialize, Deserializer, Serializer};

        /// Serialises NaN/∞ entries as `null`.
        pub fn serialize<S: Serializer>(v: &[f64], s: S) -> Result<S::Ok, S::Error> {
            s.collect_seq(v.iter().map(|x| x.is_finite().then_some(*x)))
        }

        /// Reads `null` entries as NaN.
        pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
            Ok(Vec::<Option<f64>>::deserialize(d)?
                .into_iter()
                .map(|x| x.unwrap_or(f64::NAN))
                .collect())
        }
    }

    /// The same for `Vec<Vec<f64>>`.
    pub mod vec2 {
        use serde::{Deserialize, Deserializer, Serializer};

        /// Serialises NaN/∞ entries as `null`.
        pub fn serialize<S: Serializer>(v: &[Vec<f64>], s: S) -> Result<S::Ok, S::Error> {
            s.collect_seq(v.iter().map(|r| {
                r.iter()
                    .map(|x| x.is_finite().then_some(*x))
                    .collect::<Vec<_>>()
            }))
        }

        /// Reads `null` entries as NaN.
        pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<Vec<f64>>, D::Error> {
            Ok(Vec::<Vec<Option<f64>>>::deserialize(d)?
                .into_iter()
                .map(|r| r.into_iter().map(|x| x.unwrap_or(f64::NAN)).collect())
                .collect())
        }
    }
}
