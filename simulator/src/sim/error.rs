//! Typed errors of the 1D simulator. Every failure names the vessel (or junction node),
//! the grid node and the simulated time where it can, so a failed run can be located.

use std::path::PathBuf;

/// Everything that can go wrong while reading a network or running the 1D solver.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying I/O error.
        #[source]
        source: std::io::Error,
    },
    /// The network file is not valid YAML or has the wrong top-level structure.
    #[error("{path}: {message}")]
    Yaml {
        /// The network file.
        path: PathBuf,
        /// What the YAML reader said (it names the key).
        message: String,
    },
    /// A vessel entry is invalid: unknown key, missing field, non-physical value.
    #[error("{path}: vessel '{vessel}': {message}")]
    VesselConfig {
        /// The network file (empty for networks built in code).
        path: PathBuf,
        /// The vessel label (or `#index` when the label itself is missing).
        vessel: String,
        /// What is wrong, naming the key.
        message: String,
    },
    /// The network as a whole is invalid (topology, blood, solver settings).
    #[error("network: {0}")]
    Network(String),
    /// The inlet waveform file is invalid.
    #[error("{path}, line {line}: {message}")]
    InletFile {
        /// The `.dat` file.
        path: PathBuf,
        /// 1-based line number (0 when the whole file is at fault).
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A fixed time step larger than the CFL limit dx/(|u|+c).
    #[error(
        "CFL condition violated in vessel '{vessel}' at t = {time:.6} s: dt = {dt:.3e} s > dx/(|u|+c) = {limit:.3e} s"
    )]
    Cfl {
        /// The vessel with the smallest limit.
        vessel: String,
        /// Simulated time, s.
        time: f64,
        /// The requested time step, s.
        dt: f64,
        /// The largest stable time step, s.
        limit: f64,
    },
    /// The cross-sectional area became zero or negative.
    #[error(
        "non-positive area in vessel '{vessel}' at node {node}, t = {time:.6} s (A = {area:.3e} cm^2)"
    )]
    NonPositiveArea {
        /// The vessel.
        vessel: String,
        /// Grid node index (0 = vessel inlet).
        node: usize,
        /// Simulated time, s.
        time: f64,
        /// The offending area, cm².
        area: f64,
    },
    /// A NaN or infinity appeared in the state.
    #[error("non-finite state in vessel '{vessel}' at node {node}, t = {time:.6} s")]
    NonFinite {
        /// The vessel.
        vessel: String,
        /// Grid node index.
        node: usize,
        /// Simulated time, s.
        time: f64,
    },
    /// The state is finite but unphysical (velocity or area far outside any physiology).
    #[error("exploding state in vessel '{vessel}' at node {node}, t = {time:.6} s: {what}")]
    Exploding {
        /// The vessel.
        vessel: String,
        /// Grid node index.
        node: usize,
        /// Simulated time, s.
        time: f64,
        /// Which quantity and its value.
        what: String,
    },
    /// The Newton iteration at a junction did not converge.
    #[error(
        "junction at node {node} ({vessels}) did not converge at t = {time:.6} s after {iterations} iterations (residual {residual:.3e})"
    )]
    Junction {
        /// The network node id (openBF `sn`/`tn`).
        node: i64,
        /// Labels of the vessels that meet there.
        vessels: String,
        /// Simulated time, s.
        time: f64,
        /// Iterations used.
        iterations: usize,
        /// Last relative update.
        residual: f64,
    },
    /// The Newton iteration of an inlet or outlet condition did not converge.
    #[error("{boundary} of vessel '{vessel}' did not converge at t = {time:.6} s")]
    Boundary {
        /// The vessel.
        vessel: String,
        /// "inlet" or "windkessel outlet".
        boundary: &'static str,
        /// Simulated time, s.
        time: f64,
    },
    /// The 0D model coupled at the inlet failed.
    #[error("0D inlet coupling at t = {time:.6} s: {message}")]
    Coupling {
        /// Simulated time, s.
        time: f64,
        /// What the 0D model reported.
        message: String,
    },
    /// Invalid solver options (dx, dt, Courant number, tolerance).
    #[error("solver options: {0}")]
    Options(String),
}

/// Shorthand for results of the simulator.
pub type SimResult<T> = Result<T, SimError>;
