//! Typed errors of the 0D circulation.

use std::path::PathBuf;

use thiserror::Error;

/// Everything that can go wrong loading or running the 0D circulation.
#[derive(Debug, Error)]
pub enum CirculationError {
    /// A parameter file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A parameter file is not valid TOML or lacks a key (the message names it).
    #[error("{file}: {message}")]
    Toml {
        /// The file (its name when loaded from a string).
        file: String,
        /// What the TOML reader said, naming the key and the table.
        message: String,
    },
    /// A parameter value is out of its physical range.
    #[error("{file}: `{key}` = {value}: {message}")]
    Value {
        /// The file the value came from.
        file: String,
        /// The dotted key.
        key: String,
        /// The offending value, in the file's units.
        value: f64,
        /// What is required.
        message: String,
    },
    /// The septum equilibrium P_spt − P_lvf + P_rvf = 0 did not converge.
    #[error(
        "septum Newton did not converge at t = {time:.6} s after {iterations} iterations \
         (V_lv = {v_lv:.4} ml, V_rv = {v_rv:.4} ml, residual {residual:.3e} dyn/cm^2)"
    )]
    Septum {
        /// Simulation time, s.
        time: f64,
        /// Iterations used.
        iterations: usize,
        /// LV volume, ml.
        v_lv: f64,
        /// RV volume, ml.
        v_rv: f64,
        /// Last residual, dyn/cm².
        residual: f64,
    },
    /// The aortic-valve / 1D-inlet relation could not be solved.
    #[error("aortic inlet coupling at t = {time:.6} s: {message}")]
    Coupling {
        /// Simulation time, s.
        time: f64,
        /// What failed.
        message: String,
    },
    /// The state became non-finite (diverged).
    #[error("0D state is not finite at t = {time:.6} s (component {component})")]
    NonFinite {
        /// Simulation time, s.
        time: f64,
        /// Name of the first non-finite state component.
        component: &'static str,
    },
    /// A run setting is invalid (time step, heart rate, cycle count).
    #[error("invalid setting: {0}")]
    Setting(String),
}

/// Result alias of the 0D circulation.
pub type CircResult<T> = Result<T, CirculationError>;
