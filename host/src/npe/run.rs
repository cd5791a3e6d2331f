//! A training run: every (combination, seed) model of a run in one directory
//! (`cardiotwin train`'s library side; the command is `crate::commands::train`).
//!
//! ```text
//! RUN/
//!   run.json       dataset, configuration, combinations, seeds, record counts
//!   config.toml    the resolved configuration
//!   split.json     train/validation/test record indices (shared by all models)
//!   metrics.json   combination → seed → training outcome
//!   <combo>/seed<k>/ model.bpk model.json metrics.json config.toml train_log.csv loss.png
//!                    [checkpoint/ while training]
//! ```
//! Rerunning the same command resumes: finished models are kept, interrupted ones
//! continue from their checkpoint.
//!
//! The tasks of a job array may share one run directory (`--shard K/M`: task K trains
//! the models `i % M == K`). Each task writes the same `run.json`, `config.toml` and
//! `split.json` (same bytes, each written to its own temporary name and renamed into
//! place), its models' directories only, and `metrics.json` as the union of every
//! finished model found in the directory, so that the directory ends up as a single
//! process would have left it.

use super::config::{Combo, NpeConfig};
use super::data::{Split, read_manifest};
use super::train::{TrainData, TrainOptions, TrainOutcome, files, train_model};
use crate::dataset::manifest::Job;
use anyhow::{Context, Result, anyhow, bail};
use cardiotwin_shared::SignalKind;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// `run.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunInfo {
    /// Dataset path as given.
    pub dataset: String,
    /// Dataset simulator / preset / prior seed / records.
    pub dataset_identity: (String, String, u64, u64),
    /// Configuration name.
    pub config: String,
    /// Combinations trained.
    pub combos: Vec<Combo>,
    /// Seeds per combination.
    pub seeds: u64,
    /// Usable training records.
    pub n_train: usize,
    /// Usable validation records.
    pub n_val: usize,
    /// Usable test records (left for evaluation).
    pub n_test: usize,
    /// Failed simulations per subset and kind (excluded).
    pub failed: BTreeMap<String, BTreeMap<String, u64>>,
    /// Train/validation records dropped by a preprocessing check.
    pub rejected_preprocessing: usize,
    /// Validation window offset.
    pub eval_offset: u64,
    /// Largest offset (training offsets are uniform on `0..=max_offset`).
    pub max_offset: u64,
}

/// Default number of concurrent training jobs: one per core. The paper's models are
/// small enough that one thread per model uses a core better than sharing it.
pub fn default_jobs() -> usize {
    rayon::current_num_threads().max(1)
}

/// Where model `k` of `combo` lives inside a run directory.
pub fn model_dir(run: &Path, combo: &Combo, k: u64) -> PathBuf {
    run.join(combo.name()).join(format!("seed{k}"))
}

/// Which models a run trains: every combination × `seeds`, each for the configuration's
/// `train.max_epochs` unless `combo_epochs` caps its combination otherwise.
#[derive(Debug, Clone, Copy)]
pub struct RunModels<'a> {
    /// Combinations.
    pub combos: &'a [Combo],
    /// Seeds per combination.
    pub seeds: u64,
    /// Combination name → epoch cap.
    pub combo_epochs: &'a BTreeMap<String, usize>,
}

/// Writes `bytes` to `path` so that several processes (the tasks of a job array,
/// perhaps on several hosts of a shared file system) may write the same file at once:
/// each writes a temporary file of its own, fsyncs it and renames it into place, so a
/// reader sees one whole version. ([`crate::util::atomic_write`]'s fixed temporary name
/// would let two writers truncate each other's file.)
fn write_shared(path: &Path, bytes: &[u8]) -> Result<()> {
    use std::sync::atomic::{AtomicU64, Ordering};
    static SERIAL: AtomicU64 = AtomicU64::new(0);
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let name = path
        .file_name()
        .and_then(|n| n.to_str())
        .with_context(|| format!("{} has no file name", path.display()))?;
    // The pid tells processes on one host apart, the clock and the random hasher key
    // those of different hosts.
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0);
    let salt = {
        use std::hash::{BuildHasher, Hasher};
        let mut h = std::collections::hash_map::RandomState::new().build_hasher();
        h.write_u128(nanos);
        h.finish()
    };
    let tmp = dir.join(format!(
        ".tmp-{name}.{}-{}-{salt:016x}",
        std::process::id(),
        SERIAL.fetch_add(1, Ordering::Relaxed)
    ));
    crate::util::atomic_write_via(&tmp, path, bytes)
}

/// The run's `metrics.json`: combination → `seed<k>` → training outcome of every model
/// of `run_models` whose training has finished (weights and `metrics.json` in its
/// directory), whichever process trained it. Each outcome is its model's own
/// `metrics.json` text, not a re-serialised parse of it (serde_json does not read every
/// float back exactly), so a model trained by another task reads as if trained here.
fn run_metrics(run: &Path, run_models: &[(&Combo, u64)], base_seed: u64) -> Result<String> {
    let mut texts: BTreeMap<String, BTreeMap<String, String>> = BTreeMap::new();
    for &(combo, k) in run_models {
        let dir = model_dir(run, combo, k);
        let path = dir.join(files::METRICS);
        if !(path.is_file() && dir.join(files::WEIGHTS).is_file()) {
            continue;
        }
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        // Checked as a JSON value, not a TrainOutcome: a loss that was NaN is null there.
        let o: serde_json::Value = serde_json::from_str(&text)
            .with_context(|| format!("{} is not valid JSON", path.display()))?;
        let seed = base_seed + k;
        if o.get("combo") != Some(&serde_json::to_value(combo)?)
            || o.get("seed").and_then(|s| s.as_u64()) != Some(seed)
        {
            bail!(
                "{} is not the outcome of {combo} seed {seed}; use a new run directory",
                path.display()
            );
        }
        texts
            .entry(combo.name())
            .or_default()
            .insert(format!("seed{k}"), text.trim_end().to_string());
    }
    Ok(nest_pretty(&texts))
}

/// `serde_json::to_string_pretty` of a two-level map of pretty-printed JSON values,
/// from their texts, with a final newline: the value texts are nested two levels deep,
/// which indents every line after their first by four spaces.
fn nest_pretty(texts: &BTreeMap<String, BTreeMap<String, String>>) -> String {
    fn key(k: &str) -> String {
        serde_json::to_string(k).unwrap_or_else(|_| format!("\"{k}\""))
    }
    if texts.is_empty() {
        return "{}\n".to_string();
    }
    let outer: Vec<String> = texts
        .iter()
        .map(|(combo, seeds)| {
            let inner: Vec<String> = seeds
                .iter()
                .map(|(seed, v)| format!("    {}: {}", key(seed), v.replace('\n', "\n    ")))
                .collect();
            format!("  {}: {{\n{}\n  }}", key(combo), inner.join(",\n"))
        })
        .collect();
    format!("{{\n{}\n}}\n", outer.join(",\n"))
}

/// Rewrites the run's `metrics.json` from the models finished so far, and again while
/// the directory changes under it: a task that finished meanwhile may have written an
/// older union after this one's, but every task rereads after its own write, so the
/// last writer's file holds every model finished before it.
fn write_run_metrics(
    path: &Path,
    run: &Path,
    run_models: &[(&Combo, u64)],
    base_seed: u64,
) -> Result<()> {
    let mut text = run_metrics(run, run_models, base_seed)?;
    for _ in 0..=run_models.len() {
        write_shared(path, text.as_bytes())?;
        let now = run_metrics(run, run_models, base_seed)?;
        if now == text {
            break;
        }
        text = now;
    }
    Ok(())
}

/// Parses `--combo-epochs` (`COMBO=N,COMBO=N`, empty for none) into combination name
/// → epoch cap.
pub fn parse_combo_epochs(text: &str) -> Result<BTreeMap<String, usize>> {
    let mut caps = BTreeMap::new();
    for item in text.split(',').map(str::trim).filter(|t| !t.is_empty()) {
        let Some((combo, n)) = item.split_once('=') else {
            bail!("--combo-epochs: '{item}' is not COMBO=EPOCHS");
        };
        let combo = Combo::parse(combo.trim())?;
        let n: usize = n.trim().parse().ok().filter(|&n| n > 0).with_context(|| {
            format!("--combo-epochs: '{item}' needs a positive whole number of epochs")
        })?;
        caps.insert(combo.name(), n);
    }
    Ok(caps)
}

/// Trains every (combo, seed) into `out` (library form of the command), `jobs` models
/// at a time, each on its share of the rayon threads.
pub fn train_run(
    dataset: &Path,
    models: &RunModels,
    cfg: &NpeConfig,
    out: &Path,
    progress: bool,
    jobs: usize,
) -> Result<Vec<TrainOutcome>> {
    let whole = Job { index: 0, count: 1 };
    train_run_part(dataset, models, whole, cfg, out, progress, jobs)
}

/// [`train_run`] of one part of a job array: only the models `i % part.count ==
/// part.index` (in the report's order) are trained and returned, while the run-level
/// files describe the whole run, so the parts, run one after another or at once, leave
/// the directory a single [`train_run`] would.
pub fn train_run_part(
    dataset: &Path,
    models: &RunModels,
    part: Job,
    cfg: &NpeConfig,
    out: &Path,
    progress: bool,
    jobs: usize,
) -> Result<Vec<TrainOutcome>> {
    let RunModels {
        combos,
        seeds,
        combo_epochs,
    } = *models;
    if let Some(name) = combo_epochs
        .keys()
        .find(|name| !combos.iter().any(|c| &c.name() == *name))
    {
        bail!("epoch cap for {name}, which this run does not train");
    }
    let n_models = combos.len() as u64 * seeds;
    if part.count == 0 || part.index >= part.count {
        bail!("--shard {}/{}: need 0 <= K < M", part.index, part.count);
    }
    if part.count > n_models {
        bail!(
            "--shard {}/{}: this run has only {n_models} models ({} combinations × {seeds} seeds), so at most {n_models} parts (a job array of --array=0-{})",
            part.index,
            part.count,
            combos.len(),
            n_models.saturating_sub(1)
        );
    }
    let m = read_manifest(dataset)?;
    if !m.complete() {
        bail!(
            "{}: dataset is incomplete (resume its generation first)",
            dataset.display()
        );
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let split_path = out.join("split.json");
    let split = if split_path.is_file() {
        let s = Split::read(&split_path)?;
        if s.seed != cfg.data.split_seed || s.n_records != m.n {
            bail!(
                "{}: split is for seed {} over {} records, not seed {} over {}; use a new run directory",
                split_path.display(),
                s.seed,
                s.n_records,
                cfg.data.split_seed,
                m.n
            );
        }
        s
    } else {
        let mut s = Split::make(dataset, &cfg.data)?;
        if let Some(n) = cfg.data.train_limit {
            s = s.with_train_limit(n, cfg.data.split_seed);
        }
        // Not `Split::write`: the tasks of an array may all write it at once.
        write_shared(&split_path, serde_json::to_string(&s)?.as_bytes())?;
        s
    };
    if let Some(n) = cfg.data.train_limit
        && split.train.len() > n
    {
        bail!(
            "{}: split holds {} training records, more than data.train_limit = {n}; use a new run directory",
            split_path.display(),
            split.train.len()
        );
    }
    let kinds: Vec<SignalKind> = SignalKind::ALL
        .into_iter()
        .filter(|k| combos.iter().any(|c| c.signals().contains(k)))
        .collect();
    let data = TrainData::prepare(dataset, &split, &kinds, cfg)?;
    let info = RunInfo {
        dataset: dataset.display().to_string(),
        dataset_identity: (m.simulator.clone(), m.preset.clone(), m.seed, m.n),
        config: cfg.name.clone(),
        combos: combos.to_vec(),
        seeds,
        n_train: data.train_rows.len(),
        n_val: data.val_rows.len(),
        n_test: split.test.len(),
        failed: split.failed.clone(),
        rejected_preprocessing: data.records.rejected.len(),
        eval_offset: data.eval_offset,
        max_offset: data.records.max_offset,
    };
    let run_json = out.join("run.json");
    if run_json.is_file() {
        let text = std::fs::read_to_string(&run_json)
            .with_context(|| format!("cannot read {}", run_json.display()))?;
        let prev: RunInfo = serde_json::from_str(&text).with_context(|| {
            format!(
                "{} is not valid JSON (damaged by hand or an older version): delete it and rerun, or use a new run directory",
                run_json.display()
            )
        })?;
        if prev.dataset_identity != info.dataset_identity {
            bail!(
                "{}: run was made from another dataset; use a new run directory",
                out.display()
            );
        }
    }
    write_shared(
        &run_json,
        (serde_json::to_string_pretty(&info)? + "\n").as_bytes(),
    )?;
    write_shared(&out.join("config.toml"), cfg.to_toml()?.as_bytes())?;
    eprintln!(
        "train: {} training / {} validation records ({} test held out; {} failed simulations and {} preprocessing rejects excluded)",
        info.n_train,
        info.n_val,
        info.n_test,
        split.failed.values().flat_map(|m| m.values()).sum::<u64>(),
        info.rejected_preprocessing
    );
    let opts = TrainOptions {
        max_epochs: None,
        progress,
        stop_after: None,
        bars: Some(indicatif::MultiProgress::new()),
    };
    // Models in the order reported; trained costliest first (signals × epochs: an epoch
    // costs about the same per signal) so that parallel jobs finish together.
    let run_models: Vec<(&Combo, u64)> = combos
        .iter()
        .flat_map(|c| (0..seeds).map(move |k| (c, k)))
        .collect();
    let models: Vec<(&Combo, u64)> = run_models
        .iter()
        .enumerate()
        .filter(|(i, _)| *i as u64 % part.count == part.index)
        .map(|(_, m)| *m)
        .collect();
    let epochs_of = |c: &Combo| {
        combo_epochs
            .get(&c.name())
            .copied()
            .unwrap_or(cfg.train.max_epochs)
    };
    let mut queue: Vec<usize> = (0..models.len()).collect();
    queue.sort_by_key(|&i| {
        let c = models[i].0;
        std::cmp::Reverse(c.signals().len() * epochs_of(c))
    });
    let jobs = jobs.clamp(1, models.len().max(1));
    let threads = (rayon::current_num_threads() / jobs).max(1);
    let next = std::sync::Mutex::new(queue.into_iter());
    let results: std::sync::Mutex<Vec<Option<Result<TrainOutcome>>>> =
        std::sync::Mutex::new((0..models.len()).map(|_| None).collect());
    let summary = std::sync::Mutex::new(());
    let metrics_path = out.join("metrics.json");
    let worker = || -> Result<()> {
        // Each job gets its own share of the cores: burn's CPU kernels parallelise
        // through rayon, and small models use a single thread better than two.
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .context("cannot start a training thread pool")?;
        loop {
            let Some(i) = next
                .lock()
                .map_err(|_| anyhow!("training queue poisoned"))?
                .next()
            else {
                return Ok(());
            };
            let (combo, k) = models[i];
            let seed = cfg.train.seed + k;
            let dir = model_dir(out, combo, k);
            let model_opts = TrainOptions {
                max_epochs: combo_epochs.get(&combo.name()).copied(),
                ..opts.clone()
            };
            let r = pool
                .install(|| train_model(&data, combo, cfg, seed, &dir, &model_opts))
                .with_context(|| format!("training {combo} seed {seed}"));
            if let Ok(o) = &r {
                let line = format!(
                    "train: {combo} seed {seed}: {} epochs, best validation loss {:.4} at epoch {}, {:.2} s/epoch",
                    o.epochs, o.best_val_loss, o.best_epoch, o.seconds_per_epoch
                );
                match &opts.bars {
                    Some(b) if progress => b.suspend(|| eprintln!("{line}")),
                    _ => eprintln!("{line}"),
                }
                let _one_writer = summary.lock().map_err(|_| anyhow!("summary poisoned"))?;
                write_run_metrics(&metrics_path, out, &run_models, cfg.train.seed)?;
            }
            let failed = r.is_err();
            results.lock().map_err(|_| anyhow!("results poisoned"))?[i] = Some(r);
            if failed {
                return Ok(());
            }
        }
    };
    std::thread::scope(|s| -> Result<()> {
        let handles: Vec<_> = (0..jobs).map(|_| s.spawn(worker)).collect();
        for h in handles {
            h.join().map_err(|_| anyhow!("a training job panicked"))??;
        }
        Ok(())
    })?;
    let results = results
        .into_inner()
        .map_err(|_| anyhow!("results poisoned"))?;
    let mut outcomes = Vec::with_capacity(models.len());
    for r in results.into_iter().flatten() {
        outcomes.push(r?);
    }
    if outcomes.len() != models.len() {
        bail!("training stopped before every model was trained");
    }
    Ok(outcomes)
}

/// Reads `RUN/run.json`.
pub fn read_run_info(run: &Path) -> Result<RunInfo> {
    crate::util::read_json(&run.join("run.json"))
        .with_context(|| format!("{} is not a training run", run.display()))
}

/// The dataset a run was trained on (`override_dir` if given, else the one in
/// `run.json`), checked to be that dataset by its manifest identity.
pub fn run_dataset(run: &Path, info: &RunInfo, override_dir: Option<&Path>) -> Result<PathBuf> {
    let dataset = override_dir
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from(&info.dataset));
    let m = read_manifest(&dataset).with_context(|| {
        format!(
            "dataset of run {} (pass --dataset if it moved)",
            run.display()
        )
    })?;
    let identity = (m.simulator.clone(), m.preset.clone(), m.seed, m.n);
    if identity != info.dataset_identity {
        bail!(
            "{} is not the dataset run {} was trained on ({:?} vs {:?})",
            dataset.display(),
            run.display(),
            identity,
            info.dataset_identity
        );
    }
    Ok(dataset)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nested_texts_print_as_serde_json_prints_the_map() {
        let value = |x: f64| {
            serde_json::json!({
                "combo": "apw+bcg",
                "loss": x,
                "early": true,
                "params": { "flow": 12, "embedding": { "cnn": [1, 2, 3] } },
                "empty": [],
                "none": {}
            })
        };
        let mut map: BTreeMap<String, BTreeMap<String, serde_json::Value>> = BTreeMap::new();
        let mut texts: BTreeMap<String, BTreeMap<String, String>> = BTreeMap::new();
        assert_eq!(
            nest_pretty(&texts),
            serde_json::to_string_pretty(&map).unwrap() + "\n"
        );
        for (combo, seed, x) in [
            ("ppg", "seed0", 0.1),
            ("ppg", "seed10", -1.0e-7),
            ("ppg", "seed2", 3.0),
            ("apw+bcg", "seed0", f64::MAX),
        ] {
            map.entry(combo.into())
                .or_default()
                .insert(seed.into(), value(x));
            texts.entry(combo.into()).or_default().insert(
                seed.into(),
                serde_json::to_string_pretty(&value(x)).unwrap(),
            );
        }
        assert_eq!(
            nest_pretty(&texts),
            serde_json::to_string_pretty(&map).unwrap() + "\n"
        );
    }

    #[test]
    fn combo_epochs_parse_and_name_bad_items() {
        assert!(parse_combo_epochs("").unwrap().is_empty());
        let caps = parse_combo_epochs("ppg+apw+bcg=100, ppg=5").unwrap();
        assert_eq!(caps.get("ppg+apw+bcg"), Some(&100));
        assert_eq!(caps.get("ppg"), Some(&5));
        for (bad, says) in [
            ("ppg+apw+bcg", "not COMBO=EPOCHS"),
            ("ppg=0", "positive whole number"),
            ("ppg=ten", "positive whole number"),
        ] {
            let e = format!("{:#}", parse_combo_epochs(bad).unwrap_err());
            assert!(e.contains(says) && e.contains(bad), "{bad}: {e}");
        }
        assert!(parse_combo_epochs("ecg=3").is_err());
    }
}
