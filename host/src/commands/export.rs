//! `cardiotwin export-model`: its arguments, and the call into [`crate::export::pipeline`].

use crate::export::card::card_path;
use crate::export::fidelity;
use crate::export::pipeline::{DEVICE_MODEL_BUDGET, ExportOptions, FLASH_BYTES, export_model};
use crate::npe::Combo;
use anyhow::{Context, Result};
use cardiotwin_firmware::export::QuantizeOptions;
use std::path::PathBuf;

/// Arguments of `cardiotwin export-model`.
#[derive(clap::Args, Debug, Clone)]
pub struct ExportArgs {
    /// Training run directory (made by `cardiotwin train` or `reproduce`).
    #[arg(long)]
    pub run: PathBuf,
    /// Signal combination of the model to export, e.g. `ppg+apw+bcg`.
    #[arg(long)]
    pub combo: String,
    /// Seed index k of the model in the run (`RUN/<combo>/seed<k>`).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Training cases for the activation calibration.
    #[arg(long, default_value_t = 512)]
    pub calibration_n: usize,
    /// Seed of the calibration cases and offsets.
    #[arg(long, default_value_t = 0)]
    pub calibration_seed: u64,
    /// Posterior draws per test case in the fidelity check.
    #[arg(long, default_value_t = 300, value_parser = crate::arg_limits::draws())]
    pub samples: usize,
    /// Sampling seed of the fidelity check.
    #[arg(long, default_value_t = 0)]
    pub sample_seed: u64,
    /// Sampling seeds the fidelity table averages over (`--sample-seed`, +1, …; each a
    /// common-random-number pair of the f32 and the quantised posterior).
    #[arg(long, default_value_t = fidelity::DEFAULT_SEEDS, value_parser = crate::arg_limits::fidelity_seeds())]
    pub fidelity_seeds: usize,
    /// Use only the first N test cases in the fidelity check (quick looks; the card
    /// says so).
    #[arg(long)]
    pub max_test: Option<usize>,
    /// Dataset directory (default: the one in `run.json`).
    #[arg(long)]
    pub dataset: Option<PathBuf>,
    /// Quantisation: percentile of |activation| over the calibration set that maps to
    /// the int16 full scale (32767) of the CNN activations (default: the firmware's,
    /// 100 = the calibration maximum).
    #[arg(long)]
    pub cnn_percentile: Option<f32>,
    /// Quantisation: headroom factor over the largest calibration value of the int16
    /// flow variables, hidden units and projection (default: the firmware's).
    #[arg(long)]
    pub int16_headroom: Option<f32>,
    /// Round the int8 weights without folding their mean error on the calibration
    /// inputs into the biases (the quantiser before bias correction).
    #[arg(long)]
    pub no_bias_correction: bool,
    /// Round every convolution weight to its nearest int8 step, without OPTQ's error
    /// compensation on the calibration patches (the quantiser before it).
    #[arg(long)]
    pub no_error_compensation: bool,
    /// Replace the flow's full-width context map by a rank-R factorisation fitted to
    /// the calibration features (a projection of R outputs, R-wide MADE context
    /// layers; see `export::lowrank`). For models without a context projection (the
    /// `paper` configuration); R ≤ the firmware's MAX_CONTEXT (256) and ≤ the
    /// feature width. The fidelity table then compares against the original f32
    /// model.
    #[arg(long)]
    pub context_rank: Option<usize>,
    /// With --context-rank: how the eigenvalues λ of the factorisation are split
    /// between the projection B and the MADE context weights A (B = diag(λ^{−β/2})
    /// U_rᵀY, A = U_r diag(λ^{β/2})): 1 = unit-variance projection outputs, 0 = an
    /// orthonormal A (best for A's per-row int8 scales; see `export::lowrank`).
    #[arg(long, default_value_t = 0.0)]
    pub context_balance: f64,
    /// Skip the Monte-Carlo noise floor (the f32 posterior drawn again with other
    /// seeds; costs one more f32 pass).
    #[arg(long)]
    pub no_noise_floor: bool,
    /// Export without posterior bounds (`export::bounds`): the draws may then leave
    /// the prior's support and the training range (the exporter before `.ctm`
    /// format 4).
    #[arg(long)]
    pub no_bounds: bool,
    /// Export without the out-of-distribution guard (`export::guard`).
    #[arg(long)]
    pub no_guard: bool,
    /// Output `.ctm` file; the model card goes beside it as `NAME.card.json`.
    #[arg(long)]
    pub out: PathBuf,
    /// Print the model card as JSON instead of the table.
    #[arg(long)]
    pub json: bool,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

impl ExportArgs {
    /// The options these arguments stand for.
    pub fn options(&self) -> Result<ExportOptions> {
        Ok(ExportOptions {
            run: self.run.clone(),
            combo: Combo::parse(&self.combo).with_context(|| format!("--combo {}", self.combo))?,
            seed_index: self.seed,
            calibration_n: self.calibration_n,
            calibration_seed: self.calibration_seed,
            samples: self.samples,
            sample_seed: self.sample_seed,
            fidelity_seeds: self.fidelity_seeds,
            max_test: self.max_test,
            dataset: self.dataset.clone(),
            quantize: {
                let mut q = QuantizeOptions::default();
                if let Some(p) = self.cnn_percentile {
                    q.cnn_percentile = p;
                }
                if let Some(h) = self.int16_headroom {
                    q.int16_headroom = h;
                }
                q.bias_correction = !self.no_bias_correction;
                q.error_compensation = !self.no_error_compensation;
                q
            },
            context_rank: self.context_rank,
            context_balance: self.context_balance,
            noise_floor: !self.no_noise_floor,
            bounds: !self.no_bounds,
            guard: !self.no_guard,
            out: self.out.clone(),
            progress: !self.quiet,
        })
    }

    fn command_line(&self) -> String {
        let mut s = format!(
            "cardiotwin export-model --run {} --combo {} --seed {} --calibration-n {} --samples {}",
            self.run.display(),
            self.combo,
            self.seed,
            self.calibration_n,
            self.samples
        );
        if self.calibration_seed != 0 {
            s.push_str(&format!(" --calibration-seed {}", self.calibration_seed));
        }
        if self.sample_seed != 0 {
            s.push_str(&format!(" --sample-seed {}", self.sample_seed));
        }
        if self.fidelity_seeds != fidelity::DEFAULT_SEEDS {
            s.push_str(&format!(" --fidelity-seeds {}", self.fidelity_seeds));
        }
        if let Some(m) = self.max_test {
            s.push_str(&format!(" --max-test {m}"));
        }
        if let Some(d) = &self.dataset {
            s.push_str(&format!(" --dataset {}", d.display()));
        }
        if let Some(p) = self.cnn_percentile {
            s.push_str(&format!(" --cnn-percentile {p}"));
        }
        if let Some(h) = self.int16_headroom {
            s.push_str(&format!(" --int16-headroom {h}"));
        }
        if self.no_bias_correction {
            s.push_str(" --no-bias-correction");
        }
        if self.no_error_compensation {
            s.push_str(" --no-error-compensation");
        }
        if let Some(r) = self.context_rank {
            s.push_str(&format!(
                " --context-rank {r} --context-balance {}",
                self.context_balance
            ));
        }
        s.push_str(&format!(" --out {}", self.out.display()));
        s
    }
}

/// Runs `cardiotwin export-model`.
pub fn run(args: &ExportArgs) -> Result<()> {
    let opts = args.options()?;
    let mut card = export_model(&opts)?;
    card.command = args.command_line();
    card.write(&card_path(&opts.out))?;
    for (limit, what) in [
        (FLASH_BYTES, "the wearable's whole 1 MB flash"),
        (
            DEVICE_MODEL_BUDGET,
            "the 256 KB flash budget of the default device model",
        ),
    ] {
        if card.sizes.file_bytes > limit {
            eprintln!(
                "warning: {} is {} bytes, more than {what} ({limit} bytes)",
                opts.out.display(),
                card.sizes.file_bytes
            );
            break;
        }
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&card)?);
    } else {
        print!("{}", fidelity::table(&card.fidelity));
        if let Some(l) = &card.low_rank {
            println!(
                "context map at rank {}: {:.6} of the calibration variance of the context terms kept ({:.6} on {} held-out windows)",
                l.rank,
                l.retained,
                l.held_out_retained.unwrap_or(f64::NAN),
                l.held_out_cases
            );
            if let Some(f) = &l.float_fidelity {
                println!("the factorisation alone (no quantisation):");
                print!("{}", fidelity::table(f));
            }
        }
        println!(
            "model: {} ({} bytes, {} weight bytes), card: {}, {:.1} s",
            opts.out.display(),
            card.sizes.file_bytes,
            card.sizes.weight_bytes,
            card_path(&opts.out).display(),
            card.export_seconds
        );
    }
    Ok(())
}
