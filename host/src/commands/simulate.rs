//! `cardiotwin simulate`: one closed-loop run, with its signals, traces and biomarkers
//! written as CSV/JSON and plotted.

use crate::closedloop::haemodynamics::haemodynamics;
use crate::closedloop::model::Theta;
use crate::closedloop::preset::Preset;
use crate::closedloop::run::{ClosedLoopRun, TRACES, simulate};
use crate::schema::{BIOMARKERS, CHANNELS, SIGNAL_RATE_HZ, SIGNAL_SAMPLES};
use anyhow::{Context, Result, anyhow, bail};
use plotters::prelude::*;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

/// Arguments of `cardiotwin simulate`.
#[derive(clap::Args, Debug)]
pub struct SimulateArgs {
    /// The baseline parameters of `docs/design.md` (hr 75, Olufsen's wall law, nominal LV Ees).
    #[arg(long, conflicts_with_all = ["theta", "prior_sample"])]
    pub baseline: bool,
    /// Parameters hr,k1,k2,k3,lv_ees,r2_scale,c_scale (prior order and units).
    #[arg(
        long,
        value_delimiter = ',',
        num_args = 7,
        allow_negative_numbers = true,
        conflicts_with = "prior_sample"
    )]
    pub theta: Option<Vec<f64>>,
    /// Parameter overrides on top of the baseline (or of --prior-sample), `k=v,…` with
    /// keys hr, k1, k2, k3, lv_ees, r2_scale, c_scale.
    #[arg(long, value_delimiter = ',')]
    pub params: Vec<String>,
    /// Draw the parameters from the prior: sample INDEX of seed SEED, `SEED` or `SEED:INDEX`.
    #[arg(long)]
    pub prior_sample: Option<String>,
    /// Also write simulation.png (APW, PPG, BCG, aortic pressure, LV pressure–volume loop).
    #[arg(long)]
    pub plot: bool,
    /// Preset: quick, fast or paper.
    #[arg(long, default_value = "quick")]
    pub preset: String,
    /// Override the preset's grid spacing, cm.
    #[arg(long)]
    pub dx: Option<f64>,
    /// Output directory (signals.csv, biomarkers.json, simulation.png).
    #[arg(long)]
    pub out: PathBuf,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs the command.
pub fn run(args: &SimulateArgs) -> Result<()> {
    let mut theta = match (&args.theta, &args.prior_sample) {
        (Some(v), _) => Theta::from_slice(v)?,
        (None, Some(spec)) => {
            let (seed, index) = match spec.split_once(':') {
                Some((s, i)) => (s.parse::<u64>(), i.parse::<u64>()),
                None => (spec.parse::<u64>(), Ok(0)),
            };
            let (Ok(seed), Ok(index)) = (seed, index) else {
                bail!("--prior-sample '{spec}' is not SEED or SEED:INDEX");
            };
            Theta::from_slice(&crate::schema::prior::Prior::paper().sample(seed, index))?
        }
        (None, None) => {
            if !args.baseline && args.params.is_empty() {
                bail!("give --baseline, --params k=v,…, --theta or --prior-sample");
            }
            Theta::baseline()
        }
    };
    for kv in &args.params {
        let (k, v) = kv
            .split_once('=')
            .with_context(|| format!("--params entry '{kv}' is not key=value"))?;
        let v: f64 = v
            .trim()
            .parse()
            .with_context(|| format!("--params {k}: '{v}' is not a number"))?;
        let names = crate::schema::THETA_NAMES;
        let Some(i) = names.iter().position(|n| *n == k.trim()) else {
            bail!(
                "--params: unknown key '{}' (use {})",
                k.trim(),
                names.join(", ")
            );
        };
        let mut vals = theta.to_array();
        vals[i] = v;
        theta = Theta::from_slice(&vals)?;
    }
    let prior = crate::schema::prior::Prior::paper();
    let vals = theta.to_array();
    if !vals.iter().all(|v| v.is_finite()) {
        bail!("parameters must be finite: {vals:?}");
    }
    theta.check_physical(&crate::anatomy::ArterialTree::bundled()?)?;
    if !prior.contains(&vals) {
        let outside: Vec<String> = prior
            .dims
            .iter()
            .zip(vals)
            .filter(|(d, v)| !(d.low..=d.high).contains(v))
            .map(|(d, v)| format!("{} = {v} (prior {}–{})", d.name, d.low, d.high))
            .collect();
        eprintln!(
            "note: parameters outside the prior box (the model still runs): {}",
            outside.join(", ")
        );
    }
    let mut preset = Preset::named(&args.preset)?;
    if let Some(dx) = args.dx {
        if !(dx > 0.0 && dx.is_finite()) {
            bail!("--dx must be a positive length in cm, got {dx}");
        }
        preset.dx = dx;
    }
    // The output directory must be usable before minutes of simulation are spent.
    std::fs::create_dir_all(&args.out).with_context(|| {
        format!(
            "cannot create {} (checked before simulating)",
            args.out.display()
        )
    })?;
    let probe = args.out.join(format!(".tmp-probe-{}", std::process::id()));
    std::fs::write(&probe, b"")
        .with_context(|| format!("cannot write into {}", args.out.display()))?;
    let _ = std::fs::remove_file(&probe);
    let tty = std::io::stderr().is_terminal();
    let r = simulate(&theta, &preset, |c, change| {
        if tty {
            eprint!("\rcycle {c:3}: APW change {change:8.4} mmHg   ");
        }
    })?;
    if tty {
        eprintln!();
    }
    // Every file is written under a temporary name and renamed into place, the
    // biomarkers last; a stale plot of an earlier run is removed.
    let tmp_csv = args.out.join(".tmp-signals.csv");
    write_csv(&tmp_csv, &r)?;
    let haemo = haemodynamics(&r, theta.hr);
    let summary = serde_json::json!({
        "preset": preset.name,
        "theta": theta.to_array(),
        "biomarkers": BIOMARKERS.iter().zip(r.biomarkers).map(|((k, u), v)| serde_json::json!({"name": k, "unit": u, "value": v})).collect::<Vec<_>>(),
        "cycles": r.cycles,
        "coarse_cycles": r.coarse_cycles,
        "converged": r.converged,
        "last_change": {"apw_mmhg": r.last_change[0], "lv_volume_ml": r.last_change[1], "ppg_of_range": r.last_change[2], "slow_volume_ml": r.slow_change_ml},
        "steps": r.steps,
        "nodes": r.nodes,
        "wall_s": r.wall_s,
        "haemodynamics": haemo,
    });
    let png = args.out.join("simulation.png");
    if args.plot {
        let tmp_png = args.out.join(".tmp-simulation.png");
        plot(&tmp_png, &r)?;
        std::fs::rename(&tmp_png, &png)
            .with_context(|| format!("cannot write {}", png.display()))?;
    } else if png.exists() {
        std::fs::remove_file(&png)
            .with_context(|| format!("cannot remove the earlier run's {}", png.display()))?;
    }
    let csv = args.out.join("signals.csv");
    std::fs::rename(&tmp_csv, &csv).with_context(|| format!("cannot write {}", csv.display()))?;
    crate::util::atomic_write_path(
        &args.out.join("biomarkers.json"),
        (serde_json::to_string_pretty(&summary)? + "\n").as_bytes(),
    )?;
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
        let opt = |v: Option<f64>, p: usize| v.map_or("-".to_string(), |x| format!("{x:.p$}"));
        println!(
            "aortic {:.0}/{:.0} mmHg, radial {:.0}/{:.0} mmHg (amplification {}), peak aortic flow {:.0} mL/s",
            haemo.aortic_systolic_mmhg,
            haemo.aortic_diastolic_mmhg,
            haemo.radial_systolic_mmhg,
            haemo.radial_diastolic_mmhg,
            opt(haemo.pulse_amplification, 2),
            haemo.peak_aortic_flow_ml_s
        );
        println!(
            "pre-ejection {} ms, ejection {} ms (Weissler {:.0} ms at this rate), stroke volume {} mL",
            opt(haemo.pre_ejection_ms, 0),
            opt(haemo.ejection_time_ms, 0),
            haemo.weissler_ejection_time_ms,
            opt(haemo.stroke_volume_ml, 1)
        );
        println!(
            "peak flow / stroke volume {} 1/s, aortic PWV {} m/s ({} × the wall law's c0), arterial compliance {:.2} (tree) + {:.2} (terminals) mL/mmHg",
            opt(haemo.peak_flow_per_stroke_volume, 2),
            opt(haemo.aortic_pwv_m_s, 2),
            opt(haemo.aortic_pwv_over_c0, 2),
            haemo.tree_compliance_ml_mmhg,
            haemo.terminal_compliance_ml_mmhg
        );
    }
    Ok(())
}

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
        for c in 0..TRACES.len() {
            s.push_str(&format!(",{}", r.traces[c * n + k]));
        }
        s.push('\n');
    }
    std::fs::write(path, s).with_context(|| format!("cannot write {}", path.display()))
}

fn plot(path: &Path, r: &ClosedLoopRun) -> Result<()> {
    crate::util::register_font()?;
    let n = SIGNAL_SAMPLES;
    let e = |e: &dyn std::fmt::Display| anyhow!("plot {}: {e}", path.display());
    let root = BitMapBackend::new(path, (1600, 1200)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let (left, right) = root.split_horizontally(1100);
    let units = ["mmHg", "mL", "cm/s", "cm/s", "cm/s"];
    let mut series: Vec<(String, &[f32])> = CHANNELS
        .iter()
        .zip(units)
        .enumerate()
        .map(|(c, (name, unit))| (format!("{name} [{unit}]"), &r.signals[c * n..(c + 1) * n]))
        .collect();
    series.push(("aortic root pressure [mmHg]".into(), &r.traces[..n]));
    // Beside the pressure, the ejection itself: what the systolic time intervals and
    // the peak flow in biomarkers.json are read from.
    series.push(("aortic-valve flow [mL/s]".into(), &r.traces[n..2 * n]));
    for (area, (name, v)) in left.split_evenly((series.len(), 1)).iter().zip(series) {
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
            .map_err(|x| e(&x))?;
        chart
            .configure_mesh()
            .label_style(("sans-serif", 10))
            .draw()
            .map_err(|x| e(&x))?;
        chart
            .draw_series(LineSeries::new(
                v.iter()
                    .enumerate()
                    .map(|(i, &x)| (i as f32 / SIGNAL_RATE_HZ as f32, x)),
                &BLUE,
            ))
            .map_err(|x| e(&x))?;
    }
    // LV pressure–volume loop (traces 2 = V_LV, 4 = P_LV).
    let (v, p) = (&r.traces[2 * n..3 * n], &r.traces[4 * n..5 * n]);
    let range = |s: &[f32]| {
        s.iter()
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &x| {
                (a.min(x), b.max(x))
            })
    };
    let ((v0, v1), (p0, p1)) = (range(v), range(p));
    let mut chart = ChartBuilder::on(&right.margin(20, 20, 10, 10))
        .x_label_area_size(30)
        .y_label_area_size(50)
        .caption("LV pressure-volume loop", ("sans-serif", 16))
        .build_cartesian_2d((v0 - 5.0)..(v1 + 5.0), (p0 - 5.0).min(0.0)..(p1 + 10.0))
        .map_err(|x| e(&x))?;
    chart
        .configure_mesh()
        .x_desc("LV volume [mL]")
        .y_desc("LV pressure [mmHg]")
        .label_style(("sans-serif", 11))
        .draw()
        .map_err(|x| e(&x))?;
    chart
        .draw_series(LineSeries::new(
            v.iter().zip(p).map(|(&a, &b)| (a, b)),
            &RED,
        ))
        .map_err(|x| e(&x))?;
    root.present()
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}
