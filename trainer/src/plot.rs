//! The loss-curve PNG: train and validation loss per epoch, drawn with plotters' bitmap backend
//! into memory and no text at all (no system fonts are needed), then encoded as PNG.
//! Blue = train, red = validation.

use std::path::Path;

use plotters::prelude::*;

/// Draw `train` and `val` (one value per epoch) to `path`.
pub fn loss_curve(path: &Path, train: &[f64], val: &[f64]) -> anyhow::Result<()> {
    let all: Vec<f64> = train
        .iter()
        .chain(val)
        .copied()
        .filter(|v| v.is_finite())
        .collect();
    let lo = all.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = all.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let (lo, hi) = if lo < hi {
        (lo, hi)
    } else {
        (lo - 1.0, lo + 1.0)
    };
    let n = train.len().max(val.len()).max(2);
    let (w, h) = (640u32, 400u32);
    let mut rgb = vec![0u8; (w * h * 3) as usize];
    draw(&mut rgb, (w, h), n, (lo, hi), train, val)?;
    let img =
        image::RgbImage::from_raw(w, h, rgb).ok_or_else(|| anyhow::anyhow!("plot buffer size"))?;
    let mut png = std::io::Cursor::new(Vec::new());
    img.write_to(&mut png, image::ImageFormat::Png)?;
    mmvae_sim::atomic::write_atomic(path, png.get_ref())?;
    Ok(())
}

fn draw(
    rgb: &mut [u8],
    size: (u32, u32),
    n: usize,
    (lo, hi): (f64, f64),
    train: &[f64],
    val: &[f64],
) -> anyhow::Result<()> {
    let root = BitMapBackend::with_buffer(rgb, size).into_drawing_area();
    root.fill(&WHITE)
        .map_err(|e| anyhow::anyhow!("plot: {e}"))?;
    let mut chart = ChartBuilder::on(&root)
        .margin(20)
        .build_cartesian_2d(0f64..(n - 1) as f64, lo..hi)
        .map_err(|e| anyhow::anyhow!("plot: {e}"))?;
    // Axes as plain lines (labels would need fonts): bottom at the lowest loss, left at epoch 0.
    let (x1, corner) = ((n - 1) as f64, (0.0, lo));
    for axis in [[corner, (x1, lo)], [corner, (0.0, hi)]] {
        chart
            .draw_series(LineSeries::new(axis, BLACK.stroke_width(1)))
            .map_err(|e| anyhow::anyhow!("plot: {e}"))?;
    }
    for (series, colour) in [(train, BLUE), (val, RED)] {
        let points = series
            .iter()
            .enumerate()
            .filter(|(_, v)| v.is_finite())
            .map(|(i, &v)| (i as f64, v));
        chart
            .draw_series(LineSeries::new(points, colour.stroke_width(2)))
            .map_err(|e| anyhow::anyhow!("plot: {e}"))?;
    }
    root.present().map_err(|e| anyhow::anyhow!("plot: {e}"))?;
    Ok(())
}
