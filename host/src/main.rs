//! `cardiotwin` command-line interface.

use clap::{Parser, Subcommand};

/// Cardiovascular biomarkers with calibrated uncertainty from wearable signals.
#[derive(Parser)]
#[command(name = "cardiotwin", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the shared preprocessing (resample to 125 Hz, band-limit, window, scale,
    /// quantise) on a raw signal file, exactly as the wearable does.
    Preprocess(cardiotwin::preprocess_cmd::Args),
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Preprocess(args) => cardiotwin::preprocess_cmd::run(&args),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
