//! The export of a trained model of a run: `NAME.ctm` + `NAME.card.json`
//! (`cardiotwin export-model`'s library side; the command is
//! `crate::commands::export`).

use super::bounds::BoundEntry;
use super::bounds::posterior_bounds;
use super::calibrate::{CalibrationSet, calibration_set, model_kinds};
use super::card::{BiomarkerEntry, CARD_FORMAT, CARD_VERSION, ModelCard, Sizes};
use super::convert::float_model;
use super::fidelity::{self, CompareInfo, Draws, Fidelity, case_seed, samples_from_draws};
use super::guard::GuardInfo;
use super::lowrank;
use super::lowrank::LowRank;
use crate::npe::data::{Split, load_records, read_manifest};
use crate::npe::run::model_dir;
use crate::npe::run::{read_run_info, run_dataset};
use crate::npe::train::files;
use crate::npe::{Combo, ModelMeta, Observations, Posterior};
use anyhow::{Context, Result, bail};
use cardiotwin_firmware::export::{self, FloatModel, QuantizeOptions};
use cardiotwin_shared::WINDOW_LEN;
use rayon::prelude::*;
use std::path::PathBuf;
use std::time::Instant;

/// Flash of the wearable (nRF52840), bytes.
pub const FLASH_BYTES: usize = 1024 * 1024;
/// Flash budget of the default `device` model (issue 8), bytes.
pub const DEVICE_MODEL_BUDGET: usize = 256 * 1024;

/// Library form of the command's options.
#[derive(Debug, Clone)]
pub struct ExportOptions {
    /// Run directory.
    pub run: PathBuf,
    /// Combination.
    pub combo: Combo,
    /// Seed index in the run.
    pub seed_index: u64,
    /// Calibration cases.
    pub calibration_n: usize,
    /// Calibration seed.
    pub calibration_seed: u64,
    /// Draws per test case.
    pub samples: usize,
    /// Fidelity sampling seed.
    pub sample_seed: u64,
    /// Sampling seeds of the fidelity table.
    pub fidelity_seeds: usize,
    /// First N test cases only.
    pub max_test: Option<usize>,
    /// Dataset override.
    pub dataset: Option<PathBuf>,
    /// Quantisation options.
    pub quantize: QuantizeOptions,
    /// Low-rank factorisation of the context map at this rank.
    pub context_rank: Option<usize>,
    /// Its eigenvalue split β.
    pub context_balance: f64,
    /// Also draw the f32 posterior with other seeds (the Monte-Carlo noise floor).
    pub noise_floor: bool,
    /// Posterior bounds in the `.ctm` (`export::bounds`).
    pub bounds: bool,
    /// The out-of-distribution guard in the `.ctm` (`export::guard`).
    pub guard: bool,
    /// Output `.ctm`.
    pub out: PathBuf,
    /// Progress bars.
    pub progress: bool,
}

fn progress_bar(len: u64, show: bool, prefix: &str) -> indicatif::ProgressBar {
    let bar = if show {
        indicatif::ProgressBar::new(len)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{prefix} [{bar:30}] {pos}/{len} cases ({elapsed}, eta {eta})",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    bar.set_prefix(prefix.to_string());
    bar
}

use crate::util::sha256_hex;

/// Windows of case `i` of `obs`, one slice per signal.
pub fn case_windows(obs: &Observations, i: usize) -> Vec<&[f32]> {
    obs.windows
        .iter()
        .map(|w| &w[i * WINDOW_LEN..(i + 1) * WINDOW_LEN])
        .collect()
}

/// Context scalars of case `i` of `obs` (empty for a model that takes none).
pub fn case_scalars(obs: &Observations, i: usize) -> &[f32] {
    let per = obs.scalars.len() / obs.n.max(1);
    obs.scalars.get(i * per..(i + 1) * per).unwrap_or(&[])
}

/// `n` draws per case of `obs` from the f32 reference (`export::float_posterior`).
pub fn float_draws(
    fm: &FloatModel,
    obs: &Observations,
    n: usize,
    seed: u64,
    bar: &indicatif::ProgressBar,
) -> Result<Vec<Draws>> {
    (0..obs.n)
        .into_par_iter()
        .map(|i| {
            let r = export::float_posterior_scalars(
                fm,
                &case_windows(obs, i),
                case_scalars(obs, i),
                n,
                case_seed(seed, i),
            )
            .map_err(|e| anyhow::anyhow!("f32 posterior of test case {i}: {e}"));
            bar.inc(1);
            r
        })
        .collect()
}

/// `n` draws per case of `obs` from the quantised model `ctm` through the firmware
/// library (`load` + `Model::posterior`, the device's code path); adds the draws
/// made (more than `n` per case where the bounds rejected some) to `drawn`.
pub fn quant_draws(
    ctm: &[u8],
    obs: &Observations,
    n: usize,
    seed: u64,
    bar: &indicatif::ProgressBar,
    drawn: &std::sync::atomic::AtomicUsize,
) -> Result<Vec<Draws>> {
    let model = cardiotwin_firmware::load(ctm)
        .map_err(|e| anyhow::anyhow!("the exported model does not load: {e}"))?;
    let d = model.dim();
    (0..obs.n)
        .into_par_iter()
        .map_init(
            || Box::new(cardiotwin_firmware::Scratch::new()),
            |scratch, i| {
                let mut th = vec![0.0f32; n * d];
                let mut lq = vec![0.0f32; n];
                let stats = model
                    .posterior_scalars(
                        &case_windows(obs, i),
                        case_scalars(obs, i),
                        n,
                        case_seed(seed, i),
                        scratch,
                        &mut th,
                        &mut lq,
                    )
                    .map_err(|e| anyhow::anyhow!("quantised posterior of test case {i}: {e}"))?;
                drawn.fetch_add(stats.drawn, std::sync::atomic::Ordering::Relaxed);
                bar.inc(1);
                Ok((th, lq))
            },
        )
        .collect()
}

/// The f32 CNN features and context scalars (`export::float_features_scalars`) of
/// calibration cases.
fn features_of(fm: &FloatModel, cal: &export::Calibration) -> Result<Vec<Vec<f32>>> {
    cal.windows
        .par_iter()
        .enumerate()
        .map(|(c, case)| {
            let w: Vec<&[f32]> = case.iter().map(|v| v.as_slice()).collect();
            let s = cal.scalars.get(c).map_or(&[][..], |v| v.as_slice());
            export::float_features_scalars(fm, &w, s)
                .map_err(|e| anyhow::anyhow!("f32 features: {e}"))
        })
        .collect()
}

/// Bytes of the weights and biases as the `.ctm` stores them: int8 weights (MADE
/// layers as their unmasked prefix rows only), int32 biases.
pub fn stored_weight_bytes(model: &cardiotwin_firmware::Model<'_>) -> usize {
    let p = model.payload();
    let mut n = 0;
    for c in &p.cnns {
        for l in &c.convs {
            n += l.weight.bytes().len() + l.bias.bytes().len();
        }
    }
    if let Some(l) = &p.projection {
        n += l.weight.bytes().len() + l.bias.bytes().len();
    }
    for m in &p.flow.transforms {
        for l in &m.layers {
            n += l.weight.bytes().len() + l.bias.bytes().len();
        }
        n += m.context_weight.bytes().len()
            + m.output_weight.bytes().len()
            + m.output_bias.bytes().len();
    }
    n
}

/// Exports the model (see the module docs of [`crate::export`]): writes the `.ctm`
/// and returns the model card (the caller writes it; the command does). Four steps:
/// the trained model as f32, its calibration, the quantised bytes, their fidelity.
pub fn export_model(opts: &ExportOptions) -> Result<ModelCard> {
    let started = Instant::now();
    opts.validate()?;
    let mut src = open_model(opts)?;
    let cal = calibrate(&mut src, opts)?;
    let quantised = quantise(&src, &cal, opts)?;
    let measured = measure_fidelity(&src, &quantised, opts)?;
    super::card::write_atomic(&opts.out, &quantised.ctm)?;
    model_card(&src, cal, quantised, measured, opts, started)
}

impl ExportOptions {
    /// Checks the options' ranges before anything is read.
    pub fn validate(&self) -> Result<()> {
        use crate::arg_limits::{MAX_DRAWS, MAX_FIDELITY_SEEDS};
        if !(2..=MAX_DRAWS).contains(&(self.samples as u64)) {
            bail!("--samples must be 2 to {MAX_DRAWS}, got {}", self.samples);
        }
        if !(1..=MAX_FIDELITY_SEEDS).contains(&(self.fidelity_seeds as u64)) {
            bail!(
                "--fidelity-seeds must be 1 to {MAX_FIDELITY_SEEDS}, got {}",
                self.fidelity_seeds
            );
        }
        if !(0.0..=1.0).contains(&self.context_balance) {
            bail!(
                "--context-balance must be in 0..=1 (0: orthonormal A, 1: unit-variance projection), got {}",
                self.context_balance
            );
        }
        Ok(())
    }
}

/// Step 1: the trained model of the run, as the firmware's f32 description.
struct Source {
    /// The model's directory in the run.
    dir: PathBuf,
    /// The run's dataset (checked to be the one it was trained on).
    dataset: PathBuf,
    /// The run's split.
    split: Split,
    /// The trained posterior.
    post: Posterior,
    /// Its metadata.
    meta: ModelMeta,
    /// Its f32 description (with the posterior bounds once [`calibrate`] ran).
    fm: FloatModel,
}

fn open_model(opts: &ExportOptions) -> Result<Source> {
    let run = &opts.run;
    let info = read_run_info(run)?;
    if !info.combos.contains(&opts.combo) {
        bail!(
            "combination {} is not in run {} (it has {})",
            opts.combo,
            run.display(),
            info.combos
                .iter()
                .map(|c| c.name())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    if opts.seed_index >= info.seeds {
        bail!(
            "--seed {}: run {} has {} seed(s) per combination (0..{})",
            opts.seed_index,
            run.display(),
            info.seeds,
            info.seeds
        );
    }
    let dir = model_dir(run, &opts.combo, opts.seed_index);
    for f in [files::META, files::WEIGHTS] {
        if !dir.join(f).is_file() {
            bail!(
                "no trained model in {} (missing {f}; is training finished?)",
                dir.display()
            );
        }
    }
    let dataset = run_dataset(run, &info, opts.dataset.as_deref())?;
    let post = Posterior::load(&dir)?;
    let meta = post.meta().clone();
    let fm = float_model(&post).with_context(|| format!("converting {}", dir.display()))?;
    let split = Split::read(&run.join("split.json"))?;
    Ok(Source {
        dir,
        dataset,
        split,
        post,
        meta,
        fm,
    })
}

/// Step 2: the calibration cases (training split only) and the posterior bounds.
struct Calibrated {
    /// What `export::quantize` takes, and its provenance.
    set: CalibrationSet,
    /// The bounds written into the f32 model (empty under `--no-bounds`).
    bounds: Vec<BoundEntry>,
}

fn calibrate(src: &mut Source, opts: &ExportOptions) -> Result<Calibrated> {
    eprintln!(
        "export: calibrating on {} training cases of {}",
        opts.calibration_n.min(src.split.train.len()),
        src.dataset.display()
    );
    let cal = calibration_set(
        &src.post,
        &src.dataset,
        &src.split,
        opts.calibration_n,
        opts.calibration_seed,
    )?;
    let bounds = if opts.bounds {
        let prior = read_manifest(&src.dataset)?.prior;
        let b = posterior_bounds(&src.meta, &prior, &src.dataset, &src.split)?;
        src.fm.bounds = b.iter().map(|e| [e.lo, e.hi]).collect();
        b
    } else {
        Vec::new()
    };
    Ok(Calibrated { set: cal, bounds })
}

/// Step 3: the `.ctm` bytes (of the low-rank factorisation under `--context-rank`,
/// with the guard unless `--no-guard`), loaded back through the firmware's loader.
struct Quantised {
    /// The `.ctm` bytes.
    ctm: Vec<u8>,
    /// The factorisation that was quantised instead of the trained model.
    factor: Option<lowrank::Factorisation>,
    /// The guard's fit.
    guard: Option<GuardInfo>,
    /// Bytes of stored weights in the loaded model.
    weight_bytes: usize,
}

fn quantise(src: &Source, cal: &Calibrated, opts: &ExportOptions) -> Result<Quantised> {
    let (dir, fm) = (&src.dir, &src.fm);
    // The model that is quantised: the trained one, or its low-rank factorisation.
    let factor = match opts.context_rank {
        Some(rank) => {
            let feats = features_of(fm, &cal.set.calibration)?;
            let f = lowrank::factorise(fm, &feats, rank, opts.context_balance)
                .with_context(|| format!("factorising the context map of {}", dir.display()))?;
            eprintln!(
                "export: context map factorised at rank {rank}: {:.4} of the calibration variance of the context terms kept",
                f.info.retained
            );
            Some(f)
        }
        None => None,
    };
    let fm_q = factor.as_ref().map_or(fm, |f| &f.model);
    let ctm = export::quantize(fm_q, &cal.set.calibration, &opts.quantize)
        .map_err(|e| anyhow::anyhow!("quantising {}: {e}", dir.display()))?;
    // The guard is fitted on the quantised model's contexts, then written with it
    // (the weights quantise to the same bytes again).
    let (ctm, guard) = if opts.guard {
        let (g, info) = super::guard::fit(
            &src.post,
            &ctm,
            &cal.set.calibration,
            &src.dataset,
            &src.split,
            opts.calibration_seed,
        )
        .with_context(|| format!("fitting the guard of {}", dir.display()))?;
        eprintln!(
            "export: guard on the {}-value context, threshold d² {:.1} at {:.0} % false alarms on {} validation windows (median {:.1})",
            info.context,
            info.threshold,
            100.0 * info.false_alarm,
            info.threshold_cases,
            info.median_distance
        );
        let mut with = fm_q.clone();
        with.guard = Some(g);
        let bytes = export::quantize(&with, &cal.set.calibration, &opts.quantize)
            .map_err(|e| anyhow::anyhow!("quantising {} with its guard: {e}", dir.display()))?;
        (bytes, Some(info))
    } else {
        (ctm, None)
    };
    let weight_bytes = {
        let loaded = cardiotwin_firmware::load(&ctm).map_err(|e| {
            anyhow::anyhow!("the exported model of {} does not load: {e}", dir.display())
        })?;
        if loaded.dim() != src.post.dim() || loaded.signals().len() != src.meta.signals.len() {
            bail!("the exported model does not describe {}", dir.display());
        }
        stored_weight_bytes(&loaded)
    };
    Ok(Quantised {
        ctm,
        factor,
        guard,
        weight_bytes,
    })
}

/// Step 4: the fidelity table on the held-out test set (f32 reference against the
/// quantised model, common random numbers), and the factorisation's own share.
struct Measured {
    /// The table.
    fidelity: Fidelity,
    /// The factorisation's report.
    low_rank: Option<LowRank>,
    /// Draws kept per draw made (the bounds' acceptance).
    acceptance: f64,
}

fn measure_fidelity(src: &Source, q: &Quantised, opts: &ExportOptions) -> Result<Measured> {
    let (post, meta, fm) = (&src.post, &src.meta, &src.fm);
    // Fidelity on the held-out test set.
    let mut wanted = src.split.test.clone();
    if let Some(k) = opts.max_test {
        wanted.truncate(k);
    }
    let kinds = model_kinds(post)?;
    eprintln!(
        "export: fidelity on {} test records ({} draws each)",
        wanted.len(),
        opts.samples
    );
    let records = load_records(&src.dataset, &wanted, &kinds)?;
    if records.is_empty() {
        bail!("{}: no usable test records", opts.run.display());
    }
    let rows: Vec<usize> = (0..records.len()).collect();
    let offset = meta.eval_offset.min(records.max_offset);
    let obs = post.observations(&records, &rows, offset)?;
    let mut low_rank = match &q.factor {
        Some(f) => {
            let feats = (0..obs.n)
                .into_par_iter()
                .map(|i| {
                    export::float_features_scalars(
                        fm,
                        &case_windows(&obs, i),
                        case_scalars(&obs, i),
                    )
                    .map_err(|e| anyhow::anyhow!("{e}"))
                })
                .collect::<Result<Vec<_>>>()?;
            let mut info = f.info.clone();
            info.held_out_retained = Some(f.retained_on(&feats)?);
            info.held_out_cases = feats.len();
            info.held_out_subset = "test (the fidelity windows)".into();
            eprintln!(
                "export: on the {} test windows the rank keeps {:.4} of the context-term variance",
                feats.len(),
                info.held_out_retained.unwrap_or(f64::NAN)
            );
            Some(info)
        }
        None => None,
    };
    let d = post.dim();
    // One sampling pass behind a progress bar: the draws as `Samples` and its seconds.
    let timed = |label: &str, draws: &dyn Fn(&indicatif::ProgressBar) -> Result<Vec<Draws>>| {
        let t = Instant::now();
        let bar = progress_bar(obs.n as u64, opts.progress, label);
        let s = samples_from_draws(draws(&bar)?, opts.samples, d)?;
        bar.finish_and_clear();
        anyhow::Ok((s, t.elapsed().as_secs_f64()))
    };
    let (mut t_float, mut t_quant) = (0.0, 0.0);
    let drawn = std::sync::atomic::AtomicUsize::new(0);
    let mut pairs = Vec::with_capacity(opts.fidelity_seeds);
    for k in 0..opts.fidelity_seeds as u64 {
        let seed = opts.sample_seed.wrapping_add(k);
        let (float, tf) = timed(&format!("f32 reference, seed {seed}"), &|bar| {
            float_draws(fm, &obs, opts.samples, seed, bar)
        })?;
        let (quant, tq) = timed(&format!("quantised, seed {seed}"), &|bar| {
            quant_draws(&q.ctm, &obs, opts.samples, seed, bar, &drawn)
        })?;
        t_float += tf;
        t_quant += tq;
        pairs.push((float, quant));
    }
    let (reseeded, t_reseeded) = if opts.noise_floor {
        let (r, t) = timed("f32, other seeds", &|bar| {
            float_draws(
                fm,
                &obs,
                opts.samples,
                fidelity::reseeded(opts.sample_seed),
                bar,
            )
        })?;
        (Some(r), t)
    } else {
        (None, 0.0)
    };
    let fid: Fidelity = fidelity::compare(
        &pairs,
        reseeded.as_ref(),
        &CompareInfo {
            names: post.biomarker_names(),
            units: post.biomarker_units(),
            truth: &records.biomarkers,
            reference: "f32 reference (cardiotwin_firmware::export::float_posterior on the exact converted weights)".into(),
            quantised: match &low_rank {
                None => "quantised model (int8 weights; int16 CNN and flow activations) through the firmware library on the host (load + Model::posterior)".into(),
                Some(l) => format!("quantised rank-{} factorisation of the context map (int8 weights; int16 CNN and flow activations) through the firmware library on the host (load + Model::posterior)", l.rank),
            },
            seed: opts.sample_seed,
            offset,
            seconds: [t_float, t_quant, t_reseeded],
        },
    )?;

    // The factorisation alone: its f32 model against the original f32 model (same
    // draws), which splits the error of the table above into factorisation and
    // quantisation.
    if let (Some(f), Some(info)) = (&q.factor, low_rank.as_mut()) {
        let (lr, t_lr) = timed("f32 factorised", &|bar| {
            float_draws(&f.model, &obs, opts.samples, opts.sample_seed, bar)
        })?;
        let float = pairs[0].0.clone();
        info.float_fidelity = Some(fidelity::compare(
            &[(float, lr)],
            None,
            &CompareInfo {
                names: post.biomarker_names(),
                units: post.biomarker_units(),
                truth: &records.biomarkers,
                reference: "f32 reference (the original converted weights)".into(),
                quantised: format!(
                    "f32 rank-{} factorisation of the context map (export::float_posterior), not quantised",
                    info.rank
                ),
                seed: opts.sample_seed,
                offset,
                seconds: [t_float, t_lr, 0.0],
            },
        )?);
    }
    let made = drawn.load(std::sync::atomic::Ordering::Relaxed);
    Ok(Measured {
        fidelity: fid,
        low_rank,
        acceptance: (obs.n * opts.samples * opts.fidelity_seeds) as f64 / made.max(1) as f64,
    })
}

/// The model card of an export.
fn model_card(
    src: &Source,
    cal: Calibrated,
    q: Quantised,
    m: Measured,
    opts: &ExportOptions,
    started: Instant,
) -> Result<ModelCard> {
    let (post, meta, dir) = (&src.post, &src.meta, &src.dir);
    let d = post.dim();
    let inputs = post.signal_configs()?;
    let card = ModelCard {
        format: CARD_FORMAT.into(),
        version: CARD_VERSION,
        model_file: opts
            .out
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default(),
        model_sha256: sha256_hex(&q.ctm),
        code_version: env!("CARGO_PKG_VERSION").into(),
        run: opts.run.display().to_string(),
        combo: opts.combo.name(),
        seed_index: opts.seed_index,
        train_seed: meta.seed,
        source_weights_sha256: crate::util::sha256_file(&dir.join(files::WEIGHTS))?,
        config: meta.config.name.clone(),
        dataset: meta.dataset.clone(),
        signals: inputs
            .iter()
            .map(|(k, c)| serde_json::json!({ "signal": k.name(), "preprocess": c }))
            .collect(),
        biomarkers: (0..d)
            .map(|j| BiomarkerEntry {
                name: meta.scaler.names[j].clone(),
                unit: meta.scaler.units[j].clone(),
                log: meta.scaler.log[j],
            })
            .collect(),
        sizes: Sizes {
            file_bytes: q.ctm.len(),
            weight_bytes: q.weight_bytes,
            params: meta.params,
        },
        quantisation: serde_json::to_value(&opts.quantize)?,
        calibration: cal.set.info,
        low_rank: m.low_rank,
        acceptance: (!cal.bounds.is_empty()).then_some(m.acceptance),
        bounds: cal.bounds,
        guard: q.guard,
        fidelity: m.fidelity,
        export_seconds: started.elapsed().as_secs_f64(),
        command: String::new(),
    };
    Ok(card)
}
