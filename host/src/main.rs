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
    Preprocess(cardiotwin::commands::preprocess::Args),
    /// Run a 1D arterial network (openBF YAML) to its periodic steady state and write
    /// the last cycle of every vessel as CSV plus summary.json.
    #[command(name = "sim-1d")]
    Sim1d(cardiotwin::commands::sim::Sim1dArgs),
    /// Throughput benchmarks (JSON on stdout).
    Bench(cardiotwin::commands::sim::BenchArgs),
    /// One closed-loop 0D-1D simulation: signals, traces and biomarkers (CSV, JSON, PNG).
    Simulate(cardiotwin::commands::simulate::SimulateArgs),
    /// Simulation datasets: generate, info, plot, sensitivity, merge.
    #[command(subcommand)]
    Dataset(cardiotwin::commands::dataset::DatasetCommand),
    /// Train neural posterior estimators (CNN embedding + MAF) for signal combinations
    /// and seeds into one run directory (resumable).
    Train(cardiotwin::commands::train::TrainArgs),
    /// Evaluate every model of a training run on its held-out test set: coverage,
    /// MACE, R², interval widths, SBC, TARP, contraction; figures and report.md.
    Evaluate(cardiotwin::commands::evaluate::EvaluateArgs),
    /// Ridge regression on the shared crate's pulse features (heart period, amplitudes,
    /// upstroke, harmonics) over a run's own windows and split, beside the posterior's
    /// R²: is a weak cell the signal's information or the estimator?
    Baseline(cardiotwin::commands::evaluate::BaselineArgs),
    /// Another toolkit's estimator (sbi) on one model's exact windows, split and test
    /// cases: export them, then score its draws beside ours.
    #[command(subcommand)]
    Peer(cardiotwin::commands::evaluate::PeerCommand),
    /// R² and MACE per biomarker against the number of training simulations (nested
    /// subsets, one fixed test set): one resumable run per size, a table and a figure.
    #[command(name = "learning-curve")]
    LearningCurve(cardiotwin::commands::evaluate::LearningCurveArgs),
    /// R², MACE and interval widths against one sensor perturbation at a time (SNR,
    /// gain, time offset, BCG axis tilt), for the models of one or more runs.
    #[command(name = "sensor-sweep")]
    SensorSweep(cardiotwin::commands::evaluate::SensorSweepArgs),
    /// False-alarm and detection rates of the signal-quality checks on a dataset's
    /// held-out windows (simulated, through the measurement model, and broken).
    Quality(cardiotwin::commands::quality::QualityArgs),
    /// The whole pipeline in one resumable command: dataset → training (7 combinations)
    /// → evaluation → report.
    Reproduce(cardiotwin::commands::reproduce::ReproduceArgs),
    /// Export a trained model of a run to the wearable: int8 quantisation calibrated on
    /// training windows → `NAME.ctm`, plus `NAME.card.json` with provenance, sizes and
    /// the float-vs-quantised fidelity table on the held-out test set.
    #[command(name = "export-model")]
    ExportModel(cardiotwin::commands::export::ExportArgs),
    /// Posterior biomarkers (median, 90 % interval, mode) from raw recordings with an
    /// exported `.ctm` model, through the shared preprocessing and the firmware library
    /// on the host (the wearable's code path).
    Infer(cardiotwin::commands::infer::InferArgs),
}

/// A closed stdout (`cardiotwin … | head`) ends the process quietly, as it does for
/// other Unix tools, instead of panicking in `println!`: Rust starts programs with
/// SIGPIPE ignored.
#[cfg(unix)]
fn default_sigpipe() {
    // SAFETY: resets one signal's disposition to the default, at the start of `main`
    // before any other thread exists; no handler is installed.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

fn main() -> std::process::ExitCode {
    #[cfg(unix)]
    default_sigpipe();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Preprocess(args) => cardiotwin::commands::preprocess::run(&args),
        Command::Sim1d(args) => cardiotwin::commands::sim::run_sim1d(&args),
        Command::Bench(args) => cardiotwin::commands::sim::run_bench(&args),
        Command::Simulate(args) => cardiotwin::commands::simulate::run(&args),
        Command::Dataset(cmd) => cardiotwin::commands::dataset::run(&cmd),
        Command::Train(args) => cardiotwin::commands::train::run(&args),
        Command::Evaluate(args) => cardiotwin::commands::evaluate::run(&args),
        Command::Baseline(args) => cardiotwin::commands::evaluate::run_baseline(&args),
        Command::Peer(cmd) => cardiotwin::commands::evaluate::run_peer(&cmd),
        Command::LearningCurve(args) => cardiotwin::commands::evaluate::run_learning_curve(&args),
        Command::SensorSweep(args) => cardiotwin::commands::evaluate::run_sensor_sweep(&args),
        Command::Quality(args) => cardiotwin::commands::quality::run(&args),
        Command::Reproduce(args) => cardiotwin::commands::reproduce::run(&args),
        Command::ExportModel(args) => cardiotwin::commands::export::run(&args),
        Command::Infer(args) => cardiotwin::commands::infer::run(&args),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
