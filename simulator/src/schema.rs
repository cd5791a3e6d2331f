//! The contract every layer shares, with no imports from the rest of the crate: the
//! simulator, the dataset layer, training, evaluation, the benchmarks and the toy model
//! take it from here, so nothing is spelled twice (`docs/design.md`).
//!
//! - the 7 parameters and their prior ([`prior`], [`THETA_NAMES`]);
//! - the recorded signals: [`CHANNELS`], [`SIGNAL_RATE_HZ`], [`SIGNAL_SAMPLES`];
//! - the 13 [`BIOMARKERS`];
//! - the [`Simulator`] trait with its [`Simulation`] and [`Failure`];
//! - why a simulation produced no record ([`FailureKind`]) and the dataset's status
//!   classes ([`STATUS_CLASSES`], the codes of `status.npy`).

pub mod prior;

use serde::{Deserialize, Serialize};

/// The simulator parameters θ, in prior order (`params.npy`'s columns).
pub const THETA_NAMES: [&str; 7] = ["hr", "k1", "k2", "k3", "lv_ees", "r2_scale", "c_scale"];

/// Signal channels, in the order of `signals.npy`'s second axis.
pub const CHANNELS: [&str; 5] = ["apw", "ppg", "bcg_hf", "bcg_lat", "bcg_dv"];
/// Units of the channels.
pub const CHANNEL_UNITS: [&str; 5] = ["mmHg", "mL", "cm/s", "cm/s", "cm/s"];
/// Recording rate, Hz.
pub const SIGNAL_RATE_HZ: u32 = 250;
/// Samples per channel (10.24 s).
pub const SIGNAL_SAMPLES: usize = 2560;

/// One biomarker: its key (file columns, JSON), unit and display name (the paper's
/// spelling, for tables and figures).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Biomarker {
    /// Key.
    pub key: &'static str,
    /// Unit.
    pub unit: &'static str,
    /// Display name.
    pub display: &'static str,
}

/// The 13 biomarkers, in the order of `biomarkers.npy`'s columns.
pub const BIOMARKER_TABLE: [Biomarker; 13] = {
    const fn b(key: &'static str, unit: &'static str, display: &'static str) -> Biomarker {
        Biomarker { key, unit, display }
    }
    [
        b("lv_ees", "mmHg/mL", "LV Ees"),
        b("co", "L/min", "CO"),
        b("hr", "bpm", "HR"),
        b("map", "mmHg", "MAP"),
        b("cvp", "mmHg", "CVP"),
        b("mpap", "mmHg", "mPAP"),
        b("pcwp", "mmHg", "PCWP"),
        b("svr", "dyn s cm^-5", "SVR"),
        b("pvr", "dyn s cm^-5", "PVR"),
        b("lv_ef", "%", "LV EF"),
        b("rv_ef", "%", "RV EF"),
        b("lv_edv", "mL", "LV EDV"),
        b("lv_esv", "mL", "LV ESV"),
    ]
};

/// The 13 biomarkers as (key, unit), [`BIOMARKER_TABLE`]'s order.
pub const BIOMARKERS: [(&str, &str); 13] = {
    let mut out = [("", ""); 13];
    let mut i = 0;
    while i < 13 {
        out[i] = (BIOMARKER_TABLE[i].key, BIOMARKER_TABLE[i].unit);
        i += 1;
    }
    out
};

/// The display name of biomarker `key` (the key itself if it is not one).
pub fn display_name(key: &str) -> &str {
    BIOMARKER_TABLE
        .iter()
        .find(|b| b.key == key)
        .map_or(key, |b| b.display)
}

/// Biomarker `key` of `b` (`BIOMARKERS` order); `None` for an unknown key.
pub fn biomarker(b: &[f64; 13], key: &str) -> Option<f64> {
    BIOMARKERS.iter().position(|(k, _)| *k == key).map(|i| b[i])
}

/// One successful simulation.
#[derive(Debug, Clone, PartialEq)]
pub struct Simulation {
    /// `CHANNELS.len() × SIGNAL_SAMPLES` values, channel-major.
    pub signals: Vec<f32>,
    /// The 13 biomarkers, `BIOMARKERS` order and units.
    pub biomarkers: [f64; 13],
}

/// Why a simulation produced no usable record (kept in the dataset with its status).
#[derive(Debug, Clone, PartialEq)]
pub struct Failure {
    /// Why (stored by name in the shard's error file and the manifest's counts, and
    /// by status class in `status.npy`).
    pub kind: FailureKind,
    /// Human-readable detail.
    pub message: String,
}

/// A parameter → (signals, biomarkers) map.
pub trait Simulator: Sync {
    /// Name and version, recorded in the manifest (datasets only merge when equal).
    fn version(&self) -> String;
    /// Runs one simulation for `theta` (prior order).
    fn simulate(&self, theta: &[f64]) -> Result<Simulation, Failure>;
}

/// The status classes of a dataset's `status.npy`, `(name, code)`; 0 is a usable
/// record. A manifest carries this table, so readers never hard-code it.
pub const STATUS_CLASSES: [(&str, i32); 6] = [
    ("ok", 0),
    ("numerical", 1),
    ("non_physiological", 2),
    ("non_finite", 3),
    ("panic", 4),
    ("other", 5),
];

/// Why a simulation produced no usable record: one name per cause, used alike by the
/// simulators, the dataset's error files and manifest, and `bench robustness`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FailureKind {
    /// No periodic state within the preset's cycle limit.
    NotPeriodic,
    /// A 1D junction's pressure/flow solve failed.
    Junction,
    /// A 1D boundary (inlet table, Windkessel) could not be evaluated.
    Boundary,
    /// The heart–aorta coupling did not converge.
    InletCoupling,
    /// The network's initial state could not be built.
    InitialState,
    /// The CFL time step collapsed.
    Cfl,
    /// The 0D circulation failed (solver or state).
    Circulation,
    /// A state, signal or biomarker became NaN or infinite.
    NonFinite,
    /// A result outside any circulation's bounds (EF outside 0–100 %, …).
    NonPhysiological,
    /// Parameters that no circulation can have, or of the wrong count.
    Parameters,
    /// The simulator panicked (caught; the record is kept as failed).
    Panic,
    /// Anything else (the message says what).
    Other,
}

impl FailureKind {
    /// Every kind.
    pub const ALL: [FailureKind; 12] = [
        FailureKind::NotPeriodic,
        FailureKind::Junction,
        FailureKind::Boundary,
        FailureKind::InletCoupling,
        FailureKind::InitialState,
        FailureKind::Cfl,
        FailureKind::Circulation,
        FailureKind::NonFinite,
        FailureKind::NonPhysiological,
        FailureKind::Parameters,
        FailureKind::Panic,
        FailureKind::Other,
    ];

    /// The kind's name, as serde writes it (`not_periodic`, …).
    pub fn name(self) -> &'static str {
        match self {
            FailureKind::NotPeriodic => "not_periodic",
            FailureKind::Junction => "junction",
            FailureKind::Boundary => "boundary",
            FailureKind::InletCoupling => "inlet_coupling",
            FailureKind::InitialState => "initial_state",
            FailureKind::Cfl => "cfl",
            FailureKind::Circulation => "circulation",
            FailureKind::NonFinite => "non_finite",
            FailureKind::NonPhysiological => "non_physiological",
            FailureKind::Parameters => "parameters",
            FailureKind::Panic => "panic",
            FailureKind::Other => "other",
        }
    }

    /// The status class it is stored under in `status.npy` (a name of
    /// [`STATUS_CLASSES`]): the solver's failures are `numerical`.
    pub fn status_class(self) -> &'static str {
        match self {
            FailureKind::NotPeriodic
            | FailureKind::Junction
            | FailureKind::Boundary
            | FailureKind::InletCoupling
            | FailureKind::InitialState
            | FailureKind::Cfl
            | FailureKind::Circulation => "numerical",
            FailureKind::NonFinite => "non_finite",
            FailureKind::NonPhysiological => "non_physiological",
            FailureKind::Panic => "panic",
            FailureKind::Parameters | FailureKind::Other => "other",
        }
    }

    /// Its code in `status.npy`.
    pub fn status_code(self) -> i32 {
        let class = self.status_class();
        STATUS_CLASSES
            .iter()
            .find(|(n, _)| *n == class)
            .map_or(5, |(_, c)| *c)
    }
}

impl std::fmt::Display for FailureKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_biomarker_is_spelled_once_and_found_by_its_key() {
        for (b, (key, unit)) in BIOMARKER_TABLE.iter().zip(BIOMARKERS) {
            assert_eq!((b.key, b.unit), (key, unit));
            assert_eq!(display_name(key), b.display);
        }
        assert_eq!(display_name("mpap"), "mPAP");
        assert_eq!(display_name("not_a_biomarker"), "not_a_biomarker");
    }

    #[test]
    fn names_are_serde_names_and_every_kind_has_a_status_class() {
        for k in FailureKind::ALL {
            assert_eq!(
                serde_json::to_string(&k).unwrap(),
                format!("\"{}\"", k.name())
            );
            let code = k.status_code();
            assert!(
                STATUS_CLASSES
                    .iter()
                    .any(|(n, c)| *c == code && *n == k.status_class()),
                "{k}"
            );
            assert_ne!(code, 0, "{k} must not read as ok");
        }
        assert_eq!(FailureKind::NotPeriodic.status_code(), 1);
        assert_eq!(FailureKind::NonFinite.status_code(), 3);
        assert_eq!(FailureKind::Parameters.status_code(), 5);
    }
}
