//! PNG plots with plotters. Text needs a TrueType font: DejaVu Sans from the system
//! (Debian's fonts-dejavu-core), or the file named by FUZZYLOOP_FONT.

use anyhow::{anyhow, Context, Result};
use plotters::prelude::*;
use std::path::Path;
use std::sync::OnceLock;

const FONT_CANDIDATES: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
];

fn ensure_font() -> Result<()> {
    static FONT: OnceLock<std::result::Result<(), String>> = OnceLock::new();
    FONT.get_or_init(|| {
        let env = std::env::var("FUZZYLOOP_FONT").ok();
        let paths: Vec<&str> = env.as_deref().into_iter().chain(FONT_CANDIDATES.iter().copied()).collect();
        for p in &paths {
            if let Ok(bytes) = std::fs::read(p) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                return plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
                    .map_err(|_| format!("{p} is not a usable TrueType font"));
            }
        }
        Err(format!(
            "no font for plot labels: tried {}; install one (apt-get install fonts-dejavu-core) or set FUZZYLOOP_FONT",
            paths.join(", ")
        ))
    })
    .clone()
    .map_err(|e| anyhow!(e))
}

/// Mesh, one line per series (points passing `$keep`), legend: shared by every chart kind,
/// whatever its coordinate types (linear or log axes).
macro_rules! draw_chart {
    ($chart:expr, $x_label:expr, $y_label:expr, $series:expr, $keep:expr) => {{
        let mut chart = $chart.map_err(|e| anyhow!("{e}"))?;
        chart
            .configure_mesh()
            .x_desc($x_label)
            .y_desc($y_label)
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
        for s in $series {
            let color = s.color;
            chart
                .draw_series(LineSeries::new(
                    s.points.iter().copied().filter($keep),
                    color.stroke_width(2),
                ))
                .map_err(|e| anyhow!("{e}"))?
                .label(s.label)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .draw()
            .map_err(|e| anyhow!("{e}"))?;
    }};
}

/// One curve of a panel.
pub struct Series<'a> {
    pub label: &'a str,
    pub points: Vec<(f64, f64)>,
    pub color: RGBColor,
}

/// One panel: title, axis labels, curves; `log_y` for a log-scale y axis.
pub struct Panel<'a> {
    pub title: &'a str,
    pub x_label: &'a str,
    pub y_label: &'a str,
    pub series: Vec<Series<'a>>,
    pub log_y: bool,
}

fn bounds(panel: &Panel) -> (f64, f64, f64, f64) {
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for s in &panel.series {
        for &(x, y) in &s.points {
            if !(x.is_finite() && y.is_finite()) || (panel.log_y && y <= 0.0) {
                continue;
            }
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
    }
    if !x0.is_finite() {
        return (
            0.0,
            1.0,
            if panel.log_y { 1.0 } else { 0.0 },
            if panel.log_y { 10.0 } else { 1.0 },
        );
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    if panel.log_y {
        (x0, x1, y0 / 1.5, y1 * 1.5)
    } else {
        let pad = ((y1 - y0) * 0.05).max(1e-12);
        (x0, x1, y0 - pad, y1 + pad)
    }
}

/// Panels stacked vertically into one PNG.
pub fn write_png(path: &Path, panels: &[Panel], width: u32) -> Result<()> {
    ensure_font()?;
    let height = 300 * panels.len() as u32;
    let root = BitMapBackend::new(path, (width, height)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let areas = root.split_evenly((panels.len(), 1));
    for (area, panel) in areas.iter().zip(panels) {
        let (x0, x1, y0, y1) = bounds(panel);
        let mut builder = ChartBuilder::on(area);
        builder
            .caption(panel.title, ("sans-serif", 20))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(70);
        let keep =
            |&(x, y): &(f64, f64)| x.is_finite() && y.is_finite() && (!panel.log_y || y > 0.0);
        if panel.log_y {
            draw_chart!(
                builder.build_cartesian_2d(x0..x1, (y0..y1).log_scale()),
                panel.x_label,
                panel.y_label,
                &panel.series,
                keep
            );
        } else {
            draw_chart!(
                builder.build_cartesian_2d(x0..x1, y0..y1),
                panel.x_label,
                panel.y_label,
                &panel.series,
                keep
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
/// what a deadline cares about, is visible down to 1 sample in a million.
pub fn write_ccdf_png(path: &Path, title: &str, series: &[Series]) -> Result<()> {
    ensure_font()?;
    let root = BitMapBackend::new(path, (1000, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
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
        "P(latency > x)",
        series,
        |&(x, y): &(f64, f64)| x > 0.0 && y > 0.0
    );
    root.present()
        .map_err(|e| anyhow!("{e}"))
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}
