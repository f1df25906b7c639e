//! Figures of `replay` and `compare`: overlays of two runs (tracking error, u, ρ̂/ε̂, the
//! first run's misses marked) and the sweep's line plot or heat maps. Same style and font as
//! src/plot.rs.

use crate::plot::{decimate, ensure_font, write_png_titled, Panel, Series};
use anyhow::{anyhow, Result};
use fuzzyloop_engine::LogRow;
use fuzzyloop_replay::metrics::Metrics;
use fuzzyloop_replay::sweep::{Axis, Point};
use fuzzyloop_samples::STATE_FLAG_COMMAND_MISSED;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

const ORANGE: RGBColor = RGBColor(230, 120, 0);

fn jname<const N: usize>(base: &str, j: usize) -> String {
    if N == 1 {
        base.to_string()
    } else {
        format!("{base}_{}", j + 1)
    }
}

fn series<const N: usize>(
    rows: &[LogRow<N>],
    f: impl Fn(&LogRow<N>) -> Option<f64>,
) -> Vec<(f64, f64)> {
    decimate(
        rows.iter().filter_map(|r| f(r).map(|v| (r.t, v))),
        (rows.len() / 2500).max(1),
    )
}

/// The periods of `rows` flagged COMMAND_MISSED, at the value `f` gives there (a missed
/// period without a command is marked at the last value before it).
fn misses<const N: usize>(
    rows: &[LogRow<N>],
    f: impl Fn(&LogRow<N>) -> Option<f64>,
) -> Vec<(f64, f64)> {
    let mut last = None;
    let mut out = Vec::new();
    for r in rows {
        let v = f(r).or(last);
        last = v;
        let missed = r
            .timing
            .is_some_and(|t| t.plant_flags & STATE_FLAG_COMMAND_MISSED != 0);
        if let (true, Some(v)) = (missed, v) {
            out.push((r.t, v));
        }
    }
    out
}

/// `tracking_error.png`, `u.png` and `bounds.png` in `dir`: run `a` (blue) against run `b`
/// (red), one panel per joint, `a`'s misses marked (orange) on its own curve.
pub fn overlays<const N: usize>(
    dir: &Path,
    title: &str,
    la: &str,
    a: &[LogRow<N>],
    lb: &str,
    b: &[LogRow<N>],
) -> Result<Vec<PathBuf>> {
    let panel = |title: String, y_label, series| Panel {
        title,
        x_label: "t [s]",
        y_label,
        series,
        log_y: false,
    };
    let overlay = |get: &dyn Fn(&LogRow<N>) -> Option<f64>, what: &str| {
        let mut s = vec![
            Series::new(format!("{what} {la}"), series(a, get), BLUE),
            Series::new(format!("{what} {lb}"), series(b, get), RED).thin(),
        ];
        let m = misses(a, get);
        if !m.is_empty() {
            s.push(Series::markers(
                format!("missed periods of {la} ({})", m.len()),
                m,
                ORANGE,
            ));
        }
        s
    };
    let mut out = Vec::new();
    let p = dir.join("tracking_error.png");
    let panels: Vec<Panel> = (0..N)
        .map(|j| {
            let e = format!("{} - {}", jname::<N>("q", j), jname::<N>("q_d", j));
            panel(
                format!("Tracking error {e}"),
                "rad",
                overlay(&|r: &LogRow<N>| r.error().map(|e| e[j]), &e),
            )
        })
        .collect();
    write_png_titled(&p, Some(title), &panels, 1100)?;
    out.push(p);
    let p = dir.join("u.png");
    let panels: Vec<Panel> = (0..N)
        .map(|j| {
            let u = jname::<N>("u", j);
            panel(
                format!("Control input {u}"),
                "Nm",
                overlay(&|r: &LogRow<N>| r.command.map(|c| c.u[j]), &u),
            )
        })
        .collect();
    write_png_titled(&p, Some(title), &panels, 1100)?;
    out.push(p);
    let p = dir.join("bounds.png");
    let panels = vec![
        panel(
            "Weight bound estimate rho_hat (4.21)".into(),
            "",
            overlay(&|r: &LogRow<N>| r.command.map(|c| c.rho_hat), "rho_hat"),
        ),
        panel(
            "Approximation bound estimate eps_hat (4.22)".into(),
            "",
            overlay(&|r: &LogRow<N>| r.command.map(|c| c.eps_hat), "eps_hat"),
        ),
    ];
    write_png_titled(&p, Some(title), &panels, 1100)?;
    out.push(p);
    Ok(out)
}

/// A figure of a sweep: its name, unit, and what it shows of a point.
type Figure = (String, String, Box<dyn Fn(&Metrics) -> Option<f64>>);

/// What the sweep figures show.
fn figures<const N: usize>() -> Vec<Figure> {
    let mut f: Vec<Figure> = (0..N)
        .map(|j| {
            (
                if N == 1 {
                    "RMS tracking error after 2 s".to_string()
                } else {
                    format!("RMS tracking error after 2 s, joint {}", j + 1)
                },
                "rad".to_string(),
                Box::new(move |m: &Metrics| m.rms_error_rad.get(j).copied().flatten())
                    as Box<dyn Fn(&Metrics) -> Option<f64>>,
            )
        })
        .collect();
    f.push((
        "max |u|".into(),
        "Nm".into(),
        Box::new(|m: &Metrics| Some(m.max_abs_u())),
    ));
    f
}

/// One key: `sweep.png`, one panel per figure against the key, the recorded setting dashed.
/// Two keys: `sweep_<figure>.png` heat maps with the recorded setting circled. More keys:
/// no figure (the table has them).
pub fn sweep_figures<const N: usize>(
    dir: &Path,
    title: &str,
    axes: &[Axis],
    points: &[Point],
) -> Result<Vec<PathBuf>> {
    match axes {
        [a] => {
            let figs = figures::<N>();
            let panels: Vec<Panel> = figs
                .iter()
                .map(|(name, unit, f)| {
                    let pts: Vec<(f64, f64)> = points
                        .iter()
                        .filter_map(|p| f(&p.metrics).map(|v| (p.values[0], v)))
                        .collect();
                    let mut s = vec![Series::new(name.clone(), pts.clone(), BLUE)];
                    s.push(Series::markers("", pts.clone(), BLUE));
                    if let Some(r) = a.recorded {
                        let lo = pts.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
                        let hi = pts.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
                        if lo.is_finite() {
                            s.push(Series::dashed(
                                format!("recorded {} = {r}", a.key),
                                vec![(r, lo), (r, hi)],
                                RED,
                            ));
                        }
                    }
                    Panel {
                        title: format!("{name} vs {}", a.key),
                        x_label: a.key.as_str(),
                        y_label: unit.as_str(),
                        series: s,
                        log_y: false,
                    }
                })
                .collect();
            let p = dir.join("sweep.png");
            write_png_titled(&p, Some(title), &panels, 1000)?;
            Ok(vec![p])
        }
        [x, y] => {
            let mut out = Vec::new();
            for (i, (name, unit, f)) in figures::<N>().into_iter().enumerate() {
                let file = if i < N {
                    if N == 1 {
                        "sweep_rms.png".to_string()
                    } else {
                        format!("sweep_rms_{}.png", i + 1)
                    }
                } else {
                    "sweep_max_u.png".to_string()
                };
                let p = dir.join(file);
                let recorded = match (x.recorded, y.recorded) {
                    (Some(rx), Some(ry)) => {
                        format!(" (red circle: recorded {}={rx}, {}={ry})", x.key, y.key)
                    }
                    _ => String::new(),
                };
                heat_map(&p, &format!("{name} [{unit}]{recorded}"), x, y, points, &*f)?;
                out.push(p);
            }
            Ok(out)
        }
        _ => {
            println!(
                "  (no figure for a grid of {} keys: see sweep.csv)",
                axes.len()
            );
            Ok(Vec::new())
        }
    }
}

/// Blue (low) → yellow (high).
fn color(t: f64) -> RGBColor {
    let t = t.clamp(0.0, 1.0);
    let lerp = |a: f64, b: f64| (a + (b - a) * t) as u8;
    RGBColor(lerp(40.0, 250.0), lerp(60.0, 220.0), lerp(160.0, 30.0))
}

fn heat_map(
    path: &Path,
    title: &str,
    x: &Axis,
    y: &Axis,
    points: &[Point],
    f: &dyn Fn(&Metrics) -> Option<f64>,
) -> Result<()> {
    ensure_font()?;
    let e = |e: &dyn std::fmt::Display| anyhow!("{e}");
    let root = BitMapBackend::new(path, (1000, 820)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| e(&x))?;
    let (main, bar) = root.split_horizontally(880);
    let vals: Vec<f64> = points.iter().filter_map(|p| f(&p.metrics)).collect();
    let lo = vals.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = vals.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let span = if hi > lo { hi - lo } else { 1.0 };
    // Cell edges halfway between grid values.
    let edges = |v: &[f64]| -> Vec<f64> {
        let n = v.len();
        let step = if n > 1 {
            (v[n - 1] - v[0]) / (n - 1) as f64
        } else {
            1.0
        };
        (0..=n).map(|i| v[0] + (i as f64 - 0.5) * step).collect()
    };
    let (ex, ey) = (edges(&x.values), edges(&y.values));
    let (x0, x1) = (ex[0].min(ex[ex.len() - 1]), ex[0].max(ex[ex.len() - 1]));
    let (y0, y1) = (ey[0].min(ey[ey.len() - 1]), ey[0].max(ey[ey.len() - 1]));
    let mut chart = ChartBuilder::on(&main)
        .caption(title, ("sans-serif", 18))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(80)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(|x| e(&x))?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(x.key.as_str())
        .y_desc(y.key.as_str())
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|x| e(&x))?;
    let ny = y.values.len();
    let show_text = x.values.len() <= 12 && ny <= 16;
    for (i, p) in points.iter().enumerate() {
        let (ix, iy) = (i / ny, i % ny);
        let v = f(&p.metrics);
        let c = v.map_or(RGBColor(200, 200, 200), |v| color((v - lo) / span));
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(ex[ix], ey[iy]), (ex[ix + 1], ey[iy + 1])],
                c.filled(),
            )))
            .map_err(|x| e(&x))?;
        if show_text {
            let text = v.map_or("none".into(), |v| format!("{v:.3e}"));
            chart
                .draw_series(std::iter::once(Text::new(
                    text,
                    (p.values[0], p.values[1]),
                    ("sans-serif", 12).into_font().color(&BLACK).pos(
                        plotters::style::text_anchor::Pos::new(
                            plotters::style::text_anchor::HPos::Center,
                            plotters::style::text_anchor::VPos::Center,
                        ),
                    ),
                )))
                .map_err(|x| e(&x))?;
        }
    }
    if let (Some(rx), Some(ry)) = (x.recorded, y.recorded) {
        chart
            .draw_series(std::iter::once(Circle::new(
                (rx, ry),
                12,
                RED.stroke_width(3),
            )))
            .map_err(|x| e(&x))?;
    }
    // The colour bar.
    let mut bar_chart = ChartBuilder::on(&bar)
        .margin_top(50)
        .margin_bottom(60)
        .margin_right(10)
        .y_label_area_size(0)
        .right_y_label_area_size(70)
        .build_cartesian_2d(0.0..1.0, lo..(lo + span))
        .map_err(|x| e(&x))?;
    bar_chart
        .configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .label_style(("sans-serif", 12))
        .y_label_formatter(&|v: &f64| format!("{v:.2e}"))
        .draw()
        .map_err(|x| e(&x))?;
    let steps = 100;
    bar_chart
        .draw_series((0..steps).map(|i| {
            let a = lo + span * i as f64 / steps as f64;
            let b = lo + span * (i + 1) as f64 / steps as f64;
            Rectangle::new(
                [(0.0, a), (1.0, b)],
                color(i as f64 / steps as f64).filled(),
            )
        }))
        .map_err(|x| e(&x))?;
    root.present().map_err(|x| e(&x))?;
    Ok(())
}
