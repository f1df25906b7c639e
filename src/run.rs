//! `fuzzyloop run`: start logger, controller and plant as three processes on one instance,
//! supervise them, stop them, and print one report.

use crate::plot::PlotTitle;
use crate::report::{Inputs, RunReport};
use anyhow::{bail, Context, Result};
use fuzzyloop_config::{LawKind, ValidConfig};
use fuzzyloop_engine::{log_segments, read_run_log, with_dof, DofVisitor, RunSummary};
use fuzzyloop_ipc::{Instance, Role};
use fuzzyloop_rt::Termination;
use fuzzyloop_services::common::ExitStatusError;
use fuzzyloop_services::summary::{self, ControllerSummary, LoggerSummary, PlantSummary};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

pub use crate::external::External;

/// Options of one supervised run.
pub struct RunOptions {
    pub config: ValidConfig,
    pub out: Option<PathBuf>,
    pub require_rt: bool,
    pub plots: bool,
    pub quiet: bool,
    /// Print the report (the benchmark reads the summaries itself).
    pub report: bool,
    /// Print the report as JSON instead of text.
    pub json: bool,
    /// Pass/fail limits (exit 3 when one is breached).
    pub thresholds: crate::report::Thresholds,
    /// The role the user's own process takes (`--controller external`, `--plant external`):
    /// `run` does not start it and waits for it on the instance's streams.
    pub external: Option<External>,
    /// How long to wait for the external process.
    pub peer_timeout: Duration,
}

/// How often `run` restarts a logger that died while the loop ran.
const MAX_LOGGER_RESTARTS: usize = 3;

/// Exit status of a run that breached a `--max-…` threshold (README, "Exit status").
pub const EXIT_THRESHOLD: u8 = 3;

struct Proc {
    role: &'static str,
    child: Child,
}

/// The executable to start the three roles from: this very program. `/proc/self/exe` opens
/// the running image itself, so the children are the same build as the supervisor even if the
/// file on disk was replaced meanwhile (a `cargo build`, an install); the path of
/// [`std::env::current_exe`] where /proc is not mounted.
fn self_exe() -> Result<PathBuf> {
    let proc_self = PathBuf::from("/proc/self/exe");
    if proc_self.exists() {
        return Ok(proc_self);
    }
    std::env::current_exe().context("cannot find the fuzzyloop executable's own path")
}

fn tail(path: &Path, lines: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let v: Vec<&str> = text.lines().collect();
    v[v.len().saturating_sub(lines)..].join("\n")
}

/// Send `sig` to a child that has not been reaped (callers check with `try_wait` first: a
/// reaped child's pid may be another process's by now).
fn signal(child: &Child, sig: rustix::process::Signal) {
    let _ = rustix::process::kill_process(rustix::process::Pid::from_child(child), sig);
}

fn stop_all(procs: &mut [Proc]) {
    for p in procs.iter_mut() {
        // Ok(None): alive and not reaped (std keeps the status of one it reaped).
        if matches!(p.child.try_wait(), Ok(None)) {
            signal(&p.child, rustix::process::Signal::TERM);
        }
    }
    let deadline = Instant::now() + Duration::from_secs(5);
    for p in procs.iter_mut() {
        while matches!(p.child.try_wait(), Ok(None)) {
            if Instant::now() > deadline {
                let _ = p.child.kill();
                let _ = p.child.wait();
                break;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

/// Start `role` from this executable under the name `fuzzyloop-<role>` (argv[0]), which is
/// what selects the role and what `ps -f` shows.
fn spawn(role: &'static str, exe: &Path, args: &[String], run_dir: &Path) -> Result<Proc> {
    spawn_as(role, &format!("{role}.log"), exe, args, run_dir)
}

fn spawn_as(
    role: &'static str,
    log_name: &str,
    exe: &Path,
    args: &[String],
    run_dir: &Path,
) -> Result<Proc> {
    use std::os::unix::process::CommandExt;
    let log = run_dir.join(log_name);
    let f =
        std::fs::File::create(&log).with_context(|| format!("cannot create {}", log.display()))?;
    let name = format!("fuzzyloop-{role}");
    let child = Command::new(exe)
        .arg0(&name)
        .args(args)
        .stdin(Stdio::null())
        .stdout(f.try_clone()?)
        .stderr(f)
        .spawn()
        .with_context(|| format!("cannot start {name} from {}", exe.display()))?;
    Ok(Proc { role, child })
}

fn wait_ready(p: &mut Proc, run_dir: &Path, timeout: Duration, term: &Termination) -> Result<()> {
    wait_marker(p, &format!("{}.log", p.role), run_dir, timeout, term)
}

fn wait_marker(
    p: &mut Proc,
    log_name: &str,
    run_dir: &Path,
    timeout: Duration,
    term: &Termination,
) -> Result<()> {
    let marker = run_dir.join(format!("{}.ready", p.role));
    let start = Instant::now();
    while !marker.exists() {
        if let Some(status) = p.child.try_wait()? {
            bail!(
                "{} exited during start-up ({status}):\n{}",
                p.role,
                tail(&run_dir.join(log_name), 10)
            );
        }
        if let Some(sig) = term.signal() {
            return Err(interrupted(sig, "during start-up, before the loop ran").into());
        }
        if start.elapsed() > timeout {
            bail!(
                "{} did not become ready within {:?}:\n{}",
                p.role,
                timeout,
                tail(&run_dir.join(log_name), 10)
            );
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    Ok(())
}

/// The summaries of a finished run (`<run_dir>/<role>.json`; one per logger that ran).
pub struct Summaries {
    pub plant: PlantSummary,
    pub controller: ControllerSummary,
    /// What the loggers logged, together (a logger restarted by the supervisor writes its own
    /// segments and summary).
    pub logger: LogAccount,
}

/// The logging of a run across all its loggers, counted from the segments themselves: a
/// logger killed before its summary still left its rows.
#[derive(Debug, Default)]
pub struct LogAccount {
    /// The log segments in order, with their complete data rows.
    pub files: Vec<(PathBuf, u64)>,
    /// Rows in all segments.
    pub rows: u64,
    /// States lost: published by the plant and in no segment (exact, across restarts).
    pub states_lost: u64,
    /// Rows of all segments that hold a command: the commands logged, counted from the
    /// segments like the states (a killed logger leaves no summary, but its rows).
    pub commands_logged: u64,
    /// Commands received / lost (gaps) by the loggers that wrote a summary.
    pub commands_received: u64,
    pub commands_lost: u64,
    /// Commands the loggers refused (future periods, wrong quote, duplicates).
    pub refused_commands: u64,
    /// Loggers that left no summary (killed).
    pub without_summary: usize,
    /// Summaries of the loggers, in segment order.
    pub summaries: Vec<LoggerSummary>,
}

impl LogAccount {
    fn read(run_dir: &Path, states_published: u64) -> Result<Self> {
        let mut a = Self::default();
        let segments = log_segments(run_dir)?;
        if segments.is_empty() {
            bail!("{} has no log (log.csv)", run_dir.display());
        }
        for log in segments {
            let (rows, with_command) = count_rows(&log)?;
            a.rows += rows;
            a.commands_logged += with_command;
            // Each logger's summary is named after its first segment.
            let sp = run_dir.join(format!(
                "{}.json",
                fuzzyloop_services::logger::summary_name(&log)
            ));
            if sp.exists() {
                let s: LoggerSummary = summary::read(&sp)?;
                a.commands_received += s.commands_received;
                a.commands_lost += s.commands_lost;
                a.refused_commands += s.refused_commands;
                a.summaries.push(s);
            } else if !a
                .summaries
                .iter()
                .any(|s| s.segments.iter().any(|p| Path::new(p) == log))
            {
                a.without_summary += 1;
            }
            a.files.push((log, rows));
        }
        a.states_lost = states_published.saturating_sub(a.rows);
        Ok(a)
    }
}

/// Complete data rows of a log segment and how many of them hold a command (a row without
/// one has empty controller columns: its third field, `q_d`, is empty). Streamed, through
/// `safe_file` (no symlink, a regular file, read to its size at open).
fn count_rows(log: &Path) -> Result<(u64, u64)> {
    use std::io::BufRead;
    let f = fuzzyloop_engine::safe_file::open_bounded(log)
        .with_context(|| format!("cannot read {}", log.display()))?;
    let mut r = std::io::BufReader::new(f);
    let mut line = Vec::new();
    let (mut lines, mut with_command) = (0u64, 0u64);
    loop {
        line.clear();
        let n = r
            .read_until(b'\n', &mut line)
            .with_context(|| format!("cannot read {}", log.display()))?;
        // Complete rows only: lines ended by a newline.
        if n == 0 || line.last() != Some(&b'\n') {
            break;
        }
        lines += 1;
        if lines > 1
            && line
                .split(|&b| b == b',')
                .nth(2)
                .is_some_and(|f| !f.is_empty())
        {
            with_command += 1;
        }
    }
    Ok((lines.saturating_sub(1), with_command))
}

impl Summaries {
    /// The summaries of a run whose `external` side is the user's process: that side's is
    /// derived from the log (crate::external), the others are read.
    pub fn read_with(
        run_dir: &Path,
        cfg: &ValidConfig,
        external: Option<External>,
    ) -> Result<Self> {
        use crate::external::{derive, Derived};
        let Some(ext) = external else {
            return Self::read(run_dir);
        };
        let derived = derive(run_dir, cfg, ext)
            .with_context(|| format!("cannot read the log of the external {}", ext.role()))?;
        let (plant, controller) = match derived {
            Derived::Plant(p) => (*p, summary::read(&run_dir.join("controller.json"))?),
            Derived::Controller(c) => (summary::read(&run_dir.join("plant.json"))?, *c),
        };
        let logger = LogAccount::read(run_dir, plant.states_published)?;
        Ok(Self {
            plant,
            controller,
            logger,
        })
    }

    pub fn read(run_dir: &Path) -> Result<Self> {
        let plant: PlantSummary = summary::read(&run_dir.join("plant.json"))?;
        let logger = LogAccount::read(run_dir, plant.states_published)?;
        Ok(Self {
            controller: summary::read(&run_dir.join("controller.json"))?,
            plant,
            logger,
        })
    }
}

/// The last log segment of a run directory (the one a logger wrote last).
fn newest_log(run_dir: &Path) -> Option<PathBuf> {
    log_segments(run_dir)
        .ok()
        .and_then(|v| v.into_iter().last())
}

/// A JSON file without a schema of ours (the plant's histogram buckets, cyclictest's output).
pub fn read_json(path: &Path) -> Result<serde_json::Value> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{} is not valid JSON", path.display()))
}

/// The error of an interrupted run: exit 128 + signal, as a shell reports a signal.
fn interrupted(sig: i32, what: &str) -> ExitStatusError {
    let name = fuzzyloop_rt::signal_name(sig);
    ExitStatusError {
        code: 128 + sig as u8,
        message: format!("interrupted by {name} {what}"),
    }
}

/// What the report takes from the log (all its segments, in order): the figures of merit
/// and, if asked, the plots, for the n of the run.
struct LogReport<'a> {
    run_dir: &'a Path,
    cfg: &'a ValidConfig,
    law: LawKind,
    plots: bool,
    title: PlotTitle,
}

/// The log's summary, its step / frequency-response figures, and the plots written (or why
/// not).
type LogFigures = (
    RunSummary,
    crate::response::Response,
    Option<Result<Vec<PathBuf>>>,
);

impl DofVisitor for LogReport<'_> {
    type Output = Result<LogFigures>;
    fn visit<const N: usize>(self) -> Result<LogFigures> {
        let rows = read_run_log::<N>(self.run_dir)?;
        let response = crate::response::Response::of(self.cfg, &rows)?;
        let plots = self.plots.then(|| {
            let mut p =
                crate::plot::write_run_plots(self.run_dir, "run", &rows, self.law, &self.title)?;
            let heading = format!(
                "{}, instance {}, {}",
                crate::plot::law_title(self.law),
                self.title.instance,
                self.title.started
            );
            p.extend(response.plot(self.run_dir, "run", &rows, &heading)?);
            Ok(p)
        });
        Ok((RunSummary::from_rows(&rows), response, plots))
    }
}

/// Run the three processes and report. Returns the run directory.
pub fn run(opts: RunOptions) -> Result<PathBuf> {
    let cfg = &opts.config;
    let instance = Instance::new(&cfg.ipc.instance)?;
    // One supervisor per instance, atomically (two runs started at the same instant both
    // passed the registry check below and talked to each other's processes).
    let _run_lock = instance
        .lock("run", "fuzzyloop run")
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    for role in [Role::Plant, Role::Controller, Role::Logger] {
        if let Some(pid) = instance.running(role) {
            bail!(
                "instance {:?} is already running (pid {pid}); stop it or use --instance NAME",
                instance.name()
            );
        }
    }
    let exe = self_exe()?;
    let stamp = crate::outdir::utc_stamp(std::time::SystemTime::now());
    let out = opts
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(&cfg.logging.dir));
    // <out>/<instance>-<UTC time>/ (a suffix -2 should the second repeat), <out>/latest.
    let run_dir = crate::outdir::new_in(&out, &format!("{}-{stamp}", instance.name()))
        .context("cannot create the run directory")?;
    let cfg_path = run_dir.join("config.toml");
    // The roles get the config by its sha256 and refuse any other content; the report is of
    // this text, not of what the directory holds later (issue 24, item 9).
    let config_toml = cfg.to_toml_string();
    std::fs::write(&cfg_path, &config_toml)
        .with_context(|| format!("cannot write {}", cfg_path.display()))?;
    let config_sha256 = fuzzyloop_services::common::sha256_hex(config_toml.as_bytes());

    // The signal number, so the exit status can say which (130 for SIGINT, 143 for SIGTERM).
    let term = Termination::install()?;
    let started_at = std::time::SystemTime::now();
    let mut args = vec![
        "--config".to_string(),
        cfg_path.display().to_string(),
        "--run-dir".into(),
        run_dir.display().to_string(),
        "--config-sha256".into(),
        config_sha256,
    ];
    if opts.require_rt {
        args.push("--require-rt".into());
    }
    let external = opts.external;
    // The process that ends the run: the plant, or with an external plant our controller
    // (it exits after the plant's END_OF_RUN state).
    let finisher = if external == Some(External::Plant) {
        "controller"
    } else {
        "plant"
    };
    let mut procs: Vec<Proc> = Vec::new();
    let mut logger_events: Vec<String> = Vec::new();
    let mut logger_given_up = false;
    let started = Instant::now();
    let result = (|| -> Result<()> {
        for role in ["logger", "controller", "plant"] {
            if external.is_some_and(|e| e.role() == role) {
                continue;
            }
            let mut role_args = args.clone();
            if role == "controller" && external == Some(External::Plant) {
                role_args.push("--plant-timeout".into());
                // The role's --plant-timeout is in seconds.
                role_args.push(fuzzyloop_config::to_seconds(opts.peer_timeout).to_string());
            }
            let p = spawn(role, &exe, &role_args, &run_dir)?;
            procs.push(p);
            let last = procs.len() - 1;
            if role != "plant" {
                wait_ready(&mut procs[last], &run_dir, Duration::from_secs(10), &term)?;
            }
        }
        if let Some(e) = external {
            let msg = format!(
                "waiting up to {:.0} s for your {} on instance {:?} (docs/interop.md \"Writing a {}\")",
                opts.peer_timeout.as_secs_f64(),
                e.role(),
                instance.name(),
                e.role()
            );
            if !opts.quiet {
                eprintln!("{msg}");
            }
        }

        let planned = cfg.timing.duration;
        let bar = if opts.quiet {
            indicatif::ProgressBar::hidden()
        } else {
            indicatif::ProgressBar::new(cfg.periods())
        };
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} ticks  {msg}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        let monitor_node = instance.node(Role::Monitor).ok();
        let status = monitor_node
            .as_ref()
            .and_then(|n| instance.status_subscriber(n).ok());
        loop {
            if term.signal().is_some() {
                // Stopped below like a finished run; the services write their summaries.
                bar.finish_and_clear();
                return Ok(());
            }
            let mut logger_died = None;
            for (i, p) in procs.iter_mut().enumerate() {
                if let Some(st) = p.child.try_wait()? {
                    // Ctrl-C in a terminal reaches the children too: their exit is the
                    // interruption's, not a failure.
                    if term.signal().is_some() {
                        bar.finish_and_clear();
                        return Ok(());
                    }
                    if p.role == finisher && st.success() {
                        bar.finish_and_clear();
                        return Ok(());
                    }
                    if p.role == "logger" && st.success() && external == Some(External::Plant) {
                        // The external plant ended: the logger drained its last states and
                        // finished before our controller's grace period ran out.
                        continue;
                    }
                    if let Some(e) = external.filter(|_| {
                        st.code() == Some(fuzzyloop_services::common::EXIT_NO_PEER as i32)
                    }) {
                        bail!(
                            "no external {} connected to instance {:?} within {:.0} s (--peer-timeout): start yours with --instance {} (docs/interop.md \"Writing a {}\"):\n{}",
                            e.role(),
                            instance.name(),
                            opts.peer_timeout.as_secs_f64(),
                            instance.name(),
                            e.role(),
                            tail(&run_dir.join(format!("{}.log", p.role)), 5)
                        );
                    }
                    if p.role == "logger" {
                        logger_died = Some((i, st));
                        break;
                    }
                    bail!(
                        "{} exited unexpectedly ({st}):\n{}",
                        p.role,
                        tail(&run_dir.join(format!("{}.log", p.role)), 10)
                    );
                }
            }
            if let Some((i, st)) = logger_died {
                // The loop is healthy: keep it running. Repair the dead logger's last segment
                // (whole rows only) and start a new logger, which writes new segments (nothing
                // is overwritten); after MAX_LOGGER_RESTARTS, go on without one.
                procs.remove(i);
                let repaired = newest_log(&run_dir).map(|p| {
                    let rows = fuzzyloop_services::logger::repair_log(&p);
                    (p, rows)
                });
                let what = format!(
                    "logger exited ({st}){}",
                    match &repaired {
                        Some((p, Ok(rows))) =>
                            format!("; {} kept with {rows} whole rows", p.display()),
                        Some((p, Err(e))) =>
                            format!("; {} could not be repaired: {e}", p.display()),
                        None => String::new(),
                    }
                );
                if !logger_given_up && logger_events.len() < MAX_LOGGER_RESTARTS {
                    let n = logger_events.len() + 2;
                    let log_name = format!("logger-{n}.log");
                    let _ = std::fs::remove_file(run_dir.join("logger.ready"));
                    let mut p = spawn_as("logger", &log_name, &exe, &args, &run_dir)?;
                    match wait_marker(&mut p, &log_name, &run_dir, Duration::from_secs(10), &term) {
                        Ok(()) => {
                            logger_events.push(format!("{what}; restarted ({log_name})"));
                            procs.push(p);
                        }
                        Err(e) => {
                            logger_events.push(format!(
                                "{what}; restart failed ({e:#}); the loop ran on without a logger"
                            ));
                            logger_given_up = true;
                        }
                    }
                } else {
                    logger_events.push(format!(
                        "{what}; not restarted again (at most {MAX_LOGGER_RESTARTS} restarts); the loop ran on without a logger"
                    ));
                    logger_given_up = true;
                }
                bar.println(format!(
                    "warning: {}",
                    logger_events.last().map(String::as_str).unwrap_or("")
                ));
            }
            if let Some(sub) = &status {
                let mut latest = None;
                while let Ok(Some(s)) = sub.receive() {
                    latest = Some(*s);
                }
                if let Some(s) = latest {
                    bar.set_position(s.ticks);
                    // Quantiles of the plant's coarse histograms, computed here, not in the
                    // plant: bucket upper edges (at most 12.5 % high).
                    bar.set_message(format!(
                        "misses {}{}{}  response p99 {:.0} us  wake-up p99 {:.0} us",
                        s.misses,
                        if s.safe_state != 0 { " SAFE STATE" } else { "" },
                        if s.refused_commands != 0 {
                            format!("  refused {}", s.refused_commands)
                        } else {
                            String::new()
                        },
                        s.response.quantile(0.99) as f64 / 1e3,
                        s.wakeup.quantile(0.99) as f64 / 1e3
                    ));
                }
            }
            if started.elapsed()
                > planned + cfg.rt.connect_timeout.max(opts.peer_timeout) + Duration::from_secs(30)
            {
                bail!(
                    "plant did not finish within {:.0} s of its planned {} s",
                    started.elapsed().as_secs_f64(),
                    fuzzyloop_config::to_seconds(planned)
                );
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    })();
    stop_all(&mut procs);
    result?;
    let signal = term.signal();
    if opts.report {
        let report = report(
            &run_dir,
            cfg,
            &config_toml,
            &opts,
            started_at,
            signal.is_some(),
            &logger_events,
        )?;
        if opts.json {
            print!("{}", report.to_json());
        } else {
            print!("{}", report.to_text());
        }
        if let Some(sig) = signal {
            return Err(interrupted(
                sig,
                &format!(
                    "after {} of {} ticks (report above)",
                    report.ticks, report.planned_ticks
                ),
            )
            .into());
        }
        if !report.breaches.is_empty() {
            return Err(ExitStatusError {
                code: EXIT_THRESHOLD,
                message: format!("run failed its thresholds: {}", report.breaches.join("; ")),
            }
            .into());
        }
        if report.end.truncated() {
            // No threshold set (with one, the truncation is a breach above): still a failure.
            return Err(ExitStatusError {
                code: 1,
                message: format!(
                    "the loop ended after {} of {} planned ticks without `run` being asked to stop{} (report above)",
                    report.ticks,
                    report.planned_ticks,
                    report
                        .end
                        .plant_signal
                        .as_ref()
                        .map(|e| format!("; the plant got {e}"))
                        .unwrap_or_default()
                ),
            }
            .into());
        }
    } else if let Some(sig) = signal {
        return Err(interrupted(sig, "(no report)").into());
    }
    Ok(run_dir)
}

/// Build the report of a stopped run from its summaries and log, and write report.json.
fn report(
    run_dir: &Path,
    cfg: &ValidConfig,
    config_toml: &str,
    opts: &RunOptions,
    started: std::time::SystemTime,
    interrupted: bool,
    logger_events: &[String],
) -> Result<RunReport> {
    let Summaries {
        plant,
        controller,
        logger,
    } = Summaries::read_with(run_dir, cfg, opts.external)?;
    let external_law = opts.external == Some(External::Controller);
    let log_files = log_segments(run_dir).unwrap_or_default();
    // The log is read once, for its n, for the error and the plots; a log that cannot be read
    // is reported in the report, not as a failure of the run.
    let figures = with_dof(
        cfg.dof(),
        LogReport {
            run_dir,
            cfg,
            law: cfg.controller.law,
            plots: opts.plots,
            title: PlotTitle {
                law: external_law.then(|| "external controller".to_string()),
                instance: cfg.ipc.instance.clone(),
                started: humantime::format_rfc3339_seconds(started).to_string(),
            },
        },
    )
    .map_err(anyhow::Error::from)
    .and_then(|r| r);
    let (tracking, response, plots) = match figures {
        Ok((s, r, p)) => (Ok(s), r, p.map(|p| p.map_err(|e| format!("{e:#}")))),
        Err(e) => (Err(format!("{e:#}")), Default::default(), None),
    };
    let report = RunReport::build(Inputs {
        run_dir,
        config_toml,
        law: if external_law {
            "external"
        } else {
            cfg.controller.law.name()
        },
        external: opts.external.map(External::role),
        started,
        interrupted,
        plant: &plant,
        controller: &controller,
        logger: &logger,
        logger_events,
        tracking,
        response,
        log_files,
        plots,
        thresholds: opts.thresholds,
    });
    report.write(run_dir)?;
    Ok(report)
}
