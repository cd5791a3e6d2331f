//! `cardiotwin reproduce`: the clap arguments of [`crate::reproduce`].

use crate::reproduce::ReproduceOptions;
use anyhow::Result;
use std::path::PathBuf;

/// Arguments of `cardiotwin reproduce`.
#[derive(clap::Args, Debug, Clone)]
pub struct ReproduceArgs {
    /// `quick` (a demonstration that fits a laptop) or `paper` (the paper's scale).
    #[arg(long, default_value = "quick")]
    pub preset: String,
    /// Output directory (default `reproduce-<preset>`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Worker threads of the dataset generation (default: all cores).
    #[arg(long, value_parser = crate::arg_limits::jobs())]
    pub jobs: Option<usize>,
    /// Override: simulations.
    #[arg(long)]
    pub n: Option<u64>,
    /// Override: maximum training epochs of every combination (with `--device-epochs`,
    /// of every other one).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Override: maximum epochs of the exported combination (ppg+apw+bcg) when the run
    /// trains it for the export (`quick`).
    #[arg(long)]
    pub device_epochs: Option<usize>,
    /// Override: seeds per combination.
    #[arg(long, value_parser = crate::arg_limits::seeds())]
    pub seeds: Option<u64>,
    /// Override: posterior draws per test case.
    #[arg(long, value_parser = crate::arg_limits::draws())]
    pub samples: Option<usize>,
    /// Override: simulator preset (`quick`, `fast`, `paper`, `toy`).
    #[arg(long)]
    pub sim: Option<String>,
    /// Override: training configuration (`clean`, `device`, `paper`, `quick` or a TOML
    /// file). Any but `device` trains the exported model separately (stage
    /// `train-device`): only a `device` model fits the wearable and meets its sensors.
    #[arg(long)]
    pub config: Option<String>,
    /// Override: combinations (`all` or a list such as `ppg,ppg+apw+bcg`).
    #[arg(long, default_value = "all")]
    pub combos: String,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
}

impl ReproduceArgs {
    /// The library's options.
    pub fn options(&self) -> ReproduceOptions {
        ReproduceOptions {
            preset: self.preset.clone(),
            out: self.out.clone(),
            jobs: self.jobs,
            n: self.n,
            epochs: self.epochs,
            device_epochs: self.device_epochs,
            seeds: self.seeds,
            samples: self.samples,
            sim: self.sim.clone(),
            config: self.config.clone(),
            combos: self.combos.clone(),
            quiet: self.quiet,
        }
    }
}

/// Runs `cardiotwin reproduce`.
pub fn run(args: &ReproduceArgs) -> Result<()> {
    crate::reproduce::run(&args.options())
}
