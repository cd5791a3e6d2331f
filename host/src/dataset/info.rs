//! `dataset info`: counts, failures, prior, biomarker ranges, disk size, and a checksum
//! verification of every file (the error names the corrupt one).

use super::manifest::{Manifest, verify_file};
use super::prior::PriorDim as PriorDimView;
use super::store::{read_array, read_errors};
use anyhow::{Result, bail};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;

/// Min, median and max of one biomarker over the successful simulations.
#[derive(Debug, Clone, Serialize)]
pub struct ColumnStats {
    /// Biomarker.
    pub name: String,
    /// Unit.
    pub unit: String,
    /// Minimum.
    pub min: f64,
    /// Median.
    pub median: f64,
    /// Maximum.
    pub max: f64,
}

/// The report.
#[derive(Debug, Clone, Serialize)]
pub struct DatasetInfo {
    /// Simulator.
    pub simulator: String,
    /// Preset.
    pub preset: String,
    /// Seed.
    pub seed: u64,
    /// Simulations in the whole dataset.
    pub n: u64,
    /// Job (index/count).
    pub job: [u64; 2],
    /// Shards written / expected for this job.
    pub shards: [u64; 2],
    /// All of this job's shards are present.
    pub complete: bool,
    /// Simulations present.
    pub done: u64,
    /// Successful.
    pub ok: u64,
    /// Failed by kind.
    pub failed_by_kind: BTreeMap<String, u64>,
    /// First few failure messages.
    pub failure_examples: Vec<String>,
    /// Prior ranges.
    pub prior: Vec<PriorDimView>,
    /// Biomarker ranges over successful simulations.
    pub biomarkers: Vec<ColumnStats>,
    /// Bytes on disk (manifest and shards).
    pub disk_bytes: u64,
    /// Bytes per simulation.
    pub bytes_per_simulation: f64,
    /// Files whose checksum was verified.
    pub verified_files: usize,
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Reads and verifies the dataset in `dir`.
pub fn info(dir: &Path) -> Result<DatasetInfo> {
    let Some(m) = Manifest::read(dir)? else {
        bail!(
            "{} has no manifest.json: not a cardiotwin dataset",
            dir.display()
        );
    };
    let mut verified = 0;
    let mut disk = std::fs::metadata(dir.join(super::manifest::MANIFEST))
        .map(|m| m.len())
        .unwrap_or(0);
    for s in &m.shards {
        for f in s.files.values() {
            verify_file(dir, f)?;
            verified += 1;
            disk += f.bytes;
        }
    }
    let nb = m.biomarkers.len();
    let mut cols: Vec<Vec<f64>> = vec![Vec::new(); nb];
    let mut examples = Vec::new();
    for s in &m.shards {
        let bio = read_array(dir, s, "biomarkers")?.to_f64();
        let status = read_array(dir, s, "status")?.to_f64();
        // The arrays must hold what the manifest says they hold, as `train` requires.
        let ok_rows = status.iter().filter(|&&v| v == 0.0).count() as u64;
        if status.len() as u64 != s.count || bio.len() != status.len() * nb || ok_rows != s.ok {
            bail!(
                "{}: shard {} holds {} simulations ({ok_rows} ok) in its arrays, but the manifest lists {} ({} ok)",
                dir.display(),
                s.index,
                status.len(),
                s.count,
                s.ok
            );
        }
        for (row, st) in status.iter().enumerate() {
            if *st == 0.0 {
                for (c, col) in cols.iter_mut().enumerate() {
                    col.push(bio[row * nb + c]);
                }
            }
        }
        if examples.len() < 5 {
            for e in read_errors(dir, s)?.into_iter().take(5 - examples.len()) {
                examples.push(format!("#{} {}: {}", e.index, e.kind, e.message));
            }
        }
    }
    let (done, ok, failed_by_kind) = m.counts();
    let biomarkers = m
        .biomarkers
        .iter()
        .zip(cols.iter_mut())
        .map(|(c, v)| ColumnStats {
            name: c.name.clone(),
            unit: c.unit.clone(),
            min: v.iter().copied().fold(f64::INFINITY, f64::min),
            max: v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            median: median(v),
        })
        .collect();
    Ok(DatasetInfo {
        simulator: m.simulator.clone(),
        preset: m.preset.clone(),
        seed: m.seed,
        n: m.n,
        job: [m.job.index, m.job.count],
        shards: [m.shards.len() as u64, m.job_shards().len() as u64],
        complete: m.complete(),
        done,
        ok,
        failed_by_kind,
        failure_examples: examples,
        prior: m.prior.dims.clone(),
        biomarkers,
        disk_bytes: disk,
        bytes_per_simulation: if done > 0 {
            disk as f64 / done as f64
        } else {
            0.0
        },
        verified_files: verified,
    })
}

/// Prints the report as a table.
pub fn print(i: &DatasetInfo) {
    println!(
        "simulator {} · preset {} · seed {} · job {}/{}",
        i.simulator, i.preset, i.seed, i.job[0], i.job[1]
    );
    println!(
        "simulations {}/{} ({} ok, {} failed) · shards {}/{}{} · {:.1} MB on disk ({:.0} bytes/simulation) · {} files verified",
        i.done,
        i.n,
        i.ok,
        i.done - i.ok,
        i.shards[0],
        i.shards[1],
        if i.complete {
            ""
        } else {
            " (incomplete: rerun the same generate command)"
        },
        i.disk_bytes as f64 / 1e6,
        i.bytes_per_simulation,
        i.verified_files
    );
    for (k, v) in &i.failed_by_kind {
        println!("  failed {k}: {v}");
    }
    for e in &i.failure_examples {
        println!("  e.g. {e}");
    }
    println!("prior:");
    for d in &i.prior {
        println!(
            "  {:<10} {:>12.4e} .. {:<12.4e} {}",
            d.name, d.low, d.high, d.unit
        );
    }
    println!(
        "{:<8} {:>12} {:>12} {:>12}  unit",
        "biomarker", "min", "median", "max"
    );
    for b in &i.biomarkers {
        println!(
            "{:<8} {:>12.4} {:>12.4} {:>12.4}  {}",
            b.name, b.min, b.median, b.max, b.unit
        );
    }
}
