//! PNG plots with plotters: the log plots in the layout of the paper's Figs 1–4 (from the
//! rows of a simulation or of a run's log, for any n), and the benchmark's charts. Text needs
//! a TrueType font: DejaVu Sans from the system (Debian's fonts-dejavu-core), or the file
//! named by FUZZYLOOP_FONT.

use anyhow::{anyhow, Context, Result};
use fuzzyloop_config::LawKind;
use fuzzyloop_engine::log::{CommandColumns, StateColumns};
use fuzzyloop_engine::LogRow;
use plotters::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

const GREEN: RGBColor = RGBColor(0, 140, 0);

const FONT_CANDIDATES: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
];

pub(crate) fn ensure_font() -> Result<()> {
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

/// Mesh, one line or set of markers per series (points passing `$keep`), legend in the upper
/// right (the panel's range leaves head room for it, [`bounds`]): shared by every chart kind,
/// whatever its coordinate types (linear or log axes).
macro_rules! draw_chart {
    ($chart:expr, $x_label:expr, $y_label:expr, $series:expr, $keep:expr, $y_fmt:expr) => {{
        let mut chart = $chart.map_err(|e| anyhow!("{e}"))?;
        chart
            .configure_mesh()
            .x_desc($x_label)
            .y_desc($y_label)
            .label_style(("sans-serif", 14))
            .x_label_formatter(&|v: &f64| tick_label(*v, 0.0))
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

/// A tick label with as many decimals as the axis step needs, and never "-0.0": a value that
/// rounds to zero is written "0".
fn tick_label(v: f64, step: f64) -> String {
    let decimals = if step > 0.0 && step.is_finite() {
        (-step.log10().floor()).clamp(0.0, 8.0) as usize
    } else if v.abs() >= 10.0 {
        // The x axes: seconds (one decimal is enough) or microseconds (none).
        0
    } else {
        1
    };
    let text = format!("{v:.decimals$}");
    if text
        .trim_start_matches('-')
        .chars()
        .all(|c| c == '0' || c == '.')
    {
        "0".into()
    } else {
        text
    }
}

/// A tick label of a log axis: plain down to 0.01, then 1e-3, 1e-4 ... (a row of zeros
/// cannot be read).
fn log_tick_label(v: f64) -> String {
    if v >= 0.01 || v <= 0.0 {
        tick_label(v, v.abs().max(1e-12) / 10.0)
    } else {
        format!("{v:.0e}")
    }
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
    // The x axis ends on a tick: a 10 s run logs t = 0 … 9.999 s, and an axis ending there
    // labels 9 last, as if the run were 9 s long.
    let step = nice_step((x1 - x0) / 10.0);
    x1 = x0 + ((x1 - x0) / step - 1e-6).ceil().max(1.0) * step;
    // Head room above the data for the legend (upper right), so it does not cover curves.
    let legend_rows = panel.series.iter().filter(|s| !s.label.is_empty()).count() as f64;
    if panel.log_y {
        let decades = (y1 / y0).log10().max(1.0);
        (
            x0,
            x1,
            y0 / 1.5,
            y1 * 10f64.powf(decades * 0.2 * legend_rows + 0.1),
        )
    } else {
        let span = (y1 - y0).max(y1.abs().max(y0.abs()) * 1e-3).max(1e-12);
        let pad = span * 0.05;
        (x0, x1, y0 - pad, y1 + pad + span * 0.2 * legend_rows)
    }
}

/// 1, 2 or 5 times a power of ten, at least `raw`: a step of round tick labels.
fn nice_step(raw: f64) -> f64 {
    if !(raw.is_finite() && raw > 0.0) {
        return 1.0;
    }
    let p = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * p)
        .find(|&v| v >= raw * (1.0 - 1e-9))
        .unwrap_or(10.0 * p)
}

/// Panels stacked vertically into one PNG.
pub fn write_png(path: &Path, panels: &[Panel], width: u32) -> Result<()> {
    write_png_titled(path, None, panels, width)
}

/// Height of a figure's own title above its panels.
const FIGURE_TITLE_HEIGHT: u32 = 40;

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
        "P(latency >= x)",
        series,
        |&(x, y): &(f64, f64)| x > 0.0 && y > 0.0,
        |v: &f64| log_tick_label(*v)
    );
    root.present()
        .map_err(|e| anyhow!("{e}"))
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// The name of joint `j` (0-based) of a per-joint quantity, as the log's columns have it:
/// `q` for n = 1, `q_1 … q_n` otherwise.
fn joint_name<const N: usize>(base: &str, j: usize) -> String {
    if N == 1 {
        base.to_string()
    } else {
        format!("{base}_{}", j + 1)
    }
}

/// A panel title, with the joint for n > 1.
fn joint_title<const N: usize>(title: &str, j: usize) -> String {
    if N == 1 {
        title.to_string()
    } else {
        format!("{title}, joint {}", j + 1)
    }
}

/// Curves of the rows of a log, every `every`-th point: the state's columns from every row,
/// the controller's from the rows that have a command (in a run's log, a period without one
/// leaves a gap).
struct Columns<'r, const N: usize> {
    rows: &'r [LogRow<N>],
    every: usize,
}

impl<const N: usize> Columns<'_, N> {
    fn state(&self, f: impl Fn(&StateColumns<N>) -> f64) -> Vec<(f64, f64)> {
        decimate(self.rows.iter().map(|r| (r.t, f(&r.state))), self.every)
    }

    fn command(&self, f: impl Fn(&LogRow<N>, &CommandColumns<N>) -> f64) -> Vec<(f64, f64)> {
        decimate(
            self.rows
                .iter()
                .filter_map(|r| r.command.as_ref().map(|c| (r.t, f(r, c)))),
            self.every,
        )
    }
}

/// The name of a law in figure titles, with its equation (the law's `TITLE`).
pub fn law_title(law: LawKind) -> &'static str {
    law.title()
}

/// Where the paper-layout figures go and what they repeat.
pub struct LogFigures<'a> {
    /// Figure title: the law and where the rows come from (e.g. "baseline law (5.5), sim").
    pub heading: &'a str,
    /// In a run, `name_tracking.png` already has the tracking error and the bound estimates:
    /// leave them out here (no `name_bounds.png`, `name_friction.png` instead of
    /// `name_error_friction.png`).
    pub in_run: bool,
}

/// Figures laid out like the paper's, from the rows of a simulation or of a run's log
/// (`name_states.png`: positions, speeds, input, Figs 1–2; `name_error_friction.png`: tracking
/// error, friction vs compensation, Fig. 3; for the robust law `name_bounds.png`: ρ̂ and ε̂,
/// Fig. 4). For n > 1 each per-joint quantity gets one panel per joint.
pub fn write_log_plots<const N: usize>(
    dir: &Path,
    name: &str,
    rows: &[LogRow<N>],
    law: LawKind,
    fig: &LogFigures,
) -> Result<Vec<PathBuf>> {
    let col = Columns {
        rows,
        every: (rows.len() / 2000).max(1),
    };
    let panel = |title: String, y_label, series| Panel {
        title,
        x_label: "t [s]",
        y_label,
        series,
        log_y: false,
    };
    let mut out = Vec::new();

    let p1 = dir.join(format!("{name}_states.png"));
    let mut panels = Vec::new();
    for j in 0..N {
        panels.push(panel(
            joint_title::<N>("Position", j),
            "rad",
            vec![
                Series::new(
                    joint_name::<N>("q_d", j),
                    col.command(|_, c| c.q_d[j]),
                    BLUE,
                ),
                Series::new(joint_name::<N>("q", j), col.state(|s| s.q[j]), RED),
            ],
        ));
    }
    for j in 0..N {
        panels.push(panel(
            joint_title::<N>("Speed", j),
            "rad/s",
            vec![
                Series::new(
                    joint_name::<N>("qdot_d", j),
                    col.command(|_, c| c.qdot_d[j]),
                    BLUE,
                ),
                Series::new(joint_name::<N>("qdot", j), col.state(|s| s.qdot[j]), RED),
            ],
        ));
    }
    for j in 0..N {
        panels.push(panel(
            joint_title::<N>("Control input", j),
            "Nm",
            vec![Series::new(
                joint_name::<N>("u", j),
                col.command(|_, c| c.u[j]),
                GREEN,
            )],
        ));
    }
    write_png_titled(
        &p1,
        Some(&format!("Position, speed, input: {}", fig.heading)),
        &panels,
        1000,
    )?;
    out.push(p1);

    let p2 = dir.join(if fig.in_run {
        format!("{name}_friction.png")
    } else {
        format!("{name}_error_friction.png")
    });
    let mut panels = Vec::new();
    for j in (0..N).filter(|_| !fig.in_run) {
        let e = joint_name::<N>("q", j);
        let d = joint_name::<N>("q_d", j);
        panels.push(panel(
            format!("Tracking error {e} - {d}"),
            "rad",
            vec![Series::new(
                format!("{e} - {d}"),
                col.command(|r, c| r.state.q[j] - c.q_d[j]),
                RED,
            )],
        ));
    }
    for j in 0..N {
        let mut friction = vec![Series::new(
            if N == 1 {
                "LuGre friction F".to_string()
            } else {
                format!("LuGre friction F_{}", j + 1)
            },
            col.state(|s| s.friction[j]),
            BLUE,
        )];
        if law == LawKind::Robust {
            friction.push(Series::new(
                if N == 1 {
                    "robust terms W0 xi + u_W + u_eps".to_string()
                } else {
                    format!("robust terms (W0 xi + u_W + u_eps)_{}", j + 1)
                },
                col.command(|_, c| c.compensation[j]),
                RED,
            ));
        }
        panels.push(panel(
            // The robust terms absorb all of f(x) the known part misses (friction and any
            // model error), so the panel does not call them the friction's compensation.
            joint_title::<N>(
                if law == LawKind::Robust {
                    "Friction F and the law's robust terms (these absorb friction and model error)"
                } else {
                    "Friction F (the baseline does not compensate it)"
                },
                j,
            ),
            "Nm",
            friction,
        ));
    }
    write_png_titled(
        &p2,
        Some(&format!(
            "{}: {}",
            if fig.in_run {
                "Friction"
            } else {
                "Tracking error and friction"
            },
            fig.heading
        )),
        &panels,
        1000,
    )?;
    out.push(p2);

    if law == LawKind::Robust && !fig.in_run {
        let p3 = dir.join(format!("{name}_bounds.png"));
        write_png_titled(
            &p3,
            Some(&format!("Bound estimates: {}", fig.heading)),
            &[panel(
                "Bound estimates rho_hat, eps_hat, eqs. (4.21), (4.22)".into(),
                "",
                vec![
                    Series::new("rho_hat", col.command(|_, c| c.rho_hat), BLUE),
                    Series::new("eps_hat", col.command(|_, c| c.eps_hat), RED),
                ],
            )],
            1000,
        )?;
        out.push(p3);
    }
    Ok(out)
}

/// What the title of a run's figures names besides the law.
pub struct PlotTitle {
    /// The law's name in the title when it is not fuzzyloop's (an external controller: its
    /// figures show no ρ̂, ε̂, which such a law does not have).
    pub law: Option<String>,
    /// Instance name.
    pub instance: String,
    /// Start of the run (RFC 3339).
    pub started: String,
}

/// The figures of a supervised run, made for a latency bench: `name_tracking.png` (tracking
/// error and command per joint with deadline-miss and safe-state markers; ρ̂, ε̂ for the robust
/// law only) and `name_latency.png` (per period: tick wake-up and command published, measured
/// from t_k, with the deadline t_k + Ts drawn), both titled with law, instance and date; then
/// the paper's layout ([`write_log_plots`]) for comparison with `fuzzyloop sim`.
pub fn write_run_plots<const N: usize>(
    dir: &Path,
    name: &str,
    rows: &[LogRow<N>],
    law: LawKind,
    title: &PlotTitle,
) -> Result<Vec<PathBuf>> {
    let col = Columns {
        rows,
        every: (rows.len() / 2000).max(1),
    };
    let law_name = match (&title.law, law) {
        (Some(name), _) => name.as_str(),
        (None, law) => law_title(law),
    };
    // A foreign law has no bound estimates: no ρ̂, ε̂ panels (its diagnostics are logged as 0).
    let law = if title.law.is_some() {
        LawKind::Baseline
    } else {
        law
    };
    let heading = |what: &str| {
        format!(
            "{what}: {law_name}, instance {}, {}",
            title.instance, title.started
        )
    };
    let flagged = |bit: u32, y: &dyn Fn(&LogRow<N>) -> Option<f64>| -> Vec<(f64, f64)> {
        rows.iter()
            .filter(|r| r.timing.is_some_and(|t| t.plant_flags & bit != 0))
            .filter_map(|r| y(r).map(|y| (r.t, y)))
            .collect()
    };
    // Markers sit on the curve they annotate; a period without a command marks at the last
    // value before it.
    let last_value = |f: &dyn Fn(&LogRow<N>) -> Option<f64>| {
        let mut last = 0.0;
        let values: Vec<f64> = rows
            .iter()
            .map(|r| {
                if let Some(v) = f(r) {
                    last = v;
                }
                last
            })
            .collect();
        move |r: &LogRow<N>| {
            let i = rows.partition_point(|x| x.k < r.k);
            values.get(i).copied()
        }
    };
    let panel = |title: String, y_label, series| Panel {
        title,
        x_label: "t [s]",
        y_label,
        series,
        log_y: false,
    };
    let mut out = Vec::new();
    let mut panels = Vec::new();
    for j in 0..N {
        let e = joint_name::<N>("q", j);
        let d = joint_name::<N>("q_d", j);
        let at = last_value(&|r: &LogRow<N>| r.error().map(|e| e[j]));
        let mut series = vec![Series::new(
            format!("{e} - {d}"),
            col.command(|r, c| r.state.q[j] - c.q_d[j]),
            BLUE,
        )];
        series.extend(event_markers(&flagged, &at));
        panels.push(panel(joint_title::<N>("Tracking error", j), "rad", series));
    }
    for j in 0..N {
        let at = last_value(&|r: &LogRow<N>| r.timing.map(|t| t.applied_u[j]));
        let mut series = vec![Series::new(
            joint_name::<N>("u applied", j),
            decimate(
                rows.iter()
                    .filter_map(|r| r.timing.map(|t| (r.t, t.applied_u[j]))),
                col.every,
            ),
            GREEN,
        )];
        series.extend(event_markers(&flagged, &at));
        panels.push(panel(
            joint_title::<N>("Command applied by the plant", j),
            "Nm",
            series,
        ));
    }
    if law == LawKind::Robust {
        panels.push(panel(
            "Bound estimates rho_hat, eps_hat, eqs. (4.21), (4.22)".into(),
            "",
            vec![
                Series::new("rho_hat", col.command(|_, c| c.rho_hat), BLUE),
                Series::new("eps_hat", col.command(|_, c| c.eps_hat), RED),
            ],
        ));
    }
    let p = dir.join(format!("{name}_tracking.png"));
    write_png_titled(&p, Some(&heading("Tracking")), &panels, 1100)?;
    out.push(p);

    // Latency per period from the log's CLOCK_MONOTONIC stamps, relative to the tick t_k.
    // Bucket maxima, not every n-th point: a decimated latency curve would hide the spikes.
    let period_us = rows
        .windows(2)
        .find_map(|w| match (w[0].timing, w[1].timing) {
            (Some(a), Some(b)) if w[1].k == w[0].k + 1 => {
                Some(b.t_tick_ns.saturating_sub(a.t_tick_ns) as f64 / 1e3)
            }
            _ => None,
        })
        .unwrap_or(1000.0);
    let us_since_tick = |f: fn(&fuzzyloop_engine::log::TimingColumns<N>) -> Option<u64>| {
        bucket_max(
            rows.iter().filter_map(|r| {
                let t = r.timing?;
                let v = f(&t)?;
                // At least 1 us: the log axis has no zero (a wake-up on the tick itself).
                Some((r.t, (v.saturating_sub(t.t_tick_ns) as f64 / 1e3).max(1.0)))
            }),
            col.every,
        )
    };
    let (t0, t1) = (
        rows.first().map(|r| r.t).unwrap_or(0.0),
        rows.last().map(|r| r.t).unwrap_or(1.0),
    );
    let misses = flagged(fuzzyloop_samples::STATE_FLAG_COMMAND_MISSED, &|_| {
        Some(period_us)
    });
    let safe = flagged(fuzzyloop_samples::STATE_FLAG_SAFE_STATE, &|_| {
        Some(period_us * 2.0)
    });
    let deadline = || {
        Series::dashed(
            format!("deadline t_k + Ts ({period_us:.0} us)"),
            vec![(t0, period_us), (t1, period_us)],
            BLACK,
        )
    };
    // One line per run of periods with a command: a miss is a gap, not a line across it.
    let mut response: Vec<Series> = Vec::new();
    for run in rows.split(|r| r.timing.and_then(|t| t.t_cmd_pub_ns).is_none()) {
        if run.is_empty() {
            continue;
        }
        let label = if response.is_empty() {
            "command published (t_cmd_pub - t_k)"
        } else {
            ""
        };
        let points = bucket_max(
            run.iter().filter_map(|r| {
                let t = r.timing?;
                let v = t.t_cmd_pub_ns?;
                Some((r.t, (v.saturating_sub(t.t_tick_ns) as f64 / 1e3).max(1.0)))
            }),
            col.every,
        );
        response.push(Series::new(label, points, GREEN).thin());
    }
    response.extend([
        deadline(),
        Series::markers(format!("deadline miss ({})", misses.len()), misses, RED),
    ]);
    if !safe.is_empty() {
        response.push(Series::markers(
            format!("safe state ({} periods)", safe.len()),
            safe,
            MAGENTA,
        ));
    }
    let wakeup = vec![
        Series::new(
            "tick wake-up (t_wake - t_k)",
            us_since_tick(|t| Some(t.t_wake_ns)),
            BLUE,
        )
        .thin(),
        deadline(),
    ];
    let p = dir.join(format!("{name}_latency.png"));
    write_png_titled(
        &p,
        Some(&heading("Latency per period")),
        &[
            Panel {
                title: "Command published, from the scheduled tick t_k (largest per plotted point)"
                    .into(),
                x_label: "t [s]",
                y_label: "us after t_k",
                series: response,
                log_y: true,
            },
            Panel {
                title: "Plant tick wake-up, from t_k (largest per plotted point)".into(),
                x_label: "t [s]",
                y_label: "us after t_k",
                series: wakeup,
                log_y: true,
            },
        ],
        1100,
    )?;
    out.push(p);
    let heading = format!("{law_name}, instance {}, {}", title.instance, title.started);
    out.extend(write_log_plots(
        dir,
        name,
        rows,
        law,
        &LogFigures {
            heading: &heading,
            in_run: true,
        },
    )?);
    Ok(out)
}

/// The points (t_k, value at row k) of the rows whose plant flags have a bit set.
type Flagged<'a, const N: usize> =
    dyn Fn(u32, &dyn Fn(&LogRow<N>) -> Option<f64>) -> Vec<(f64, f64)> + 'a;

/// Deadline-miss and safe-state markers on a curve (`at` gives the curve's value at a row);
/// none when the run had none (no empty legend entries).
fn event_markers<'a, const N: usize>(
    flagged: &Flagged<N>,
    at: &'a dyn Fn(&LogRow<N>) -> Option<f64>,
) -> Vec<Series> {
    let mut out = Vec::new();
    for (bit, label, color) in [
        (
            fuzzyloop_samples::STATE_FLAG_COMMAND_MISSED,
            "deadline miss",
            RED,
        ),
        (
            fuzzyloop_samples::STATE_FLAG_SAFE_STATE,
            "safe state",
            MAGENTA,
        ),
    ] {
        let pts = flagged(bit, at);
        if !pts.is_empty() {
            out.push(Series::markers(
                format!("{label} ({})", pts.len()),
                pts,
                color,
            ));
        }
    }
    out
}

/// The largest y of every `every` consecutive points (at the x of the largest).
fn bucket_max(points: impl Iterator<Item = (f64, f64)>, every: usize) -> Vec<(f64, f64)> {
    let mut out: Vec<(f64, f64)> = Vec::new();
    for (i, p) in points.enumerate() {
        if i % every.max(1) == 0 {
            out.push(p);
        } else if let Some(last) = out.last_mut() {
            if p.1 > last.1 {
                *last = p;
            }
        }
    }
    out
}

/// The step response of each stepped joint: r, q_d, q with the ±2 % band around the target,
/// the figures in the panel title.
pub fn write_step_png<const N: usize>(
    path: &Path,
    heading: &str,
    rows: &[LogRow<N>],
    steps: &[crate::response::StepJson],
) -> Result<()> {
    let col = Columns {
        rows,
        every: (rows.len() / 2000).max(1),
    };
    let (t0, t1) = (
        rows.first().map(|r| r.t).unwrap_or(0.0),
        rows.last().map(|r| r.t).unwrap_or(1.0),
    );
    let mut panels = Vec::new();
    for s in steps {
        let j = s.joint;
        let band = 0.02 * (s.target_rad - s.initial_rad).abs();
        let secs = |v: Option<f64>| v.map(|x| format!("{x:.3} s")).unwrap_or_else(|| "–".into());
        panels.push(Panel {
            title: format!(
                "{}rise {} (10-90 %), overshoot {:.1} %, settling {} (2 %), steady-state error {:.1e} rad",
                if N == 1 { String::new() } else { format!("Joint {}: ", j + 1) },
                secs(s.rise_time_10_90_s),
                s.overshoot_pct,
                secs(s.settling_time_2pct_s),
                s.steady_state_error_rad
            ),
            x_label: "t [s]",
            y_label: "rad",
            series: vec![
                Series::new(
                    joint_name::<N>("r", j),
                    vec![
                        (t0, s.initial_rad),
                        (s.step_time_s, s.initial_rad),
                        (s.step_time_s, s.target_rad),
                        (t1, s.target_rad),
                    ],
                    BLACK,
                )
                .thin(),
                Series::new(joint_name::<N>("q_d", j), col.command(|_, c| c.q_d[j]), BLUE),
                Series::new(joint_name::<N>("q", j), col.state(|st| st.q[j]), RED),
                Series::dashed(
                    "target +/- 2 %",
                    vec![(s.step_time_s, s.target_rad + band), (t1, s.target_rad + band)],
                    GREEN,
                ),
                Series::dashed(
                    "",
                    vec![(s.step_time_s, s.target_rad - band), (t1, s.target_rad - band)],
                    GREEN,
                ),
            ],
            log_y: false,
        });
    }
    write_png_titled(
        path,
        Some(&format!("Step response: {heading}")),
        &panels,
        1100,
    )
}

/// A Bode plot: magnitude [dB] and phase [°] of each curve against frequency on a log axis.
pub fn write_bode_png(
    path: &Path,
    heading: &str,
    curves: &[(String, &[crate::response::FrequencyPointJson])],
) -> Result<()> {
    ensure_font()?;
    let root = BitMapBackend::new(path, (1100, 700 + FIGURE_TITLE_HEIGHT)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let root = root
        .titled(
            &format!("Closed-loop frequency response q/q_d from the chirp: {heading}"),
            ("sans-serif", 22),
        )
        .map_err(|e| anyhow!("{e}"))?;
    let areas = root.split_evenly((2, 1));
    let all = || curves.iter().flat_map(|(_, p)| p.iter());
    let (f0, f1) = all().fold((f64::INFINITY, 0.0f64), |(a, b), p| {
        (a.min(p.frequency_hz), b.max(p.frequency_hz))
    });
    let (f0, f1) = if f0.is_finite() && f1 > f0 {
        (f0, f1)
    } else {
        (0.1, 10.0)
    };
    let palette = [BLUE, RED, GREEN, MAGENTA, CYAN, BLACK];
    for (i, area) in areas.iter().enumerate() {
        let value = |p: &crate::response::FrequencyPointJson| {
            if i == 0 {
                p.magnitude_db
            } else {
                p.phase_deg
            }
        };
        let (lo, hi) = all()
            .map(value)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                (a.min(v), b.max(v))
            });
        // At least ±3 dB / ±10° around the data, and the legend's head room.
        let min_span = if i == 0 { 6.0 } else { 20.0 };
        let (lo, hi) = if lo.is_finite() {
            (lo, hi)
        } else {
            (-1.0, 1.0)
        };
        let mid = 0.5 * (lo + hi);
        let half = (0.5 * (hi - lo)).max(0.5 * min_span);
        let (lo, hi) = (
            mid - half * 1.1,
            mid + half * 1.1 + half * 0.25 * curves.len() as f64,
        );
        let series: Vec<Series> = curves
            .iter()
            .enumerate()
            .map(|(k, (label, pts))| {
                Series::new(
                    label.clone(),
                    pts.iter().map(|p| (p.frequency_hz, value(p))).collect(),
                    palette[k % palette.len()],
                )
            })
            .collect();
        let mut builder = ChartBuilder::on(area);
        builder
            .caption(
                if i == 0 {
                    "Magnitude |q/q_d| (0 dB: q follows q_d)"
                } else {
                    "Phase of q/q_d (negative: q lags q_d)"
                },
                ("sans-serif", 20),
            )
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(70);
        let step = (hi - lo) / 10.0;
        draw_chart!(
            builder.build_cartesian_2d((f0 / 1.1..f1 * 1.1).log_scale(), lo..hi),
            "f [Hz]",
            if i == 0 { "dB" } else { "deg" },
            &series,
            |&(x, y): &(f64, f64)| x > 0.0 && y.is_finite(),
            |v: &f64| tick_label(*v, step)
        );
    }
    root.present()
        .map_err(|e| anyhow!("{e}"))
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// `sim` with both laws: the tracking errors on one log axis (the headline ratio in the
/// title) and the positions q_d, q of both laws.
pub fn write_comparison_png<const N: usize>(
    path: &Path,
    baseline: &[LogRow<N>],
    robust: &[LogRow<N>],
    rms: (Option<f64>, Option<f64>),
) -> Result<()> {
    let every = (robust.len() / 2000).max(1);
    let (b, r) = (
        Columns {
            rows: baseline,
            every,
        },
        Columns {
            rows: robust,
            every,
        },
    );
    let ratio = match rms {
        (Some(b), Some(r)) if r > 0.0 => format!(
            "RMS after 2 s: baseline {b:.3e} rad, robust {r:.3e} rad ({:.1}x smaller)",
            b / r
        ),
        _ => "no RMS after 2 s (run shorter than 2 s)".into(),
    };
    let mut panels = Vec::new();
    for j in 0..N {
        // |e| on a log axis: two errors 50x apart are both readable.
        // Floored at 1 µrad: the dips at each sign change would stretch the axis to nothing.
        let abs_err =
            |c: &Columns<N>| c.command(|row, cmd| (row.state.q[j] - cmd.q_d[j]).abs().max(1e-6));
        panels.push(Panel {
            title: joint_title::<N>(&format!("Tracking error |q - q_d|, {ratio}"), j),
            x_label: "t [s]",
            y_label: "rad",
            series: vec![
                Series::new("baseline (5.5)", abs_err(&b), RED).thin(),
                Series::new("robust fuzzy (4.8)", abs_err(&r), BLUE).thin(),
            ],
            log_y: true,
        });
    }
    for j in 0..N {
        panels.push(Panel {
            title: joint_title::<N>("Position", j),
            x_label: "t [s]",
            y_label: "rad",
            // q_d last and dashed: the robust q lies on it.
            series: vec![
                Series::new("q baseline", b.state(|s| s.q[j]), RED),
                Series::new("q robust", r.state(|s| s.q[j]), BLUE),
                Series::dashed(joint_name::<N>("q_d", j), r.command(|_, c| c.q_d[j]), BLACK),
            ],
            log_y: false,
        });
    }
    write_png_titled(
        path,
        Some("Baseline (5.5) against the robust fuzzy law (4.8): sim, same plant and reference"),
        &panels,
        1100,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use fuzzyloop_engine::log::{CommandColumns, StateColumns};

    fn rows<const N: usize>() -> Vec<LogRow<N>> {
        (0..3000u64)
            .map(|k| {
                let t = k as f64 * 1e-3;
                let per_joint = |a: f64| core::array::from_fn(|j| a * (j + 1) as f64 * t.sin());
                LogRow {
                    k,
                    t,
                    state: StateColumns {
                        q: per_joint(1.0),
                        qdot: per_joint(2.0),
                        friction: per_joint(0.3),
                    },
                    measured: None,
                    // A run's log: some periods without a command.
                    command: (k % 500 != 7).then(|| CommandColumns {
                        q_d: per_joint(1.1),
                        qdot_d: per_joint(2.1),
                        u: per_joint(0.5),
                        compensation: per_joint(0.28),
                        s: per_joint(0.01),
                        rho_hat: t / 3.0,
                        eps_hat: t / 4.0,
                        effective_gain: 1.0,
                    }),
                    timing: None,
                }
            })
            .collect()
    }

    /// n > 1: one panel per joint, so the figures grow by the number of joints; n = 1 keeps
    /// the paper's layout (3 + 2 + 1 panels of 300 px).
    #[test]
    fn log_plots_have_one_panel_per_joint() {
        if let Err(e) = ensure_font() {
            // A skipped test is not a pass: under CI=true (.ci/run installs the font) it fails.
            assert!(
                std::env::var("CI").map_or(true, |v| v != "true" && v != "1"),
                "CI=true and the plot font is missing (fonts-dejavu-core): {e:#}"
            );
            eprintln!("skipped: no font for the plot labels (fonts-dejavu-core): {e:#}");
            return;
        }
        let dir = std::env::temp_dir().join(format!("fuzzyloop-plot-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let height = |p: &Path| {
            let b = std::fs::read(p).unwrap();
            assert_eq!(&b[..8], b"\x89PNG\r\n\x1a\n");
            u32::from_be_bytes([b[20], b[21], b[22], b[23]])
        };
        let fig = LogFigures {
            heading: "test",
            in_run: false,
        };
        let one = write_log_plots(&dir, "n1", &rows::<1>(), LawKind::Robust, &fig).unwrap();
        let two = write_log_plots(&dir, "n2", &rows::<2>(), LawKind::Robust, &fig).unwrap();
        // Panels of 300 px under the figure's title.
        let heights = |v: &[PathBuf]| {
            v.iter()
                .map(|p| height(p) - FIGURE_TITLE_HEIGHT)
                .collect::<Vec<_>>()
        };
        assert_eq!(heights(&one), [900, 600, 300]);
        assert_eq!(heights(&two), [1800, 1200, 300]);
        let base = write_log_plots(&dir, "b2", &rows::<2>(), LawKind::Baseline, &fig).unwrap();
        assert_eq!(heights(&base), [1800, 1200]);
        // In a run: no repeated tracking-error panels, no bounds figure.
        let run = LogFigures {
            heading: "test",
            in_run: true,
        };
        let r = write_log_plots(&dir, "r1", &rows::<1>(), LawKind::Robust, &run).unwrap();
        assert_eq!(heights(&r), [900, 300]);
        assert!(r[1].ends_with("r1_friction.png"));
        if std::env::var_os("FUZZYLOOP_KEEP_PLOTS").is_none() {
            let _ = std::fs::remove_dir_all(&dir);
        } else {
            eprintln!("plots kept in {}", dir.display());
        }
    }
}
