//! `cardiotwin train`: its arguments, and the call into [`crate::npe::run`], where the run
//! directory's layout is described.

use crate::dataset::manifest::Job;
use crate::npe::config::{Combo, NpeConfig};
use anyhow::{Result, bail};
use std::path::PathBuf;

use crate::npe::run::{RunModels, default_jobs, parse_combo_epochs, train_run_part};

/// Arguments of `cardiotwin train`.
#[derive(clap::Args, Debug, Clone)]
pub struct TrainArgs {
    /// Dataset directory (made by `cardiotwin dataset generate`).
    #[arg(long)]
    pub dataset: PathBuf,
    /// `all` or a comma-separated list such as `ppg,apw+bcg,ppg+apw+bcg`.
    #[arg(long, default_value = "all")]
    pub combos: String,
    /// `paper`, `quick` (paper architecture, small-data optimisation), `device` (the
    /// wearable's size, through the measurement model), `clean` (that size on clean
    /// windows) or a TOML file.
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
    /// This task's part of a job array, K/M (0-based K): the models i with i % M == K,
    /// counting combination by combination and seed by seed in the order of the report.
    /// Every task writes the same run-level files into the shared `--out`.
    #[arg(long, value_parser = crate::arg_limits::job_part, default_value = "0/1")]
    pub shard: Job,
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
    let outcomes = train_run_part(
        &args.dataset,
        &RunModels {
            combos: &combos,
            seeds: args.seeds,
            combo_epochs: &combo_epochs,
        },
        args.shard,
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
