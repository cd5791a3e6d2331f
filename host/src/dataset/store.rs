//! Shard files: `shard-NNNNN-{params,biomarkers,signals,status}.npy` and
//! `shard-NNNNN-errors.json`, written atomically and listed in the manifest.

use super::manifest::{FileEntry, ShardEntry, atomic_write, sha256_hex};
use super::simulator::{BIOMARKERS, CHANNELS, Failure, SIGNAL_SAMPLES, Simulation};
use crate::util::npy::{self, Dtype};
use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// One simulation's outcome, before it is written.
#[derive(Debug, Clone, PartialEq)]
pub struct Record {
    /// Global sample index.
    pub index: u64,
    /// Parameters (prior order).
    pub theta: Vec<f64>,
    /// Signals and biomarkers, or why not.
    pub outcome: Result<Simulation, Failure>,
}

/// A failed simulation as listed in `errors.json`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ErrorEntry {
    /// Global sample index.
    pub index: u64,
    /// Failure kind.
    pub kind: String,
    /// Detail.
    pub message: String,
}

/// The file name of one of a shard's arrays.
pub fn file_name(shard: u64, role: &str) -> String {
    let ext = if role == "errors" { "json" } else { "npy" };
    format!("shard-{shard:05}-{role}.{ext}")
}

/// True for names this module writes (so stray ones can be cleaned up).
pub fn is_shard_file(name: &str) -> bool {
    name.starts_with("shard-") && (name.ends_with(".npy") || name.ends_with("-errors.json"))
}

/// Writes shard `shard` (records in index order) and returns its manifest entry. The
/// entry is what makes it count: call [`super::manifest::Manifest::write`] after.
pub fn write_shard(dir: &Path, shard: u64, records: &[Record]) -> Result<ShardEntry> {
    let n = records.len();
    let first = records.first().map_or(0, |r| r.index);
    let n_params = records.first().map_or(0, |r| r.theta.len());
    let mut params = Vec::with_capacity(n * n_params);
    let mut bio = Vec::with_capacity(n * BIOMARKERS.len());
    let mut sig = Vec::with_capacity(n * CHANNELS.len() * SIGNAL_SAMPLES);
    let mut status = Vec::with_capacity(n);
    let mut errors = Vec::new();
    let mut failed_by_kind = BTreeMap::new();
    for (k, r) in records.iter().enumerate() {
        if r.index != first + k as u64 || r.theta.len() != n_params {
            bail!("internal: shard {shard} records are not contiguous");
        }
        params.extend_from_slice(&r.theta);
        match &r.outcome {
            Ok(s) => {
                bio.extend_from_slice(&s.biomarkers);
                sig.extend_from_slice(&s.signals);
                status.push(0);
            }
            Err(f) => {
                bio.extend(std::iter::repeat_n(f64::NAN, BIOMARKERS.len()));
                sig.extend(std::iter::repeat_n(
                    f32::NAN,
                    CHANNELS.len() * SIGNAL_SAMPLES,
                ));
                status.push(f.kind.status_code());
                *failed_by_kind.entry(f.kind.name().to_string()).or_insert(0) += 1;
                errors.push(ErrorEntry {
                    index: r.index,
                    kind: f.kind.name().to_string(),
                    message: f.message.clone(),
                });
            }
        }
    }
    let mut files = BTreeMap::new();
    let mut put = |role: &str, bytes: Vec<u8>| -> Result<()> {
        let name = file_name(shard, role);
        atomic_write(dir, &name, &bytes)?;
        files.insert(
            role.to_string(),
            FileEntry {
                sha256: sha256_hex(&bytes),
                bytes: bytes.len() as u64,
                name,
            },
        );
        Ok(())
    };
    let arr = |dtype, shape: &[usize], data: Vec<u8>| -> Result<Vec<u8>> {
        let mut out = Vec::with_capacity(data.len() + 128);
        npy::write(&mut out, dtype, shape, &data)?;
        Ok(out)
    };
    put(
        "params",
        arr(Dtype::F64, &[n, n_params], npy::f64_bytes(&params))?,
    )?;
    put(
        "biomarkers",
        arr(Dtype::F64, &[n, BIOMARKERS.len()], npy::f64_bytes(&bio))?,
    )?;
    put(
        "signals",
        arr(
            Dtype::F32,
            &[n, CHANNELS.len(), SIGNAL_SAMPLES],
            npy::f32_bytes(&sig),
        )?,
    )?;
    put("status", arr(Dtype::I32, &[n], npy::i32_bytes(&status))?)?;
    let mut ej = serde_json::to_string_pretty(&errors)?;
    ej.push('\n');
    put("errors", ej.into_bytes())?;
    Ok(ShardEntry {
        index: shard,
        first,
        count: n as u64,
        ok: (n - errors.len()) as u64,
        failed_by_kind,
        files,
    })
}

/// Reads one array of a shard (by role), checking its checksum first.
pub fn read_array(dir: &Path, entry: &ShardEntry, role: &str) -> Result<npy::Array> {
    let f = entry
        .files
        .get(role)
        .with_context(|| format!("shard {} has no '{role}' file in the manifest", entry.index))?;
    super::manifest::verify_file(dir, f)?;
    let bytes =
        std::fs::read(dir.join(&f.name)).with_context(|| format!("cannot read {}", f.name))?;
    npy::read(&mut bytes.as_slice()).map_err(|e| anyhow::anyhow!("{}: {e}", f.name))
}

/// Reads a shard's failure list.
pub fn read_errors(dir: &Path, entry: &ShardEntry) -> Result<Vec<ErrorEntry>> {
    let f = entry
        .files
        .get("errors")
        .with_context(|| format!("shard {} has no errors file in the manifest", entry.index))?;
    super::manifest::verify_file(dir, f)?;
    let text = std::fs::read_to_string(dir.join(&f.name))?;
    serde_json::from_str(&text).with_context(|| format!("{} is not valid JSON", f.name))
}
