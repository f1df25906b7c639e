//! `fuzzyloop sim`: the offline run of paper.md §5, CSV + PNG in the layout of Figs 1–4 + summary.

use crate::plot::{law_title, write_comparison_png, write_log_plots, LogFigures};
use crate::response::Response;
use anyhow::{Context, Result};
use fuzzyloop_config::{LawKind, ValidConfig};
use fuzzyloop_engine::{
    log_header_with, simulate_loop, with_dof, write_log_row, DofVisitor, LogRow, MissSchedule,
    RunSummary,
};
use std::io::{BufWriter, Write};
use std::path::Path;

/// Write rows as CSV (header + one line per period), via a temporary file renamed into place
/// so a crash never leaves a half-written file under the final name.
pub fn write_csv<const N: usize>(path: &Path, rows: &[LogRow<N>]) -> Result<()> {
    let tmp = path.with_extension("csv.partial");
    let f =
        std::fs::File::create(&tmp).with_context(|| format!("cannot create {}", tmp.display()))?;
    let mut w = BufWriter::new(f);
    // Measured columns only with the sensor model on: the paper run's CSV stays as it was.
    let measured = rows.first().is_some_and(|r| r.measured.is_some());
    writeln!(w, "{}", log_header_with::<N>(false, measured))?;
    for r in rows {
        write_log_row(&mut w, r)?;
    }
    w.into_inner().map_err(|e| e.into_error())?.sync_all()?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot rename to {}", path.display()))?;
    Ok(())
}

/// Whether `name` is a file `sim` writes into its output folder (what `sim --clean` removes).
pub fn owns(name: &str) -> bool {
    let laws = ["robust", "baseline"];
    name == "summary.json"
        || name == "comparison.png"
        || laws.iter().any(|l| {
            name == format!("{l}.csv")
                || name == format!("{l}.csv.partial")
                || ["states", "error_friction", "bounds", "step", "bode"]
                    .iter()
                    .any(|p| name == format!("{l}_{p}.png"))
        })
}

/// The summary as JSON (`rms_error_after_2s_rad` is null when the run has no period after 2 s;
/// for n > 1 `rms_error_after_2s_per_joint_rad` gives it per joint).
pub fn summary_json(law: LawKind, s: &RunSummary) -> serde_json::Value {
    let mut j = serde_json::json!({
        "controller": format!("{law:?}").to_lowercase(),
        "periods": s.periods,
        "periods_after_2s": s.periods_after_2s,
        "rms_error_after_2s_rad": s.rms_error_after_2s,
        "max_error_after_2s_rad": s.max_error_after_2s,
        "max_abs_command_nm": s.max_abs_command,
        "max_abs_command_after_1s_nm": s.max_abs_command_after_1s,
        "final_rho_hat": s.final_rho_hat,
        "final_eps_hat": s.final_eps_hat,
        "max_effective_gain": s.max_effective_gain,
    });
    if !s.rms_error_after_2s_per_joint.is_empty() {
        j["rms_error_after_2s_per_joint_rad"] = serde_json::json!(s.rms_error_after_2s_per_joint);
    }
    j
}

/// The tracking-error part of a summary line: RMS and max after 2 s, or that there is no
/// such period.
pub fn error_after_2s(s: &RunSummary) -> String {
    match s.rms_error_after_2s {
        Some(rms) => format!(
            "RMS error after 2 s {rms:.4e} rad, max {:.4e} rad",
            s.max_error_after_2s
        ),
        None => format!(
            "RMS error after 2 s: none (no period at t >= 2 s in {} periods)",
            s.periods
        ),
    }
}

/// For n > 1, the RMS error after 2 s of each joint (`joint 1 2.8200e-3, joint 2 6.5900e-4
/// rad`); None for n = 1 (the overall figure is the joint's) or without a period after 2 s.
pub fn rms_per_joint(s: &RunSummary) -> Option<String> {
    let per = &s.rms_error_after_2s_per_joint;
    (!per.is_empty()).then(|| {
        let joints: Vec<String> = per
            .iter()
            .enumerate()
            .map(|(j, r)| format!("joint {} {r:.4e}", j + 1))
            .collect();
        format!("{} rad", joints.join(", "))
    })
}

/// Run `sim` for each law and write everything to `out`, for the configured n.
pub fn run(cfg: &ValidConfig, laws: &[LawKind], out: &Path, plots: bool) -> Result<()> {
    with_dof(
        cfg.dof(),
        Sim {
            cfg,
            laws,
            out,
            plots,
        },
    )?
}

struct Sim<'a> {
    cfg: &'a ValidConfig,
    laws: &'a [LawKind],
    out: &'a Path,
    plots: bool,
}

impl DofVisitor for Sim<'_> {
    type Output = Result<()>;
    fn visit<const N: usize>(self) -> Result<()> {
        run_n::<N>(self.cfg, self.laws, self.out, self.plots)
    }
}

fn run_n<const N: usize>(
    cfg: &ValidConfig,
    laws: &[LawKind],
    out: &Path,
    plots: bool,
) -> Result<()> {
    std::fs::create_dir_all(out)
        .with_context(|| format!("cannot create output directory {}", out.display()))?;
    let mut summaries = serde_json::Map::new();
    let mut rms = Vec::new();
    let mut kept: Vec<(LawKind, Vec<LogRow<N>>)> = Vec::new();
    for &law in laws {
        let name = format!("{law:?}").to_lowercase();
        let started = std::time::Instant::now();
        let run = simulate_loop::<N>(cfg, law, &MissSchedule::none())?;
        let elapsed = started.elapsed();
        let csv = out.join(format!("{name}.csv"));
        write_csv(&csv, &run.rows)?;
        let s = &run.summary;
        println!(
            "{name:>8}: {}, max |u| {:.3} Nm (after 1 s {:.3}), final rho_hat {:.3}, eps_hat {:.3}  [{} periods simulated in {:.1} ms]",
            error_after_2s(s),
            s.max_abs_command,
            s.max_abs_command_after_1s,
            s.final_rho_hat,
            s.final_eps_hat,
            s.periods,
            elapsed.as_secs_f64() * 1e3
        );
        if let Some(per) = rms_per_joint(s) {
            println!("          RMS error after 2 s per joint: {per}");
        }
        let mut j = summary_json(law, s);
        j["sim_wall_time_s"] = serde_json::json!(elapsed.as_secs_f64());
        // Step figures / frequency response when the reference is a step / a chirp.
        let response = Response::of(cfg, &run.rows)?;
        for (label, text) in response.lines(N) {
            println!("          {label}: {text}");
        }
        if !response.is_empty() {
            j["response"] = serde_json::to_value(&response)?;
        }
        summaries.insert(name.clone(), j);
        rms.push((law, s.rms_error_after_2s));
        println!("          {}", csv.display());
        if plots {
            let heading = format!("{}, sim", law_title(law));
            let fig = LogFigures {
                heading: &heading,
                in_run: false,
            };
            for p in write_log_plots(out, &name, &run.rows, law, &fig)? {
                println!("          {}", p.display());
            }
            for p in response.plot(out, &name, &run.rows, &heading)? {
                println!("          {}", p.display());
            }
            kept.push((law, run.rows));
        }
    }
    let rows_of = |law| kept.iter().find(|(l, _)| *l == law).map(|(_, r)| r);
    if let (Some(b), Some(r)) = (rows_of(LawKind::Baseline), rows_of(LawKind::Robust)) {
        let of = |law| rms.iter().find(|(l, _)| *l == law).and_then(|(_, r)| *r);
        let p = out.join("comparison.png");
        write_comparison_png(&p, b, r, (of(LawKind::Baseline), of(LawKind::Robust)))?;
        println!("  comparison: {}", p.display());
    }
    let of = |law| rms.iter().find(|(l, _)| *l == law).and_then(|(_, r)| *r);
    if let (Some(b), Some(r)) = (of(LawKind::Baseline), of(LawKind::Robust)) {
        println!("  baseline / robust RMS error: {:.1}x", b / r);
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
