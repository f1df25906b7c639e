//! `fuzzyloop sim`: the offline run of paper.md §5, CSV + PNG in the layout of Figs 1–4 + summary.

use crate::plot::{decimate, write_png, Panel, Series};
use anyhow::{Context, Result};
use fuzzyloop_config::{Config, LawKind};
use fuzzyloop_engine::{csv_header, simulate, write_csv_row, LogRow, RunSummary};
use plotters::style::{RGBColor, BLUE, RED};
use std::io::{BufWriter, Write};
use std::path::Path;

const GREEN: RGBColor = RGBColor(0, 140, 0);

/// Write rows as CSV (header + one line per period), via a temporary file renamed into place
/// so a crash never leaves a half-written file under the final name.
pub fn write_csv(path: &Path, rows: &[LogRow]) -> Result<()> {
    let tmp = path.with_extension("csv.partial");
    let f =
        std::fs::File::create(&tmp).with_context(|| format!("cannot create {}", tmp.display()))?;
    let mut w = BufWriter::new(f);
    writeln!(w, "{}", csv_header())?;
    for r in rows {
        write_csv_row(&mut w, r)?;
        writeln!(w)?;
    }
    w.into_inner().map_err(|e| e.into_error())?.sync_all()?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot rename to {}", path.display()))?;
    Ok(())
}

/// The summary as JSON.
pub fn summary_json(law: LawKind, s: &RunSummary) -> serde_json::Value {
    serde_json::json!({
        "controller": format!("{law:?}").to_lowercase(),
        "periods": s.periods,
        "rms_error_after_2s_rad": s.rms_error_after_2s,
        "max_error_after_2s_rad": s.max_error_after_2s,
        "max_abs_command_nm": s.max_abs_command,
        "max_abs_command_after_1s_nm": s.max_abs_command_after_1s,
        "final_rho_hat": s.final_rho_hat,
        "final_eps_hat": s.final_eps_hat,
        "max_effective_gain": s.max_effective_gain,
    })
}

/// Figures laid out like the paper's: positions/speeds/input (Figs 1–2), tracking error and
/// friction vs compensation (Fig. 3), ρ̂ and ε̂ (Fig. 4).
pub fn write_plots(
    dir: &Path,
    name: &str,
    rows: &[LogRow],
    law: LawKind,
) -> Result<Vec<std::path::PathBuf>> {
    let every = (rows.len() / 2000).max(1);
    let col = |f: fn(&LogRow) -> f64| decimate(rows.iter().map(|r| (r.t, f(r))), every);
    let mut out = Vec::new();
    let p1 = dir.join(format!("{name}_states.png"));
    write_png(
        &p1,
        &[
            Panel {
                title: "Position",
                x_label: "t [s]",
                y_label: "rad",
                series: vec![
                    Series {
                        label: "q_d",
                        points: col(|r| r.q_d),
                        color: BLUE,
                    },
                    Series {
                        label: "q",
                        points: col(|r| r.q),
                        color: RED,
                    },
                ],
                log_y: false,
            },
            Panel {
                title: "Speed",
                x_label: "t [s]",
                y_label: "rad/s",
                series: vec![
                    Series {
                        label: "qdot_d",
                        points: col(|r| r.qdot_d),
                        color: BLUE,
                    },
                    Series {
                        label: "qdot",
                        points: col(|r| r.qdot),
                        color: RED,
                    },
                ],
                log_y: false,
            },
            Panel {
                title: "Control input",
                x_label: "t [s]",
                y_label: "Nm",
                series: vec![Series {
                    label: "u",
                    points: col(|r| r.u),
                    color: GREEN,
                }],
                log_y: false,
            },
        ],
        1000,
    )?;
    out.push(p1);
    let p2 = dir.join(format!("{name}_error_friction.png"));
    let mut friction = vec![Series {
        label: "LuGre friction F",
        points: col(|r| r.friction),
        color: BLUE,
    }];
    if law == LawKind::Robust {
        friction.push(Series {
            label: "compensation W0 xi + u_W + u_eps",
            points: col(|r| r.compensation),
            color: RED,
        });
    }
    write_png(
        &p2,
        &[
            Panel {
                title: "Tracking error q - q_d",
                x_label: "t [s]",
                y_label: "rad",
                series: vec![Series {
                    label: "q - q_d",
                    points: col(|r| r.q - r.q_d),
                    color: RED,
                }],
                log_y: false,
            },
            Panel {
                title: "Friction and its compensation",
                x_label: "t [s]",
                y_label: "Nm",
                series: friction,
                log_y: false,
            },
        ],
        1000,
    )?;
    out.push(p2);
    if law == LawKind::Robust {
        let p3 = dir.join(format!("{name}_bounds.png"));
        write_png(
            &p3,
            &[Panel {
                title: "Bound estimates (4.21), (4.22)",
                x_label: "t [s]",
                y_label: "",
                series: vec![
                    Series {
                        label: "rho_hat",
                        points: col(|r| r.rho_hat),
                        color: BLUE,
                    },
                    Series {
                        label: "eps_hat",
                        points: col(|r| r.eps_hat),
                        color: RED,
                    },
                ],
                log_y: false,
            }],
            1000,
        )?;
        out.push(p3);
    }
    Ok(out)
}

/// Run `sim` for each law and write everything to `out`.
pub fn run(cfg: &Config, laws: &[LawKind], out: &Path, plots: bool) -> Result<()> {
    std::fs::create_dir_all(out)
        .with_context(|| format!("cannot create output directory {}", out.display()))?;
    let mut summaries = serde_json::Map::new();
    for &law in laws {
        let name = format!("{law:?}").to_lowercase();
        let started = std::time::Instant::now();
        let run = simulate(cfg, law)?;
        let elapsed = started.elapsed();
        let csv = out.join(format!("{name}.csv"));
        write_csv(&csv, &run.rows)?;
        let s = &run.summary;
        println!(
            "{name:>8}: RMS error after 2 s {:.4e} rad, max {:.4e} rad, max |u| {:.3} Nm (after 1 s {:.3}), final rho_hat {:.3}, eps_hat {:.3}  [{} periods simulated in {:.1} ms]",
            s.rms_error_after_2s,
            s.max_error_after_2s,
            s.max_abs_command,
            s.max_abs_command_after_1s,
            s.final_rho_hat,
            s.final_eps_hat,
            s.periods,
            elapsed.as_secs_f64() * 1e3
        );
        let mut j = summary_json(law, s);
        j["sim_wall_time_s"] = serde_json::json!(elapsed.as_secs_f64());
        summaries.insert(name.clone(), j);
        println!("          {}", csv.display());
        if plots {
            for p in write_plots(out, &name, &run.rows, law)? {
                println!("          {}", p.display());
            }
        }
    }
    if let (Some(b), Some(r)) = (summaries.get("baseline"), summaries.get("robust")) {
        if let (Some(b), Some(r)) = (
            b["rms_error_after_2s_rad"].as_f64(),
            r["rms_error_after_2s_rad"].as_f64(),
        ) {
            println!("  baseline / robust RMS error: {:.1}x", b / r);
        }
    }
    let summary = out.join("summary.json");
    std::fs::write(
        &summary,
        serde_json::to_string_pretty(&serde_json::Value::Object(summaries))?,
    )
    .with_context(|| format!("cannot write {}", summary.display()))?;
    println!("  summary: {}", summary.display());
    Ok(())
}

/// Read a run's log.csv (rows with a command) back into rows.
pub fn read_log_rows(path: &Path) -> Result<Vec<LogRow>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut rows = Vec::new();
    for line in text.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let g = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok());
        let (
            Some(k),
            Some(t),
            Some(q_d),
            Some(qdot_d),
            Some(q),
            Some(qdot),
            Some(u),
            Some(friction),
        ) = (
            f.first().and_then(|v| v.parse::<u64>().ok()),
            g(1),
            g(2),
            g(3),
            g(4),
            g(5),
            g(6),
            g(7),
        )
        else {
            continue;
        };
        rows.push(LogRow {
            k,
            t,
            q_d,
            qdot_d,
            q,
            qdot,
            u,
            friction,
            compensation: g(8).unwrap_or(f64::NAN),
            s: g(9).unwrap_or(f64::NAN),
            rho_hat: g(10).unwrap_or(f64::NAN),
            eps_hat: g(11).unwrap_or(f64::NAN),
            effective_gain: g(12).unwrap_or(f64::NAN),
        });
    }
    Ok(rows)
}

/// Plots of a HIL run in the sim layout.
pub fn plot_run_log(log: &Path, dir: &Path) -> Result<Vec<std::path::PathBuf>> {
    let rows = read_log_rows(log)?;
    write_plots(dir, "run", &rows, LawKind::Robust)
}
