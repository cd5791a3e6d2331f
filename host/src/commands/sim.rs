//! The simulator's commands: `cardiotwin sim-1d` and `cardiotwin bench`
//! (`sim`, `closed-loop`, `robustness`).

use std::path::PathBuf;

use anyhow::Context;
use serde::Serialize;

use crate::closedloop::{bench, robustness};
use crate::sim::network::read_openbf_yaml;
use crate::sim::output::{Summary, write_cycle_csvs, write_summary};
use crate::sim::simulation::{RunOptions, run_periodic};
use crate::sim::solver::{Network, TimeStep};
use crate::sim::vessel::TubeLaw;

/// Default grid spacing, cm (the paper's 0.1 cm).
pub const DEFAULT_DX_CM: f64 = 0.1;
/// Default Courant number when neither the file nor the command line sets one.
pub const DEFAULT_COURANT: f64 = 0.9;

/// Arguments of `sim-1d`.
#[derive(clap::Args, Debug, Clone)]
pub struct Sim1dArgs {
    /// openBF YAML network file (SI units); its inlet .dat is read from beside it.
    #[arg(long)]
    pub network: PathBuf,
    /// Grid spacing, cm (each vessel gets the largest uniform spacing ≤ this).
    #[arg(long, default_value_t = DEFAULT_DX_CM)]
    pub dx: f64,
    /// CFL-adaptive time step with this Courant number (default: the file's Ccfl, else 0.9).
    #[arg(long, conflicts_with = "dt")]
    pub courant: Option<f64>,
    /// Fixed time step, s (an error if it violates CFL).
    #[arg(long)]
    pub dt: Option<f64>,
    /// Most cardiac cycles to run.
    #[arg(long, default_value_t = 50)]
    pub cycles_max: usize,
    /// Periodicity tolerance: max over vessels of the RMS change of midpoint pressure
    /// between consecutive cycles, mmHg.
    #[arg(long, default_value_t = 0.01)]
    pub tolerance_mmhg: f64,
    /// Output directory (created): <vessel label>.csv per vessel and summary.json.
    #[arg(long)]
    pub out: PathBuf,
    /// Also print the summary JSON to stdout.
    #[arg(long)]
    pub json: bool,
}

/// Runs `sim-1d`.
pub fn run_sim1d(args: &Sim1dArgs) -> anyhow::Result<()> {
    let spec = read_openbf_yaml(&args.network)?;
    let time_step = match (args.dt, args.courant) {
        (Some(dt), _) => TimeStep::Fixed(dt),
        (None, Some(c)) => TimeStep::Cfl { courant: c },
        (None, None) => TimeStep::Cfl {
            courant: spec.courant.unwrap_or(DEFAULT_COURANT),
        },
    };
    let mut net = Network::from_spec(&spec, args.dx)?;
    let opts = RunOptions {
        time_step,
        cycles_max: args.cycles_max,
        tolerance_mmhg: args.tolerance_mmhg,
        ..RunOptions::default()
    };
    let bar = indicatif::ProgressBar::new(args.cycles_max as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{prefix} [{bar:30}] cycle {pos}/{len} {msg} ({elapsed})",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_prefix(spec.name.clone());
    let report = run_periodic(&mut net, &opts, |c, rms| {
        bar.set_position(c as u64);
        if let Some(r) = rms {
            bar.set_message(format!("ΔP_rms {r:.3e} mmHg"));
        }
    })?;
    bar.finish_and_clear();
    let ts = match time_step {
        TimeStep::Fixed(dt) => format!("fixed {dt}"),
        TimeStep::Cfl { courant } => format!("cfl {courant}"),
    };
    let summary = Summary::new(
        &spec.name,
        &report,
        args.tolerance_mmhg,
        args.dx,
        ts,
        net.period(),
        net.vessels.len(),
    );
    write_cycle_csvs(&args.out, &report.last_cycle)?;
    write_summary(&args.out.join("summary.json"), &summary)?;
    if !report.converged {
        eprintln!(
            "warning: {} not periodic to {} mmHg after {} cycles (last change {:?} mmHg)",
            spec.name,
            args.tolerance_mmhg,
            report.cycles,
            report.rms_history.last()
        );
    }
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&summary).context("summary JSON")?
        );
    }
    Ok(())
}

/// `bench` command: what to measure.
#[derive(clap::Args, Debug, Clone)]
pub struct BenchArgs {
    /// What to benchmark.
    #[command(subcommand)]
    pub target: BenchTarget,
}

/// Benchmark targets.
#[derive(clap::Subcommand, Debug, Clone)]
pub enum BenchTarget {
    /// 1D solver: vessel-kernel node updates per second and ADAN56 seconds per cycle (JSON on stdout).
    Sim(BenchSimArgs),
    /// Closed loop: two presets on the same prior samples (time, biomarker and signal
    /// differences; JSON on stdout).
    ClosedLoop(ClosedLoopBenchArgs),
    /// Closed loop: the 128 prior corners and seeded prior samples through one preset;
    /// failure rate by kind, cycles and seconds per simulation, the spread of the
    /// converged runs' haemodynamic indices and the physiological acceptance table
    /// (`--json` for JSON).
    Robustness(RobustnessArgs),
}

/// Arguments of `bench sim`.
#[derive(clap::Args, Debug, Clone)]
pub struct BenchSimArgs {
    /// Network to time (default: the ADAN56 benchmark shipped in host/data).
    #[arg(long)]
    pub network: Option<PathBuf>,
    /// Grid spacing, cm.
    #[arg(long, default_value_t = DEFAULT_DX_CM)]
    pub dx: f64,
    /// Courant number.
    #[arg(long, default_value_t = DEFAULT_COURANT)]
    pub courant: f64,
    /// Cardiac cycles to time.
    #[arg(long, default_value_t = 3)]
    pub cycles: usize,
    /// Nodes of the kernel-benchmark vessel.
    #[arg(long, default_value_t = 1000)]
    pub kernel_nodes: usize,
    /// Time steps of the kernel benchmark.
    #[arg(long, default_value_t = 20000)]
    pub kernel_steps: u64,
}

/// Arguments of `cardiotwin bench closed-loop`.
#[derive(clap::Args, Debug, Clone)]
pub struct ClosedLoopBenchArgs {
    /// Prior samples to compare (sample 0 is replaced by the baseline).
    #[arg(long, default_value_t = 3, value_parser = crate::arg_limits::bench_simulations())]
    pub samples: u64,
    /// Prior seed.
    #[arg(long, default_value_t = 2026)]
    pub seed: u64,
    /// Reference preset.
    #[arg(long, default_value = "paper")]
    pub reference: String,
    /// Preset under test.
    #[arg(long, default_value = "fast")]
    pub candidate: String,
    /// Worker threads.
    #[arg(long, value_parser = crate::arg_limits::jobs())]
    pub jobs: Option<usize>,
    /// Instead of `--reference`: the candidate preset itself run for exactly this many
    /// cycles with no convergence test, no coarse start and no cycle replication (a long
    /// plain run, the reference for what stopping at periodicity loses).
    #[arg(long)]
    pub reference_cycles: Option<usize>,
    /// Also append each sample's comparison to this file as one JSON line as soon as
    /// it is done (a long `paper` run cut short keeps what it finished).
    #[arg(long)]
    pub jsonl: Option<std::path::PathBuf>,
}

impl ClosedLoopBenchArgs {
    /// The comparison these arguments ask for.
    pub fn options(&self) -> bench::BenchOptions {
        bench::BenchOptions {
            samples: self.samples,
            seed: self.seed,
            reference: self.reference.clone(),
            candidate: self.candidate.clone(),
            jobs: self.jobs,
            reference_cycles: self.reference_cycles,
            jsonl: self.jsonl.clone(),
        }
    }
}

/// Arguments of `cardiotwin bench robustness`.
#[derive(clap::Args, Debug, Clone)]
pub struct RobustnessArgs {
    /// Preset under test.
    #[arg(long, default_value = "quick")]
    pub preset: String,
    /// Seeded prior samples (indices `first .. first + samples` of `seed`).
    #[arg(long, default_value_t = 500, value_parser = crate::arg_limits::bench_simulations())]
    pub samples: u64,
    /// First prior sample index.
    #[arg(long, default_value_t = 0, value_parser = crate::arg_limits::bench_simulations())]
    pub first: u64,
    /// Prior seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Leave out the 128 corners of the prior box.
    #[arg(long)]
    pub no_corners: bool,
    /// Worker threads (default: all cores).
    #[arg(long, value_parser = crate::arg_limits::jobs())]
    pub jobs: Option<usize>,
    /// Paired sensitivities over this many prior samples (0 = none): each at c_scale 0.5
    /// and 2 (pulse pressures must fall, the PPG amplitude rise), plus the baseline, the
    /// baseline with LV Ees 0.5 (PCWP up, EF down) and with HR 150 (CO ratio).
    #[arg(long, default_value_t = 0, value_parser = crate::arg_limits::bench_simulations())]
    pub pairs: u64,
    /// Print the whole report as JSON instead of the tables.
    #[arg(long)]
    pub json: bool,
}

impl RobustnessArgs {
    /// The run these arguments ask for.
    pub fn options(&self) -> robustness::RobustnessOptions {
        robustness::RobustnessOptions {
            preset: self.preset.clone(),
            samples: self.samples,
            first: self.first,
            seed: self.seed,
            no_corners: self.no_corners,
            jobs: self.jobs,
            pairs: self.pairs,
        }
    }
}

#[derive(Serialize)]
struct BenchOutput {
    kernel: Vec<crate::sim::bench::KernelBench>,
    network: crate::sim::bench::NetworkBench,
}

/// Runs `bench sim` and prints JSON.
pub fn run_bench(args: &BenchArgs) -> anyhow::Result<()> {
    let a = match &args.target {
        BenchTarget::Sim(a) => a,
        BenchTarget::ClosedLoop(c) => {
            let r = bench::run(&c.options())?;
            println!("{}", serde_json::to_string_pretty(&r)?);
            return Ok(());
        }
        BenchTarget::Robustness(c) => {
            let r = robustness::run(&c.options())?;
            if c.json {
                println!("{}", serde_json::to_string_pretty(&r)?);
            } else {
                print!("{}", robustness::render(&r));
            }
            return Ok(());
        }
    };
    let path = a.network.clone().unwrap_or_else(|| {
        PathBuf::from(crate::sim::network::BENCHMARK_DIR).join("adan56/adan56.yaml")
    });
    let spec = read_openbf_yaml(&path)?;
    let olufsen = TubeLaw::Olufsen {
        k1: 2e7,
        k2: -22.53,
        k3: 8.65e5,
    };
    let mut kernel = Vec::new();
    for (law, tapered) in [
        (TubeLaw::Benchmark, false),
        (TubeLaw::Benchmark, true),
        (olufsen, true),
    ] {
        kernel.push(crate::sim::bench::kernel(
            law,
            tapered,
            a.kernel_nodes.max(5),
            a.kernel_steps,
        )?);
    }
    let network = crate::sim::bench::network(&spec, a.dx, a.courant, a.cycles.max(1))?;
    println!(
        "{}",
        serde_json::to_string_pretty(&BenchOutput { kernel, network }).context("bench JSON")?
    );
    Ok(())
}
