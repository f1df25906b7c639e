//! `sim` with both laws: the baseline against the robust fuzzy law.

use super::chart::{write_png_titled, Panel, Series};
use super::columns::{joint_name, joint_title, Columns};
use anyhow::Result;
use fuzzyloop_engine::LogRow;
use plotters::prelude::*;
use std::path::Path;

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
