//! `cardiotwin train`: every (combination, seed) model of a run in one directory.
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

use super::config::{Combo, NpeConfig};
use super::data::{Split, read_manifest};
use super::train::{TrainData, TrainOptions, TrainOutcome, train_model};
use crate::util::atomic_write_path;
use anyhow::{Context, Result, anyhow, bail};
use cardiotwin_shared::SignalKind;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Arguments of `cardiotwin train`.
#[derive(clap::Args, Debug, Clone)]
pub struct TrainArgs {
    /// Dataset directory (made by `cardiotwin dataset generate`).
    #[arg(long)]
    pub dataset: PathBuf,
    /// `all` or a comma-separated list such as `ppg,apw+bcg,ppg+apw+bcg`.
    #[arg(long, default_value = "all")]
    pub combos: String,
    /// `paper`, `quick` (paper architecture, small-data optimisation), `device` or a TOML
    /// file.
    #[arg(long, default_value = "paper")]
    pub config: String,
    /// Training seeds per combination (seed k = train.seed + k).
    #[arg(long, default_value_t = 1, value_parser = crate::arg_limits::seeds())]
    pub seeds: u64,
    /// Override of `train.max_epochs`.
    #[arg(long)]
    pub max_epochs: Option<usize>,
    /// Per-combination epoch caps overriding `train.max_epochs` (and `--max-epochs`)
    /// for those combinations, e.g. `ppg+apw+bcg=100`; comma-separated.
    #[arg(long, default_value = "")]
    pub combo_epochs: String,
    /// Run directory.
    #[arg(long)]
    pub out: PathBuf,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Models trained at once (default: one per core; each job gets an equal share of
    /// the threads).
    #[arg(long, value_parser = crate::arg_limits::jobs())]
    pub jobs: Option<usize>,
}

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

/// Runs `cardiotwin train`.
pub fn run(args: &TrainArgs) -> Result<()> {
    let mut cfg = NpeConfig::resolve(&args.config)?;
    if let Some(e) = args.max_epochs {
        cfg.train.max_epochs = e;
    }
    cfg.validate()?;
    let combos = Combo::parse_list(&args.combos)?;
    if args.seeds == 0 {
        bail!("--seeds must be at least 1");
    }
    let combo_epochs = parse_combo_epochs(&args.combo_epochs)?;
    let outcomes = train_run(
        &args.dataset,
        &RunModels {
            combos: &combos,
            seeds: args.seeds,
            combo_epochs: &combo_epochs,
        },
        &cfg,
        &args.out,
        !args.quiet,
        args.jobs.unwrap_or_else(default_jobs),
    )?;
    println!(
        "{:<14} {:>5} {:>7} {:>10} {:>10} {:>8}",
        "combo", "seed", "epochs", "best val", "train", "s/epoch"
    );
    for o in &outcomes {
        println!(
            "{:<14} {:>5} {:>7} {:>10.4} {:>10.4} {:>8.2}",
            o.combo.name(),
            o.seed,
            o.epochs,
            o.best_val_loss,
            o.train_loss_at_best,
            o.seconds_per_epoch
        );
    }
    println!("run directory: {}", args.out.display());
    Ok(())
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
        s.write(&split_path)?;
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
    atomic_write_path(
        &run_json,
        (serde_json::to_string_pretty(&info)? + "\n").as_bytes(),
    )?;
    atomic_write_path(&out.join("config.toml"), cfg.to_toml()?.as_bytes())?;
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
    let models: Vec<(&Combo, u64)> = combos
        .iter()
        .flat_map(|c| (0..seeds).map(move |k| (c, k)))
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
    let summary: std::sync::Mutex<BTreeMap<String, BTreeMap<String, TrainOutcome>>> =
        std::sync::Mutex::new(BTreeMap::new());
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
                let mut sum = summary.lock().map_err(|_| anyhow!("summary poisoned"))?;
                sum.entry(combo.name())
                    .or_default()
                    .insert(format!("seed{k}"), o.clone());
                atomic_write_path(
                    &metrics_path,
                    (serde_json::to_string_pretty(&*sum)? + "\n").as_bytes(),
                )?;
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

#[cfg(test)]
mod tests {
    use super::*;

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
