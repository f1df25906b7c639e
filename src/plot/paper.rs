//! Figures laid out like the paper's Figs 1–4, from the rows of a simulation or of a run's log.

use super::chart::{write_png_titled, Panel, Series, GREEN};
use super::columns::{joint_name, joint_title, Columns};
use anyhow::Result;
use fuzzyloop_config::LawKind;
use fuzzyloop_engine::LogRow;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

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
                "friction F".to_string()
            } else {
                format!("friction F_{}", j + 1)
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
                // The plant's own friction model (LuGre for the paper's motor; viscous and
                // Coulomb for the pendulum), so the label names no model.
                match law {
                    LawKind::Robust => {
                        "Friction F and the law's robust terms (these absorb friction and model error)"
                    }
                    LawKind::Baseline => "Friction F (the baseline does not compensate it)",
                    _ => "Friction F",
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plot::chart::FIGURE_TITLE_HEIGHT;
    use crate::plot::font::ensure_font;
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
