//! `fuzzyloop run`: start logger, controller and plant as three processes on one instance,
//! supervise them, stop them, and print one report.

use anyhow::{bail, Context, Result};
use fuzzyloop_config::{Config, LawKind};
use fuzzyloop_engine::{read_log, with_dof, DofVisitor, RunSummary};
use fuzzyloop_ipc::{Instance, Role};
use fuzzyloop_rt::Percentiles;
use fuzzyloop_services::summary::{self, ControllerSummary, LoggerSummary, PlantSummary};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

/// How often `run` restarts a logger that died while the loop ran.
const MAX_LOGGER_RESTARTS: usize = 3;

/// The newest log file of a run directory (log.csv, log-2.csv, …: the one a logger wrote last).
fn newest_log(run_dir: &Path) -> Option<PathBuf> {
    (1..10_000)
        .map(|i| {
            run_dir.join(if i == 1 {
                "log.csv".to_string()
            } else {
                format!("log-{i}.csv")
            })
        })
        .take_while(|p| p.exists())
        .last()
}

/// Options of one supervised run.
pub struct RunOptions {
    pub config: Config,
    pub out: Option<PathBuf>,
    pub require_rt: bool,
    pub plots: bool,
    pub quiet: bool,
    /// Print the report (the benchmark reads the summaries itself).
    pub report: bool,
}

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

fn signal(child: &Child, sig: i32) {
    // SAFETY: kill(2) on a PID we spawned and have not reaped yet.
    unsafe { libc::kill(child.id() as i32, sig) };
}

fn stop_all(procs: &mut [Proc]) {
    for p in procs.iter() {
        if matches!(p.child.try_wait_ref(), Ok(None)) {
            signal(&p.child, libc::SIGTERM);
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

trait TryWaitRef {
    fn try_wait_ref(&self) -> std::io::Result<Option<()>>;
}

impl TryWaitRef for Child {
    fn try_wait_ref(&self) -> std::io::Result<Option<()>> {
        // A child is alive while /proc/<pid> exists and is not a zombie we already reaped.
        let stat = std::fs::read_to_string(format!("/proc/{}/stat", self.id()));
        Ok(match stat {
            Ok(s) if !s.contains(") Z ") => None,
            _ => Some(()),
        })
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

fn wait_ready(
    p: &mut Proc,
    run_dir: &Path,
    timeout: Duration,
    term: &std::sync::atomic::AtomicBool,
) -> Result<()> {
    wait_marker(p, &format!("{}.log", p.role), run_dir, timeout, term)
}

fn wait_marker(
    p: &mut Proc,
    log_name: &str,
    run_dir: &Path,
    timeout: Duration,
    term: &std::sync::atomic::AtomicBool,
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
        if term.load(Ordering::Relaxed) {
            bail!("interrupted");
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
    /// file and summary).
    pub logger: LogAccount,
}

/// The logging of a run across all its loggers, counted from the files themselves: a logger
/// killed before its summary still left its rows.
#[derive(Debug, Default)]
pub struct LogAccount {
    /// The log files in order, with their complete data rows.
    pub files: Vec<(PathBuf, u64)>,
    /// Rows in all files.
    pub rows: u64,
    /// States received by the loggers that wrote a summary.
    pub states_received: u64,
    /// States lost: published by the plant and in no log file (exact, across restarts).
    pub states_lost: u64,
    /// Commands received / lost (gaps) by the loggers that wrote a summary.
    pub commands_received: u64,
    pub commands_lost: u64,
    /// Loggers that left no summary (killed).
    pub without_summary: usize,
    /// Summaries of the loggers, in file order.
    pub summaries: Vec<LoggerSummary>,
}

impl LogAccount {
    fn read(run_dir: &Path, states_published: u64) -> Result<Self> {
        let mut a = Self::default();
        for i in 1..10_000 {
            let (log, name) = if i == 1 {
                ("log.csv".to_string(), "logger".to_string())
            } else {
                (format!("log-{i}.csv"), format!("logger-{i}"))
            };
            let log = run_dir.join(log);
            if !log.exists() {
                break;
            }
            let text =
                std::fs::read(&log).with_context(|| format!("cannot read {}", log.display()))?;
            // Complete rows only: lines ended by a newline, after the header.
            let rows = (text.iter().filter(|&&b| b == b'\n').count() as u64).saturating_sub(1);
            a.rows += rows;
            a.files.push((log, rows));
            let sp = run_dir.join(format!("{name}.json"));
            if sp.exists() {
                let s: LoggerSummary = summary::read(&sp)?;
                a.states_received += s.states_received;
                a.commands_received += s.commands_received;
                a.commands_lost += s.commands_lost;
                a.summaries.push(s);
            } else {
                a.without_summary += 1;
            }
        }
        if a.files.is_empty() {
            bail!("{} has no log (log.csv)", run_dir.display());
        }
        a.states_lost = states_published.saturating_sub(a.rows);
        Ok(a)
    }
}

impl Summaries {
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

/// A JSON file without a schema of ours (the plant's histogram buckets, cyclictest's output).
pub fn read_json(path: &Path) -> Result<serde_json::Value> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{} is not valid JSON", path.display()))
}

/// A latency in us with one decimal, "-" when nothing was recorded.
fn us(p: &Percentiles, v: fn(&Percentiles) -> u64) -> String {
    if p.count == 0 {
        "-".into()
    } else {
        format!("{:.1}", v(p) as f64 / 1000.0)
    }
}

/// What the report takes from the log: the figures of merit and, if asked, the plots, for
/// the n of the run.
struct LogReport<'a> {
    log: &'a Path,
    run_dir: &'a Path,
    law: LawKind,
    plots: bool,
}

/// The log's summary, and the plots written (or why not).
type LogFigures = (RunSummary, Option<Result<Vec<PathBuf>>>);

impl DofVisitor for LogReport<'_> {
    type Output = Result<LogFigures>;
    fn visit<const N: usize>(self) -> Result<LogFigures> {
        let rows = read_log::<N>(self.log)?;
        let plots = self
            .plots
            .then(|| crate::plot::write_log_plots(self.run_dir, "run", &rows, self.law));
        Ok((RunSummary::from_rows(&rows), plots))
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
    let stamp = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis())
        .unwrap_or(0);
    let out = opts
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(&cfg.logging.dir));
    let run_dir = out.join(format!("{}-{stamp}", instance.name()));
    std::fs::create_dir_all(&run_dir)
        .with_context(|| format!("cannot create run directory {}", run_dir.display()))?;
    let cfg_path = run_dir.join("config.toml");
    std::fs::write(&cfg_path, cfg.to_toml_string())
        .with_context(|| format!("cannot write {}", cfg_path.display()))?;

    let term = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, std::sync::Arc::clone(&term))?;
    }
    let mut args = vec![
        "--config".to_string(),
        cfg_path.display().to_string(),
        "--run-dir".into(),
        run_dir.display().to_string(),
    ];
    if opts.require_rt {
        args.push("--require-rt".into());
    }
    let mut procs: Vec<Proc> = Vec::new();
    let mut logger_events: Vec<String> = Vec::new();
    let mut logger_given_up = false;
    let started = Instant::now();
    let result = (|| -> Result<()> {
        for role in ["logger", "controller", "plant"] {
            let p = spawn(role, &exe, &args, &run_dir)?;
            procs.push(p);
            let last = procs.len() - 1;
            if role != "plant" {
                wait_ready(&mut procs[last], &run_dir, Duration::from_secs(10), &term)?;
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
            if term.load(Ordering::Relaxed) {
                bail!("interrupted: stopping all processes");
            }
            let mut logger_died = None;
            for (i, p) in procs.iter_mut().enumerate() {
                if let Some(st) = p.child.try_wait()? {
                    if p.role == "plant" && st.success() {
                        bar.finish_and_clear();
                        return Ok(());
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
                // The loop is healthy: keep it running. Repair the dead logger's file (whole
                // rows only) and start a new logger, which writes a new file (nothing is
                // overwritten); after MAX_LOGGER_RESTARTS, go on without one.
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
                    let _ = std::fs::remove_file(run_dir.join("logger.ready"));
                    let mut p =
                        spawn_as("logger", &format!("logger-{n}.log"), &exe, &args, &run_dir)?;
                    let started = wait_marker(
                        &mut p,
                        &format!("logger-{n}.log"),
                        &run_dir,
                        Duration::from_secs(10),
                        &term,
                    );
                    match started {
                        Ok(()) => {
                            logger_events.push(format!("{what}; restarted (logger-{n}.log)"));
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
                    logger_events.push(format!("{what}; not restarted again (at most {MAX_LOGGER_RESTARTS} restarts); the loop ran on without a logger"));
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
            if started.elapsed().as_secs_f64() > planned + cfg.rt.connect_timeout + 30.0 {
                bail!(
                    "plant did not finish within {:.0} s of its planned {planned} s",
                    started.elapsed().as_secs_f64()
                );
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    })();
    stop_all(&mut procs);
    result?;
    if opts.report {
        report(&run_dir, cfg, opts.plots, &logger_events)?;
    }
    Ok(run_dir)
}

fn report(run_dir: &Path, cfg: &Config, plots: bool, logger_events: &[String]) -> Result<()> {
    let Summaries {
        plant,
        controller: ctrl,
        logger,
    } = Summaries::read(run_dir)?;
    let log = run_dir.join("log.csv");
    // The log is read once, for its n, for the error and the plots; a log that cannot be read
    // is reported after the rest of the report.
    let figures = with_dof(
        cfg.dof(),
        LogReport {
            log: &log,
            run_dir,
            law: cfg.controller.law,
            plots,
        },
    )
    .map_err(anyhow::Error::from)
    .and_then(|r| r);
    let r = &plant.latency_ns.response;
    let w = &plant.latency_ns.wakeup;
    println!("fuzzyloop run: {}", run_dir.display());
    println!(
        "  ticks                 {} of {} planned",
        plant.ticks, plant.planned_ticks
    );
    match &figures {
        Ok((s, _)) => match s.rms_error_after_2s {
            Some(rms) => println!(
                "  tracking RMS error    {rms:.4e} rad after 2 s ({} periods)",
                s.periods_after_2s
            ),
            None => println!(
                "  tracking RMS error    none: no period after 2 s with a command ({} rows in the log)",
                s.periods
            ),
        },
        Err(_) => println!("  tracking RMS error    unknown: the log cannot be read (below)"),
    }
    println!(
        "  deadline misses       {} (max consecutive {}, safe-state entries {})",
        plant.deadline_misses, plant.max_consecutive_misses, plant.safe_state_entries
    );
    println!(
        "  refused samples       plant: {} commands (header {}, non-finite {}, not its controller {}), controller: {} states (header {}, stale {}, off-clock {}, catching up {}, not its plant {}); non-finite states answered with u = 0: {}",
        plant.refused_header_commands + plant.refused_non_finite_commands + plant.refused_sender_commands,
        plant.refused_header_commands,
        plant.refused_non_finite_commands,
        plant.refused_sender_commands,
        ctrl.refused_header + ctrl.refused_stale + ctrl.refused_off_clock + ctrl.catching_up + ctrl.refused_foreign,
        ctrl.refused_header,
        ctrl.refused_stale,
        ctrl.refused_off_clock,
        ctrl.catching_up,
        ctrl.refused_foreign,
        ctrl.non_finite_states
    );
    println!(
        "  drive/integrator      {} periods at the drive limit, {} over the substep budget, {} plant faults",
        plant.drive_limited_periods, plant.substep_budget_periods, plant.plant_faults
    );
    println!(
        "  controller response   p50 {} us  p99 {} us  p99.9 {} us  max {} us  (state published -> command at plant)",
        us(r, |p| p.p50),
        us(r, |p| p.p99),
        us(r, |p| p.p99_9),
        us(r, |p| p.max)
    );
    println!(
        "  tick wake-up          p50 {} us  p99 {} us  max {} us",
        us(w, |p| p.p50),
        us(w, |p| p.p99),
        us(w, |p| p.max)
    );
    let c = &ctrl.latency_ns.compute;
    println!(
        "  controller compute    p50 {} us  p99 {} us",
        us(c, |p| p.p50),
        us(c, |p| p.p99)
    );
    println!(
        "  samples logged        states {} of {} published (lost {}), commands {} (lost {}), rows {}{}",
        logger.rows,
        plant.states_published,
        logger.states_lost,
        logger.commands_received,
        logger.commands_lost,
        logger.rows,
        if logger.files.len() > 1 {
            format!(" in {} files", logger.files.len())
        } else {
            String::new()
        }
    );
    for e in logger_events {
        println!("  warning (logger): {e}");
    }
    println!(
        "  loop allocations      plant {}, controller {} (system allocator calls in the loop body)",
        plant.loop_allocations, ctrl.loop_allocations
    );
    let cpu = |c: Option<usize>| c.map(|c| c.to_string()).unwrap_or_else(|| "any".into());
    let policy = |p: i32| {
        if p > 0 {
            format!("FIFO {p}")
        } else {
            "SCHED_OTHER (best effort)".to_string()
        }
    };
    println!(
        "  real-time             plant {} cpu {}, controller {} cpu {}",
        policy(plant.rt.fifo_priority),
        cpu(plant.rt.cpu),
        policy(ctrl.rt.fifo_priority),
        cpu(ctrl.rt.cpu)
    );
    for (role, ws) in [
        ("plant", &plant.rt.warnings),
        ("controller", &ctrl.rt.warnings),
    ] {
        for w in ws {
            println!("  warning ({role}): {w}");
        }
    }
    println!("  log                   {}", log.display());
    let (_, plotted) = figures?;
    match plotted {
        Some(Ok(paths)) => paths
            .iter()
            .for_each(|p| println!("  plot                  {}", p.display())),
        Some(Err(e)) => println!("  (no plots: {e:#})"),
        None => {}
    }
    Ok(())
}
