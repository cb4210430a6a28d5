//! PNG charts with title, axes, ticks, units and legend, drawn by plotters into memory with the
//! DejaVu Sans font embedded in the binary (no system fonts, so the same pixels on every
//! machine): line charts, and the training curve drawn with them. [`crate::charts`] (reach
//! curves, bars) and [`crate::pictures`] are built on the same pieces.

use std::path::Path;
use std::sync::OnceLock;

use anyhow::Context;
use image::RgbImage;
use plotters::coord::ranged1d::ValueFormatter;
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;

use mmvae_trainer::train::EpochMetrics;

/// DejaVu Sans (lab/assets/fonts, its licence beside it).
const FONT: &[u8] = include_bytes!("../assets/fonts/DejaVuSans.ttf");
/// The family every text style names; the embedded font is registered under it.
pub const SANS: &str = "sans-serif";

/// Distinct line and bar colours (the tab10 palette), used in order.
pub const COLOURS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

pub type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

/// Register the embedded font with plotters (once per process); every drawing calls this.
pub fn register_font() -> anyhow::Result<()> {
    static OK: OnceLock<bool> = OnceLock::new();
    let ok =
        *OK.get_or_init(|| plotters::style::register_font(SANS, FontStyle::Normal, FONT).is_ok());
    anyhow::ensure!(ok, "the embedded plot font does not parse");
    Ok(())
}

/// Draw with `draw` on a white `w` x `h` canvas.
pub fn canvas(
    (w, h): (u32, u32),
    draw: impl FnOnce(&Area) -> anyhow::Result<()>,
) -> anyhow::Result<RgbImage> {
    draw_on(RgbImage::from_pixel(w, h, image::Rgb([255; 3])), draw)
}

/// Draw with `draw` over `img` (pixel coordinates: x right, y down from the top left).
pub fn draw_on(
    mut img: RgbImage,
    draw: impl FnOnce(&Area) -> anyhow::Result<()>,
) -> anyhow::Result<RgbImage> {
    register_font()?;
    let size = img.dimensions();
    {
        let root = BitMapBackend::with_buffer(&mut img, size).into_drawing_area();
        draw(&root)?;
        root.present()?;
    }
    Ok(img)
}

/// Encode `img` as PNG and write it to `path` atomically.
pub fn write_png(path: &Path, img: &RgbImage) -> anyhow::Result<()> {
    let mut png = std::io::Cursor::new(Vec::new());
    img.write_to(&mut png, image::ImageFormat::Png)?;
    mmvae_sim::atomic::write_atomic(path, png.get_ref())
        .with_context(|| format!("writing {}", path.display()))
}

/// One named line of a chart.
#[derive(Debug, Clone)]
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
}

/// A line chart: its texts, its lines, and how the y axis is scaled.
#[derive(Debug, Clone)]
pub struct LineChart {
    pub title: String,
    pub x_desc: String,
    pub y_desc: String,
    pub series: Vec<Series>,
    /// Fixed x and y limits (else the data's range; y limits in data units).
    pub x_range: Option<(f64, f64)>,
    pub y_range: Option<(f64, f64)>,
    /// Tick labels on the x axis at most (whole epochs want no more than there are).
    pub x_labels: usize,
    pub y_scale: Scale,
    /// Where the legend goes (where the lines are not).
    pub legend_at: SeriesLabelPosition,
}

/// How the y axis maps values.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scale {
    Linear,
    /// Positive values spanning decades.
    Log,
    /// Log on both sides of a linear band around zero: values of both signs and very different
    /// sizes (the sigma-VAE image term near -40,000 beside a KL near 10) each keep a slope.
    SignedLog,
}

impl Scale {
    /// Log where every value is positive and they span more than a factor of 20; signed log
    /// where magnitudes span more than 20x across both signs or zero; else linear.
    pub fn for_values(values: impl Iterator<Item = f64> + Clone) -> Self {
        let finite = values.filter(|v| v.is_finite());
        let (lo, hi) = range(finite.clone());
        let (small, big) = range(finite.clone().map(f64::abs));
        if finite.clone().all(|v| v > 0.0) && hi > 20.0 * lo {
            Scale::Log
        } else if big > 20.0 * small.max(1.0) && finite.clone().any(|v| v <= 0.0) {
            Scale::SignedLog
        } else {
            Scale::Linear
        }
    }

    /// The word the axis title carries.
    pub fn note(self) -> &'static str {
        match self {
            Scale::Linear => "",
            Scale::Log => ", log",
            Scale::SignedLog => ", signed log",
        }
    }
}

/// Linear within ±1, sign(v) (1 + log10 |v|) beyond: whole ticks are ±1, ±10, ±100, ...
fn signed_log(v: f64) -> f64 {
    if v.abs() <= 1.0 {
        v
    } else {
        v.signum() * (1.0 + v.abs().log10())
    }
}

fn signed_exp(t: f64) -> f64 {
    if t.abs() <= 1.0 {
        t
    } else {
        t.signum() * 10f64.powf(t.abs() - 1.0)
    }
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

/// A tick label: whole numbers without a fraction, others to 3 decimals without trailing
/// zeros, large ones in thousands.
pub fn tick(v: &f64) -> String {
    let v = if v.abs() < 1e-9 { 0.0 } else { *v };
    if v.abs() >= 10_000.0 {
        format!("{:.0}k", v / 1000.0)
    } else {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

impl LineChart {
    /// The drawable points: finite, positive on a log axis, transformed on a signed-log one.
    fn points<'a>(&'a self, s: &'a Series) -> impl Iterator<Item = (f64, f64)> + Clone + 'a {
        s.points
            .iter()
            .copied()
            .filter(move |p| {
                p.0.is_finite() && p.1.is_finite() && (self.y_scale != Scale::Log || p.1 > 0.0)
            })
            .map(move |(x, y)| match self.y_scale {
                Scale::SignedLog => (x, signed_log(y)),
                _ => (x, y),
            })
    }

    /// Draw the chart filling `area`.
    pub fn draw(&self, area: &Area) -> anyhow::Result<()> {
        let all = || self.series.iter().flat_map(|s| self.points(s));
        let xs = self.x_range.unwrap_or_else(|| range(all().map(|p| p.0)));
        let mut builder = ChartBuilder::on(area);
        builder
            .caption(&self.title, (SANS, 20))
            .margin(14)
            .x_label_area_size(44)
            .y_label_area_size(72);
        let padded = |(lo, hi): (f64, f64)| (lo - 0.05 * (hi - lo), hi + 0.05 * (hi - lo));
        match self.y_scale {
            Scale::Log => {
                let (lo, hi) = self.y_range.unwrap_or_else(|| range(all().map(|p| p.1)));
                let ys = (lo / 1.25..hi * 1.25).log_scale();
                self.draw_lines(builder.build_cartesian_2d(xs.0..xs.1, ys)?, &tick)
            }
            Scale::SignedLog => {
                let (lo, hi) = padded(range(all().map(|p| p.1)));
                let label = |t: &f64| tick(&signed_exp(*t));
                self.draw_lines(builder.build_cartesian_2d(xs.0..xs.1, lo..hi)?, &label)
            }
            Scale::Linear => {
                let (lo, hi) = self
                    .y_range
                    .unwrap_or_else(|| padded(range(all().map(|p| p.1))));
                self.draw_lines(builder.build_cartesian_2d(xs.0..xs.1, lo..hi)?, &tick)
            }
        }
    }

    fn draw_lines<'a, Y>(
        &self,
        mut chart: ChartContext<'a, BitMapBackend<'a>, Cartesian2d<RangedCoordf64, Y>>,
        y_label: &dyn Fn(&f64) -> String,
    ) -> anyhow::Result<()>
    where
        Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
    {
        chart
            .configure_mesh()
            .x_desc(&self.x_desc)
            .y_desc(&self.y_desc)
            .x_labels(self.x_labels)
            .x_label_formatter(&tick)
            .y_label_formatter(y_label)
            .label_style((SANS, 13))
            .axis_desc_style((SANS, 15))
            .light_line_style(WHITE)
            .draw()?;
        for (i, s) in self.series.iter().enumerate() {
            let colour = COLOURS[i % COLOURS.len()];
            chart
                .draw_series(LineSeries::new(self.points(s), colour.stroke_width(2)).point_size(3))?
                .label(&s.name)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .position(self.legend_at.clone())
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font((SANS, 13))
            .draw()?;
        Ok(())
    }
}

/// Line charts stacked top to bottom, each `size` large.
pub fn render_lines(charts: &[LineChart], (w, h): (u32, u32)) -> anyhow::Result<RgbImage> {
    canvas((w, h * charts.len().max(1) as u32), |root| {
        root.fill(&WHITE)?;
        for (chart, area) in charts
            .iter()
            .zip(root.split_evenly((charts.len().max(1), 1)))
        {
            chart.draw(&area)?;
        }
        Ok(())
    })
}

/// The training curve: every part of the objective and the validation loss per epoch, and
/// (where the model maps images to trajectories) the validation trajectory error below.
pub fn training_charts(history: &[EpochMetrics]) -> Vec<LineChart> {
    let per_epoch = |f: &dyn Fn(&EpochMetrics) -> Option<f64>| -> Vec<(f64, f64)> {
        history
            .iter()
            .filter_map(|h| f(h).map(|v| ((h.epoch + 1) as f64, v)))
            .collect()
    };
    let mut losses = vec![
        Series {
            name: "train loss".into(),
            points: per_epoch(&|h| Some(h.train_loss)),
        },
        Series {
            name: "validation loss".into(),
            points: per_epoch(&|h| Some(h.val_loss)),
        },
    ];
    let names = history
        .first()
        .map(|h| h.parts.iter().map(|(n, _)| n.clone()));
    for (k, name) in names.into_iter().flatten().enumerate() {
        losses.push(Series {
            name: format!("train {name}"),
            points: per_epoch(&|h| h.parts.get(k).map(|p| p.1)),
        });
    }
    let x_labels = history.len().clamp(2, 10);
    let y_scale = Scale::for_values(losses.iter().flat_map(|s| s.points.iter().map(|p| p.1)));
    let mut charts = vec![LineChart {
        title: "Training objective".into(),
        x_desc: "epoch".into(),
        y_desc: format!("loss (mean per batch{})", y_scale.note()),
        series: losses,
        x_range: None,
        y_range: None,
        x_labels,
        y_scale,
        legend_at: SeriesLabelPosition::UpperRight,
    }];
    let err = per_epoch(&|h| h.val_traj_err_m.map(|e| 100.0 * e));
    if !err.is_empty() {
        let y_scale = Scale::for_values(err.iter().map(|p| p.1));
        charts.push(LineChart {
            title: "Validation trajectory error".into(),
            x_desc: "epoch".into(),
            y_desc: format!("mean x, y, z error (cm{})", y_scale.note()),
            series: vec![Series {
                name: "image + instruction → trajectory".into(),
                points: err,
            }],
            x_range: None,
            y_range: None,
            x_labels,
            y_scale,
            legend_at: SeriesLabelPosition::UpperRight,
        });
    }
    charts
}

/// Write the training curve of `history` to `path`.
pub fn training_curve(path: &Path, history: &[EpochMetrics]) -> anyhow::Result<()> {
    write_png(path, &render_lines(&training_charts(history), (800, 420))?)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Pixels of `img` inside rows `rows` that are not white.
    fn inked(img: &RgbImage, rows: std::ops::Range<u32>) -> usize {
        img.enumerate_pixels()
            .filter(|(_, y, p)| rows.contains(y) && p.0 != [255, 255, 255])
            .count()
    }

    fn history() -> Vec<EpochMetrics> {
        (0..5)
            .map(|e| EpochMetrics {
                epoch: e,
                train_loss: 100.0 / (e + 1) as f64,
                val_loss: 120.0 / (e + 1) as f64,
                parts: vec![("traj".into(), 10.0 / (e + 1) as f64), ("kl".into(), 0.5)],
                val_traj_err_m: Some(0.2 / (e + 1) as f64),
                samples_per_s: 1.0,
            })
            .collect()
    }

    fn unlabelled(mut c: LineChart) -> LineChart {
        c.title.clear();
        c.x_desc.clear();
        c.y_desc.clear();
        c.series.iter_mut().for_each(|s| s.name.clear());
        c
    }

    #[test]
    fn the_embedded_font_draws_titles_and_labels() {
        let chart = training_charts(&history()).remove(0);
        let with = render_lines(std::slice::from_ref(&chart), (400, 300)).unwrap();
        let without = render_lines(&[unlabelled(chart)], (400, 300)).unwrap();
        assert_ne!(with, without);
        // The title band (above the plot area) has ink only when there is a title.
        assert!(inked(&with, 0..30) > 20);
        assert_eq!(inked(&without, 0..14), 0);
    }

    #[test]
    fn the_training_curve_has_every_part_and_the_error_on_log_axes() {
        let charts = training_charts(&history());
        assert_eq!(charts.len(), 2);
        let names: Vec<&str> = charts[0].series.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(
            names,
            ["train loss", "validation loss", "train traj", "train kl"]
        );
        // Losses from 0.5 to 120 span far more than 20x; the error 4 to 20 cm does not.
        assert_eq!(
            (charts[0].y_scale, charts[1].y_scale),
            (Scale::Log, Scale::Linear)
        );
        assert_eq!(charts[1].series[0].points[0], (1.0, 20.0));
        let img = render_lines(&charts, (500, 300)).unwrap();
        assert_eq!(img.dimensions(), (500, 600));
        let blank: Vec<LineChart> = charts.into_iter().map(unlabelled).collect();
        assert_ne!(img, render_lines(&blank, (500, 300)).unwrap());
    }

    #[test]
    fn negative_losses_of_very_different_sizes_get_a_signed_log_axis() {
        let mut h = history();
        h.iter_mut().for_each(|e| e.parts[0].1 = -40_000.0);
        let charts = training_charts(&h);
        assert_eq!(charts[0].y_scale, Scale::SignedLog);
        assert!((signed_exp(signed_log(-40_000.0)) + 40_000.0).abs() < 1e-6);
        assert_eq!(tick(&signed_exp(-5.0)), "-10k");
        assert_eq!(signed_exp(signed_log(0.5)), 0.5);
        // Of one size, they stay linear.
        assert_eq!(
            Scale::for_values([-3.0, -2.0, 1.0].into_iter()),
            Scale::Linear
        );
        // A NaN validation loss (no validation rows) is left out, not drawn.
        h.iter_mut().for_each(|e| e.val_loss = f64::NAN);
        assert!(render_lines(&training_charts(&h), (300, 200)).is_ok());
    }
}
