//! The lab's charts: accuracy against the reach threshold (the paper's Fig. 4) for one or more
//! models, and the experiment's accuracies beside the paper's as bars. They are drawn with the
//! chart pieces of [`crate::plot`] (the embedded font, line charts, colours).

use std::path::Path;

use image::RgbImage;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::plot::{
    canvas, render_lines, tick, write_png, Area, LineChart, Scale, Series, COLOURS, SANS,
};

/// The reach-threshold curve (paper Fig. 4): per model, the share of test scenes whose grasp
/// point came within each distance of the target. `curves`: (model name, (threshold m, fraction)).
pub fn reach_chart(title: &str, curves: &[(String, Vec<(f32, f64)>)]) -> LineChart {
    let widest = curves
        .iter()
        .flat_map(|(_, c)| c.iter().map(|p| p.0))
        .fold(0.01f32, f32::max);
    LineChart {
        title: title.into(),
        x_desc: "distance threshold (cm)".into(),
        y_desc: "test scenes reached within it (%)".into(),
        series: curves
            .iter()
            .map(|(name, c)| Series {
                name: name.clone(),
                points: c
                    .iter()
                    .map(|&(th, f)| (100.0 * th as f64, 100.0 * f))
                    .collect(),
            })
            .collect(),
        // From 0 cm, the distance no model can be nearer than.
        x_range: Some((0.0, 100.0 * f64::from(widest))),
        y_range: Some((0.0, 102.0)),
        x_labels: 10,
        y_scale: Scale::Linear,
        legend_at: SeriesLabelPosition::LowerRight,
    }
}

/// Write the reach-threshold curves of `curves` to `path`.
pub fn reach_curves(
    path: &Path,
    title: &str,
    curves: &[(String, Vec<(f32, f64)>)],
) -> anyhow::Result<()> {
    write_png(
        path,
        &render_lines(&[reach_chart(title, curves)], (800, 500))?,
    )
}

/// Horizontal grouped bars: one row per label, one bar per kind, values in %.
#[derive(Debug, Clone)]
pub struct BarChart {
    pub title: String,
    pub x_desc: String,
    /// The legend: what each bar of a row is.
    pub kinds: Vec<String>,
    /// (row label, one value per kind; None where that side has no number).
    pub rows: Vec<(String, Vec<Option<f64>>)>,
}

impl BarChart {
    /// Render at `width`, as tall as the rows need.
    pub fn render(&self, width: u32) -> anyhow::Result<RgbImage> {
        let bar_px = 11;
        let row_px = bar_px * self.kinds.len().max(1) as u32 + 10;
        let height = 150 + row_px * self.rows.len().max(1) as u32;
        canvas((width, height), |root| {
            root.fill(&WHITE)?;
            self.draw(root)
        })
    }

    fn draw(&self, root: &Area) -> anyhow::Result<()> {
        let n = self.rows.len().max(1) as f64;
        let mut chart = ChartBuilder::on(root)
            .caption(&self.title, (SANS, 20))
            .margin(14)
            .x_label_area_size(44)
            .y_label_area_size(250)
            // Room right of 100 % for the legend, so it covers no bar.
            .build_cartesian_2d(0.0..140.0, 0.0..n)?;
        let percent = |v: &f64| if *v > 100.0 { String::new() } else { tick(v) };
        chart
            .configure_mesh()
            .x_desc(&self.x_desc)
            .y_labels(0)
            .disable_y_mesh()
            .disable_x_mesh()
            .x_label_formatter(&percent)
            .label_style((SANS, 13))
            .axis_desc_style((SANS, 15))
            .light_line_style(WHITE)
            .draw()?;
        // Row i from the top spans y in (n - i - 1, n - i); its bars share the middle 80 %.
        let kinds = self.kinds.len().max(1) as f64;
        for (k, kind) in self.kinds.iter().enumerate() {
            let colour = COLOURS[k % COLOURS.len()];
            let bars = self.rows.iter().enumerate().filter_map(|(i, (_, v))| {
                let value = (*v.get(k)?)?;
                let top = n - i as f64 - 0.1 - 0.8 * k as f64 / kinds;
                Some(Rectangle::new(
                    [(0.0, top), (value.clamp(0.0, 100.0), top - 0.8 / kinds)],
                    colour.filled(),
                ))
            });
            chart.draw_series(bars)?.label(kind).legend(move |(x, y)| {
                Rectangle::new([(x, y - 5), (x + 12, y + 5)], colour.filled())
            });
        }
        let label = TextStyle::from((SANS, 13)).pos(Pos::new(HPos::Right, VPos::Center));
        for (i, (name, _)) in self.rows.iter().enumerate() {
            let (x, y) = chart.backend_coord(&(0.0, n - i as f64 - 0.5));
            root.draw(&Text::new(name.as_str(), (x - 8, y), &label))?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font((SANS, 13))
            .draw()?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bars_draw_their_row_labels_and_grow_with_the_rows() {
        let chart = BarChart {
            title: "Ours beside the paper".into(),
            x_desc: "accuracy (%)".into(),
            kinds: vec!["ours".into(), "paper".into()],
            rows: vec![
                (
                    "reach-fixed mvae sigma".into(),
                    vec![Some(100.0), Some(100.0)],
                ),
                ("reach-random mvae sigma".into(), vec![Some(40.0), None]),
            ],
        };
        let img = chart.render(600).unwrap();
        let mut blank = chart.clone();
        blank.rows.iter_mut().for_each(|r| r.0.clear());
        let no_labels = blank.render(600).unwrap();
        assert_eq!(img.dimensions(), no_labels.dimensions());
        // The row labels sit left of the plot area: ink there only with labels.
        let left = |img: &RgbImage| {
            img.enumerate_pixels()
                .filter(|(x, y, p)| *x < 200 && (40..140).contains(y) && p.0 != [255; 3])
                .count()
        };
        assert!(left(&img) > 50 && left(&no_labels) == 0);
        let mut more = chart.clone();
        more.rows
            .push(("left-fixed mvae sigma".into(), vec![None, Some(100.0)]));
        assert!(more.render(600).unwrap().height() > img.height());
    }
}
