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
                .label(s.label.as_str())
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
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
    pub color: RGBColor,
}

impl Series {
    pub fn new(label: impl Into<String>, points: Vec<(f64, f64)>, color: RGBColor) -> Self {
        Self {
            label: label.into(),
            points,
            color,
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
            .caption(panel.title.as_str(), ("sans-serif", 20))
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

/// Figures laid out like the paper's, from the rows of a simulation or of a run's log
/// (`name_states.png`: positions, speeds, input, Figs 1–2; `name_error_friction.png`: tracking
/// error, friction vs compensation, Fig. 3; for the robust law `name_bounds.png`: ρ̂ and ε̂,
/// Fig. 4). For n > 1 each per-joint quantity gets one panel per joint.
pub fn write_log_plots<const N: usize>(
    dir: &Path,
    name: &str,
    rows: &[LogRow<N>],
    law: LawKind,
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
    write_png(&p1, &panels, 1000)?;
    out.push(p1);

    let p2 = dir.join(format!("{name}_error_friction.png"));
    let mut panels = Vec::new();
    for j in 0..N {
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
                    "compensation W0 xi + u_W + u_eps".to_string()
                } else {
                    format!("compensation (W0 xi + u_W + u_eps)_{}", j + 1)
                },
                col.command(|_, c| c.compensation[j]),
                RED,
            ));
        }
        panels.push(panel(
            joint_title::<N>("Friction and its compensation", j),
            "Nm",
            friction,
        ));
    }
    write_png(&p2, &panels, 1000)?;
    out.push(p2);

    if law == LawKind::Robust {
        let p3 = dir.join(format!("{name}_bounds.png"));
        write_png(
            &p3,
            &[panel(
                "Bound estimates (4.21), (4.22)".into(),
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
    /// Instance name.
    pub instance: String,
    /// Start of the run (RFC 3339).
    pub started: String,
}

/// The figures of a supervised run (see below).
pub fn write_run_plots<const N: usize>(
    dir: &Path,
    name: &str,
    rows: &[LogRow<N>],
    law: LawKind,
    _title: &PlotTitle,
) -> Result<Vec<PathBuf>> {
    write_log_plots(dir, name, rows, law)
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
        if ensure_font().is_err() {
            eprintln!("no font: skipped");
            return;
        }
        let dir = std::env::temp_dir().join(format!("fuzzyloop-plot-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let height = |p: &Path| {
            let b = std::fs::read(p).unwrap();
            assert_eq!(&b[..8], b"\x89PNG\r\n\x1a\n");
            u32::from_be_bytes([b[20], b[21], b[22], b[23]])
        };
        let one = write_log_plots(&dir, "n1", &rows::<1>(), LawKind::Robust).unwrap();
        let two = write_log_plots(&dir, "n2", &rows::<2>(), LawKind::Robust).unwrap();
        let heights = |v: &[PathBuf]| v.iter().map(|p| height(p)).collect::<Vec<_>>();
        assert_eq!(heights(&one), [900, 600, 300]);
        assert_eq!(heights(&two), [1800, 1200, 300]);
        let base = write_log_plots(&dir, "b2", &rows::<2>(), LawKind::Baseline).unwrap();
        assert_eq!(heights(&base), [1800, 1200]);
        if std::env::var_os("FUZZYLOOP_KEEP_PLOTS").is_none() {
            let _ = std::fs::remove_dir_all(&dir);
        } else {
            eprintln!("plots kept in {}", dir.display());
        }
    }
}
