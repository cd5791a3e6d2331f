//! `cardiotwin dataset generate | info | plot | sensitivity | merge`.

use crate::dataset::generate::{GenerateOptions, generate};
use crate::dataset::manifest::Job;
use crate::dataset::simulator::simulator_for;
use anyhow::Result;
use std::path::PathBuf;
use std::time::Duration;

/// `cardiotwin dataset …`.
#[derive(clap::Subcommand, Debug)]
pub enum DatasetCommand {
    /// Simulate N samples of the prior into sharded .npy files (resumable: rerun the
    /// same command after an interruption).
    Generate(GenerateArgs),
    /// Counts, failures, prior and biomarker ranges, disk size; verifies every checksum.
    Info {
        /// Dataset directory.
        dir: PathBuf,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Example signals and biomarker histograms as a PNG.
    Plot {
        /// Dataset directory.
        dir: PathBuf,
        /// Output PNG.
        #[arg(long)]
        out: PathBuf,
    },
    /// Which prior parameters each biomarker and signal feature depends on over the
    /// dataset (held-out R² of a polynomial fit, the variance share only each parameter
    /// explains, and the signed effect of sweeping it across its prior range).
    Sensitivity {
        /// Dataset directory.
        dir: PathBuf,
        /// Also draw the unique shares as a heat map (PNG).
        #[arg(long)]
        plot: Option<PathBuf>,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Merge datasets made by the jobs of a job array into a new directory.
    Merge {
        /// Input directories.
        #[arg(required = true)]
        inputs: Vec<PathBuf>,
        /// Output directory (must not hold a dataset).
        #[arg(long)]
        out: PathBuf,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
}

/// Arguments of `dataset generate`.
#[derive(clap::Args, Debug)]
pub struct GenerateArgs {
    /// Simulations in the whole dataset.
    #[arg(long)]
    pub n: u64,
    /// Prior seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Simulation preset: `quick`, `fast`, `paper` (the closed-loop 0D-1D simulator), or
    /// `toy` (a closed-form circulation for testing the dataset machinery).
    #[arg(long)]
    pub preset: String,
    /// Dataset directory.
    #[arg(long)]
    pub out: PathBuf,
    /// Worker threads (default: all cores).
    #[arg(long, value_parser = crate::arg_limits::jobs())]
    pub jobs: Option<usize>,
    /// This job's part of a job array, K/M (0-based K): shards i with i % M == K.
    #[arg(long, value_parser = crate::arg_limits::job_part, default_value = "0/1")]
    pub shard: Job,
    /// Simulations per shard file.
    #[arg(long, default_value_t = 256)]
    pub shard_size: u64,
    /// Seconds between log lines when stderr is not a terminal.
    #[arg(long, default_value_t = 10.0, value_parser = crate::arg_limits::log_seconds)]
    pub log_every: f64,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs a dataset command.
pub fn run(cmd: &DatasetCommand) -> Result<()> {
    match cmd {
        DatasetCommand::Generate(a) => {
            let sim = simulator_for(&a.preset)?;
            let opts = GenerateOptions {
                n: a.n,
                seed: a.seed,
                preset: a.preset.clone(),
                out: a.out.clone(),
                jobs: a.jobs,
                job: a.shard,
                shard_size: a.shard_size,
                log_every: Duration::from_secs_f64(a.log_every.max(0.1)),
            };
            let s = generate(&opts, sim.as_ref())?;
            if a.json {
                println!("{}", serde_json::to_string_pretty(&s)?);
            } else {
                let failed: u64 = s.failed_by_kind.values().sum();
                println!(
                    "{}: {} simulations ({} ok, {failed} failed){}; this run: {} in {:.1} s ({:.2}/s), {} shards resumed, {} redone",
                    a.out.display(),
                    s.done,
                    s.ok,
                    if s.complete { "" } else { ", INCOMPLETE" },
                    s.simulated_now,
                    s.seconds,
                    s.sims_per_second,
                    s.shards_resumed,
                    s.shards_redone
                );
                for (k, v) in &s.failed_by_kind {
                    println!("  failed {k}: {v}");
                }
            }
        }
        DatasetCommand::Info { dir, json } => {
            let i = crate::dataset::info::info(dir)?;
            if *json {
                println!("{}", serde_json::to_string_pretty(&i)?);
            } else {
                crate::dataset::info::print(&i);
            }
        }
        DatasetCommand::Plot { dir, out } => {
            crate::dataset::plot::plot(dir, out)?;
            println!("wrote {}", out.display());
        }
        DatasetCommand::Sensitivity { dir, plot, json } => {
            let s = crate::dataset::sensitivity::sensitivity(dir)?;
            if let Some(png) = plot {
                crate::dataset::plot::sensitivity_heatmap(&s, png)?;
            }
            if *json {
                println!("{}", serde_json::to_string_pretty(&s)?);
            } else {
                crate::dataset::sensitivity::print(&s);
                if let Some(png) = plot {
                    println!("wrote {}", png.display());
                }
            }
        }
        DatasetCommand::Merge { inputs, out, json } => {
            let s = crate::dataset::merge::merge(inputs, out)?;
            if *json {
                println!("{}", serde_json::to_string_pretty(&s)?);
            } else {
                println!(
                    "{}: {} shards of {} ({} simulations){}",
                    out.display(),
                    s.shards,
                    s.total_shards,
                    s.simulations,
                    if s.complete { "" } else { ", incomplete" }
                );
            }
        }
    }
    Ok(())
}
