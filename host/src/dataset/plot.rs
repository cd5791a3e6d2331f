//! `dataset plot`: example signals and biomarker histograms, one PNG.

use super::manifest::Manifest;
use super::store::read_array;
use anyhow::{Context, Result, anyhow, bail};
use plotters::prelude::*;
use std::path::Path;

/// DejaVu Sans (Bitstream Vera licence, `host/assets/fonts/LICENSE`), so text renders
/// without system fonts.
static FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");

/// Registers the bundled font as `sans-serif` (idempotent).
pub fn register_font() -> Result<()> {
    static ONCE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *ONCE.get_or_init(|| {
        plotters::style::register_font("sans-serif", FontStyle::Normal, FONT).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(anyhow!("cannot load the bundled font"))
    }
}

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
