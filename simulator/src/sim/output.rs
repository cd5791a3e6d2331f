//! Writers for the `sim-1d` results: one CSV per vessel (the last cycle, SI-ish units
//! for people: kPa, mL/s, mm) and a JSON run summary.

use std::io::Write;
use std::path::Path;

use serde::Serialize;

use super::KPA;
use super::error::{SimError, SimResult};
use super::simulation::{CHANNEL_NAMES, CycleRecord, RunReport};

/// Summary of a run, written as `summary.json`.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    /// Network name (`project_name`).
    pub network: String,
    /// Cardiac cycles simulated.
    pub cycles_run: usize,
    /// Whether the periodicity tolerance was met.
    pub converged: bool,
    /// Tolerance, mmHg (max over vessels of the RMS midpoint-pressure change per cycle).
    pub tolerance_mmhg: f64,
    /// That RMS change after each cycle from the second on, mmHg.
    pub rms_change_mmhg: Vec<f64>,
    /// Wall time of the time stepping, s.
    pub wall_time_s: f64,
    /// Wall time per simulated cycle, s.
    pub wall_time_per_cycle_s: f64,
    /// Grid nodes in the network.
    pub node_count: usize,
    /// Vessels in the network.
    pub vessel_count: usize,
    /// Time steps taken.
    pub steps: u64,
    /// Node updates per second of wall time.
    pub node_updates_per_s: f64,
    /// Requested grid spacing, cm.
    pub dx_cm: f64,
    /// Time-step rule ("cfl C" or "fixed DT").
    pub time_step: String,
    /// Mean time step, s.
    pub mean_dt_s: f64,
    /// Period of the inlet cycle, s.
    pub period_s: f64,
}

impl Summary {
    /// From a run report and the settings used.
    pub fn new(
        network: &str,
        report: &RunReport,
        tolerance_mmhg: f64,
        dx_cm: f64,
        time_step: String,
        period_s: f64,
        vessel_count: usize,
    ) -> Self {
        Self {
            network: network.to_owned(),
            cycles_run: report.cycles,
            converged: report.converged,
            tolerance_mmhg,
            rms_change_mmhg: report.rms_history.clone(),
            wall_time_s: report.wall_s,
            wall_time_per_cycle_s: report.wall_s / report.cycles.max(1) as f64,
            node_count: report.nodes,
            vessel_count,
            steps: report.steps,
            node_updates_per_s: report.node_updates as f64 / report.wall_s.max(1e-12),
            dx_cm,
            time_step,
            mean_dt_s: report.cycles as f64 * period_s / report.steps.max(1) as f64,
            period_s,
        }
    }
}

fn io_err(path: &Path) -> impl Fn(std::io::Error) -> SimError + '_ {
    move |source| SimError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Writes `dir/<label>.csv` for every vessel: t_s and [`CHANNEL_NAMES`].
pub fn write_cycle_csvs(dir: &Path, rec: &CycleRecord) -> SimResult<()> {
    std::fs::create_dir_all(dir).map_err(io_err(dir))?;
    for (v, label) in rec.labels.iter().enumerate() {
        let path = dir.join(format!("{label}.csv"));
        let file = std::fs::File::create(&path).map_err(io_err(&path))?;
        let mut w = std::io::BufWriter::new(file);
        let mut line = String::from("t_s");
        for name in CHANNEL_NAMES {
            line.push(',');
            line.push_str(name);
        }
        writeln!(w, "{line}").map_err(io_err(&path))?;
        for (k, s) in rec.data[v].iter().enumerate() {
            // CGS → kPa, mL/s, mm.
            writeln!(
                w,
                "{:.4},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6}",
                k as f64 * rec.dt,
                s[0] / KPA,
                s[1] / KPA,
                s[2] / KPA,
                s[3],
                s[4],
                s[5],
                s[6] * 10.0
            )
            .map_err(io_err(&path))?;
        }
        w.flush().map_err(io_err(&path))?;
    }
    Ok(())
}

/// Writes `summary` as pretty JSON to `path`.
pub fn write_summary(path: &Path, summary: &Summary) -> SimResult<()> {
    let text = serde_json::to_string_pretty(summary).map_err(|e| SimError::Io {
        path: path.to_path_buf(),
        source: std::io::Error::other(e),
    })?;
    std::fs::write(path, text + "\n").map_err(io_err(path))
}
