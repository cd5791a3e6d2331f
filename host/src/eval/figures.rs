//! PNG figures of an evaluation (plotters, bundled font).
//!
//! - [`coverage_curves`]: paper Fig. 3 — rows are biomarkers; the left, middle and
//!   right columns compare ppg with ppg+bcg, apw with apw+bcg, ppg+apw with
//!   ppg+apw+bcg; the diagonal is perfect calibration.
//! - [`metric_bars`]: Tables 2 and 3 as grouped bar charts (mean ± sd over seeds).
//! - [`width_boxes`]: paper Fig. 4 — box plots of the 90 % interval widths.
//! - [`pair_plot`]: paper Fig. 5 — marginals on the diagonal, draws below it, truth.
//! - [`tarp_curves`], [`sbc_histograms`]: the extra diagnostics.

use super::cache::ModelMetrics;
use super::display_name;
use super::evaluate::PairPlot;
use super::metrics::{LEVELS, quantile_sorted};
use super::summary::{ComboSummary, Summary};
use anyhow::{Result, anyhow};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;

/// The three column pairs of Fig. 3.
pub const FIG3_PAIRS: [(&str, &str); 3] = [
    ("ppg", "ppg+bcg"),
    ("apw", "apw+bcg"),
    ("ppg+apw", "ppg+apw+bcg"),
];

/// Colour of a combination (tab10, one per paper combination).
pub fn combo_colour(name: &str) -> RGBColor {
    match name {
        "ppg" => RGBColor(31, 119, 180),
        "apw" => RGBColor(148, 103, 189),
        "bcg" => RGBColor(140, 86, 75),
        "apw+bcg" => RGBColor(227, 119, 194),
        "ppg+apw" => RGBColor(255, 127, 14),
        "ppg+bcg" => RGBColor(23, 190, 207),
        "ppg+apw+bcg" => RGBColor(44, 160, 44),
        _ => RGBColor(127, 127, 127),
    }
}

fn err<E: std::fmt::Display>(path: &Path) -> impl Fn(E) -> anyhow::Error + '_ {
    move |e| anyhow!("plot {}: {e}", path.display())
}

fn combo<'a>(s: &'a Summary, name: &str) -> Option<&'a ComboSummary> {
    s.combos.iter().find(|c| c.combo == name)
}

fn finite_range(vals: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    let (lo, hi) = vals
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    (lo.is_finite() && hi.is_finite()).then_some((lo, hi))
}

fn padded(lo: f64, hi: f64) -> (f64, f64) {
    let span = (hi - lo).abs().max(1e-9 * (1.0 + lo.abs()));
    (lo - 0.05 * span, hi + 0.05 * span)
}

/// Fig. 3: coverage curves of `biomarkers` (rows) in the three column pairs.
pub fn coverage_curves(out: &Path, s: &Summary, biomarkers: &[&str]) -> Result<()> {
    crate::util::register_font()?;
    let e = err(out);
    let rows = biomarkers.len().max(1);
    let root = BitMapBackend::new(out, (1200, 60 + 300 * rows as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let (title, body) = root.split_vertically(40);
    title
        .titled(
            &format!(
                "Coverage (mean over seeds, {} test cases, {} draws)",
                s.n_test, s.samples
            ),
            ("sans-serif", 22),
        )
        .map_err(&e)?;
    let panels = body.split_evenly((rows, 3));
    for (r, key) in biomarkers.iter().enumerate() {
        for (c, (a, b)) in FIG3_PAIRS.iter().enumerate() {
            let area = &panels[r * 3 + c];
            let mut chart = ChartBuilder::on(area)
                .margin(8)
                .caption(
                    format!("{}: {a} vs {b}", display_name(key)),
                    ("sans-serif", 15),
                )
                .x_label_area_size(28)
                .y_label_area_size(40)
                .build_cartesian_2d(0.0f64..1.0, 0.0f64..1.0)
                .map_err(&e)?;
            chart
                .configure_mesh()
                .x_desc("nominal")
                .y_desc("empirical")
                .label_style(("sans-serif", 11))
                .draw()
                .map_err(&e)?;
            chart
                .draw_series(LineSeries::new(
                    [(0.0, 0.0), (1.0, 1.0)],
                    BLACK.mix(0.4).stroke_width(1),
                ))
                .map_err(&e)?;
            let mut drawn = 0;
            for name in [a, b] {
                let Some(cs) = combo(s, name) else { continue };
                drawn += 1;
                let Some(j) = cs.biomarkers.iter().position(|k| k == key) else {
                    continue;
                };
                let col = combo_colour(name);
                let pts: Vec<(f64, f64)> = std::iter::once((0.0, 0.0))
                    .chain(
                        LEVELS
                            .iter()
                            .zip(&cs.per_biomarker[j].coverage)
                            .map(|(x, y)| (*x, *y)),
                    )
                    .chain(std::iter::once((1.0, 1.0)))
                    .collect();
                chart
                    .draw_series(LineSeries::new(pts.clone(), col.stroke_width(2)))
                    .map_err(&e)?
                    .label(format!(
                        "{name} (MACE {:.3})",
                        cs.per_biomarker[j].mace_mean
                    ))
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 16, y)], col.stroke_width(2))
                    });
                chart
                    .draw_series(
                        pts[1..pts.len() - 1]
                            .iter()
                            .map(|p| Circle::new(*p, 3, col.filled())),
                    )
                    .map_err(&e)?;
            }
            if drawn == 0 {
                continue;
            }
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperLeft)
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK.mix(0.3))
                .label_font(("sans-serif", 11))
                .draw()
                .map_err(&e)?;
        }
    }
    root.present().map_err(&e)?;
    Ok(())
}

/// Coverage curves of every combination, one panel per biomarker (4 columns).
pub fn coverage_by_combo(out: &Path, s: &Summary) -> Result<()> {
    crate::util::register_font()?;
    let e = err(out);
    let Some(first) = s.combos.first() else {
        return Ok(());
    };
    let keys = &first.biomarkers;
    let cols = 4usize;
    let rows = keys.len().div_ceil(cols).max(1);
    let root = BitMapBackend::new(out, (1400, 40 + 340 * rows as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let (title, body) = root.split_vertically(40);
    title
        .titled(
            "Coverage of every combination (mean over seeds; diagonal = calibrated)",
            ("sans-serif", 20),
        )
        .map_err(&e)?;
    let panels = body.split_evenly((rows, cols));
    for (j, key) in keys.iter().enumerate() {
        let mut chart = ChartBuilder::on(&panels[j])
            .margin(8)
            .caption(display_name(key), ("sans-serif", 15))
            .x_label_area_size(26)
            .y_label_area_size(36)
            .build_cartesian_2d(0.0f64..1.0, 0.0f64..1.0)
            .map_err(&e)?;
        chart
            .configure_mesh()
            .label_style(("sans-serif", 10))
            .draw()
            .map_err(&e)?;
        chart
            .draw_series(LineSeries::new(
                [(0.0, 0.0), (1.0, 1.0)],
                BLACK.mix(0.4).stroke_width(1),
            ))
            .map_err(&e)?;
        for c in &s.combos {
            let col = combo_colour(&c.combo);
            let pts: Vec<(f64, f64)> = std::iter::once((0.0, 0.0))
                .chain(
                    LEVELS
                        .iter()
                        .zip(&c.per_biomarker[j].coverage)
                        .map(|(x, y)| (*x, *y)),
                )
                .chain(std::iter::once((1.0, 1.0)))
                .collect();
            let series = chart
                .draw_series(LineSeries::new(pts, col.stroke_width(2)))
                .map_err(&e)?;
            if j == 0 {
                series.label(c.combo.clone()).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 16, y)], col.stroke_width(2))
                });
            }
        }
        if j == 0 {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperLeft)
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK.mix(0.3))
                .label_font(("sans-serif", 10))
                .draw()
                .map_err(&e)?;
        }
    }
    root.present().map_err(&e)?;
    Ok(())
}

/// Which summary value [`metric_bars`] shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BarMetric {
    /// MACE (Table 2).
    Mace,
    /// R² (Table 3).
    R2,
}

/// Tables 2/3 as grouped bars: biomarkers on x, one bar per combination, ± sd.
pub fn metric_bars(out: &Path, s: &Summary, metric: BarMetric) -> Result<()> {
    crate::util::register_font()?;
    let e = err(out);
    let Some(first) = s.combos.first() else {
        return Ok(());
    };
    let keys = &first.biomarkers;
    let nb = keys.len();
    let nc = s.combos.len();
    let val = |c: &ComboSummary, j: usize| -> (f64, f64) {
        let b = &c.per_biomarker[j];
        match metric {
            BarMetric::Mace => (b.mace_mean, b.mace_std),
            BarMetric::R2 => (b.r2_mean, b.r2_std),
        }
    };
    let (lo, hi) = finite_range(s.combos.iter().flat_map(|c| {
        (0..nb).flat_map(move |j| {
            let (m, sd) = val(c, j);
            let sd = if sd.is_finite() { sd } else { 0.0 };
            [m - sd, m + sd]
        })
    }))
    .unwrap_or((0.0, 1.0));
    let (ylo, yhi) = match metric {
        BarMetric::Mace => (0.0, hi.max(0.05) * 1.1),
        BarMetric::R2 => (lo.clamp(-1.0, 0.0), 1.02),
    };
    let root = BitMapBackend::new(out, (1500, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let title = match metric {
        BarMetric::Mace => "MACE per biomarker (Table 2; mean ± sd over seeds; lower is better)",
        BarMetric::R2 => "R² of the posterior mode (Table 3; mean ± sd over seeds)",
    };
    let mut chart = ChartBuilder::on(&root)
        .margin(12)
        .caption(title, ("sans-serif", 20))
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0f64..nb as f64, ylo..yhi)
        .map_err(&e)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(nb * 2 + 1)
        .x_label_formatter(&|x| {
            let k = x.floor() as usize;
            if (x - k as f64 - 0.5).abs() < 0.01 && k < nb {
                display_name(&keys[k]).to_string()
            } else {
                String::new()
            }
        })
        .y_desc(match metric {
            BarMetric::Mace => "MACE",
            BarMetric::R2 => "R²",
        })
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(&e)?;
    let w = 0.8 / nc as f64;
    for (ci, c) in s.combos.iter().enumerate() {
        let col = combo_colour(&c.combo);
        let mut rects = Vec::new();
        let mut bars = Vec::new();
        for j in 0..nb {
            let (m, sd) = val(c, j);
            if !m.is_finite() {
                continue;
            }
            let x0 = j as f64 + 0.1 + ci as f64 * w;
            let base = if metric == BarMetric::R2 { ylo } else { 0.0 };
            rects.push(Rectangle::new(
                [(x0, base), (x0 + w * 0.9, m.max(ylo))],
                col.filled(),
            ));
            if sd.is_finite() {
                let xm = x0 + w * 0.45;
                bars.push(PathElement::new(
                    vec![(xm, (m - sd).max(ylo)), (xm, (m + sd).min(yhi))],
                    BLACK.stroke_width(1),
                ));
            }
        }
        chart
            .draw_series(rects)
            .map_err(&e)?
            .label(c.combo.clone())
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], col.filled()));
        chart.draw_series(bars).map_err(&e)?;
    }
    chart
        .configure_series_labels()
        .position(match metric {
            BarMetric::Mace => SeriesLabelPosition::UpperRight,
            BarMetric::R2 => SeriesLabelPosition::LowerRight,
        })
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.3))
        .label_font(("sans-serif", 12))
        .draw()
        .map_err(&e)?;
    root.present().map_err(&e)?;
    Ok(())
}

/// Fig. 4: box plots (quartiles, whiskers at the 5th/95th percentiles) of the 90 %
/// interval widths of `biomarkers` per combination, pooled over seeds.
pub fn width_boxes(
    out: &Path,
    models: &[ModelMetrics],
    combos: &[String],
    biomarkers: &[&str],
) -> Result<()> {
    crate::util::register_font()?;
    let e = err(out);
    let nb = biomarkers.len().max(1);
    let root = BitMapBackend::new(out, (400 * nb as u32, 520)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let (title, body) = root.split_vertically(36);
    title
        .titled(
            "90 % credible-interval widths (box: quartiles, whiskers: 5th–95th percentile)",
            ("sans-serif", 18),
        )
        .map_err(&e)?;
    for (area, key) in body.split_evenly((1, nb)).iter().zip(biomarkers) {
        let mut stats = Vec::new();
        let mut unit = String::new();
        for c in combos {
            let mut w: Vec<f64> = models
                .iter()
                .filter(|m| &m.combo == c)
                .filter_map(|m| {
                    let j = m.metrics.biomarkers.iter().position(|k| k == key)?;
                    unit = m.metrics.units[j].clone();
                    Some(m.metrics.width90[j].clone())
                })
                .flatten()
                .filter(|v| v.is_finite())
                .collect();
            w.sort_by(f64::total_cmp);
            let q = |p| quantile_sorted(&w, p);
            stats.push((c.clone(), [q(0.05), q(0.25), q(0.5), q(0.75), q(0.95)]));
        }
        let (lo, hi) =
            finite_range(stats.iter().flat_map(|(_, q)| q.iter().copied())).unwrap_or((0.0, 1.0));
        let (lo, hi) = padded(lo.min(0.0), hi);
        let mut chart = ChartBuilder::on(area)
            .margin(10)
            .caption(
                format!("{} [{unit}]", display_name(key)),
                ("sans-serif", 16),
            )
            .x_label_area_size(70)
            .y_label_area_size(55)
            .build_cartesian_2d(0.0f64..combos.len() as f64, lo..hi)
            .map_err(&e)?;
        let names = combos.to_vec();
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(combos.len() * 2 + 1)
            .x_label_formatter(&|x| {
                let k = x.floor() as usize;
                if (x - k as f64 - 0.5).abs() < 0.01 && k < names.len() {
                    names[k].clone()
                } else {
                    String::new()
                }
            })
            .x_label_style(
                ("sans-serif", 10)
                    .into_font()
                    .transform(FontTransform::Rotate90),
            )
            .y_label_style(("sans-serif", 11))
            .draw()
            .map_err(&e)?;
        for (i, (c, q)) in stats.iter().enumerate() {
            if !q[2].is_finite() {
                continue;
            }
            let col = combo_colour(c);
            let (x0, x1, xm) = (i as f64 + 0.2, i as f64 + 0.8, i as f64 + 0.5);
            chart
                .draw_series([
                    Rectangle::new([(x0, q[1]), (x1, q[3])], col.mix(0.5).filled()),
                    Rectangle::new([(x0, q[1]), (x1, q[3])], col.stroke_width(1)),
                ])
                .map_err(&e)?;
            chart
                .draw_series([
                    PathElement::new(vec![(x0, q[2]), (x1, q[2])], BLACK.stroke_width(2)),
                    PathElement::new(vec![(xm, q[0]), (xm, q[1])], col.stroke_width(1)),
                    PathElement::new(vec![(xm, q[3]), (xm, q[4])], col.stroke_width(1)),
                ])
                .map_err(&e)?;
        }
    }
    root.present().map_err(&e)?;
    Ok(())
}

/// Fig. 5: pair plot of the shown biomarkers' draws for one test case: 1D histograms
/// on the diagonal, draws below it, the truth as a black cross / line.
pub fn pair_plot(out: &Path, p: &PairPlot) -> Result<()> {
    crate::util::register_font()?;
    let e = err(out);
    let k = p.biomarkers.len();
    if k == 0 || p.draws.is_empty() {
        return Ok(());
    }
    let root = BitMapBackend::new(out, (240 * k as u32, 240 * k as u32 + 50)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let (title, body) = root.split_vertically(50);
    let legend: Vec<String> = p.draws.iter().map(|(c, _)| c.clone()).collect();
    title
        .titled(
            &format!(
                "Test record {} — {} (black: truth)",
                p.record,
                legend.join(" / ")
            ),
            ("sans-serif", 18),
        )
        .map_err(&e)?;
    // Per-variable ranges over all draws (central 99.5 %) and the truth.
    let ranges: Vec<(f64, f64)> = (0..k)
        .map(|v| {
            let mut all: Vec<f64> = p
                .draws
                .iter()
                .flat_map(|(_, d)| d.chunks_exact(k).map(move |r| r[v]))
                .filter(|x| x.is_finite())
                .collect();
            all.sort_by(f64::total_cmp);
            let lo = quantile_sorted(&all, 0.0025).min(p.truth[v]);
            let hi = quantile_sorted(&all, 0.9975).max(p.truth[v]);
            padded(lo, hi)
        })
        .collect();
    let cells = body.split_evenly((k, k));
    for r in 0..k {
        for c in 0..k {
            let area: &DrawingArea<BitMapBackend, Shift> = &cells[r * k + c];
            if c > r {
                continue;
            }
            let (xlo, xhi) = ranges[c];
            let xlab = if r == k - 1 {
                display_name(&p.biomarkers[c]).to_string()
            } else {
                String::new()
            };
            if r == c {
                let bins = 40usize;
                let hists: Vec<(String, Vec<f64>)> = p
                    .draws
                    .iter()
                    .map(|(name, d)| {
                        let mut h = vec![0.0f64; bins];
                        let mut n = 0.0;
                        for row in d.chunks_exact(k) {
                            let x = row[c];
                            if x.is_finite() && x >= xlo && x < xhi {
                                let b = (((x - xlo) / (xhi - xlo)) * bins as f64) as usize;
                                h[b.min(bins - 1)] += 1.0;
                            }
                            n += 1.0;
                        }
                        let bw = (xhi - xlo) / bins as f64;
                        (name.clone(), h.into_iter().map(|v| v / (n * bw)).collect())
                    })
                    .collect();
                let ymax = hists
                    .iter()
                    .flat_map(|(_, h)| h.iter().copied())
                    .fold(0.0f64, f64::max)
                    .max(1e-12)
                    * 1.1;
                let mut chart = ChartBuilder::on(area)
                    .margin(6)
                    .x_label_area_size(if r == k - 1 { 30 } else { 12 })
                    .y_label_area_size(12)
                    .build_cartesian_2d(xlo..xhi, 0.0..ymax)
                    .map_err(&e)?;
                chart
                    .configure_mesh()
                    .disable_mesh()
                    .y_labels(0)
                    .x_labels(4)
                    .x_desc(xlab)
                    .label_style(("sans-serif", 10))
                    .draw()
                    .map_err(&e)?;
                let bw = (xhi - xlo) / bins as f64;
                for (name, h) in &hists {
                    let col = combo_colour(name);
                    let mut pts = vec![(xlo, 0.0)];
                    for (b, v) in h.iter().enumerate() {
                        let x0 = xlo + b as f64 * bw;
                        pts.push((x0, *v));
                        pts.push((x0 + bw, *v));
                    }
                    pts.push((xhi, 0.0));
                    chart
                        .draw_series(LineSeries::new(pts, col.stroke_width(2)))
                        .map_err(&e)?;
                }
                chart
                    .draw_series([PathElement::new(
                        vec![(p.truth[c], 0.0), (p.truth[c], ymax)],
                        BLACK.stroke_width(2),
                    )])
                    .map_err(&e)?;
            } else {
                let (ylo, yhi) = ranges[r];
                let mut chart = ChartBuilder::on(area)
                    .margin(6)
                    .x_label_area_size(if r == k - 1 { 30 } else { 12 })
                    .y_label_area_size(if c == 0 { 45 } else { 12 })
                    .build_cartesian_2d(xlo..xhi, ylo..yhi)
                    .map_err(&e)?;
                chart
                    .configure_mesh()
                    .disable_mesh()
                    .x_labels(if r == k - 1 { 4 } else { 0 })
                    .y_labels(if c == 0 { 4 } else { 0 })
                    .x_desc(xlab)
                    .y_desc(if c == 0 {
                        display_name(&p.biomarkers[r]).to_string()
                    } else {
                        String::new()
                    })
                    .label_style(("sans-serif", 10))
                    .draw()
                    .map_err(&e)?;
                for (name, d) in &p.draws {
                    let col = combo_colour(name);
                    chart
                        .draw_series(
                            d.chunks_exact(k)
                                .filter(|row| {
                                    row[c] >= xlo && row[c] <= xhi && row[r] >= ylo && row[r] <= yhi
                                })
                                .map(|row| {
                                    Circle::new((row[c], row[r]), 1, col.mix(0.35).filled())
                                }),
                        )
                        .map_err(&e)?;
                }
                chart
                    .draw_series([Cross::new(
                        (p.truth[c], p.truth[r]),
                        6,
                        BLACK.stroke_width(2),
                    )])
                    .map_err(&e)?;
            }
        }
    }
    // Legend in the upper-right triangle.
    let legend_area = &cells[k - 1];
    for (i, (name, _)) in p.draws.iter().enumerate() {
        let col = combo_colour(name);
        let y = 20 + 22 * i as i32;
        legend_area
            .draw(&Rectangle::new([(10, y - 6), (24, y + 6)], col.filled()))
            .map_err(&e)?;
        legend_area
            .draw(&Text::new(name.clone(), (30, y - 7), ("sans-serif", 14)))
            .map_err(&e)?;
    }
    root.present().map_err(&e)?;
    Ok(())
}

/// TARP expected-coverage curves of every combination.
pub fn tarp_curves(out: &Path, s: &Summary) -> Result<()> {
    crate::util::register_font()?;
    let e = err(out);
    let root = BitMapBackend::new(out, (700, 640)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let mut chart = ChartBuilder::on(&root)
        .margin(12)
        .caption(
            "TARP expected coverage (all 13 biomarkers jointly)",
            ("sans-serif", 18),
        )
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0f64..1.0, 0.0f64..1.0)
        .map_err(&e)?;
    chart
        .configure_mesh()
        .x_desc("credibility level α")
        .y_desc("expected coverage")
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(&e)?;
    chart
        .draw_series(LineSeries::new([(0.0, 0.0), (1.0, 1.0)], BLACK.mix(0.4)))
        .map_err(&e)?;
    for c in &s.combos {
        let col = combo_colour(&c.combo);
        chart
            .draw_series(LineSeries::new(
                c.tarp_alpha.iter().copied().zip(c.tarp_ecp.iter().copied()),
                col.stroke_width(2),
            ))
            .map_err(&e)?
            .label(format!("{} (|ECP−α| {:.3})", c.combo, c.tarp_mean))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], col.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.3))
        .label_font(("sans-serif", 12))
        .draw()
        .map_err(&e)?;
    root.present().map_err(&e)?;
    Ok(())
}

/// SBC rank histograms (pooled over seeds): rows are combinations, columns the
/// figure biomarkers; the grey line is the uniform expectation.
pub fn sbc_histograms(out: &Path, s: &Summary, biomarkers: &[&str]) -> Result<()> {
    crate::util::register_font()?;
    let e = err(out);
    let rows = s.combos.len().max(1);
    let cols = biomarkers.len().max(1);
    let root =
        BitMapBackend::new(out, (220 * cols as u32, 40 + 160 * rows as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let (title, body) = root.split_vertically(40);
    title
        .titled(
            "SBC rank histograms (pooled over seeds)",
            ("sans-serif", 18),
        )
        .map_err(&e)?;
    let cells = body.split_evenly((rows, cols));
    for (r, c) in s.combos.iter().enumerate() {
        for (k, key) in biomarkers.iter().enumerate() {
            let Some(j) = c.biomarkers.iter().position(|b| b == key) else {
                continue;
            };
            let h = &c.sbc_hist[j];
            let total: u64 = h.iter().sum();
            let nb = h.len().max(1);
            let expect = total as f64 / nb as f64;
            let ymax = h.iter().copied().max().unwrap_or(1).max(1) as f64 * 1.15;
            let mut chart = ChartBuilder::on(&cells[r * cols + k])
                .margin(4)
                .caption(
                    format!("{} {}", c.combo, display_name(key)),
                    ("sans-serif", 12),
                )
                .x_label_area_size(10)
                .y_label_area_size(10)
                .build_cartesian_2d(0.0f64..nb as f64, 0.0..ymax)
                .map_err(&e)?;
            chart
                .configure_mesh()
                .disable_mesh()
                .x_labels(0)
                .y_labels(0)
                .draw()
                .map_err(&e)?;
            let col = combo_colour(&c.combo);
            chart
                .draw_series(h.iter().enumerate().map(|(b, &v)| {
                    Rectangle::new([(b as f64, 0.0), (b as f64 + 0.9, v as f64)], col.filled())
                }))
                .map_err(&e)?;
            chart
                .draw_series([PathElement::new(
                    vec![(0.0, expect), (nb as f64, expect)],
                    BLACK.mix(0.5).stroke_width(1),
                )])
                .map_err(&e)?;
        }
    }
    root.present().map_err(&e)?;
    Ok(())
}
