//! `dataset generate`: parallel, resumable, sharded simulation.
//!
//! Crash safety: a shard is simulated in memory, its files are written under temporary
//! names, synced and renamed, and only then is it added to `manifest.json` (itself
//! replaced atomically). On a rerun, temporary files and shard files the manifest does
//! not list are deleted, listed shards are verified against their checksums (a corrupt
//! one is dropped and redone), and the missing shards are simulated. Because every
//! parameter vector is a function of (seed, index), a redone shard is byte-identical.

use super::manifest::{Job, Manifest, verify_file};
use super::prior::Prior;
use super::simulator::{Failure, Simulator, check_output};
use super::store::{Record, is_shard_file, write_shard};
use anyhow::{Context, Result, bail};
use rayon::prelude::*;
use serde::Serialize;
use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// What to generate.
#[derive(Debug, Clone)]
pub struct GenerateOptions {
    /// Simulations in the whole dataset.
    pub n: u64,
    /// Prior seed.
    pub seed: u64,
    /// Preset name (recorded).
    pub preset: String,
    /// Dataset directory.
    pub out: PathBuf,
    /// Worker threads (None: all cores).
    pub jobs: Option<usize>,
    /// Part of a job array.
    pub job: Job,
    /// Simulations per shard.
    pub shard_size: u64,
    /// Interval of the plain log lines when stderr is not a terminal.
    pub log_every: Duration,
}

/// What a run did.
#[derive(Debug, Clone, Serialize)]
pub struct GenerateSummary {
    /// Simulations run by this invocation.
    pub simulated_now: u64,
    /// Shards found already written (resumed from).
    pub shards_resumed: u64,
    /// Shards dropped because their files failed verification.
    pub shards_redone: u64,
    /// Simulations in the directory now.
    pub done: u64,
    /// Successful ones.
    pub ok: u64,
    /// Failed ones by kind.
    pub failed_by_kind: BTreeMap<String, u64>,
    /// All of this job's shards are written.
    pub complete: bool,
    /// Wall time, s.
    pub seconds: f64,
    /// Simulations per second in this invocation.
    pub sims_per_second: f64,
}

fn simulate_one(sim: &dyn Simulator, prior: &Prior, seed: u64, index: u64) -> Record {
    let theta = prior.sample(seed, index);
    let outcome =
        match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| sim.simulate(&theta))) {
            Ok(Ok(s)) => check_output(&s).map(|_| s),
            Ok(Err(f)) => Err(f),
            Err(p) => Err(Failure {
                kind: crate::schema::FailureKind::Panic,
                message: p
                    .downcast_ref::<&str>()
                    .map(|s| s.to_string())
                    .or_else(|| p.downcast_ref::<String>().cloned())
                    .unwrap_or_else(|| "simulator panicked".into()),
            }),
        };
    Record {
        index,
        theta,
        outcome,
    }
}

/// Prepares `opts.out` for (re)generation and returns its manifest with only verified
/// shards listed, plus (resumed, dropped) shard counts.
/// The most simulations one dataset holds (checked before anything is planned: the
/// shard list is built up front).
pub const MAX_SIMULATIONS: u64 = 100_000_000;
/// The most shards one dataset is split into.
pub const MAX_SHARDS: u64 = 1_000_000;

fn prepare(
    opts: &GenerateOptions,
    sim: &dyn Simulator,
) -> Result<(Manifest, u64, u64, super::lock::DatasetLock)> {
    if opts.n == 0 || opts.shard_size == 0 {
        bail!("--n and --shard-size must be at least 1");
    }
    if opts.n > MAX_SIMULATIONS {
        bail!(
            "--n {} is more than the {MAX_SIMULATIONS} simulations one dataset holds",
            opts.n
        );
    }
    if opts.n.div_ceil(opts.shard_size) > MAX_SHARDS {
        bail!(
            "--n {} in shards of {} makes {} shards, more than {MAX_SHARDS}; use a larger --shard-size",
            opts.n,
            opts.shard_size,
            opts.n.div_ceil(opts.shard_size)
        );
    }
    if opts.job.count == 0 || opts.job.index >= opts.job.count {
        bail!(
            "--shard {}/{}: K must be in 0..M",
            opts.job.index,
            opts.job.count
        );
    }
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("cannot create {}", opts.out.display()))?;
    let lock = super::lock::DatasetLock::acquire(&opts.out)?;
    let fresh = Manifest::new(
        sim.version(),
        &opts.preset,
        opts.seed,
        opts.n,
        opts.shard_size,
        opts.job,
        Prior::paper(),
    );
    let mut m = match Manifest::read(&opts.out)? {
        Some(old) => {
            if let Some((field, ours, theirs)) = fresh.identity_mismatch(&old) {
                bail!(
                    "{} already holds a different dataset ({field} is {theirs} there, {ours} here); use another --out",
                    opts.out.display()
                );
            }
            if old.job != fresh.job {
                bail!(
                    "{} holds job {}/{}, not {}/{}; use another --out",
                    opts.out.display(),
                    old.job.index,
                    old.job.count,
                    fresh.job.index,
                    fresh.job.count
                );
            }
            old
        }
        None => fresh,
    };
    let before = m.shards.len() as u64;
    m.shards.retain(|s| {
        let bad = s
            .files
            .values()
            .find_map(|f| verify_file(&opts.out, f).err());
        if let Some(e) = &bad {
            eprintln!("warning: redoing shard {}: {e:#}", s.index);
        }
        bad.is_none()
    });
    let dropped = before - m.shards.len() as u64;
    // Anything we might have been writing when interrupted.
    let listed: std::collections::BTreeSet<String> = m
        .shards
        .iter()
        .flat_map(|s| s.files.values().map(|f| f.name.clone()))
        .collect();
    for entry in std::fs::read_dir(&opts.out)
        .with_context(|| format!("cannot list {}", opts.out.display()))?
    {
        let entry = entry?;
        let name = entry.file_name().to_string_lossy().to_string();
        if name.starts_with(".tmp-") || (is_shard_file(&name) && !listed.contains(&name)) {
            std::fs::remove_file(entry.path())
                .with_context(|| format!("cannot remove stray {name}"))?;
        }
    }
    m.write(&opts.out)?;
    Ok((m, before - dropped, dropped, lock))
}

/// Generates (or completes) the dataset in `opts.out`.
pub fn generate(opts: &GenerateOptions, sim: &dyn Simulator) -> Result<GenerateSummary> {
    let start = Instant::now();
    let (mut m, resumed, redone, _lock) = prepare(opts, sim)?;
    let done: std::collections::BTreeSet<u64> = m.shards.iter().map(|s| s.index).collect();
    let todo: Vec<u64> = m
        .job_shards()
        .into_iter()
        .filter(|i| !done.contains(i))
        .collect();
    let total: u64 = todo.iter().map(|&i| m.shard_range(i).1).sum();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(opts.jobs.unwrap_or(0))
        .build()
        .context("cannot start worker threads")?;
    let counter = AtomicU64::new(0);
    let failures = AtomicU64::new(0);
    let finished = AtomicBool::new(false);
    let tty = std::io::stderr().is_terminal();
    let bar = if tty {
        let b = indicatif::ProgressBar::new(total);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{bar:40} {pos}/{len} sims  {per_sec}  ETA {eta}  {msg}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b
    } else {
        indicatif::ProgressBar::hidden()
    };
    let prior = m.prior.clone();
    let result: Result<()> = std::thread::scope(|scope| {
        if !tty && total > 0 {
            scope.spawn(|| {
                let t0 = Instant::now();
                let mut next = opts.log_every;
                while !finished.load(Ordering::Relaxed) {
                    std::thread::sleep(Duration::from_millis(100));
                    if t0.elapsed() >= next {
                        next += opts.log_every;
                        let c = counter.load(Ordering::Relaxed);
                        let rate = c as f64 / t0.elapsed().as_secs_f64();
                        let eta = if rate > 0.0 { (total - c) as f64 / rate } else { f64::INFINITY };
                        eprintln!(
                            "dataset: {c}/{total} simulations ({:.1} %), {rate:.1}/s, ETA {eta:.0} s, {} failed",
                            100.0 * c as f64 / total as f64,
                            failures.load(Ordering::Relaxed)
                        );
                    }
                }
            });
        }
        for &shard in &todo {
            let (first, count) = m.shard_range(shard);
            let records: Vec<Record> = pool.install(|| {
                (first..first + count)
                    .into_par_iter()
                    .map(|i| {
                        let r = simulate_one(sim, &prior, opts.seed, i);
                        counter.fetch_add(1, Ordering::Relaxed);
                        if r.outcome.is_err() {
                            let f = failures.fetch_add(1, Ordering::Relaxed) + 1;
                            bar.set_message(format!("{f} failed"));
                        }
                        bar.inc(1);
                        r
                    })
                    .collect()
            });
            let entry = write_shard(&opts.out, shard, &records)?;
            m.shards.push(entry);
            m.shards.sort_by_key(|s| s.index);
            m.write(&opts.out)?;
        }
        finished.store(true, Ordering::Relaxed);
        Ok(())
    });
    finished.store(true, Ordering::Relaxed);
    bar.finish_and_clear();
    result?;
    let (done, ok, failed_by_kind) = m.counts();
    let seconds = start.elapsed().as_secs_f64();
    Ok(GenerateSummary {
        simulated_now: total,
        shards_resumed: resumed,
        shards_redone: redone,
        done,
        ok,
        failed_by_kind,
        complete: m.complete(),
        seconds,
        sims_per_second: total as f64 / seconds.max(1e-9),
    })
}
