//! `cardiotwin quality`: its arguments, and the rates of [`crate::eval::quality`]
//! printed as a table or JSON.

use crate::eval::quality::{QualityOptions, measure};
use anyhow::Result;
use std::path::PathBuf;

/// Arguments of `cardiotwin quality`.
#[derive(clap::Args, Debug)]
pub struct QualityArgs {
    /// Dataset directory.
    #[arg(long)]
    pub dataset: PathBuf,
    /// Records: `val` (where the thresholds were chosen) or `test` (where their rates
    /// are reported).
    #[arg(long, value_enum, default_value_t = crate::npe::data::EvalSplit::Test)]
    pub split: crate::npe::data::EvalSplit,
    /// Evaluate only the first N records.
    #[arg(long, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=1_000_000))]
    pub max_cases: Option<usize>,
    /// Sensor seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Also measure an exported model's whole verdict (its guard on the flow's
    /// context, with the signal-quality checks): the same genuine and broken windows
    /// through the model's preprocessing, one input broken at a time.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Print the rates as JSON.
    #[arg(long)]
    pub json: bool,
}

impl QualityArgs {
    /// The measurement these arguments ask for.
    pub fn options(&self) -> QualityOptions {
        QualityOptions {
            dataset: self.dataset.clone(),
            split: self.split,
            max_cases: self.max_cases,
            seed: self.seed,
            model: self.model.clone(),
        }
    }
}

/// Runs `cardiotwin quality`.
pub fn run(args: &QualityArgs) -> Result<()> {
    let report = measure(&args.options())?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    println!(
        "signal-quality checks on {} {} records of {}\n",
        report.n_records, report.split, report.dataset
    );
    println!("| signal | case | rate | flagged / n | by check |");
    println!("|---|---|---|---|---|");
    for r in &report.rates {
        let by: Vec<String> = r.by_flag.iter().map(|(k, v)| format!("{k} {v}")).collect();
        println!(
            "| {} | {} | {} {:.1} % | {} / {} | {} |",
            r.signal,
            r.case,
            if r.kind == "false_alarm" {
                "false alarm"
            } else {
                "detection"
            },
            100.0 * r.fraction(),
            r.flagged,
            r.n,
            by.join(", ")
        );
    }
    println!(
        "\ngenuine {} windows through the measurement model: quantiles 1 / 5 / 50 / 95 / 99 %\n",
        report.split
    );
    for (signal, stats) in &report.genuine_quantiles {
        for (k, q) in stats {
            println!(
                "{signal:>4} {k:<20} {:>8.3} {:>8.3} {:>8.3} {:>8.3} {:>8.3}",
                q[0], q[1], q[2], q[3], q[4]
            );
        }
    }
    println!("\nthe BCG in the PPG slot: the same quantiles\n");
    for (k, q) in &report.bcg_as_ppg_quantiles {
        println!(
            " ppg {k:<20} {:>8.3} {:>8.3} {:>8.3} {:>8.3} {:>8.3}",
            q[0], q[1], q[2], q[3], q[4]
        );
    }
    Ok(())
}
