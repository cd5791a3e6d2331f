//! `dataset plot`: example signals and biomarker histograms, one PNG.

use super::manifest::Manifest;
use super::store::read_array;
use anyhow::{Context, Result, anyhow, bail};
use plotters::prelude::*;
use std::path::Path;

pub use crate::util::register_font;

/// Draws up to three successful records' channels and the 13 biomarker histograms.
pub fn plot(dir: &Path, out: &Path) -> Result<()> {
    register_font()?;
    let Some(m) = Manifest::read(dir)? else {
        bail!(
            "{} has no manifest.json: not a cardiotwin dataset",
            dir.display()
        );
    };
    let nb = m.biomarkers.len();
    let nc = m.channels.len();
    let ns = m.signal_samples;
    let mut examples: Vec<Vec<f32>> = Vec::new();
    let mut cols: Vec<Vec<f64>> = vec![Vec::new(); nb];
    for s in &m.shards {
        let status = read_array(dir, s, "status")?.to_f64();
        let bio = read_array(dir, s, "biomarkers")?.to_f64();
        let sig = if examples.len() < 3 {
            Some(read_array(dir, s, "signals")?.to_f64())
        } else {
            None
        };
        for (row, st) in status.iter().enumerate() {
            if *st != 0.0 {
                continue;
            }
            for (c, col) in cols.iter_mut().enumerate() {
                col.push(bio[row * nb + c]);
            }
            if let Some(sig) = &sig
                && examples.len() < 3
            {
                examples.push(
                    sig[row * nc * ns..(row + 1) * nc * ns]
                        .iter()
                        .map(|&v| v as f32)
                        .collect(),
                );
            }
        }
    }
    if examples.is_empty() {
        bail!("{}: no successful simulation to plot", dir.display());
    }
    let root = BitMapBackend::new(out, (1600, 1500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let (top, bottom) = root.split_vertically(600);
    let colours = [BLUE, RED, GREEN];
    for (c, area) in top.split_evenly((nc, 1)).iter().enumerate() {
        let (lo, hi) = examples
            .iter()
            .flat_map(|e| e[c * ns..(c + 1) * ns].iter())
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| {
                (a.min(v), b.max(v))
            });
        let pad = ((hi - lo) * 0.05).max(1e-6);
        let mut chart = ChartBuilder::on(area)
            .margin(4)
            .x_label_area_size(18)
            .y_label_area_size(70)
            .caption(
                format!("{} [{}]", m.channels[c].name, m.channels[c].unit),
                ("sans-serif", 14),
            )
            .build_cartesian_2d(
                0f32..(ns as f32 / m.signal_rate_hz as f32),
                (lo - pad)..(hi + pad),
            )
            .map_err(|e| anyhow!("{e}"))?;
        chart
            .configure_mesh()
            .label_style(("sans-serif", 11))
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
        for (e, col) in examples.iter().zip(colours) {
            chart
                .draw_series(LineSeries::new(
                    e[c * ns..(c + 1) * ns]
                        .iter()
                        .enumerate()
                        .map(|(i, &v)| (i as f32 / m.signal_rate_hz as f32, v)),
                    col,
                ))
                .map_err(|e| anyhow!("{e}"))?;
        }
    }
    for (b, area) in bottom.split_evenly((4, 4)).iter().enumerate().take(nb) {
        let v = &cols[b];
        let (mut lo, mut hi) = v
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, c), &x| {
                (a.min(x), c.max(x))
            });
        if hi - lo <= 1e-9 * lo.abs().max(1.0) {
            // A constant column: centre one bar on it.
            let pad = 0.01 * lo.abs().max(1.0);
            (lo, hi) = (lo - pad, hi + pad);
        }
        let width = (hi - lo) / 30.0;
        let mut counts = [0u32; 30];
        for &x in v {
            counts[(((x - lo) / width) as usize).min(29)] += 1;
        }
        let top_count = counts.iter().copied().max().unwrap_or(1);
        let mut chart = ChartBuilder::on(area)
            .margin(6)
            .x_label_area_size(20)
            .y_label_area_size(40)
            .caption(
                format!("{} [{}]", m.biomarkers[b].name, m.biomarkers[b].unit),
                ("sans-serif", 14),
            )
            .build_cartesian_2d(lo..(lo + 30.0 * width), 0u32..top_count + 1)
            .map_err(|e| anyhow!("{e}"))?;
        chart
            .configure_mesh()
            .label_style(("sans-serif", 10))
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
        chart
            .draw_series(counts.iter().enumerate().map(|(k, &n)| {
                let x0 = lo + k as f64 * width;
                Rectangle::new([(x0, 0), (x0 + width, n)], BLUE.mix(0.6).filled())
            }))
            .map_err(|e| anyhow!("{e}"))?;
    }
    root.present()
        .with_context(|| format!("cannot write {}", out.display()))?;
    Ok(())
}

/// The unique variance shares of [`Sensitivity`](super::sensitivity::Sensitivity) as a
/// heat map: one row per target, one column per parameter; the colour is the share
/// (white 0 → dark 1; red where sweeping the parameter up raises the target, blue where
/// it lowers it) and the text the share with the sweep's sign.
pub fn sensitivity_heatmap(s: &super::sensitivity::Sensitivity, out: &Path) -> Result<()> {
    register_font()?;
    let (rows, cols) = (s.targets.len(), s.parameters.len());
    let (label_w, head_h, cell_w, cell_h) = (250i32, 60i32, 110i32, 34i32);
    let size = (
        (label_w + cell_w * (cols as i32 + 1) + 20) as u32,
        (head_h + cell_h * rows as i32 + 20) as u32,
    );
    let root = BitMapBackend::new(out, size).into_drawing_area();
    let e = |e: DrawingAreaErrorKind<_>| anyhow!("{e}");
    root.fill(&WHITE).map_err(e)?;
    let font = ("sans-serif", 16).into_font();
    let bold = ("sans-serif", 16).into_font().style(FontStyle::Bold);
    root.draw(&Text::new(
        format!(
            "variance share only each parameter explains (held-out R², degree-{} fit, {} records)",
            s.degree,
            s.n_fit + s.n_test
        ),
        (10, 8),
        font.clone(),
    ))
    .map_err(e)?;
    for (k, p) in s.parameters.iter().enumerate() {
        root.draw(&Text::new(
            p.clone(),
            (label_w + cell_w * k as i32 + 8, head_h - 24),
            bold.clone(),
        ))
        .map_err(e)?;
    }
    root.draw(&Text::new(
        "R² (all)".to_string(),
        (label_w + cell_w * cols as i32 + 8, head_h - 24),
        bold.clone(),
    ))
    .map_err(e)?;
    for (i, t) in s.targets.iter().enumerate() {
        let y = head_h + cell_h * i as i32;
        root.draw(&Text::new(
            format!("{} [{}]", t.name, t.unit),
            (10, y + 8),
            font.clone(),
        ))
        .map_err(e)?;
        for (k, (u, fx)) in t.unique_share.iter().zip(&t.sweep_effect).enumerate() {
            let share = u.clamp(0.0, 1.0);
            let (r, g, b) = if *fx >= 0.0 {
                (200, 40, 40)
            } else {
                (40, 70, 200)
            };
            let mix = |c: u8| (255.0 - share.sqrt() * (255.0 - c as f64)) as u8;
            let x = label_w + cell_w * k as i32;
            root.draw(&Rectangle::new(
                [(x, y), (x + cell_w - 2, y + cell_h - 2)],
                RGBColor(mix(r), mix(g), mix(b)).filled(),
            ))
            .map_err(e)?;
            let sign = if *fx < 0.0 { '−' } else { '+' };
            let text_colour = if share > 0.3 { WHITE } else { BLACK };
            root.draw(&Text::new(
                format!("{sign}{share:.3}"),
                (x + 18, y + 8),
                font.clone().color(&text_colour),
            ))
            .map_err(e)?;
        }
        root.draw(&Text::new(
            format!("{:.3}", t.r2),
            (label_w + cell_w * cols as i32 + 18, y + 8),
            font.clone(),
        ))
        .map_err(e)?;
    }
    root.present()
        .with_context(|| format!("cannot write {}", out.display()))?;
    Ok(())
}
