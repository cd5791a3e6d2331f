//! `dataset merge`: joins directories made by the jobs of a job array (or on several
//! machines) into one, refusing datasets that are not parts of the same whole.

use super::manifest::{Job, Manifest, verify_file};
use anyhow::{Context, Result, bail};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// What a merge did.
#[derive(Debug, Clone, Serialize)]
pub struct MergeSummary {
    /// Shards in the result.
    pub shards: u64,
    /// Shards the whole dataset has.
    pub total_shards: u64,
    /// Simulations in the result.
    pub simulations: u64,
    /// Every shard of the dataset is present.
    pub complete: bool,
}

/// Merges `inputs` into the new directory `out`.
pub fn merge(inputs: &[PathBuf], out: &Path) -> Result<MergeSummary> {
    if inputs.is_empty() {
        bail!("dataset merge needs at least one input directory");
    }
    if Manifest::read(out)?.is_some() {
        bail!(
            "{} already holds a dataset; merge into a new directory",
            out.display()
        );
    }
    let mut manifests = Vec::new();
    for dir in inputs {
        let m = Manifest::read(dir)?.with_context(|| {
            format!(
                "{} has no manifest.json: not a cardiotwin dataset",
                dir.display()
            )
        })?;
        manifests.push((dir, m));
    }
    let (first_dir, base) = (&manifests[0].0, manifests[0].1.clone());
    for (dir, m) in &manifests[1..] {
        if let Some((field, a, b)) = base.identity_mismatch(m) {
            bail!(
                "cannot merge {} into {}: {field} differs ({b} vs {a}); only parts of one dataset merge",
                dir.display(),
                first_dir.display()
            );
        }
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let _lock = super::lock::DatasetLock::acquire(out)?;
    let mut merged = base.clone();
    merged.shards.clear();
    merged.job = Job { index: 0, count: 1 };
    for (dir, m) in &manifests {
        for s in &m.shards {
            if let Some(prev) = merged.shards.iter().find(|p| p.index == s.index) {
                if prev.files == s.files {
                    continue; // the same shard from two places: identical bytes, keep one
                }
                bail!(
                    "shard {} appears in two inputs with different contents ({})",
                    s.index,
                    dir.display()
                );
            }
            for f in s.files.values() {
                verify_file(dir, f)?;
                let tmp = out.join(format!(".tmp-{}", f.name));
                std::fs::copy(dir.join(&f.name), &tmp)
                    .with_context(|| format!("cannot copy {} from {}", f.name, dir.display()))?;
                std::fs::File::open(&tmp).and_then(|h| h.sync_all())?;
                std::fs::rename(&tmp, out.join(&f.name))?;
            }
            merged.shards.push(s.clone());
        }
    }
    merged.shards.sort_by_key(|s| s.index);
    merged.write(out)?;
    let (done, _, _) = merged.counts();
    Ok(MergeSummary {
        shards: merged.shards.len() as u64,
        total_shards: merged.total_shards(),
        simulations: done,
        complete: merged.complete(),
    })
}
