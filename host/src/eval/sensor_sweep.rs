//! `cardiotwin sensor-sweep` (issue #22, item 2): how the posterior holds up when the
//! sensor is not the simulator. One perturbation at a time is set to a fixed level
//! (everything else as simulated) and every model of every run given is evaluated on
//! the same held-out records: R², MACE and the 90 % interval width per biomarker
//! against in-band SNR, gain error, time offset between sensors and BCG axis tilt.
//! Give a run trained without the measurement model and one trained with it to see
//! what the measurement model buys.
//!
//! ```text
//! OUT/
//!   sensor_sweep.json  every cell: run, combo, axis, level, per-biomarker metrics
//!   sensor_sweep.md    one table per axis: mean R² (mode) and mean MACE per level
//!   sensor_sweep.png   mean R² against the level, one panel per axis
//! ```
//!
//! The perturbations are the measurement model's own ([`crate::npe::measurement`]):
//! - `snr`: white + 1/f noise (half the power each) on every signal, in-band SNR in dB;
//! - `gain`: every signal multiplied by the factor (the APW's level too: a
//!   calibration error);
//! - `offset`: the first and last signal of a combination shifted by ∓ the level
//!   (ms) against the middle one (two signals: ∓ half of it); single signals skip it;
//! - `tilt`: the BCG sensor's axis tilted from head–foot by the level (degrees) in a
//!   direction drawn per record; combinations without a BCG skip it.

use super::evaluate::{EvalOptions, sample_chunked};
use super::metrics;
use super::metrics::compute_metrics;
use crate::npe::data::{EvalSplit, Split, load_records_with};
use crate::npe::measurement::SensorDraw;
use crate::npe::run::{model_dir, read_run_info, run_dataset};
use crate::npe::{Combo, Posterior};
use crate::util::rng::Rng;
use anyhow::{Context, Result, bail};
use cardiotwin_shared::{MODEL_RATE_HZ, SignalKind};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// One perturbation of the sweep.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Axis {
    /// In-band SNR, dB.
    Snr,
    /// Gain factor.
    Gain,
    /// Time offset between sensors, ms.
    Offset,
    /// BCG axis tilt, degrees.
    Tilt,
}

impl Axis {
    /// All four, in report order.
    pub const ALL: [Axis; 4] = [Axis::Snr, Axis::Gain, Axis::Offset, Axis::Tilt];

    /// Name in files.
    pub fn name(self) -> &'static str {
        match self {
            Axis::Snr => "snr",
            Axis::Gain => "gain",
            Axis::Offset => "offset",
            Axis::Tilt => "tilt",
        }
    }

    /// Axis label with unit.
    pub fn label(self) -> &'static str {
        match self {
            Axis::Snr => "in-band SNR (dB)",
            Axis::Gain => "gain factor",
            Axis::Offset => "time offset (ms)",
            Axis::Tilt => "BCG axis tilt (deg)",
        }
    }

    /// The levels swept, from the simulated signal outwards (`f64::INFINITY`: no noise).
    pub fn levels(self) -> &'static [f64] {
        match self {
            Axis::Snr => &[f64::INFINITY, 40.0, 30.0, 20.0, 10.0, 0.0],
            Axis::Gain => &[1.0, 1.15, 0.87, 2.0, 0.5, 10.0, 0.1],
            Axis::Offset => &[0.0, 10.0, 25.0, 50.0, 100.0],
            Axis::Tilt => &[0.0, 10.0, 20.0, 30.0, 45.0, 60.0],
        }
    }

    /// Whether the axis means anything for `combo`.
    pub fn applies(self, combo: &Combo) -> bool {
        match self {
            Axis::Offset => combo.signals().len() > 1,
            Axis::Tilt => combo.signals().contains(&SignalKind::Bcg),
            Axis::Snr | Axis::Gain => true,
        }
    }

    /// The sensors of record `record` for the signals `kinds` at `level`.
    pub fn sensors(
        self,
        level: f64,
        kinds: &[SignalKind],
        seed: u64,
        record: u64,
    ) -> Vec<SensorDraw> {
        let n = kinds.len();
        kinds
            .iter()
            .enumerate()
            .map(|(j, &k)| {
                let mut d = SensorDraw::identity();
                let mut rng = Rng::derived(&[seed, record, u64::from(k.code()), SWEEP_STREAM]);
                match self {
                    Axis::Snr => {
                        d.snr_db = level;
                        d.pink_fraction = 0.5;
                        d.noise_seed = rng.next_u64();
                    }
                    Axis::Gain => {
                        d.gain = level;
                    }
                    Axis::Offset => {
                        // −1, 0, +1 (three signals) or −½, +½ (two), times the level.
                        let rel = if n > 1 {
                            (j as f64 - (n as f64 - 1.0) / 2.0) * 2.0 / (n as f64 - 1.0)
                        } else {
                            0.0
                        };
                        let half = if n == 2 { 0.5 } else { 1.0 };
                        d.shift = rel * half * level * 1e-3 * f64::from(MODEL_RATE_HZ);
                    }
                    Axis::Tilt => {
                        if k == SignalKind::Bcg {
                            let phi = rng.uniform_range(0.0, std::f64::consts::TAU);
                            let a = level.to_radians();
                            d.axis = [a.cos(), a.sin() * phi.cos(), a.sin() * phi.sin()];
                        }
                    }
                }
                d
            })
            .collect()
    }
}

/// Stream label of the sweep's per-record draws.
const SWEEP_STREAM: u64 = 0x5BEE;

/// What to sweep.
#[derive(Debug, Clone)]
pub struct SweepOptions {
    /// `(label, run directory)`, e.g. `("clean", …)`, `("sensor", …)`.
    pub runs: Vec<(String, PathBuf)>,
    /// Only these combinations (default: every one a run holds).
    pub combos: Option<Vec<Combo>>,
    /// Held-out records.
    pub split: EvalSplit,
    /// Evaluate only the first N records.
    pub max_cases: Option<usize>,
    /// Posterior draws per record.
    pub samples: usize,
    /// Sampling and sensor seed.
    pub seed: u64,
    /// Axes to sweep.
    pub axes: Vec<Axis>,
    /// Output directory.
    pub out: PathBuf,
    /// Progress bar.
    pub progress: bool,
}

/// One (run, combination, axis, level).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct SweepCell {
    /// Run label.
    pub run: String,
    /// Combination.
    pub combo: String,
    /// Axis.
    pub axis: Axis,
    /// Level (`null` in JSON for an infinite SNR).
    #[serde(with = "super::nan")]
    pub level: f64,
    /// Biomarker keys.
    pub biomarkers: Vec<String>,
    /// R² of the posterior mode per biomarker.
    #[serde(with = "super::nan::vec")]
    pub r2_mode: Vec<f64>,
    /// R² of the posterior median per biomarker.
    #[serde(with = "super::nan::vec")]
    pub r2_median: Vec<f64>,
    /// MACE per biomarker.
    #[serde(with = "super::nan::vec")]
    pub mace: Vec<f64>,
    /// Mean 90 % interval width over the prior's standard deviation, per biomarker.
    #[serde(with = "super::nan::vec")]
    pub width90_rel: Vec<f64>,
}

impl SweepCell {
    /// Mean over the biomarkers that vary (finite values).
    pub fn mean(v: &[f64]) -> f64 {
        let f: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
        if f.is_empty() {
            f64::NAN
        } else {
            f.iter().sum::<f64>() / f.len() as f64
        }
    }
}

/// The whole sweep.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SensorSweep {
    /// Split evaluated.
    pub split: EvalSplit,
    /// Records per cell.
    pub n_cases: usize,
    /// Draws per record.
    pub samples: usize,
    /// Seed.
    pub seed: u64,
    /// Every cell.
    pub cells: Vec<SweepCell>,
}

/// Runs the sweep and writes `sensor_sweep.{json,md,png}` into `opts.out`.
pub fn sensor_sweep(opts: &SweepOptions) -> Result<SensorSweep> {
    if opts.runs.is_empty() {
        bail!("sensor-sweep needs at least one --run LABEL=DIR");
    }
    if opts.axes.is_empty() {
        bail!("sensor-sweep needs at least one axis");
    }
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("cannot create {}", opts.out.display()))?;
    let mut cells = Vec::new();
    let mut n_cases = None;
    for (label, run) in &opts.runs {
        let info = read_run_info(run)?;
        let dataset = run_dataset(run, &info, None)?;
        let split = Split::read(&run.join("split.json"))?;
        let mut wanted = split.held_out(opts.split).to_vec();
        if let Some(k) = opts.max_cases {
            wanted.truncate(k);
        }
        let combos: Vec<Combo> = info
            .combos
            .iter()
            .filter(|c| opts.combos.as_ref().is_none_or(|w| w.contains(c)))
            .cloned()
            .collect();
        if combos.is_empty() {
            bail!(
                "{}: none of the asked combinations was trained",
                run.display()
            );
        }
        let kinds: Vec<SignalKind> = SignalKind::ALL
            .into_iter()
            .filter(|k| combos.iter().any(|c| c.signals().contains(k)))
            .collect();
        let records = load_records_with(&dataset, &wanted, &kinds, true)?;
        if records.is_empty() {
            bail!("{}: no usable {} records", run.display(), opts.split.name());
        }
        match n_cases {
            Some(n) if n != records.len() => bail!(
                "{}: {} usable records, the first run had {n}: sweep runs of one split",
                run.display(),
                records.len()
            ),
            _ => n_cases = Some(records.len()),
        }
        let n = records.len();
        let d = records.n_biomarkers;
        let truth = &records.biomarkers;
        let prior_sd: Vec<f64> = (0..d)
            .map(|j| metrics::mean_sd(&(0..n).map(|i| truth[i * d + j]).collect::<Vec<_>>()).1)
            .collect();
        let prior_var: Vec<f64> = prior_sd.iter().map(|s| s * s).collect();
        let eval_opts = EvalOptions {
            samples: opts.samples,
            seed: opts.seed,
            progress: false,
            ..EvalOptions::default()
        };
        let rows: Vec<usize> = (0..n).collect();
        let total: usize = combos
            .iter()
            .map(|c| {
                opts.axes
                    .iter()
                    .filter(|a| a.applies(c))
                    .map(|a| a.levels().len())
                    .sum::<usize>()
            })
            .sum();
        let bar = if opts.progress {
            indicatif::ProgressBar::new((total * n) as u64)
        } else {
            indicatif::ProgressBar::hidden()
        };
        for combo in &combos {
            let dir = model_dir(run, combo, 0);
            let post = Posterior::load(&dir)
                .with_context(|| format!("{label}: loading {}", dir.display()))?;
            let offset = post.meta().eval_offset.min(records.max_offset);
            let ks = combo.signals().to_vec();
            for &axis in opts.axes.iter().filter(|a| a.applies(combo)) {
                for &level in axis.levels() {
                    bar.set_prefix(format!("{label} {combo} {} {level}", axis.name()));
                    let obs = post.observations_as(&records, &rows, offset, |r| {
                        Some(axis.sensors(level, &ks, opts.seed, records.index[r]))
                    })?;
                    let s = sample_chunked(&post, &obs, opts.samples, opts.seed, &bar)?;
                    let m = compute_metrics(
                        &s,
                        truth,
                        &prior_var,
                        post.biomarker_names(),
                        post.biomarker_units(),
                        &eval_opts.metric_options(),
                    );
                    cells.push(cell(label, combo, axis, level, &m, &prior_sd));
                }
            }
        }
        bar.finish_and_clear();
    }
    let sweep = SensorSweep {
        split: opts.split,
        n_cases: n_cases.unwrap_or(0),
        samples: opts.samples,
        seed: opts.seed,
        cells,
    };
    crate::util::write_json(&opts.out.join("sensor_sweep.json"), &sweep)?;
    crate::util::atomic_write(&opts.out, "sensor_sweep.md", markdown(&sweep).as_bytes())?;
    figure(&sweep, &opts.out.join("sensor_sweep.png"))?;
    Ok(sweep)
}

/// One cell from the evaluation's own metrics (the same R², MACE and widths as
/// `cardiotwin evaluate`).
fn cell(
    label: &str,
    combo: &Combo,
    axis: Axis,
    level: f64,
    m: &super::metrics::Metrics,
    prior_sd: &[f64],
) -> SweepCell {
    let varies = |j: usize| prior_sd.get(j).is_some_and(|s| *s > 0.0);
    let pick = |v: &[f64]| -> Vec<f64> {
        v.iter()
            .enumerate()
            .map(|(j, x)| if varies(j) { *x } else { f64::NAN })
            .collect()
    };
    SweepCell {
        run: label.to_string(),
        combo: combo.name(),
        axis,
        level,
        biomarkers: m.biomarkers.clone(),
        r2_mode: pick(&m.r2),
        r2_median: pick(&m.r2_median),
        mace: pick(&m.mace),
        width90_rel: m
            .width90_mean
            .iter()
            .enumerate()
            .map(|(j, w)| if varies(j) { w / prior_sd[j] } else { f64::NAN })
            .collect(),
    }
}

fn level_text(axis: Axis, level: f64) -> String {
    match axis {
        Axis::Snr if level.is_infinite() => "clean".into(),
        Axis::Gain => format!("×{level}"),
        _ => format!("{level}"),
    }
}

/// One table per axis: rows (run, combination), columns the levels, cells mean R² of
/// the mode / of the median / mean MACE over the biomarkers that vary.
pub fn markdown(s: &SensorSweep) -> String {
    let mut out = format!(
        "# Sensor sweep\n\n{} {} records, {} draws each, seed {}. Cells: mean R² of the posterior mode / of the median / mean MACE, over the biomarkers that vary. Gain levels run outwards from ×1.\n",
        s.n_cases,
        s.split.name(),
        s.samples,
        s.seed
    );
    for axis in Axis::ALL {
        let cells: Vec<&SweepCell> = s.cells.iter().filter(|c| c.axis == axis).collect();
        if cells.is_empty() {
            continue;
        }
        out.push_str(&format!("\n## {}\n\n| run | combination |", axis.label()));
        for &l in axis.levels() {
            out.push_str(&format!(" {} |", level_text(axis, l)));
        }
        out.push_str("\n|---|---|");
        out.push_str(&"---|".repeat(axis.levels().len()));
        out.push('\n');
        let mut keys: Vec<(String, String)> = Vec::new();
        for c in &cells {
            let k = (c.run.clone(), c.combo.clone());
            if !keys.contains(&k) {
                keys.push(k);
            }
        }
        for (run, combo) in keys {
            out.push_str(&format!("| {run} | {combo} |"));
            for &l in axis.levels() {
                match cells
                    .iter()
                    .find(|c| c.run == run && c.combo == combo && same_level(c.level, l))
                {
                    Some(c) => out.push_str(&format!(
                        " {:.2} / {:.2} / {:.3} |",
                        SweepCell::mean(&c.r2_mode),
                        SweepCell::mean(&c.r2_median),
                        SweepCell::mean(&c.mace)
                    )),
                    None => out.push_str(" – |"),
                }
            }
            out.push('\n');
        }
    }
    out
}

fn same_level(a: f64, b: f64) -> bool {
    a == b || (a.is_infinite() && b.is_infinite())
}

/// Mean R² of the mode against the level, one panel per axis, one line per
/// (run, combination).
fn figure(s: &SensorSweep, path: &Path) -> Result<()> {
    use plotters::prelude::*;
    crate::util::register_font()?;
    let axes: Vec<Axis> = Axis::ALL
        .into_iter()
        .filter(|a| s.cells.iter().any(|c| c.axis == *a))
        .collect();
    let root = BitMapBackend::new(path, (460 * axes.len().max(1) as u32, 460)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut keys: Vec<(String, String)> = Vec::new();
    for c in &s.cells {
        let k = (c.run.clone(), c.combo.clone());
        if !keys.contains(&k) {
            keys.push(k);
        }
    }
    for (area, &axis) in root.split_evenly((1, axes.len().max(1))).iter().zip(&axes) {
        let levels = axis.levels();
        // Plot positions: the levels in their listed order (clean first).
        let mut chart = ChartBuilder::on(area)
            .caption(axis.label(), ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(45)
            .build_cartesian_2d(-0.3f64..(levels.len() as f64 - 0.7), -0.5f64..1.0)?;
        chart
            .configure_mesh()
            .x_labels(levels.len())
            .x_label_formatter(&|x| {
                let i = x.round();
                if (x - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < levels.len() {
                    level_text(axis, levels[i as usize])
                } else {
                    String::new()
                }
            })
            .y_desc("mean R² (mode)")
            .draw()?;
        for (i, (run, combo)) in keys.iter().enumerate() {
            let color = Palette99::pick(i).to_rgba();
            let pts: Vec<(f64, f64)> = levels
                .iter()
                .enumerate()
                .filter_map(|(x, &l)| {
                    let c = s.cells.iter().find(|c| {
                        c.axis == axis
                            && &c.run == run
                            && &c.combo == combo
                            && same_level(c.level, l)
                    })?;
                    Some((x as f64, SweepCell::mean(&c.r2_mode).max(-0.5)))
                })
                .collect();
            if pts.is_empty() {
                continue;
            }
            let style = if run == &keys[0].0 {
                color.stroke_width(2)
            } else {
                color.stroke_width(3)
            };
            chart
                .draw_series(LineSeries::new(pts.clone(), style))?
                .label(format!("{run} {combo}"))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], style));
            chart.draw_series(pts.into_iter().map(|p| Circle::new(p, 3, color.filled())))?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerLeft)
            .label_font(("sans-serif", 11))
            .background_style(WHITE.mix(0.8))
            .draw()?;
    }
    root.present()
        .with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn combo(s: &str) -> Combo {
        Combo::parse(s).unwrap_or_else(|e| panic!("{e}"))
    }

    #[test]
    fn offsets_spread_the_sensors_by_the_level_and_tilts_touch_only_the_bcg() {
        let kinds = combo("ppg+apw+bcg").signals().to_vec();
        let d = Axis::Offset.sensors(50.0, &kinds, 1, 7);
        let ms: Vec<f64> = d.iter().map(|s| s.shift / 125.0 * 1e3).collect();
        assert!((ms[0] + 50.0).abs() < 1e-9 && ms[1].abs() < 1e-9 && (ms[2] - 50.0).abs() < 1e-9);
        let two = combo("ppg+apw").signals().to_vec();
        let d = Axis::Offset.sensors(50.0, &two, 1, 7);
        assert!((d[1].shift - d[0].shift - 50e-3 * 125.0).abs() < 1e-9);
        let d = Axis::Tilt.sensors(30.0, &kinds, 1, 7);
        assert_eq!(d[0], SensorDraw::identity());
        assert!((d[2].axis[0] - 30f64.to_radians().cos()).abs() < 1e-12);
        let norm: f64 = d[2].axis.iter().map(|v| v * v).sum();
        assert!((norm - 1.0).abs() < 1e-12);
        assert!(!Axis::Offset.applies(&combo("ppg")));
        assert!(!Axis::Tilt.applies(&combo("ppg+apw")));
        // The clean end of every axis is the simulated signal itself.
        for axis in Axis::ALL {
            let first = axis.levels()[0];
            for s in axis.sensors(first, &kinds, 3, 9) {
                assert_eq!(
                    SensorDraw {
                        noise_seed: 0,
                        pink_fraction: 0.0,
                        ..s
                    },
                    SensorDraw::identity(),
                    "{}",
                    axis.name()
                );
            }
        }
    }
}
