//! `cardiotwin preprocess`: the shared preprocessing on a raw signal file (or the
//! bundled demo record), with a report and, optionally, the window as CSV.

use crate::signal_io::{ColumnSel, SignalArg, read_signal};
use anyhow::{Context, Result, bail};
use cardiotwin_firmware::demo;
use cardiotwin_shared::digest::{digest_f32, digest_i8};
use cardiotwin_shared::pipeline::Preprocessor;
use cardiotwin_shared::{MODEL_RATE_HZ, Quantizer, SignalConfig, SignalKind, WINDOW_LEN};
use serde::Serialize;
use std::path::PathBuf;

/// Arguments of `cardiotwin preprocess`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Signal kind of the input: apw, ppg or bcg (sets the band and baseline).
    #[arg(long, value_parser = parse_kind, required_unless_present = "demo")]
    pub signal: Option<SignalKind>,
    /// Raw signal file, `FILE`, `FILE@HZ` or `FILE@HZ:COLUMN` (.csv, .txt, .f32 or .npy).
    #[arg(long, required_unless_present = "demo")]
    pub input: Option<SignalArg>,
    /// Raw rate in Hz, if not given as `FILE@HZ`.
    #[arg(long)]
    pub rate: Option<u32>,
    /// CSV column to read: a 0-based index or a header name (`FILE@HZ:COLUMN` overrides).
    #[arg(long, default_value = "0")]
    pub column: ColumnSel,
    /// Window offset in model-rate (125 Hz) samples.
    #[arg(long, default_value_t = 0)]
    pub offset: u64,
    /// int8 quantiser scale (signal units per step); omit to skip quantisation.
    #[arg(long)]
    pub quant_scale: Option<f32>,
    /// int8 quantiser zero point.
    #[arg(long, default_value_t = 0, allow_hyphen_values = true)]
    pub quant_zero: i32,
    /// Write the window(s) as CSV here.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Run all three signals of the bundled demo record (10.24 s at 250 Hz, the
    /// record `cargo qemu-demo` runs on the emulated wearable, with its scaling and
    /// quantisation) instead of a file; the digests match the board's.
    #[arg(long, conflicts_with_all = ["input", "signal"])]
    pub demo: bool,
}

fn parse_kind(s: &str) -> Result<SignalKind, String> {
    SignalKind::from_name(s).ok_or_else(|| format!("unknown signal '{s}' (use apw, ppg or bcg)"))
}

/// One channel's report.
#[derive(Debug, Serialize)]
pub struct ChannelReport {
    /// Signal kind.
    pub signal: &'static str,
    /// Raw rate, Hz.
    pub rate_hz: u32,
    /// Raw samples read.
    pub raw_samples: usize,
    /// Resampling ratio L/M.
    pub ratio: [u32; 2],
    /// FIR taps per output.
    pub taps: usize,
    /// Window offset (model-rate samples).
    pub offset: u64,
    /// Largest offset this record allows.
    pub max_offset: u64,
    /// Raw samples inside the window.
    pub raw_span: [u64; 2],
    /// Raw peak-to-peak inside the window.
    pub raw_peak_to_peak: f32,
    /// Window mean, min, max, standard deviation.
    pub window_stats: [f32; 4],
    /// FNV-1a 64 digest of the window's f32 bits (hex).
    pub digest_f32: String,
    /// Quantisation result, if asked for.
    pub quantized: Option<QuantSummary>,
    /// Wall time of the preprocessing, microseconds.
    pub micros: u128,
    #[serde(skip)]
    window: Vec<f32>,
    #[serde(skip)]
    window_q: Vec<i8>,
}

/// Quantisation summary.
#[derive(Debug, Serialize)]
pub struct QuantSummary {
    /// Scale.
    pub scale: f32,
    /// Zero point.
    pub zero_point: i32,
    /// Values clamped to the int8 range.
    pub saturated: u32,
    /// FNV-1a 64 digest of the int8 window (hex).
    pub digest_i8: String,
}

fn process(
    kind: SignalKind,
    raw: &[f32],
    rate_hz: u32,
    offset: u64,
    cfg: &SignalConfig,
    quant: Option<Quantizer>,
) -> Result<ChannelReport> {
    let start = std::time::Instant::now();
    let pre =
        Preprocessor::new(rate_hz, cfg).with_context(|| format!("{} channel", kind.name()))?;
    let mut w = vec![0.0f32; WINDOW_LEN];
    let rep = pre.window(raw, offset, &mut w).with_context(|| {
        format!(
            "{} channel ({} samples at {rate_hz} Hz)",
            kind.name(),
            raw.len()
        )
    })?;
    let mut q = vec![0i8; WINDOW_LEN];
    let quantized = quant.map(|qz| {
        let r = qz.quantize(&w, &mut q);
        QuantSummary {
            scale: qz.scale(),
            zero_point: qz.zero_point(),
            saturated: r.saturated,
            digest_i8: format!("{:016x}", digest_i8(&q)),
        }
    });
    let micros = start.elapsed().as_micros();
    let n = w.len() as f32;
    let mean = w.iter().sum::<f32>() / n;
    let var = w.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / n;
    let (lo, hi) = w
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    let (up, down) = pre.resampler().ratio();
    Ok(ChannelReport {
        signal: kind.name(),
        rate_hz,
        raw_samples: raw.len(),
        ratio: [up, down],
        taps: pre.resampler().taps(),
        offset,
        max_offset: pre.max_offset(raw.len() as u64, WINDOW_LEN).unwrap_or(0),
        raw_span: [rep.raw_start, rep.raw_start + rep.raw_len],
        raw_peak_to_peak: rep.raw_peak_to_peak,
        window_stats: [mean, lo, hi, var.sqrt()],
        digest_f32: format!("{:016x}", digest_f32(&w)),
        quantized,
        micros,
        window: w,
        window_q: if quant.is_some() { q } else { Vec::new() },
    })
}

/// Runs the command.
pub fn run(args: &Args) -> Result<()> {
    let quant = args
        .quant_scale
        .map(|s| Quantizer::new(s, args.quant_zero))
        .transpose()
        .context("--quant-scale/--quant-zero")?;
    if let Some(path) = &args.out {
        check_out(path)?;
    }
    let mut reports = Vec::new();
    if args.demo {
        for kind in SignalKind::ALL {
            let raw: Vec<f32> = (0..demo::SAMPLES).map(|i| demo::sample(kind, i)).collect();
            let (cfg, demo_quant) = demo::config(kind)?;
            let q = quant.or(Some(demo_quant));
            reports.push(process(kind, &raw, demo::RATE_HZ, args.offset, &cfg, q)?);
        }
    } else {
        let (Some(kind), Some(input)) = (args.signal, args.input.as_ref()) else {
            bail!("--signal and --input are required (or use --demo)");
        };
        let rate = match (input.rate_hz, args.rate) {
            (Some(a), Some(b)) if a != b => {
                bail!("rate given twice: {a} Hz in --input, {b} Hz in --rate")
            }
            (Some(r), _) | (None, Some(r)) => r,
            (None, None) => bail!(
                "no rate for {}: write FILE@HZ or pass --rate",
                input.path.display()
            ),
        };
        let raw = read_signal(&input.path, input.column_or(&args.column))?;
        let cfg = SignalConfig::default_for(kind);
        reports.push(process(kind, &raw, rate, args.offset, &cfg, quant)?);
    }
    if let Some(path) = &args.out {
        write_windows(path, &reports)?;
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&reports)?);
    } else {
        print_table(&reports);
    }
    Ok(())
}

fn write_windows(path: &std::path::Path, reports: &[ChannelReport]) -> Result<()> {
    let mut text = String::from("index,t_s");
    for r in reports {
        text.push_str(&format!(",{}", r.signal));
        if !r.window_q.is_empty() {
            text.push_str(&format!(",{}_q", r.signal));
        }
    }
    text.push('\n');
    for i in 0..WINDOW_LEN {
        text.push_str(&format!("{i},{:.3}", i as f64 / f64::from(MODEL_RATE_HZ)));
        for r in reports {
            text.push_str(&format!(",{:e}", r.window[i]));
            if let Some(q) = r.window_q.get(i) {
                text.push_str(&format!(",{q}"));
            }
        }
        text.push('\n');
    }
    crate::util::atomic_write_path(path, text.as_bytes())
}

/// `--out` must name a file that can be (re)written: checked before any work.
fn check_out(path: &std::path::Path) -> Result<()> {
    if path.is_dir() {
        bail!(
            "--out {} is a directory; name the CSV file to write",
            path.display()
        );
    }
    Ok(())
}

fn print_table(reports: &[ChannelReport]) {
    println!(
        "{:<4} {:>6} {:>7} {:>9} {:>5} {:>7} {:>11} {:>11} {:>11} {:>16} {:>6}",
        "sig", "rate", "raw", "L/M", "taps", "offset", "mean", "min", "max", "digest", "us"
    );
    for r in reports {
        println!(
            "{:<4} {:>6} {:>7} {:>9} {:>5} {:>7} {:>11.4} {:>11.4} {:>11.4} {:>16} {:>6}",
            r.signal,
            r.rate_hz,
            r.raw_samples,
            format!("{}/{}", r.ratio[0], r.ratio[1]),
            r.taps,
            r.offset,
            r.window_stats[0],
            r.window_stats[1],
            r.window_stats[2],
            r.digest_f32,
            r.micros
        );
        if let Some(q) = &r.quantized {
            println!(
                "     int8: scale {} zero {} saturated {} digest {}",
                q.scale, q.zero_point, q.saturated, q.digest_i8
            );
        }
    }
}
