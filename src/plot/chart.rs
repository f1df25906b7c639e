//! What every figure is drawn with: series, panels, the chart macro shared by every kind of
//! axis, and the PNG writers.

use super::axes::{bounds, log_tick_label, log_x_tick_label, tick_label};
use super::font::ensure_font;
use anyhow::{anyhow, Context, Result};
use plotters::prelude::*;
use std::path::Path;

pub(super) const GREEN: RGBColor = RGBColor(0, 140, 0);

/// Mesh, one line or set of markers per series (points passing `$keep`), legend in the upper
/// right (the panel's range leaves head room for it, [`bounds`]): shared by every chart kind,
/// whatever its coordinate types (linear or log axes).
macro_rules! draw_chart {
    ($chart:expr, $x_label:expr, $y_label:expr, $series:expr, $keep:expr, $y_fmt:expr) => {
        draw_chart!(
            $chart,
            $x_label,
            $y_label,
            $series,
            $keep,
            $y_fmt,
            |v: &f64| tick_label(*v, 0.0)
        )
    };
    ($chart:expr, $x_label:expr, $y_label:expr, $series:expr, $keep:expr, $y_fmt:expr, $x_fmt:expr) => {{
        let mut chart = $chart.map_err(|e| anyhow!("{e}"))?;
        chart
            .configure_mesh()
            .x_desc($x_label)
            .y_desc($y_label)
            .label_style(("sans-serif", 14))
            .x_label_formatter(&$x_fmt)
            .y_label_formatter(&$y_fmt)
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
        for s in $series {
            let color = s.color;
            let points = s.points.iter().copied().filter($keep);
            let drawn = match s.kind {
                SeriesKind::Line => chart
                    .draw_series(LineSeries::new(points, color.stroke_width(s.width)))
                    .map_err(|e| anyhow!("{e}"))?,
                SeriesKind::Dashed => chart
                    .draw_series(DashedLineSeries::new(points, 8, 6, color.stroke_width(2)))
                    .map_err(|e| anyhow!("{e}"))?,
                SeriesKind::Points => chart
                    .draw_series(points.map(|p| Circle::new(p, 3, color.filled())))
                    .map_err(|e| anyhow!("{e}"))?,
            };
            if s.label.is_empty() {
                continue;
            }
            match s.kind {
                SeriesKind::Points => drawn
                    .label(s.label.as_str())
                    .legend(move |(x, y)| Circle::new((x + 10, y), 3, color.filled())),
                _ => drawn.label(s.label.as_str()).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                }),
            };
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
    }};
}

/// How a series is drawn.
#[derive(Clone, Copy, PartialEq)]
pub enum SeriesKind {
    /// A line through the points.
    Line,
    /// A dashed line (a limit: the deadline).
    Dashed,
    /// One marker per point (events: deadline misses, safe-state periods).
    Points,
}

/// One curve of a panel.
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    pub color: RGBColor,
    pub kind: SeriesKind,
    /// Line width [px]: 2, or 1 for jagged data (thick zig-zags grow miter spikes).
    pub width: u32,
}

impl Series {
    /// A line.
    pub fn new(label: impl Into<String>, points: Vec<(f64, f64)>, color: RGBColor) -> Self {
        Self {
            label: label.into(),
            points,
            color,
            kind: SeriesKind::Line,
            width: 2,
        }
    }

    /// The same, drawn 1 px wide (latency per period: a thick zig-zag draws spikes past the
    /// axis at its sharp turns).
    pub fn thin(self) -> Self {
        Self { width: 1, ..self }
    }

    /// Markers, one per point.
    pub fn markers(label: impl Into<String>, points: Vec<(f64, f64)>, color: RGBColor) -> Self {
        Self {
            kind: SeriesKind::Points,
            ..Self::new(label, points, color)
        }
    }

    /// A dashed line.
    pub fn dashed(label: impl Into<String>, points: Vec<(f64, f64)>, color: RGBColor) -> Self {
        Self {
            kind: SeriesKind::Dashed,
            ..Self::new(label, points, color)
        }
    }
}

/// One panel: title, axis labels, curves; `log_y` for a log-scale y axis.
pub struct Panel<'a> {
    pub title: String,
    pub x_label: &'a str,
    pub y_label: &'a str,
    pub series: Vec<Series>,
    pub log_y: bool,
}

/// Height of a figure's own title above its panels.
pub(super) const FIGURE_TITLE_HEIGHT: u32 = 40;

/// Panels stacked vertically into one PNG, under a figure title if given.
pub fn write_png_titled(
    path: &Path,
    title: Option<&str>,
    panels: &[Panel],
    width: u32,
) -> Result<()> {
    ensure_font()?;
    let top = if title.is_some() {
        FIGURE_TITLE_HEIGHT
    } else {
        0
    };
    let height = 300 * panels.len() as u32 + top;
    let root = BitMapBackend::new(path, (width, height)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let root = match title {
        Some(t) => root
            .titled(t, ("sans-serif", 22))
            .map_err(|e| anyhow!("{e}"))?,
        None => root,
    };
    let areas = root.split_evenly((panels.len(), 1));
    for (area, panel) in areas.iter().zip(panels) {
        let (x0, x1, y0, y1) = bounds(panel);
        let mut builder = ChartBuilder::on(area);
        builder
            .caption(panel.title.as_str(), ("sans-serif", 20))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(70);
        let keep =
            |&(x, y): &(f64, f64)| x.is_finite() && y.is_finite() && (!panel.log_y || y > 0.0);
        // Ticks: about 10 per axis; decimals from that step.
        let step = (y1 - y0) / 10.0;
        if panel.log_y {
            draw_chart!(
                builder.build_cartesian_2d(x0..x1, (y0..y1).log_scale()),
                panel.x_label,
                panel.y_label,
                &panel.series,
                keep,
                |v: &f64| log_tick_label(*v)
            );
        } else {
            draw_chart!(
                builder.build_cartesian_2d(x0..x1, y0..y1),
                panel.x_label,
                panel.y_label,
                &panel.series,
                keep,
                |v: &f64| tick_label(*v, step)
            );
        }
    }
    root.present()
        .map_err(|e| anyhow!("{e}"))
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// Every n-th point, so that a 10 s run at 1 kHz plots quickly.
pub fn decimate(points: impl Iterator<Item = (f64, f64)>, every: usize) -> Vec<(f64, f64)> {
    points.step_by(every.max(1)).collect()
}

/// Latency distributions as survival curves P(latency > x) on log-log axes: the tail, which is
/// what a deadline cares about, is visible down to 1 sample in a million. `heading`, if given,
/// goes above the chart's title (the machine it ran on, say).
pub fn write_ccdf_png(
    path: &Path,
    title: &str,
    heading: Option<&str>,
    series: &[Series],
) -> Result<()> {
    ensure_font()?;
    let top = if heading.is_some() {
        FIGURE_TITLE_HEIGHT
    } else {
        0
    };
    let root = BitMapBackend::new(path, (1000, 600 + top)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let root = match heading {
        Some(t) => root
            .titled(t, ("sans-serif", 22))
            .map_err(|e| anyhow!("{e}"))?,
        None => root,
    };
    let (mut x0, mut x1, mut y0) = (f64::INFINITY, 0.0f64, 1.0f64);
    for s in series {
        for &(x, y) in &s.points {
            if x > 0.0 && y > 0.0 {
                x0 = x0.min(x);
                x1 = x1.max(x);
                y0 = y0.min(y);
            }
        }
    }
    if !x0.is_finite() {
        (x0, x1) = (1.0, 10.0);
    }
    let mut builder = ChartBuilder::on(&root);
    builder
        .caption(title, ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(70);
    draw_chart!(
        builder.build_cartesian_2d(
            (x0 / 1.2..x1 * 1.2).log_scale(),
            (y0 / 2.0..1.5).log_scale()
        ),
        "latency [us]",
        "P(latency >= x)",
        series,
        |&(x, y): &(f64, f64)| x > 0.0 && y > 0.0,
        |v: &f64| log_tick_label(*v),
        |v: &f64| log_x_tick_label(*v)
    );
    root.present()
        .map_err(|e| anyhow!("{e}"))
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}
