//! `cardiotwin infer`: its arguments, the signal files read into [`Recording`]s, and
//! the call into [`crate::infer`].

use crate::infer::{Recording, infer, table};
use crate::signal_io::{ColumnSel, SignalArg, read_signal};
use anyhow::{Context, Result, bail};
use cardiotwin_shared::SignalKind;
use std::path::PathBuf;

/// Arguments of `cardiotwin infer`.
#[derive(clap::Args, Debug, Clone)]
pub struct InferArgs {
    /// Exported model (`.ctm`, made by `cardiotwin export-model`).
    #[arg(long)]
    pub model: PathBuf,
    /// PPG recording, `FILE`, `FILE@HZ` or `FILE@HZ:COLUMN` (.csv, .txt, .f32 or .npy).
    #[arg(long)]
    pub ppg: Option<SignalArg>,
    /// Arterial pressure wave recording (mmHg), `FILE` or `FILE@HZ`.
    #[arg(long)]
    pub apw: Option<SignalArg>,
    /// Head–foot BCG recording, `FILE` or `FILE@HZ`.
    #[arg(long)]
    pub bcg: Option<SignalArg>,
    /// Rate in Hz of every file given without `@HZ`.
    #[arg(long)]
    pub rate: Option<u32>,
    /// CSV column of every file without `:COLUMN`: a 0-based index or a header name.
    #[arg(long, default_value = "0")]
    pub column: ColumnSel,
    /// Posterior draws.
    #[arg(long, default_value_t = 256)]
    pub samples: usize,
    /// Sampling seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Window offset in model-rate (125 Hz) samples (default: the latest window).
    #[arg(long)]
    pub offset: Option<u64>,
    /// Fail instead of warning when a signal the model does not use is given, and exit
    /// non-zero (after the report) when a signal-quality check fires.
    #[arg(long)]
    pub strict: bool,
    /// Print JSON instead of the table.
    #[arg(long)]
    pub json: bool,
}

fn recording(
    kind: SignalKind,
    arg: &SignalArg,
    rate: Option<u32>,
    column: &ColumnSel,
) -> Result<Recording> {
    let rate_hz = match (arg.rate_hz, rate) {
        (Some(r), _) => r,
        (None, Some(r)) => r,
        (None, None) => bail!(
            "--{} {}: no rate; write FILE@HZ or pass --rate",
            kind.name(),
            arg.path.display()
        ),
    };
    Ok(Recording {
        kind,
        samples: read_signal(&arg.path, arg.column_or(column))
            .with_context(|| format!("--{} {}", kind.name(), arg.path.display()))?,
        rate_hz,
        source: arg.path.display().to_string(),
    })
}

/// Runs `cardiotwin infer`.
pub fn run(args: &InferArgs) -> Result<()> {
    let bytes = std::fs::read(&args.model)
        .with_context(|| format!("cannot read model {}", args.model.display()))?;
    let model = cardiotwin_firmware::load(&bytes)
        .map_err(|e| anyhow::anyhow!("{} is not a usable model: {e}", args.model.display()))?;
    let mut recs = Vec::new();
    for (kind, arg) in [
        (SignalKind::Ppg, &args.ppg),
        (SignalKind::Apw, &args.apw),
        (SignalKind::Bcg, &args.bcg),
    ] {
        if let Some(a) = arg {
            recs.push(recording(kind, a, args.rate, &args.column)?);
        }
    }
    let name = args.model.display().to_string();
    let report = infer(
        &model,
        &name,
        &recs,
        args.samples,
        args.seed,
        args.offset,
        args.strict,
    )?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", table(&report));
    }
    if args.strict && report.verdict != "ok" {
        bail!(
            "--strict: the verdict is '{}' (see the quality and guard lines above)",
            report.verdict
        );
    }
    Ok(())
}
