//! Loss-curve PNG: training and validation loss per epoch, learning rate below.

use super::train::EpochLog;
use anyhow::{Result, anyhow};
use plotters::prelude::*;
use std::path::Path;

/// Draws `history` to `out` (PNG).
pub fn loss_curve(out: &Path, title: &str, history: &[EpochLog]) -> Result<()> {
    crate::util::register_font()?;
    let e = |e: DrawingAreaErrorKind<_>| anyhow!("{}: {e}", out.display());
    let root = BitMapBackend::new(out, (900, 640)).into_drawing_area();
    root.fill(&WHITE).map_err(e)?;
    let (top, bottom) = root.split_vertically(450);
    let n = history.len().max(1) as f64;
    let vals: Vec<f64> = history
        .iter()
        .flat_map(|h| [h.train_loss, h.val_loss])
        .filter(|v| v.is_finite())
        .collect();
    let (mut lo, mut hi) = vals
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        (lo, hi) = (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-3);
    let mut chart = ChartBuilder::on(&top)
        .margin(8)
        .caption(format!("{title}: −log q(θ|x)"), ("sans-serif", 18))
        .x_label_area_size(30)
        .y_label_area_size(60)
        .build_cartesian_2d(0.5f64..n + 0.5, (lo - pad)..(hi + pad))
        .map_err(|x| anyhow!("{x}"))?;
    chart
        .configure_mesh()
        .x_desc("epoch")
        .y_desc("loss")
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(|x| anyhow!("{x}"))?;
    for (label, colour, pick) in [("train", BLUE, 0usize), ("validation", RED, 1usize)] {
        chart
            .draw_series(LineSeries::new(
                history
                    .iter()
                    .map(|h| {
                        (
                            h.epoch as f64,
                            if pick == 0 { h.train_loss } else { h.val_loss },
                        )
                    })
                    .filter(|p| p.1.is_finite()),
                colour.stroke_width(2),
            ))
            .map_err(|x| anyhow!("{x}"))?
            .label(label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], colour));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .draw()
        .map_err(|x| anyhow!("{x}"))?;
    let lrs: Vec<f64> = history.iter().map(|h| h.lr.max(1e-12).log10()).collect();
    let (llo, lhi) = lrs
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    let (llo, lhi) = if llo.is_finite() {
        (llo - 0.2, lhi + 0.2)
    } else {
        (-4.0, -2.0)
    };
    let mut lr_chart = ChartBuilder::on(&bottom)
        .margin(8)
        .x_label_area_size(30)
        .y_label_area_size(60)
        .build_cartesian_2d(0.5f64..n + 0.5, llo..lhi)
        .map_err(|x| anyhow!("{x}"))?;
    lr_chart
        .configure_mesh()
        .x_desc("epoch")
        .y_desc("log10 lr")
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(|x| anyhow!("{x}"))?;
    lr_chart
        .draw_series(LineSeries::new(
            history.iter().zip(&lrs).map(|(h, &l)| (h.epoch as f64, l)),
            GREEN.stroke_width(2),
        ))
        .map_err(|x| anyhow!("{x}"))?;
    root.present().map_err(e)?;
    Ok(())
}
