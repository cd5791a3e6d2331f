//! `manifest.json`: what a dataset directory holds, and the proof of it (a shard counts
//! as written only once it is listed here with its checksums).

use super::prior::Prior;
use super::simulator::{BIOMARKERS, CHANNEL_UNITS, CHANNELS, SIGNAL_RATE_HZ, SIGNAL_SAMPLES};
use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// Manifest file name.
pub const MANIFEST: &str = "manifest.json";
/// Format identifier.
pub const FORMAT: &str = "cardiotwin-dataset";
/// Format version.
pub const FORMAT_VERSION: u32 = 1;

/// A name with a unit.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Column {
    /// Name.
    pub name: String,
    /// Unit.
    pub unit: String,
}

/// One file of a shard.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FileEntry {
    /// File name inside the dataset directory.
    pub name: String,
    /// Size, bytes.
    pub bytes: u64,
    /// SHA-256, hex.
    pub sha256: String,
}

/// One written shard.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ShardEntry {
    /// Shard number (0-based).
    pub index: u64,
    /// Global index of its first simulation.
    pub first: u64,
    /// Simulations in it.
    pub count: u64,
    /// Successful ones.
    pub ok: u64,
    /// Failed ones by kind.
    pub failed_by_kind: BTreeMap<String, u64>,
    /// Files: `params`, `biomarkers`, `signals`, `status`, `errors`.
    pub files: BTreeMap<String, FileEntry>,
}

/// Which part of a job array wrote this directory: shards `i` with `i % count == index`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Job {
    /// This job (0-based).
    pub index: u64,
    /// Jobs in the array.
    pub count: u64,
}

/// The whole manifest. No timestamps or host names: two runs with the same inputs
/// write the same bytes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Always [`FORMAT`].
    pub format: String,
    /// [`FORMAT_VERSION`].
    pub format_version: u32,
    /// cardiotwin version that wrote it.
    pub code_version: String,
    /// Simulator name and version.
    pub simulator: String,
    /// Simulation preset.
    pub preset: String,
    /// Prior seed.
    pub seed: u64,
    /// Simulations in the whole dataset (all jobs).
    pub n: u64,
    /// Simulations per shard (the last may hold fewer).
    pub shard_size: u64,
    /// The part of a job array this directory covers.
    pub job: Job,
    /// The prior the parameters were drawn from.
    pub prior: Prior,
    /// Signal rate, Hz.
    pub signal_rate_hz: u32,
    /// Samples per channel.
    pub signal_samples: usize,
    /// Signal channels (second axis of `signals`).
    pub channels: Vec<Column>,
    /// Parameter columns.
    pub params: Vec<Column>,
    /// Biomarker columns.
    pub biomarkers: Vec<Column>,
    /// Meaning of the values in `status`.
    pub status_codes: BTreeMap<String, i32>,
    /// Written shards, by index.
    pub shards: Vec<ShardEntry>,
}

/// Status codes of `status.npy` (0 = ok).
pub fn status_codes() -> BTreeMap<String, i32> {
    crate::schema::STATUS_CLASSES
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect()
}

impl Manifest {
    /// A manifest with no shards yet.
    pub fn new(
        simulator: String,
        preset: &str,
        seed: u64,
        n: u64,
        shard_size: u64,
        job: Job,
        prior: Prior,
    ) -> Self {
        let col = |name: &str, unit: &str| Column {
            name: name.into(),
            unit: unit.into(),
        };
        Self {
            format: FORMAT.into(),
            format_version: FORMAT_VERSION,
            code_version: concat!("cardiotwin ", env!("CARGO_PKG_VERSION")).into(),
            simulator,
            preset: preset.into(),
            seed,
            n,
            shard_size,
            job,
            params: prior.dims.iter().map(|d| col(&d.name, &d.unit)).collect(),
            prior,
            signal_rate_hz: SIGNAL_RATE_HZ,
            signal_samples: SIGNAL_SAMPLES,
            channels: CHANNELS
                .iter()
                .zip(CHANNEL_UNITS)
                .map(|(c, u)| col(c, u))
                .collect(),
            biomarkers: BIOMARKERS.iter().map(|(b, u)| col(b, u)).collect(),
            status_codes: status_codes(),
            shards: Vec::new(),
        }
    }

    /// Shards in the whole dataset.
    pub fn total_shards(&self) -> u64 {
        self.n.div_ceil(self.shard_size.max(1))
    }

    /// Shard indices this job is responsible for.
    pub fn job_shards(&self) -> Vec<u64> {
        (0..self.total_shards())
            .filter(|i| i % self.job.count == self.job.index)
            .collect()
    }

    /// (first, count) of shard `i`.
    pub fn shard_range(&self, i: u64) -> (u64, u64) {
        let first = i * self.shard_size;
        (first, self.shard_size.min(self.n.saturating_sub(first)))
    }

    /// True when every shard of this job is written.
    pub fn complete(&self) -> bool {
        self.shards.len() as u64 == self.job_shards().len() as u64
    }

    /// Simulations written, successful, and failed by kind.
    pub fn counts(&self) -> (u64, u64, BTreeMap<String, u64>) {
        let mut failed = BTreeMap::new();
        let (mut done, mut ok) = (0, 0);
        for s in &self.shards {
            done += s.count;
            ok += s.ok;
            for (k, v) in &s.failed_by_kind {
                *failed.entry(k.clone()).or_insert(0) += v;
            }
        }
        (done, ok, failed)
    }

    /// The first field in which `other` describes a different dataset (everything but
    /// the shard list and the job), as `(field, ours, theirs)`.
    pub fn identity_mismatch(&self, other: &Manifest) -> Option<(&'static str, String, String)> {
        macro_rules! cmp {
            ($($f:ident),*) => {$(
                if self.$f != other.$f {
                    return Some((stringify!($f), format!("{:?}", self.$f), format!("{:?}", other.$f)));
                }
            )*};
        }
        cmp!(
            format,
            format_version,
            code_version,
            simulator,
            preset,
            seed,
            n,
            shard_size,
            prior,
            signal_rate_hz,
            signal_samples,
            channels,
            params,
            biomarkers,
            status_codes
        );
        None
    }

    /// Reads `dir/manifest.json`, `None` if there is none.
    pub fn read(dir: &Path) -> Result<Option<Self>> {
        let path = dir.join(MANIFEST);
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(e).with_context(|| format!("cannot read {}", path.display())),
        };
        let m: Manifest = serde_json::from_str(&text)
            .with_context(|| format!("{} is not a valid cardiotwin manifest", path.display()))?;
        if m.format != FORMAT {
            bail!(
                "{}: format '{}' is not '{FORMAT}'",
                path.display(),
                m.format
            );
        }
        if m.format_version != FORMAT_VERSION {
            bail!(
                "{}: format version {} is not supported (this cardiotwin reads {FORMAT_VERSION})",
                path.display(),
                m.format_version
            );
        }
        m.check_consistent()
            .with_context(|| format!("{} does not add up", path.display()))?;
        Ok(Some(m))
    }

    /// Checks that the shard list describes this dataset: the job is a part of an
    /// array, `n` within what one dataset holds, and every shard listed once, this
    /// job's, at its place, with the size its place has and its successes and failures
    /// adding up to that size. (Without it a hand-edited manifest could claim 644 of
    /// 600 simulations.)
    pub fn check_consistent(&self) -> Result<()> {
        use super::generate::{MAX_SHARDS, MAX_SIMULATIONS};
        if self.shard_size == 0 {
            bail!("shard_size is 0");
        }
        if self.n > MAX_SIMULATIONS || self.total_shards() > MAX_SHARDS {
            bail!(
                "n = {} in shards of {} is beyond what one dataset holds ({MAX_SIMULATIONS} simulations, {MAX_SHARDS} shards)",
                self.n,
                self.shard_size
            );
        }
        if self.job.count == 0 || self.job.index >= self.job.count {
            bail!(
                "job {}/{} is not a part of an array (need 0 <= index < count)",
                self.job.index,
                self.job.count
            );
        }
        let mut seen = std::collections::BTreeSet::new();
        for s in &self.shards {
            if s.index >= self.total_shards() {
                bail!(
                    "shard {} is beyond the {} shards of n = {} in shards of {}",
                    s.index,
                    self.total_shards(),
                    self.n,
                    self.shard_size
                );
            }
            if s.index % self.job.count != self.job.index {
                bail!(
                    "shard {} belongs to job {} of {}, not to this directory's job {}",
                    s.index,
                    s.index % self.job.count,
                    self.job.count,
                    self.job.index
                );
            }
            if !seen.insert(s.index) {
                bail!("shard {} is listed twice", s.index);
            }
            let (first, count) = self.shard_range(s.index);
            if s.first != first || s.count != count {
                bail!(
                    "shard {} lists simulations {}..{}, but its place in n = {} (shards of {}) is {first}..{}",
                    s.index,
                    s.first,
                    s.first.saturating_add(s.count),
                    self.n,
                    self.shard_size,
                    first + count
                );
            }
            let failed: u64 = s.failed_by_kind.values().sum();
            if s.ok.checked_add(failed) != Some(s.count) {
                bail!(
                    "shard {}: {} ok and {failed} failed do not add up to its {} simulations",
                    s.index,
                    s.ok,
                    s.count
                );
            }
        }
        Ok(())
    }

    /// Writes `dir/manifest.json` atomically (temporary file, fsync, rename, fsync dir).
    pub fn write(&self, dir: &Path) -> Result<()> {
        let mut text = serde_json::to_string_pretty(self)?;
        text.push('\n');
        atomic_write(dir, MANIFEST, text.as_bytes())
    }
}

pub use crate::util::{atomic_write, atomic_write_path, sha256_hex};

/// Checks one file against its entry; the error names the file and what differs.
pub fn verify_file(dir: &Path, f: &FileEntry) -> Result<()> {
    let path = dir.join(&f.name);
    let bytes = std::fs::read(&path).with_context(|| format!("cannot read {}", path.display()))?;
    if bytes.len() as u64 != f.bytes {
        bail!(
            "{} is corrupt: {} bytes, the manifest says {}",
            path.display(),
            bytes.len(),
            f.bytes
        );
    }
    let sum = sha256_hex(&bytes);
    if sum != f.sha256 {
        bail!(
            "{} is corrupt: SHA-256 {sum} differs from the manifest's {}",
            path.display(),
            f.sha256
        );
    }
    Ok(())
}
