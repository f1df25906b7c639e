//! The figures of a supervised run: tracking with deadline-miss and safe-state markers, and
//! latency per period.

use super::chart::{decimate, write_png_titled, Panel, Series, GREEN};
use super::columns::{joint_name, joint_title, Columns};
use super::paper::{law_title, write_log_plots, LogFigures};
use anyhow::Result;
use fuzzyloop_config::LawKind;
use fuzzyloop_engine::LogRow;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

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
            // A tick run late without sleeping (after a stall) has no wake-up.
            us_since_tick(|t| {
                (t.plant_flags & fuzzyloop_samples::STATE_FLAG_TICK_OVERDUE == 0)
                    .then_some(t.t_wake_ns)
            }),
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
pub(super) type Flagged<'a, const N: usize> =
    dyn Fn(u32, &dyn Fn(&LogRow<N>) -> Option<f64>) -> Vec<(f64, f64)> + 'a;

/// Deadline-miss and safe-state markers on a curve (`at` gives the curve's value at a row);
/// none when the run had none (no empty legend entries).
pub(super) fn event_markers<'a, const N: usize>(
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
pub(super) fn bucket_max(
    points: impl Iterator<Item = (f64, f64)>,
    every: usize,
) -> Vec<(f64, f64)> {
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
