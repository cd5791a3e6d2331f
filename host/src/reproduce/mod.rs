//! `cardiotwin reproduce --preset quick|paper`: the paper's pipeline in one command.
//!
//! ```text
//! OUT/
//!   dataset/      cardiotwin dataset generate
//!   run/          cardiotwin train (all 7 combinations × seeds)
//!   eval/         cardiotwin evaluate (report.md, figures, metrics.json, summary.*)
//!   run-device/   `paper` only: cardiotwin train --config device --combos ppg+apw+bcg,
//!                 trained at the same time as run/ (the wearable's model: the paper's CNN
//!                 with a 48-wide context and a 5 × [64, 64] flow, through the
//!                 measurement model; `quick` trains every combination that way, so its
//!                 own ppg+apw+bcg model is the one exported)
//!   export/       cardiotwin export-model: device.ctm + device.card.json (int8 weights,
//!                 float-vs-quantised fidelity on the test set, appended to report.md)
//!   eval/sensitivity.{png,json}  cardiotwin dataset sensitivity: which prior parameters
//!                 each biomarker depends on (appended to report.md)
//!   stages.json   wall time of each stage in the invocation that ran it
//! ```
//!
//! Every stage is resumable and skipped when its outputs are complete: the dataset
//! generator resumes shard by shard, training keeps finished models and continues
//! interrupted ones from their checkpoints, evaluation reuses each model's
//! `metrics.json` while its weights, seed, draws and test set are unchanged. A failed
//! stage is named in the error.
//!
//! Presets (overridable with `--n`, `--epochs`, `--seeds`, `--samples`, `--sim`):
//!
//! | preset | simulator | n | training | seeds | draws |
//! |---|---|---|---|---|---|
//! | `quick` | `quick` (dx 1 cm) | 2000 | `device` config (the paper's CNN, 48-wide context, 5 × [64, 64] MADE; batch 32, lr 2e-3, biomarker jitter; trained through the measurement model), ≤ 40 epochs; the exported ppg+apw+bcg ≤ 100 | 1 | 300 |
//! | `paper` | `fast` (dx 0.6 cm graded by wave speed, shown to agree with `paper`) | 10000 | `clean` config (the `device` network and optimisation on clean windows, as the paper trains and tests, with the PPG's amplitude in the context and jitter floor 0), ≤ 100 epochs for every combination (the 2.5-hour budget on 2 cores), and beside them the exported ppg+apw+bcg in the `device` config (floor 0); `--config paper` for the paper's network | 1 | 1000 |
//!
//! Measured stage times of both presets, and the history of those measurements, are
//! in `docs/results.md` ("What the main job does and what it costs", "The paper's
//! scale"). With `--config paper --seeds 3` (the paper's network, ≤ 5000 epochs × 21
//! models) the command is days on 2 cores: a bigger machine's job (`--jobs`).
//!
//! `--jobs` sets the dataset workers only; training runs one model per core, each on
//! its own single-thread pool; sampling uses burn's CPU backend threads.

use crate::dataset::generate::{GenerateOptions, generate};
use crate::dataset::manifest::{Job, Manifest};
use crate::dataset::simulator::simulator_for;
use crate::eval::evaluate::EvalOptions;
use crate::eval::report::evaluate_and_report;
use crate::eval::report::{ReportContext, StageTime};
use crate::export::card::{ModelCard, card_path};
use crate::export::fidelity;
use crate::export::pipeline::{ExportOptions, export_model};
use crate::npe::run::{RunModels, default_jobs, model_dir, train_run};
use crate::npe::{Combo, NpeConfig};
use crate::util::write_json;
use anyhow::{Context, Result, bail};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// What `cardiotwin reproduce` is asked for: a preset and its overrides (library
/// form of the command's arguments, `crate::commands::reproduce`).
#[derive(Debug, Clone)]
pub struct ReproduceOptions {
    /// `quick` (a demonstration that fits a laptop) or `paper` (the paper's scale).
    pub preset: String,
    /// Output directory (default `reproduce-<preset>`).
    pub out: Option<PathBuf>,
    /// Worker threads of the dataset generation (default: all cores).
    pub jobs: Option<usize>,
    /// Override: simulations.
    pub n: Option<u64>,
    /// Override: maximum training epochs of every combination (with `--device-epochs`,
    /// of every other one).
    pub epochs: Option<usize>,
    /// Override: maximum epochs of the exported combination (ppg+apw+bcg) when the run
    /// trains it for the export (`quick`).
    pub device_epochs: Option<usize>,
    /// Override: seeds per combination.
    pub seeds: Option<u64>,
    /// Override: posterior draws per test case.
    pub samples: Option<usize>,
    /// Override: simulator preset (`quick`, `fast`, `paper`, `toy`).
    pub sim: Option<String>,
    /// Override: training configuration (`clean`, `device`, `paper`, `quick` or a TOML
    /// file). Any but `device` trains the exported model separately (stage
    /// `train-device`): only a `device` model fits the wearable and meets its sensors.
    pub config: Option<String>,
    /// Override: combinations (`all` or a list such as `ppg,ppg+apw+bcg`).
    pub combos: String,
    /// No progress bars.
    pub quiet: bool,
}

/// The resolved plan of a reproduction.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Plan {
    /// `quick` or `paper`.
    pub preset: String,
    /// Simulator preset.
    pub sim: String,
    /// Simulations.
    pub n: u64,
    /// Prior seed.
    pub prior_seed: u64,
    /// Training configuration (`paper`, `device`, …).
    pub config: String,
    /// The exported wearable model is the run's own ppg+apw+bcg model (its
    /// configuration is device-sized); otherwise a `device`-config model is trained
    /// beside the run for the export (stage `train-device`).
    #[serde(default)]
    pub export_from_run: bool,
    /// Jitter floor of the exported combination's `device` model when it is trained
    /// beside the run (stage `train-device`; None: the `device` configuration's own).
    #[serde(default)]
    pub device_floor: Option<f64>,
    /// Maximum epochs (None: the configuration's 5000 with early stopping).
    pub max_epochs: Option<usize>,
    /// Maximum epochs of the exported combination, where the run's own model is the
    /// export (None: `max_epochs`). Training runs one model per core, costliest first,
    /// so the longer run of the one three-signal model overlaps the others' epochs.
    #[serde(default)]
    pub device_epochs: Option<usize>,
    /// Seeds per combination.
    pub seeds: u64,
    /// Posterior draws per test case.
    pub samples: usize,
    /// Combinations.
    pub combos: String,
}

impl Plan {
    /// The plan of `args`.
    pub fn of(args: &ReproduceOptions) -> Result<Plan> {
        let mut p = match args.preset.as_str() {
            "quick" => Plan {
                preset: "quick".into(),
                sim: "quick".into(),
                n: 2000,
                prior_seed: 0,
                config: "device".into(),
                export_from_run: true,
                device_floor: None,
                max_epochs: Some(40),
                device_epochs: Some(DEVICE_EPOCHS_QUICK),
                seeds: 1,
                samples: 300,
                combos: "all".into(),
            },
            "paper" => Plan {
                preset: "paper".into(),
                sim: "fast".into(),
                n: 10_000,
                prior_seed: 0,
                config: "clean".into(),
                export_from_run: false,
                device_floor: Some(PAPER_DEVICE_FLOOR),
                max_epochs: Some(PAPER_EPOCHS),
                device_epochs: None,
                seeds: 1,
                samples: 1000,
                combos: "all".into(),
            },
            other => bail!("unknown reproduce preset '{other}' (use quick or paper)"),
        };
        if let Some(n) = args.n {
            p.n = n;
        }
        if let Some(c) = &args.config {
            p.config = c.clone();
            // Only a `device` model fits the wearable and meets its sensors: any other
            // configuration's run is evaluated, and a `device` model is trained beside
            // it for export.
            p.export_from_run = c == "device";
            if p.export_from_run {
                p.device_floor = None;
            } else {
                p.device_epochs = None;
            }
        }
        if let Some(e) = args.epochs {
            if e == 0 {
                bail!("--epochs must be at least 1");
            }
            // One cap for every combination unless --device-epochs says otherwise.
            p.max_epochs = Some(e);
            p.device_epochs = None;
        }
        if let Some(e) = args.device_epochs {
            if !p.export_from_run {
                bail!(
                    "--device-epochs: reproduce --preset {} trains its exported model separately (with --epochs)",
                    p.preset
                );
            }
            if e == 0 {
                bail!("--device-epochs must be at least 1");
            }
            p.device_epochs = Some(e);
        }
        if let Some(s) = args.seeds {
            p.seeds = s;
        }
        if let Some(s) = args.samples {
            p.samples = s;
        }
        if let Some(s) = &args.sim {
            p.sim = s.clone();
        }
        p.combos = args.combos.clone();
        if p.seeds == 0 {
            bail!("reproduce needs at least one seed (--seeds)");
        }
        let max_n = crate::dataset::generate::MAX_SIMULATIONS;
        if !(10..=max_n).contains(&p.n) {
            bail!(
                "reproduce --n must be 10 to {max_n} simulations, got {}",
                p.n
            );
        }
        if p.export_from_run
            && !Combo::parse_list(&p.combos)?
                .iter()
                .any(|c| c.name() == DEVICE_COMBO)
        {
            bail!(
                "reproduce --preset {} exports the run's {DEVICE_COMBO} model: --combos must include {DEVICE_COMBO} (got '{}')",
                p.preset,
                p.combos
            );
        }
        Ok(p)
    }

    /// Notes for the report: what this preset changes relative to the paper.
    pub fn notes(&self) -> Vec<String> {
        let mut v = vec![format!(
            "`reproduce --preset {}`: {} simulations with the `{}` simulator preset, `{}` training config{}, {} seed(s) per combination, {} draws per test case.",
            self.preset,
            self.n,
            self.sim,
            self.config,
            match self.max_epochs {
                Some(e) => format!(" capped at {e} epochs (early stopping patience 20)"),
                None => " (≤ 5000 epochs, early stopping)".into(),
            },
            self.seeds,
            self.samples
        )];
        if let (true, Some(e)) = (self.export_from_run, self.device_epochs) {
            v.push(format!(
                "The exported combination, {DEVICE_COMBO}, is capped at {e} epochs instead (its jitter annealed over them): it is the model the wearable runs, and two training jobs at once let its longer run overlap the other six combinations' epochs."
            ));
        }
        if self.preset == "quick" {
            v.push("This is the *quick* demonstration, not the paper's experiment: 5× fewer simulations than the paper's 10,000, a coarser simulator (dx 1 cm), the wearable's model size for every combination (the paper's CNN, its features projected to a 48-wide context, a flow of 5 MADEs with two hidden layers of 64 instead of three of 200: the exported model is the evaluated ppg+apw+bcg one), 40 epochs of small-data optimisation (100 for the exported ppg+apw+bcg model; batch 32 instead of 128, lr 2e-3, plateau patience 3, and Gaussian jitter σ = 0.2 on the standardised biomarkers, annealed linearly over the epochs to a floor of 0.05 — it keeps the flow from collapsing onto the 7-dimensional manifold the 13 biomarkers live on; it broadens the sharpest posteriors, HR and MAP, so their coverage runs above the diagonal; these settings were chosen on the validation split, not on this test set), one seed and 300 instead of 1000 draws. Expect lower R² and noisier calibration than the paper; differences to the paper below are dominated by this.".into());
        }
        if self.preset == "paper" && self.config == "clean" {
            v.push(format!("{PAPER_SCALE}with the APW's level and the PPG's amplitude in the context (the CNNs see the mean-removed windows, the PPG's and BCG's amplitude-normalised), trained on the clean simulated windows as the paper does, with the small-data optimisation of `quick` (batch 32, lr 2e-3, jitter annealed over the epochs to nothing; the amplitudes and the floor chosen on the validation split) capped at {} epochs, and one seed instead of three (`--seeds`, `--config paper` for the paper's network on a bigger machine). The exported model is trained beside them in the `device` configuration, through the measurement model (jitter floor {PAPER_DEVICE_FLOOR}): the wearable meets sensors, not simulations, so on the clean test windows below its posteriors are wider than its errors.", self.max_epochs.unwrap_or(PAPER_EPOCHS)));
        }
        if self.preset == "paper" && self.config == "device" {
            v.push(format!("{PAPER_SCALE}trained through the measurement model with the APW's level in the context and amplitude-normalised PPG and BCG, with the small-data optimisation of `quick` (batch 32, lr 2e-3, jitter annealed over the epochs) capped at {} epochs, and one seed instead of three (`--seeds`, `--config paper` for the paper's network on a bigger machine). The exported model is the evaluated ppg+apw+bcg one.", self.max_epochs.unwrap_or(PAPER_EPOCHS)));
        }
        if self.sim != "paper" {
            v.push(format!(
                "Simulator preset `{}` instead of the paper's fixed dt = 1e-5 s, dx = 0.1 cm, 30 cycles (`paper`); `fast` agrees with `paper` within 1 % on every biomarker and 2 % (normalised RMS) on every signal over 20 prior samples (`cardiotwin bench closed-loop`; see the closed-loop docs).",
                self.sim
            ));
        }
        v
    }
}

/// Stage bookkeeping (`stages.json`).
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
struct Stages {
    plan: Option<Plan>,
    stages: Vec<StageTime>,
}

impl Stages {
    fn set(&mut self, st: StageTime) {
        if st.reused
            && let Some(prev) = self.stages.iter().find(|s| s.stage == st.stage)
        {
            // Keep the time of the invocation that did the work.
            let mut keep = prev.clone();
            keep.reused = true;
            self.stages.retain(|s| s.stage != st.stage);
            self.stages.push(keep);
        } else {
            self.stages.retain(|s| s.stage != st.stage);
            self.stages.push(st);
        }
        let order = ["dataset", "train", "train-device", "evaluate", "export"];
        self.stages
            .sort_by_key(|s| order.iter().position(|o| *o == s.stage).unwrap_or(9));
    }

    /// Reports a finished stage on stderr, records it and saves `stages.json`.
    fn record(&mut self, st: StageTime, path: &Path) -> Result<()> {
        eprintln!(
            "reproduce: {} {:.1} s ({})",
            st.stage, st.seconds, st.detail
        );
        self.set(st);
        write_json(path, self)
    }
}

fn dataset_stage(plan: &Plan, dir: &Path, args: &ReproduceOptions) -> Result<StageTime> {
    let started = Instant::now();
    if let Some(m) = Manifest::read(dir)? {
        if m.n != plan.n || m.preset != plan.sim || m.seed != plan.prior_seed {
            bail!(
                "{} holds a dataset of {} `{}` simulations (seed {}), not {} `{}` (seed {}); use another --out",
                dir.display(),
                m.n,
                m.preset,
                m.seed,
                plan.n,
                plan.sim,
                plan.prior_seed
            );
        }
        if m.complete() {
            return Ok(StageTime {
                stage: "dataset".into(),
                seconds: started.elapsed().as_secs_f64(),
                reused: true,
                detail: format!("{} `{}` simulations", plan.n, plan.sim),
            });
        }
    }
    let sim = simulator_for(&plan.sim)?;
    let opts = GenerateOptions {
        n: plan.n,
        seed: plan.prior_seed,
        preset: plan.sim.clone(),
        out: dir.to_path_buf(),
        jobs: args.jobs,
        job: Job { index: 0, count: 1 },
        shard_size: 256,
        log_every: Duration::from_secs(30),
    };
    let s = generate(&opts, sim.as_ref())?;
    if !s.complete {
        bail!("{}: dataset generation did not complete", dir.display());
    }
    let failed: u64 = s.failed_by_kind.values().sum();
    Ok(StageTime {
        stage: "dataset".into(),
        seconds: started.elapsed().as_secs_f64(),
        reused: false,
        detail: format!(
            "{} `{}` simulations ({} ok, {failed} failed), {:.2} sim/s",
            s.done, plan.sim, s.ok, s.sims_per_second
        ),
    })
}

fn train_stage(plan: &Plan, dataset: &Path, run: &Path, quiet: bool) -> Result<StageTime> {
    let started = Instant::now();
    let mut cfg = NpeConfig::resolve(&plan.config)?;
    if let Some(e) = plan.max_epochs {
        cfg.train.max_epochs = e;
    }
    cfg.validate()?;
    let combos = Combo::parse_list(&plan.combos)?;
    // Plan::of makes sure an exporting run trains DEVICE_COMBO.
    let mut combo_epochs = BTreeMap::new();
    if let (true, Some(e)) = (plan.export_from_run, plan.device_epochs) {
        combo_epochs.insert(DEVICE_COMBO.to_string(), e);
    }
    let all_done = combos.iter().all(|c| {
        (0..plan.seeds).all(|k| {
            let d = model_dir(run, c, k);
            d.join("metrics.json").is_file() && d.join("model.bpk").is_file()
        })
    });
    let outcomes = train_run(
        dataset,
        &RunModels {
            combos: &combos,
            seeds: plan.seeds,
            combo_epochs: &combo_epochs,
        },
        &cfg,
        run,
        !quiet,
        default_jobs(),
    )?;
    let epochs: usize = outcomes.iter().map(|o| o.epochs).sum();
    let secs: f64 = outcomes.iter().map(|o| o.seconds_total).sum();
    Ok(StageTime {
        stage: "train".into(),
        seconds: started.elapsed().as_secs_f64(),
        reused: all_done,
        detail: format!(
            "{} models ({} combinations × {} seeds), {epochs} epochs in all, {:.0} s of epochs",
            outcomes.len(),
            combos.len(),
            plan.seeds,
            secs
        ),
    })
}

/// The combination the wearable runs and `reproduce` exports.
const DEVICE_COMBO: &str = "ppg+apw+bcg";

/// `quick`'s epoch cap for [`DEVICE_COMBO`] (the other combinations get 40).
const DEVICE_EPOCHS_QUICK: usize = 100;

/// How the `paper` preset's notes begin, whichever device-sized configuration it trains.
const PAPER_SCALE: &str = "This is the paper's scale on a laptop-class machine (2 cores, ≤ 2.5 hours): 10,000 simulations as in the paper, but every combination in the wearable's model size (the paper's CNN with its features projected to a 48-wide context and a flow of 5 MADEs with two hidden layers of 64, instead of three of 200 on the raw features: the paper's size costs ~38 s per epoch at this scale on 2 threads and does not fit), ";

/// `paper`'s jitter floor for the exported model (the `device` configuration's is
/// `quick`'s 0.05): on the 10,000-simulation validation split, floor 0 cuts its MACE
/// from 0.179 to 0.103 on clean windows and from 0.076 to 0.028 on sensor windows, for
/// 0.005 of mean R² (`docs/notes/paper-scale-plan.md`).
const PAPER_DEVICE_FLOOR: f64 = 0.0;

/// `paper`'s epoch cap for every combination: `quick`'s choice for the exported model
/// (100, on the validation split), affordable at 10,000 simulations for all seven
/// within the 2.5-hour budget on 2 cores (measured epochs at 8,000 training records:
/// ppg+apw+bcg 20.7 s, ppg 7.6 s, two jobs at once; `docs/notes/paper-scale-plan.md`).
const PAPER_EPOCHS: usize = 100;

/// Trains the `device`-config model of [`DEVICE_COMBO`] beside a run whose own
/// configuration is not the wearable's (too large for it, or trained on clean windows
/// where the wearable meets sensors): same dataset, split, epoch cap and first seed as
/// the run's models, the jitter floor of [`Plan::device_floor`].
fn train_device_stage(plan: &Plan, dataset: &Path, run: &Path) -> Result<StageTime> {
    let started = Instant::now();
    let mut cfg = NpeConfig::device();
    if let Some(e) = plan.max_epochs {
        cfg.train.max_epochs = e;
    }
    if let Some(floor) = plan.device_floor {
        cfg.train.theta_noise_min = floor;
    }
    cfg.validate()?;
    let combo = Combo::parse(DEVICE_COMBO)?;
    let done = model_dir(run, &combo, 0).join("model.bpk").is_file()
        && model_dir(run, &combo, 0).join("metrics.json").is_file();
    let outcomes = train_run(
        dataset,
        &RunModels {
            combos: std::slice::from_ref(&combo),
            seeds: 1,
            combo_epochs: &BTreeMap::new(),
        },
        &cfg,
        run,
        // It trains beside stage 'train', whose bars would overwrite its own.
        false,
        1,
    )?;
    Ok(StageTime {
        stage: "train-device".into(),
        seconds: started.elapsed().as_secs_f64(),
        reused: done,
        detail: format!(
            "`device` config, {DEVICE_COMBO}: {} epochs, jitter floor {}, beside stage 'train'",
            outcomes.iter().map(|o| o.epochs).sum::<usize>(),
            cfg.train.theta_noise_min
        ),
    })
}

/// Exports the first-seed [`DEVICE_COMBO`] model of `run` to `export/device.ctm`.
/// Reuses an export whose card names the same source weights and whose file still
/// loads with this firmware with its bounds and guard (a changed format, or an export
/// from before them, re-exports).
fn export_stage(
    plan: &Plan,
    run: &Path,
    export: &Path,
    quiet: bool,
) -> Result<(StageTime, ModelCard)> {
    let started = Instant::now();
    let combo = Combo::parse(DEVICE_COMBO)?;
    let ctm = export.join("device.ctm");
    let card_file = card_path(&ctm);
    let weights = model_dir(run, &combo, 0).join("model.bpk");
    let weights_sha = crate::util::sha256_file(&weights)?;
    let reusable = card_file.is_file()
        && ModelCard::read(&card_file)
            .ok()
            .filter(|c| c.source_weights_sha256 == weights_sha)
            .is_some()
        && std::fs::read(&ctm).ok().is_some_and(|b| {
            // An export from before `.ctm` format 4 loads too, but lacks the bounds and
            // the guard this stage writes: export it again.
            cardiotwin_firmware::load(&b)
                .is_ok_and(|m| !m.bounds().is_empty() && m.guard().is_some())
        });
    let card = if reusable {
        ModelCard::read(&card_file)?
    } else {
        std::fs::create_dir_all(export)
            .with_context(|| format!("cannot create {}", export.display()))?;
        // The fidelity check draws as many samples per test case as the evaluation, so
        // it compares the posteriors the report judges. Its float and quantised draws
        // share their base noise (common random numbers, 5 seeds), so the Δs carry
        // little Monte-Carlo noise at 300 draws; the mode's ΔR² is in fact noisier at
        // 1000 draws, where the highest-density draw reaches into density spikes (on the
        // `quick` model: LV Ees ΔR² −0.0008 ± 0.0003 at 300, −0.0054 ± 0.0042 at 1000).
        // Capped at 300: at `paper`'s 1000 draws × 1000 test cases the check would take
        // longer than the training of a combination.
        let fidelity_samples = plan.samples.min(FIDELITY_SAMPLES_MAX);
        let opts = ExportOptions {
            run: run.to_path_buf(),
            combo,
            seed_index: 0,
            calibration_n: 512,
            calibration_seed: 0,
            samples: fidelity_samples,
            sample_seed: 0,
            fidelity_seeds: fidelity::DEFAULT_SEEDS,
            max_test: None,
            dataset: None,
            quantize: cardiotwin_firmware::export::QuantizeOptions::default(),
            context_rank: None,
            context_balance: 0.0,
            noise_floor: true,
            bounds: true,
            guard: true,
            out: ctm.clone(),
            progress: !quiet,
        };
        let mut card = export_model(&opts)?;
        card.command = format!(
            "cardiotwin export-model --run {} --combo {DEVICE_COMBO} --samples {} --out {}",
            run.display(),
            fidelity_samples,
            ctm.display()
        );
        card.write(&card_file)?;
        card
    };
    let flagged = card.fidelity.rows.iter().filter(|r| r.flagged).count();
    let st = StageTime {
        stage: "export".into(),
        seconds: started.elapsed().as_secs_f64(),
        reused: reusable,
        detail: format!(
            "{} ({} bytes), {flagged} of {} biomarkers outside |ΔMACE| ≤ 0.01 / |ΔR²| ≤ 0.005",
            ctm.display(),
            card.sizes.file_bytes,
            card.fidelity.rows.len()
        ),
    };
    Ok((st, card))
}

/// Most draws per test case in the export's float-vs-quantised check.
const FIDELITY_SAMPLES_MAX: usize = 300;

/// Runs `cardiotwin reproduce`.
pub fn run(args: &ReproduceOptions) -> Result<()> {
    let plan = Plan::of(args)?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("reproduce-{}", plan.preset)));
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let stages_path = out.join("stages.json");
    let mut stages: Stages = if stages_path.is_file() {
        let text = std::fs::read_to_string(&stages_path)
            .with_context(|| format!("cannot read {}", stages_path.display()))?;
        serde_json::from_str(&text).unwrap_or_default()
    } else {
        Stages::default()
    };
    stages.plan = Some(plan.clone());
    let (dataset, run_dir, eval_dir) = (out.join("dataset"), out.join("run"), out.join("eval"));
    eprintln!(
        "reproduce {}: {} `{}` simulations → {} → train {} × {} seed(s) → evaluate",
        plan.preset,
        plan.n,
        plan.sim,
        dataset.display(),
        plan.combos,
        plan.seeds
    );

    let st = dataset_stage(&plan, &dataset, args)
        .with_context(|| format!("reproduce: stage 'dataset' failed ({})", dataset.display()))?;
    stages.record(st, &stages_path)?;

    let run_device = out.join("run-device");
    let (train, train_device) = if plan.export_from_run {
        (train_stage(&plan, &dataset, &run_dir, args.quiet), None)
    } else {
        // The wearable's model trains beside the run's models, one more single-thread
        // job on the cores they share, so that neither stage waits for the other.
        std::thread::scope(|s| {
            let device = s.spawn(|| {
                rayon::ThreadPoolBuilder::new()
                    .num_threads(1)
                    .build()
                    .context("cannot start the device model's thread pool")?
                    .install(|| train_device_stage(&plan, &dataset, &run_device))
            });
            let train = train_stage(&plan, &dataset, &run_dir, args.quiet);
            let device = device
                .join()
                .unwrap_or_else(|_| Err(anyhow::anyhow!("the device model's training panicked")));
            (train, Some(device))
        })
    };
    let st = train
        .with_context(|| format!("reproduce: stage 'train' failed ({})", run_dir.display()))?;
    stages.record(st, &stages_path)?;
    match train_device {
        Some(st) => {
            let st = st.with_context(|| {
                format!(
                    "reproduce: stage 'train-device' failed ({})",
                    run_device.display()
                )
            })?;
            stages.record(st, &stages_path)?;
        }
        None => stages.stages.retain(|s| s.stage != "train-device"),
    }

    let started = Instant::now();
    let opts = EvalOptions {
        samples: plan.samples,
        progress: !args.quiet,
        ..EvalOptions::default()
    };
    // The report carries the stage table, so evaluate first and write the report with
    // this stage's time afterwards (a second, cheap report pass).
    let mut ctx = ReportContext {
        title: format!("cardiotwin reproduce --preset {}", plan.preset),
        notes: plan.notes(),
        stages: stages.stages.clone(),
    };
    let (ev, _) = evaluate_and_report(&run_dir, &eval_dir, &opts, &ctx).with_context(|| {
        format!(
            "reproduce: stage 'evaluate' failed ({})",
            eval_dir.display()
        )
    })?;
    let secs = started.elapsed().as_secs_f64();
    let st = StageTime {
        stage: "evaluate".into(),
        seconds: secs,
        reused: ev.reused_models == ev.models.len(),
        detail: format!(
            "{} models × {} test cases × {} draws, figures, report",
            ev.models.len(),
            ev.summary.n_test,
            plan.samples
        ),
    };
    stages.record(st, &stages_path)?;
    let export_dir = out.join("export");
    let source = if plan.export_from_run {
        run_dir.clone()
    } else {
        run_device
    };
    let (st, card) = export_stage(&plan, &source, &export_dir, args.quiet).with_context(|| {
        format!(
            "reproduce: stage 'export' failed ({})",
            export_dir.display()
        )
    })?;
    stages.record(st, &stages_path)?;

    ctx.stages = stages.stages.clone();
    let report = crate::eval::report::write_report(&eval_dir, &ev, &ctx)?;
    append_export_section(&report, &card)?;
    append_sensitivity_section(&report, &dataset, &eval_dir)?;
    print!("{}", crate::eval::report::table(&ev.summary));
    print!("{}", fidelity::table(&card.fidelity));
    for s in &stages.stages {
        println!(
            "stage {:<12} {:>8.1} s{}  {}",
            s.stage,
            s.seconds,
            if s.reused { " (reused)" } else { "" },
            s.detail
        );
    }
    println!("report: {}", report.display());
    Ok(())
}

/// Appends what the biomarkers depend on over the dataset
/// ([`crate::dataset::sensitivity`]): its table, heat map (`sensitivity.png`) and JSON
/// (`sensitivity.json`) next to the report.
fn append_sensitivity_section(report: &Path, dataset: &Path, eval_dir: &Path) -> Result<()> {
    use crate::dataset::sensitivity;
    use std::io::Write;
    // A dataset too small for the analysis leaves the reason in the report, not a
    // failed pipeline.
    let text = match sensitivity::sensitivity(dataset) {
        Ok(s) => {
            let png = eval_dir.join("sensitivity.png");
            crate::dataset::plot::sensitivity_heatmap(&s, &png)?;
            crate::util::write_json(&eval_dir.join("sensitivity.json"), &s)?;
            let n_biomarkers = crate::schema::BIOMARKERS.len();
            sensitivity::markdown(&s, n_biomarkers, Some("sensitivity.png"))
        }
        Err(e) => {
            eprintln!("reproduce: no sensitivity section: {e:#}");
            format!(
                "\n## What the biomarkers depend on (dataset sensitivity)\n\nNot computed: {e:#}\n"
            )
        }
    };
    let mut f = std::fs::OpenOptions::new()
        .append(true)
        .open(report)
        .with_context(|| format!("cannot append to {}", report.display()))?;
    f.write_all(text.as_bytes())
        .with_context(|| format!("cannot write {}", report.display()))
}

/// Appends the exported model's float-vs-quantised table to the report.
fn append_export_section(report: &Path, card: &ModelCard) -> Result<()> {
    use std::io::Write;
    let mut f = std::fs::OpenOptions::new()
        .append(true)
        .open(report)
        .with_context(|| format!("cannot append to {}", report.display()))?;
    let text = format!(
        "\n## Exported device model ({DEVICE_COMBO}, `{}` config, int8 weights)\n\n\
         `{}`: {} bytes ({} bytes of weights). Float (f32 reference) vs quantised \
         (firmware library on the host, same base draws) on the {} held-out test cases, \
         {} draws each; the noise-floor columns redraw the float model with other seeds, \
         the size of Monte-Carlo differences in the mode-based R².\n\n```text\n{}```\n",
        card.config,
        card.model_file,
        card.sizes.file_bytes,
        card.sizes.weight_bytes,
        card.fidelity.n_test,
        card.fidelity.samples,
        fidelity::table(&card.fidelity)
    );
    f.write_all(text.as_bytes())
        .with_context(|| format!("cannot write {}", report.display()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        args: crate::commands::reproduce::ReproduceArgs,
    }

    fn plan(argv: &[&str]) -> Result<Plan> {
        let cli = Cli::try_parse_from(std::iter::once("reproduce").chain(argv.iter().copied()))?;
        Plan::of(&cli.args.options())
    }

    #[test]
    fn the_paper_preset_compares_clean_models_and_exports_a_sensor_trained_one() -> Result<()> {
        let p = plan(&["--preset", "paper"])?;
        assert_eq!(
            (p.sim.as_str(), p.n, p.config.as_str()),
            ("fast", 10_000, "clean")
        );
        assert!(!p.export_from_run && p.device_floor == Some(PAPER_DEVICE_FLOOR));
        assert_eq!(
            (p.max_epochs, p.seeds, p.samples),
            (Some(PAPER_EPOCHS), 1, 1000)
        );
        // The `device` config on every combination exports the run's own model.
        let d = plan(&["--preset", "paper", "--config", "device"])?;
        assert!(d.export_from_run);
        // The paper's network does not fit the wearable: a device model beside it.
        let p = plan(&["--preset", "paper", "--config", "paper", "--seeds", "3"])?;
        assert!(!p.export_from_run && p.device_epochs.is_none() && p.seeds == 3);
        // `quick` keeps its longer cap for the exported combination.
        let q = plan(&["--preset", "quick"])?;
        assert_eq!(q.device_epochs, Some(DEVICE_EPOCHS_QUICK));
        assert!(
            plan(&["--preset", "quick", "--config", "quick"])?
                .device_epochs
                .is_none()
        );
        Ok(())
    }
}
