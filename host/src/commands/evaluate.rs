//! `cardiotwin evaluate`: every (combination, seed) model of a run on its test set.

use crate::eval::display_name;
use crate::eval::evaluate::EvalOptions;
use crate::eval::report::{ReportContext, evaluate_and_report, table};
use crate::npe::data::EvalSplit;
use anyhow::{Context, Result};
use std::path::PathBuf;

/// Arguments of `cardiotwin evaluate`.
#[derive(clap::Args, Debug, Clone)]
pub struct EvaluateArgs {
    /// Training run directory (made by `cardiotwin train`).
    #[arg(long)]
    pub run: PathBuf,
    /// Posterior draws per test case.
    #[arg(long, default_value_t = 1000, value_parser = crate::arg_limits::draws())]
    pub samples: usize,
    /// Sampling seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output directory (metrics, tables, figures, report.md).
    #[arg(long)]
    pub out: PathBuf,
    /// Dataset directory, if it moved since training (default: the one in run.json).
    #[arg(long)]
    pub dataset: Option<PathBuf>,
    /// Evaluate only the first N test cases.
    #[arg(long)]
    pub max_test: Option<usize>,
    /// Held-out split: `test` (results) or `val` (the validation records, for choosing
    /// training settings without looking at the test set).
    #[arg(long, value_enum, default_value_t = EvalSplit::Test)]
    pub split: EvalSplit,
    /// Evaluate the windows as sensors drawn from the measurement model's documented
    /// ranges would give them (gain, offset, wander, noise, motion, BCG axis, time
    /// offsets, clock error, low rates; `docs/notes/measurement-model.md`), one sensor
    /// per record and signal seeded by `--seed`.
    #[arg(long)]
    pub sensor: bool,
    /// Print the summary as JSON instead of the table.
    #[arg(long)]
    pub json: bool,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// Runs `cardiotwin evaluate`.
pub fn run(args: &EvaluateArgs) -> Result<()> {
    let opts = EvalOptions {
        samples: args.samples,
        seed: args.seed,
        dataset: args.dataset.clone(),
        max_test: args.max_test,
        split: args.split,
        progress: !args.quiet,
        sensor: args.sensor,
        ..EvalOptions::default()
    };
    let ctx = ReportContext {
        title: format!("cardiotwin evaluation of {}", args.run.display()),
        notes: args
            .max_test
            .map(|k| {
                vec![format!(
                    "Only the first {k} test cases were evaluated (--max-test)."
                )]
            })
            .unwrap_or_default(),
        stages: Vec::new(),
    };
    let (ev, report) = evaluate_and_report(&args.run, &args.out, &opts, &ctx)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&ev.summary)?);
    } else {
        print!("{}", table(&ev.summary));
        println!("report: {}", report.display());
    }
    Ok(())
}

/// Arguments of `cardiotwin baseline`.
#[derive(clap::Args, Debug, Clone)]
pub struct BaselineArgs {
    /// Training run directory (its dataset, split and evaluation offset are used).
    #[arg(long)]
    pub run: PathBuf,
    /// An evaluation of the same run (`cardiotwin evaluate --out DIR`): its posterior
    /// R² of the mode and median go beside the baseline's.
    #[arg(long)]
    pub eval: Option<PathBuf>,
    /// Dataset directory, if it moved since training.
    #[arg(long)]
    pub dataset: Option<PathBuf>,
    /// Also write the report as JSON here.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print JSON instead of the table.
    #[arg(long)]
    pub json: bool,
}

/// Runs `cardiotwin baseline`.
pub fn run_baseline(args: &BaselineArgs) -> Result<()> {
    let r = crate::eval::baseline::regression_baseline(
        &args.run,
        args.eval.as_deref(),
        args.dataset.as_deref(),
    )?;
    let json = serde_json::to_string_pretty(&r)? + "\n";
    if let Some(path) = &args.out {
        crate::util::atomic_write_path(path, json.as_bytes())?;
    }
    if args.json {
        print!("{json}");
    } else {
        print!("{}", crate::eval::baseline::table(&r));
    }
    Ok(())
}

/// Arguments of `cardiotwin learning-curve`.
#[derive(clap::Args, Debug, Clone)]
pub struct LearningCurveArgs {
    /// Dataset directory.
    #[arg(long)]
    pub dataset: PathBuf,
    /// Training sizes (simulations), ascending, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "500,1000,2000,5000,9000")]
    pub sizes: Vec<usize>,
    /// Combinations.
    #[arg(long, default_value = "ppg,bcg,ppg+apw+bcg")]
    pub combos: String,
    /// Training configuration (`clean`, `device`, `paper`, … or a TOML file); `clean`,
    /// that of `reproduce --preset paper`'s compared models, by default.
    #[arg(long, default_value = "clean")]
    pub config: String,
    /// Override of `train.max_epochs`.
    #[arg(long)]
    pub max_epochs: Option<usize>,
    /// Training seeds per combination.
    #[arg(long, default_value_t = 1, value_parser = crate::arg_limits::seeds())]
    pub seeds: u64,
    /// Posterior draws per test case.
    #[arg(long, default_value_t = 300, value_parser = crate::arg_limits::draws())]
    pub samples: usize,
    /// Models trained at once (default: one per core).
    #[arg(long, value_parser = crate::arg_limits::jobs())]
    pub jobs: Option<usize>,
    /// Output directory (one run per size, the table and the figure).
    #[arg(long)]
    pub out: PathBuf,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
    /// Print the curve as JSON instead of the table.
    #[arg(long)]
    pub json: bool,
}

/// Runs `cardiotwin learning-curve`.
pub fn run_learning_curve(args: &LearningCurveArgs) -> Result<()> {
    let mut config = crate::npe::NpeConfig::resolve(&args.config)?;
    if let Some(e) = args.max_epochs {
        config.train.max_epochs = e;
    }
    let curve =
        crate::eval::learning_curve::learning_curve(&crate::eval::learning_curve::CurveOptions {
            dataset: args.dataset.clone(),
            config,
            sizes: args.sizes.clone(),
            combos: crate::npe::Combo::parse_list(&args.combos)?,
            seeds: args.seeds,
            jobs: args.jobs.unwrap_or_else(crate::npe::run::default_jobs),
            eval: EvalOptions {
                samples: args.samples,
                progress: !args.quiet,
                ..EvalOptions::default()
            },
            out: args.out.clone(),
        })?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&curve)?);
    } else {
        print!("{}", crate::eval::learning_curve::markdown(&curve));
        println!(
            "\nfigure: {}",
            args.out.join("learning_curve.png").display()
        );
    }
    Ok(())
}

/// Arguments of `cardiotwin sensor-sweep`.
#[derive(clap::Args, Debug, Clone)]
pub struct SensorSweepArgs {
    /// A run to evaluate, as `LABEL=DIR` (repeat it: e.g. `clean=runs/a`,
    /// `sensor=runs/b`).
    #[arg(long = "run", required = true)]
    pub runs: Vec<String>,
    /// Only these combinations (default: every one the runs hold).
    #[arg(long)]
    pub combos: Option<String>,
    /// Perturbations to sweep (`snr`, `gain`, `offset`, `tilt`), comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "snr,gain,offset,tilt")]
    pub axes: Vec<String>,
    /// Held-out split (`val` for choosing settings, `test` for results).
    #[arg(long, value_enum, default_value_t = EvalSplit::Test)]
    pub split: EvalSplit,
    /// Evaluate only the first N records of the split.
    #[arg(long, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=1_000_000))]
    pub max_cases: Option<usize>,
    /// Posterior draws per record.
    #[arg(long, default_value_t = 200, value_parser = crate::arg_limits::draws())]
    pub samples: usize,
    /// Sampling and sensor seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
    /// Print the sweep as JSON instead of the tables.
    #[arg(long)]
    pub json: bool,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// Runs `cardiotwin sensor-sweep`.
pub fn run_sensor_sweep(args: &SensorSweepArgs) -> Result<()> {
    use crate::eval::sensor_sweep::{Axis, SweepOptions, markdown, sensor_sweep};
    let runs = args
        .runs
        .iter()
        .map(|r| match r.split_once('=') {
            Some((l, d)) if !l.is_empty() && !d.is_empty() => Ok((l.to_string(), PathBuf::from(d))),
            _ => anyhow::bail!("--run {r}: expected LABEL=DIR, e.g. clean=runs/quick/run"),
        })
        .collect::<Result<Vec<_>>>()?;
    let axes = args
        .axes
        .iter()
        .map(|a| {
            Axis::ALL
                .into_iter()
                .find(|x| x.name() == a.trim())
                .with_context(|| format!("--axes: unknown '{a}' (snr, gain, offset, tilt)"))
        })
        .collect::<Result<Vec<_>>>()?;
    let sweep = sensor_sweep(&SweepOptions {
        runs,
        combos: args
            .combos
            .as_deref()
            .map(crate::npe::Combo::parse_list)
            .transpose()?,
        split: args.split,
        max_cases: args.max_cases,
        samples: args.samples,
        seed: args.seed,
        axes,
        out: args.out.clone(),
        progress: !args.quiet,
    })?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&sweep)?);
    } else {
        print!("{}", markdown(&sweep));
        println!("\nfigure: {}", args.out.join("sensor_sweep.png").display());
    }
    Ok(())
}

/// `cardiotwin peer`: another toolkit's estimator on one model's windows.
#[derive(clap::Subcommand, Debug, Clone)]
pub enum PeerCommand {
    /// Write a trained model's inputs for its run's train, validation and test records
    /// as `.npy` (windows, context scalars, biomarkers) with `meta.json`.
    Windows(PeerWindowsArgs),
    /// Score a peer's posterior draws on those test records with this crate's metrics,
    /// beside the model's own evaluation.
    Evaluate(PeerEvaluateArgs),
}

/// Arguments of `cardiotwin peer windows`.
#[derive(clap::Args, Debug, Clone)]
pub struct PeerWindowsArgs {
    /// Training run directory.
    #[arg(long)]
    pub run: PathBuf,
    /// Combination (its first seed's model).
    #[arg(long)]
    pub combo: String,
    /// Copies of each training record (each a random offset and, for a model trained
    /// through the measurement model, its own sensor).
    #[arg(long, default_value_t = 4)]
    pub train_draws: usize,
    /// Seed of the offsets and sensors.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output directory.
    #[arg(long)]
    pub out: PathBuf,
}

/// Arguments of `cardiotwin peer evaluate`.
#[derive(clap::Args, Debug, Clone)]
pub struct PeerEvaluateArgs {
    /// The `peer windows` directory.
    #[arg(long)]
    pub windows: PathBuf,
    /// The peer's draws, `[test cases, draws, biomarkers]`, physical units (default
    /// WINDOWS/samples.npy).
    #[arg(long)]
    pub samples: Option<PathBuf>,
    /// Their log densities, `[test cases, draws]` (default WINDOWS/log_prob.npy).
    #[arg(long)]
    pub log_prob: Option<PathBuf>,
    /// The model's own evaluation (`evaluate --out` directory) to print beside it.
    #[arg(long)]
    pub ours: Option<PathBuf>,
    /// Write the peer's metrics here (default WINDOWS/peer_metrics.json).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print JSON instead of the table.
    #[arg(long)]
    pub json: bool,
}

/// Runs `cardiotwin peer`.
pub fn run_peer(cmd: &PeerCommand) -> Result<()> {
    match cmd {
        PeerCommand::Windows(a) => {
            let combo = crate::npe::Combo::parse(&a.combo)?;
            let dir = crate::npe::run::model_dir(&a.run, &combo, 0);
            let meta =
                crate::eval::peer::export_windows(&a.run, &dir, &a.out, a.train_draws, a.seed)?;
            eprintln!(
                "peer windows: {} ({}), train {} rows, val {}, test {} -> {}",
                meta.combo,
                meta.signals.join(", "),
                meta.index.get("train").map_or(0, Vec::len),
                meta.index.get("val").map_or(0, Vec::len),
                meta.index.get("test").map_or(0, Vec::len),
                a.out.display()
            );
            Ok(())
        }
        PeerCommand::Evaluate(a) => {
            let samples = a
                .samples
                .clone()
                .unwrap_or_else(|| a.windows.join("samples.npy"));
            let log_prob = a
                .log_prob
                .clone()
                .unwrap_or_else(|| a.windows.join("log_prob.npy"));
            let opts = EvalOptions::default();
            let m = crate::eval::peer::evaluate_peer(&a.windows, &samples, &log_prob, &opts)?;
            let out = a
                .out
                .clone()
                .unwrap_or_else(|| a.windows.join("peer_metrics.json"));
            crate::util::write_json(&out, &m)?;
            let ours = match &a.ours {
                Some(dir) => {
                    let meta: crate::eval::peer::PeerMeta = serde_json::from_slice(
                        &std::fs::read(a.windows.join("meta.json")).with_context(|| {
                            format!("cannot read {}/meta.json", a.windows.display())
                        })?,
                    )?;
                    let path = dir.join(&meta.combo).join("seed0").join("metrics.json");
                    let text = std::fs::read(&path)
                        .with_context(|| format!("cannot read {}", path.display()))?;
                    let mm: crate::eval::cache::ModelMetrics = serde_json::from_slice(&text)
                        .with_context(|| format!("{}", path.display()))?;
                    Some(mm.metrics)
                }
                None => None,
            };
            if a.json {
                println!(
                    "{}",
                    serde_json::to_string_pretty(&serde_json::json!({ "peer": m, "ours": ours }))?
                );
                return Ok(());
            }
            println!(
                "{:<10} {:>9} {:>9} {:>9} {:>9}",
                "biomarker", "R2 peer", "R2 ours", "MACE peer", "MACE ours"
            );
            for (j, name) in m.biomarkers.iter().enumerate() {
                let o = |f: &dyn Fn(&crate::eval::metrics::Metrics) -> f64| {
                    ours.as_ref()
                        .map_or("-".to_string(), |x| format!("{:.3}", f(x)))
                };
                println!(
                    "{:<10} {:>9.3} {:>9} {:>9.3} {:>9}",
                    display_name(name),
                    m.r2[j],
                    o(&|x| x.r2[j]),
                    m.mace[j],
                    o(&|x| x.mace[j])
                );
            }
            println!(
                "{:<10} {:>9.3} {:>9} {:>9.3} {:>9}",
                "mean",
                m.r2_overall,
                ours.as_ref()
                    .map_or("-".into(), |x| format!("{:.3}", x.r2_overall)),
                m.mace_overall,
                ours.as_ref()
                    .map_or("-".into(), |x| format!("{:.3}", x.mace_overall))
            );
            eprintln!(
                "peer evaluate: {} test cases × {} draws -> {}",
                m.n_test,
                m.n_samples,
                out.display()
            );
            Ok(())
        }
    }
}
