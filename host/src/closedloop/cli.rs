//! `cardiotwin simulate`: one closed-loop run, with its signals, traces and biomarkers
//! written as CSV/JSON and plotted.

use super::model::Theta;
use super::preset::Preset;
use super::run::{ClosedLoopRun, simulate};
use crate::dataset::simulator::{BIOMARKERS, CHANNELS, SIGNAL_RATE_HZ, SIGNAL_SAMPLES};
use anyhow::{Context, Result, anyhow, bail};
use plotters::prelude::*;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

/// Arguments of `cardiotwin simulate`.
#[derive(clap::Args, Debug)]
pub struct SimulateArgs {
    /// DESIGN.md's baseline parameters (hr 75, Olufsen's wall law, nominal LV Ees).
    #[arg(long, conflicts_with = "theta")]
    pub baseline: bool,
    /// Parameters hr,k1,k2,k3,lv_ees,r2_scale,c_scale (prior order and units).
    #[arg(long, value_delimiter = ',', num_args = 7)]
    pub theta: Option<Vec<f64>>,
    /// Preset: quick, fast or paper.
    #[arg(long, default_value = "quick")]
    pub preset: String,
    /// Output directory (signals.csv, biomarkers.json, simulation.png).
    #[arg(long)]
    pub out: PathBuf,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs the command.
pub fn run(args: &SimulateArgs) -> Result<()> {
    let theta = match (&args.theta, args.baseline) {
        (Some(v), _) => Theta::from_slice(v)?,
        (None, true) => Theta::baseline(),
        (None, false) => bail!("give --baseline or --theta hr,k1,k2,k3,lv_ees,r2_scale,c_scale"),
    };
    let preset = Preset::named(&args.preset)?;
    let tty = std::io::stderr().is_terminal();
    let r = simulate(&theta, &preset, |c, change| {
        if tty {
            eprint!("\rcycle {c:3}: APW change {change:8.4} mmHg   ");
        }
    })?;
    if tty {
        eprintln!();
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    write_csv(&args.out.join("signals.csv"), &r)?;
    let summary = serde_json::json!({
        "preset": preset.name,
        "theta": [theta.hr, theta.k1, theta.k2, theta.k3, theta.lv_ees, theta.r2_scale, theta.c_scale],
        "biomarkers": BIOMARKERS.iter().zip(r.biomarkers).map(|((k, u), v)| serde_json::json!({"name": k, "unit": u, "value": v})).collect::<Vec<_>>(),
        "cycles": r.cycles,
        "converged": r.converged,
        "last_change": {"apw_mmhg": r.last_change[0], "lv_volume_ml": r.last_change[1]},
        "steps": r.steps,
        "nodes": r.nodes,
        "wall_s": r.wall_s,
    });
    std::fs::write(
        args.out.join("biomarkers.json"),
        serde_json::to_string_pretty(&summary)? + "\n",
    )
    .with_context(|| {
        format!(
            "cannot write {}",
            args.out.join("biomarkers.json").display()
        )
    })?;
    plot(&args.out.join("simulation.png"), &r)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        println!(
            "{} preset: {} cycles ({}), {} nodes, {} steps, {:.1} s",
            preset.name,
            r.cycles,
            if r.converged {
                "periodic"
            } else {
                "NOT periodic"
            },
            r.nodes,
            r.steps,
            r.wall_s
        );
        for ((k, u), v) in BIOMARKERS.iter().zip(r.biomarkers) {
            println!("  {k:<7} {v:>10.3} {u}");
        }
    }
    Ok(())
}

const TRACES: [(&str, &str); 4] = [
    ("p_root", "mmHg"),
    ("q_av", "mL/s"),
    ("v_lv", "mL"),
    ("v_rv", "mL"),
];

fn write_csv(path: &Path, r: &ClosedLoopRun) -> Result<()> {
    let n = SIGNAL_SAMPLES;
    let mut s = String::from("t_s");
    for c in CHANNELS.iter().chain(TRACES.iter().map(|t| &t.0)) {
        s.push(',');
        s.push_str(c);
    }
    s.push('\n');
    for k in 0..n {
        s.push_str(&format!("{:.4}", k as f64 / f64::from(SIGNAL_RATE_HZ)));
        for c in 0..5 {
            s.push_str(&format!(",{}", r.signals[c * n + k]));
        }
        for c in 0..4 {
            s.push_str(&format!(",{}", r.traces[c * n + k]));
        }
        s.push('\n');
    }
    std::fs::write(path, s).with_context(|| format!("cannot write {}", path.display()))
}

fn plot(path: &Path, r: &ClosedLoopRun) -> Result<()> {
    crate::dataset::plot::register_font()?;
    let n = SIGNAL_SAMPLES;
    let root = BitMapBackend::new(path, (1400, 1600)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let series: Vec<(String, &[f32])> =
        CHANNELS
            .iter()
            .enumerate()
            .map(|(c, name)| (name.to_string(), &r.signals[c * n..(c + 1) * n]))
            .chain(TRACES.iter().enumerate().map(|(c, (name, unit))| {
                (format!("{name} [{unit}]"), &r.traces[c * n..(c + 1) * n])
            }))
            .collect();
    for (area, (name, v)) in root.split_evenly((series.len(), 1)).iter().zip(series) {
        let (lo, hi) = v
            .iter()
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &x| {
                (a.min(x), b.max(x))
            });
        let pad = ((hi - lo) * 0.05).max(1e-6);
        let mut chart = ChartBuilder::on(area)
            .margin(4)
            .x_label_area_size(16)
            .y_label_area_size(70)
            .caption(name, ("sans-serif", 14))
            .build_cartesian_2d(
                0f32..(n as f32 / SIGNAL_RATE_HZ as f32),
                (lo - pad)..(hi + pad),
            )
            .map_err(|e| anyhow!("{e}"))?;
        chart
            .configure_mesh()
            .label_style(("sans-serif", 10))
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
        chart
            .draw_series(LineSeries::new(
                v.iter()
                    .enumerate()
                    .map(|(i, &x)| (i as f32 / SIGNAL_RATE_HZ as f32, x)),
                &BLUE,
            ))
            .map_err(|e| anyhow!("{e}"))?;
    }
    root.present()
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}
