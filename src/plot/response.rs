//! The response figures: step response and Bode plot.

use super::axes::{log_x_tick_label, tick_label};
use super::chart::{write_png_titled, Panel, Series, SeriesKind, FIGURE_TITLE_HEIGHT, GREEN};
use super::columns::{joint_name, Columns};
use super::font::ensure_font;
use anyhow::{anyhow, Context, Result};
use fuzzyloop_engine::LogRow;
use plotters::prelude::*;
use std::path::Path;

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
            |v: &f64| tick_label(*v, step),
            |v: &f64| log_x_tick_label(*v)
        );
    }
    root.present()
        .map_err(|e| anyhow!("{e}"))
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}
