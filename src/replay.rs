//! `fuzzyloop replay RUN_DIR` and `fuzzyloop compare RUN_A RUN_B` (docs/replay.md): the shells
//! around `fuzzyloop_replay` — load a run directory, replay or what-if, write the what-if
//! directory, the sweep's table and figures, the comparison table and overlays.

use crate::outdir;
use crate::replay_plot;
use anyhow::{Context, Result};
use fuzzyloop_config::ValidConfig;
use fuzzyloop_engine::{log_segments, read_log, with_dof, DofVisitor, LogReadError, LogRow};
use fuzzyloop_replay::metrics::{table, table_json, Metrics};
use fuzzyloop_replay::set::{apply_set, SetError};
use fuzzyloop_replay::sweep::{sweep, Axis};
use fuzzyloop_replay::{replay, verify, Schedule};
use fuzzyloop_services::common::ExitStatusError;
use std::path::{Path, PathBuf};

/// Exit status of a replay that ran but differs from the log.
pub const EXIT_DIFFERS: u8 = 3;
/// Exit status of a replay of a log with lost rows that matches up to the loss.
pub const EXIT_INCOMPLETE: u8 = 4;

/// What `fuzzyloop replay` was asked.
pub struct ReplayOptions {
    pub run_dir: PathBuf,
    /// `--controller` (a `controller.law` value).
    pub controller: Option<String>,
    pub set: Vec<String>,
    pub no_misses: bool,
    pub sweep: Vec<String>,
    pub out: Option<PathBuf>,
    pub plots: bool,
}

impl ReplayOptions {
    fn what_if(&self) -> bool {
        self.controller.is_some() || !self.set.is_empty() || self.no_misses
    }

    /// The what-if's assignments: `--controller X` is `controller.law=X`, first.
    fn assignments(&self) -> Vec<String> {
        self.controller
            .iter()
            .map(|c| format!("controller.law={c}"))
            .chain(self.set.iter().cloned())
            .collect()
    }

    /// A directory name from the options: `whatif-controller-baseline_no-misses`.
    fn slug(&self, prefix: &str, parts: &[String]) -> String {
        let mut s: Vec<String> = parts.to_vec();
        if self.no_misses {
            s.push("no-misses".into());
        }
        let text = s.join("_");
        let clean: String = text
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || "._-".contains(c) {
                    c
                } else {
                    '-'
                }
            })
            .collect();
        format!(
            "{prefix}-{}",
            if clean.is_empty() { "same" } else { &clean }
        )
    }
}

/// A run directory: its config and its log (every segment).
struct Recorded<const N: usize> {
    cfg: ValidConfig,
    rows: Vec<LogRow<N>>,
    /// A damaged segment: the rows before the damage were kept.
    damage: Option<String>,
}

fn load_config(dir: &Path) -> Result<ValidConfig> {
    let path = dir.join("config.toml");
    if !path.exists() {
        anyhow::bail!(
            "{} has no config.toml: give a run directory of `fuzzyloop run` (or a what-if directory of `fuzzyloop replay`)",
            dir.display()
        );
    }
    Ok(ValidConfig::load(&path)
        .with_context(|| format!("the run's config {}", path.display()))?
        .0)
}

/// The data row (1-based) a read error is at, if it names one.
fn error_row(e: &LogReadError) -> Option<u64> {
    match e {
        LogReadError::Field { row, .. } => Some(*row),
        // Line 1 is the header.
        LogReadError::Io { source, .. } => source.position().map(|p| p.line().saturating_sub(1)),
        _ => None,
    }
}

/// Every segment's rows in order. A segment damaged at a row (cut mid-row, a field that does
/// not parse) gives its rows before the damage, and the log ends there; `damage` says so.
fn read_rows<const N: usize>(dir: &Path) -> Result<(Vec<LogRow<N>>, Option<String>)> {
    let segments = log_segments(dir).with_context(|| format!("cannot list {}", dir.display()))?;
    if segments.is_empty() {
        anyhow::bail!("{} holds no log (log.csv)", dir.display());
    }
    let mut rows = Vec::new();
    for seg in &segments {
        match read_log::<N>(seg) {
            Ok(r) => rows.extend(r),
            Err(e) => {
                let Some(bad) = error_row(&e).filter(|&r| r >= 1) else {
                    return Err(e).context("cannot read the run's log");
                };
                // The rows before the damaged one, read by the same reader from a copy.
                let text = std::fs::read_to_string(seg)
                    .with_context(|| format!("cannot read {}", seg.display()))?;
                let keep: Vec<&str> = text.lines().take(bad as usize).collect();
                let tmp = std::env::temp_dir().join(format!(
                    "fuzzyloop-replay-{}-{}.csv",
                    std::process::id(),
                    rows.len()
                ));
                std::fs::write(&tmp, keep.join("\n") + "\n")
                    .with_context(|| format!("cannot write {}", tmp.display()))?;
                let prefix = read_log::<N>(&tmp);
                let _ = std::fs::remove_file(&tmp);
                rows.extend(prefix.context("cannot read the rows before the damage")?);
                let later =
                    segments.len() - 1 - segments.iter().position(|s| s == seg).unwrap_or(0);
                return Ok((
                    rows,
                    Some(format!(
                        "{e} — the log is read up to the row before it{}",
                        if later > 0 {
                            format!(" ({later} later segment(s) not read)")
                        } else {
                            String::new()
                        }
                    )),
                ));
            }
        }
    }
    Ok((rows, None))
}

fn load<const N: usize>(dir: &Path, cfg: ValidConfig) -> Result<Recorded<N>> {
    let (rows, damage) = read_rows::<N>(dir)?;
    Ok(Recorded { cfg, rows, damage })
}

/// Run `fuzzyloop replay`.
pub fn run(opts: ReplayOptions) -> Result<()> {
    let cfg = load_config(&opts.run_dir)?;
    with_dof(cfg.dof(), ReplayCmd { opts: &opts, cfg })?
}

struct ReplayCmd<'a> {
    opts: &'a ReplayOptions,
    cfg: ValidConfig,
}

impl DofVisitor for ReplayCmd<'_> {
    type Output = Result<()>;
    fn visit<const N: usize>(self) -> Result<()> {
        replay_n::<N>(self.opts, self.cfg)
    }
}

fn set_error(e: SetError) -> anyhow::Error {
    // A bad --set is a bad command line: exit 2, the key named.
    ExitStatusError {
        code: 2,
        message: e.to_string(),
    }
    .into()
}

fn replay_n<const N: usize>(opts: &ReplayOptions, cfg: ValidConfig) -> Result<()> {
    let rec = load::<N>(&opts.run_dir, cfg)?;
    if let Some(d) = &rec.damage {
        println!("log damaged: {d}");
    }
    let recorded =
        Schedule::from_log(&rec.cfg, &rec.rows).context("cannot rebuild the run's schedule")?;
    let misses = recorded.misses();
    println!(
        "{}: {} periods, {} logged rows, {} recorded misses, {} refusal periods",
        opts.run_dir.display(),
        recorded.planned_periods,
        rec.rows.len(),
        misses.len(),
        recorded.periods.iter().filter(|p| p.refusals != 0).count()
    );
    let what_cfg = apply_set(&rec.cfg, &opts.assignments()).map_err(set_error)?;
    let schedule = if opts.no_misses {
        recorded.clean_like()
    } else {
        recorded.clone()
    };
    if !opts.sweep.is_empty() {
        return sweep_n::<N>(opts, &rec, &what_cfg, &schedule);
    }
    let started = std::time::Instant::now();
    let run = replay::<N>(&what_cfg, &schedule)?;
    let elapsed = started.elapsed();
    if !opts.what_if() {
        let v = verify(&rec.rows, &recorded, &run);
        println!("{}", v.line());
        // Bit for bit holds against the recording build; say so when this is another one, so
        // that a rounding difference from a changed build is not read as a damaged log.
        let recorded_by = crate::report::RunReport::read(&opts.run_dir.join("report.json"))
            .ok()
            .map(|r| r.build.build_id);
        if let Some(b) = recorded_by.filter(|b| b != fuzzyloop_ipc::build_id()) {
            println!(
                "  note: recorded by build {b}, replayed by build {}; a build that changed the plant's or the law's arithmetic reproduces a run only up to its first rounding difference (docs/replay.md)",
                fuzzyloop_ipc::build_id()
            );
        }
        println!(
            "  [{} periods replayed in {:.1} ms]",
            run.rows.len(),
            elapsed.as_secs_f64() * 1e3
        );
        if v.identical() {
            return Ok(());
        }
        let code = if v.first_difference.is_some() {
            EXIT_DIFFERS
        } else {
            EXIT_INCOMPLETE
        };
        return Err(ExitStatusError {
            code,
            message: if code == EXIT_DIFFERS {
                "the replay differs from the log".into()
            } else {
                "the log is incomplete: reproduced only up to its first loss".into()
            },
        }
        .into());
    }
    // The what-if directory.
    let out = opts
        .out
        .clone()
        .unwrap_or_else(|| opts.run_dir.join(opts.slug("whatif", &opts.assignments())));
    prepare(&out, "replay", whatif_owns)?;
    write_log(&out.join("log.csv"), &run.rows)?;
    std::fs::write(out.join("config.toml"), what_cfg.to_toml_string())
        .with_context(|| format!("cannot write {}", out.join("config.toml").display()))?;
    let a = Metrics::of(&rec.rows);
    let b = Metrics::of(&run.rows);
    let (la, lb) = ("recorded", "what-if");
    print!("{}", table(la, &a, lb, &b));
    let comparison = table_json(la, &a, lb, &b);
    write_json(&out.join("comparison.json"), &comparison)?;
    let report = serde_json::json!({
        "kind": "what_if",
        "run_dir": opts.run_dir.display().to_string(),
        "controller": format!("{:?}", what_cfg.controller.law).to_lowercase(),
        "set": opts.assignments(),
        "no_misses": opts.no_misses,
        "periods": run.rows.len(),
        "recorded_misses": misses.len(),
        "what_if_misses": run.arbiter.misses,
        "what_if_safe_state_entries": run.arbiter.safe_state_entries,
        "replay_wall_time_s": elapsed.as_secs_f64(),
        "comparison": comparison,
    });
    write_json(&out.join("report.json"), &report)?;
    if opts.plots {
        let title = format!(
            "{} vs what-if ({})",
            run_name(&opts.run_dir),
            describe(opts)
        );
        for p in replay_plot::overlays(&out, &title, la, &rec.rows, lb, &run.rows)? {
            println!("  {}", p.display());
        }
    }
    println!("  what-if: {}", out.display());
    Ok(())
}

fn describe(opts: &ReplayOptions) -> String {
    let mut parts = opts.assignments();
    if opts.no_misses {
        parts.push("no misses".into());
    }
    parts.join(", ")
}

fn run_name(dir: &Path) -> String {
    dir.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| dir.display().to_string())
}

/// The what-if's rows as a log with timing columns (on the replay's clock), so that
/// `compare` and the log readers take a what-if directory as they take a run directory.
fn write_log<const N: usize>(path: &Path, rows: &[LogRow<N>]) -> Result<()> {
    use std::io::Write;
    let tmp = path.with_extension("csv.partial");
    let f =
        std::fs::File::create(&tmp).with_context(|| format!("cannot create {}", tmp.display()))?;
    let mut w = std::io::BufWriter::new(f);
    let measured = rows.first().is_some_and(|r| r.measured.is_some());
    writeln!(
        w,
        "{}",
        fuzzyloop_engine::log_header_with::<N>(true, measured)
    )?;
    for r in rows {
        fuzzyloop_engine::write_log_row(&mut w, r)?;
    }
    w.into_inner().map_err(|e| e.into_error())?.sync_all()?;
    std::fs::rename(&tmp, path).with_context(|| format!("cannot rename to {}", path.display()))?;
    Ok(())
}

fn write_json(path: &Path, v: &serde_json::Value) -> Result<()> {
    std::fs::write(path, serde_json::to_string_pretty(v)? + "\n")
        .with_context(|| format!("cannot write {}", path.display()))
}

/// Files a what-if directory holds (what a second what-if into it replaces).
fn whatif_owns(name: &str) -> bool {
    [
        "log.csv",
        "log.csv.partial",
        "config.toml",
        "report.json",
        "comparison.json",
        "tracking_error.png",
        "u.png",
        "bounds.png",
    ]
    .contains(&name)
}

fn sweep_owns(name: &str) -> bool {
    name == "sweep.csv"
        || name == "sweep.json"
        || (name.starts_with("sweep") && name.ends_with(".png"))
}

fn prepare(out: &Path, command: &str, owned: fn(&str) -> bool) -> Result<()> {
    outdir::prepare(out, command, outdir::NonEmpty::Clean { owned: &owned })?;
    Ok(())
}

fn sweep_n<const N: usize>(
    opts: &ReplayOptions,
    rec: &Recorded<N>,
    base: &ValidConfig,
    schedule: &Schedule,
) -> Result<()> {
    let axes = opts
        .sweep
        .iter()
        .map(|a| Axis::parse(a, base))
        .collect::<Result<Vec<_>, _>>()
        .map_err(set_error)?;
    let started = std::time::Instant::now();
    let points = sweep::<N>(base, schedule, &axes).map_err(|e| match e {
        fuzzyloop_replay::sweep::SweepError::Set(s) => set_error(s),
        other => other.into(),
    })?;
    let elapsed = started.elapsed();
    println!(
        "sweep: {} points of {} periods in {:.3} s on {} threads",
        points.len(),
        schedule.len(),
        elapsed.as_secs_f64(),
        rayon::current_num_threads()
    );
    let keys: Vec<String> = axes.iter().map(|a| a.key.clone()).collect();
    let out = opts
        .out
        .clone()
        .unwrap_or_else(|| opts.run_dir.join(opts.slug("sweep", &keys)));
    prepare(&out, "replay --sweep", sweep_owns)?;
    // The table: one line per point.
    let mut csv = keys.join(",");
    let jn = |base: &str, j: usize| {
        if N == 1 {
            base.to_string()
        } else {
            format!("{base}_{}", j + 1)
        }
    };
    for j in 0..N {
        csv += &format!(",{}", jn("rms_error_rad", j));
    }
    for j in 0..N {
        csv += &format!(",{}", jn("max_error_rad", j));
    }
    csv += ",max_abs_u_nm,safe_state_periods,missed_periods\n";
    for p in &points {
        let mut line: Vec<String> = p.values.iter().map(|v| v.to_string()).collect();
        line.extend(
            p.metrics
                .rms_error_rad
                .iter()
                .map(|v| v.map_or(String::new(), |v| v.to_string())),
        );
        line.extend(p.metrics.max_error_rad.iter().map(|v| v.to_string()));
        line.push(p.metrics.max_abs_u().to_string());
        line.push(p.metrics.safe_state_periods.to_string());
        line.push(p.metrics.missed_periods.to_string());
        csv += &(line.join(",") + "\n");
    }
    std::fs::write(out.join("sweep.csv"), &csv)
        .with_context(|| format!("cannot write {}", out.join("sweep.csv").display()))?;
    let recorded = Metrics::of(&rec.rows);
    write_json(
        &out.join("sweep.json"),
        &serde_json::json!({
            "run_dir": opts.run_dir.display().to_string(),
            "base": opts.assignments(),
            "no_misses": opts.no_misses,
            "axes": axes,
            "periods": schedule.len(),
            "wall_time_s": elapsed.as_secs_f64(),
            "threads": rayon::current_num_threads(),
            "recorded": recorded,
            "points": points,
        }),
    )?;
    // The best point by RMS over joints, on stdout beside the recorded setting.
    let total = |m: &Metrics| {
        let v: Vec<f64> = m.rms_error_rad.iter().flatten().copied().collect();
        (!v.is_empty()).then(|| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt())
    };
    print!("{}", csv_preview(&csv, 12));
    if let Some(best) = points
        .iter()
        .filter_map(|p| total(&p.metrics).map(|t| (t, p)))
        .min_by(|a, b| a.0.total_cmp(&b.0))
    {
        println!(
            "lowest RMS error: {:.4e} rad at {} (recorded run: {})",
            best.0,
            axes.iter()
                .zip(&best.1.values)
                .map(|(a, v)| format!("{}={v}", a.key))
                .collect::<Vec<_>>()
                .join(", "),
            total(&recorded).map_or("none".into(), |t| format!("{t:.4e} rad"))
        );
    }
    println!("  {}", out.join("sweep.csv").display());
    if opts.plots {
        let title = format!("{}: sweep", run_name(&opts.run_dir));
        for p in replay_plot::sweep_figures::<N>(&out, &title, &axes, &points)? {
            println!("  {}", p.display());
        }
    }
    Ok(())
}

/// The first `n` lines of the table (and how many more there are).
fn csv_preview(csv: &str, n: usize) -> String {
    let lines: Vec<&str> = csv.lines().collect();
    let mut s: String = lines
        .iter()
        .take(n + 1)
        .map(|l| format!("  {l}\n"))
        .collect();
    if lines.len() > n + 1 {
        s += &format!("  … {} more rows in sweep.csv\n", lines.len() - n - 1);
    }
    s
}

/// Run `fuzzyloop compare RUN_A RUN_B`.
pub fn compare(a: &Path, b: &Path, out: Option<PathBuf>, plots: bool) -> Result<()> {
    let ca = load_config(a)?;
    let cb = load_config(b)?;
    if ca.dof() != cb.dof() {
        anyhow::bail!(
            "{} has n = {} degrees of freedom, {} has n = {}: only runs of the same plant compare",
            a.display(),
            ca.dof(),
            b.display(),
            cb.dof()
        );
    }
    with_dof(
        ca.dof(),
        CompareCmd {
            a,
            b,
            ca,
            cb,
            out,
            plots,
        },
    )?
}

struct CompareCmd<'a> {
    a: &'a Path,
    b: &'a Path,
    ca: ValidConfig,
    cb: ValidConfig,
    out: Option<PathBuf>,
    plots: bool,
}

impl DofVisitor for CompareCmd<'_> {
    type Output = Result<()>;
    fn visit<const N: usize>(self) -> Result<()> {
        let ra = load::<N>(self.a, self.ca)?;
        let rb = load::<N>(self.b, self.cb)?;
        for (d, r) in [(self.a, &ra), (self.b, &rb)] {
            if let Some(e) = &r.damage {
                println!("{}: log damaged: {e}", d.display());
            }
        }
        let (la, lb) = (run_name(self.a), run_name(self.b));
        let (ma, mb) = (Metrics::of(&ra.rows), Metrics::of(&rb.rows));
        print!("{}", table(&la, &ma, &lb, &mb));
        let out = self
            .out
            .unwrap_or_else(|| PathBuf::from(format!("compare-{la}-{lb}")));
        prepare(&out, "compare", whatif_owns)?;
        write_json(
            &out.join("comparison.json"),
            &table_json(&la, &ma, &lb, &mb),
        )?;
        if self.plots {
            let title = format!("{la} vs {lb}");
            for p in replay_plot::overlays(&out, &title, &la, &ra.rows, &lb, &rb.rows)? {
                println!("  {}", p.display());
            }
        }
        println!("  comparison: {}", out.join("comparison.json").display());
        Ok(())
    }
}
