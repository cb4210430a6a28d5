//! PNG line charts drawn with plotters' bitmap backend into memory and no text at all (no
//! system fonts are needed), then encoded as PNG: the loss curve (blue = train, red =
//! validation) and the evaluation's accuracy-versus-threshold curve.

use std::path::Path;

use plotters::prelude::*;

type Series = (Vec<(f64, f64)>, RGBColor);

/// Draw `train` and `val` (one value per epoch) to `path`.
pub fn loss_curve(path: &Path, train: &[f64], val: &[f64]) -> anyhow::Result<()> {
    let per_epoch = |v: &[f64]| v.iter().enumerate().map(|(i, &y)| (i as f64, y)).collect();
    chart(path, &[(per_epoch(train), BLUE), (per_epoch(val), RED)])
}

/// Draw the points (x[i], y[i]) to `path`.
pub fn curve(path: &Path, x: &[f64], y: &[f64]) -> anyhow::Result<()> {
    chart(
        path,
        &[(x.iter().copied().zip(y.iter().copied()).collect(), BLUE)],
    )
}

/// The finite range of `values`, widened when empty or flat.
fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if lo < hi {
        (lo, hi)
    } else if lo.is_finite() {
        (lo - 1.0, lo + 1.0)
    } else {
        (0.0, 1.0)
    }
}

fn chart(path: &Path, series: &[Series]) -> anyhow::Result<()> {
    let points = || series.iter().flat_map(|(p, _)| p.iter());
    let xs = range(points().map(|p| p.0));
    let ys = range(points().map(|p| p.1));
    let (w, h) = (640u32, 400u32);
    let mut rgb = vec![0u8; (w * h * 3) as usize];
    draw(&mut rgb, (w, h), xs, ys, series)?;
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
    xs: (f64, f64),
    ys: (f64, f64),
    series: &[Series],
) -> anyhow::Result<()> {
    let err = |e: &dyn std::fmt::Display| anyhow::anyhow!("plot: {e}");
    let root = BitMapBackend::with_buffer(rgb, size).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let mut chart = ChartBuilder::on(&root)
        .margin(20)
        .build_cartesian_2d(xs.0..xs.1, ys.0..ys.1)
        .map_err(|e| err(&e))?;
    // Axes as plain lines (labels would need fonts), through the lower-left corner.
    let corner = (xs.0, ys.0);
    for axis in [[corner, (xs.1, ys.0)], [corner, (xs.0, ys.1)]] {
        chart
            .draw_series(LineSeries::new(axis, BLACK.stroke_width(1)))
            .map_err(|e| err(&e))?;
    }
    for (points, colour) in series {
        let finite = points.iter().copied().filter(|p| p.1.is_finite());
        chart
            .draw_series(LineSeries::new(finite, colour.stroke_width(2)))
            .map_err(|e| err(&e))?;
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}
