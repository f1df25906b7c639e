//! What the three service processes share: command line, config loading, termination flag,
//! readiness and summary files, process name.

use anyhow::{Context, Result};
use clap::Args;
use fuzzyloop_config::ValidConfig;
use fuzzyloop_rt::Termination;
use std::path::{Path, PathBuf};

/// The configuration options of every front end — the three processes and the CLI's `run`,
/// `sim`, `config`, `bench` — and the one implementation of loading them: the file (or the
/// built-in paper defaults), then the overrides, then validation.
#[derive(Args, Debug, Clone, Default)]
pub struct ConfigArgs {
    /// Run configuration (TOML); built-in paper defaults when absent.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Instance name (overrides ipc.instance); services are namespaced by it.
    #[arg(long)]
    pub instance: Option<String>,
    /// Run length, e.g. 10s, 500ms (overrides timing.duration; of the three processes, the
    /// plant decides it).
    #[arg(long, value_parser = parse_duration)]
    pub duration: Option<std::time::Duration>,
}

impl ConfigArgs {
    /// Load the config (the file, validated, its warnings logged; or the defaults), apply
    /// `--instance` and `--duration`, and validate the result again when they changed it.
    /// A bad file or value is a [`fuzzyloop_config::ConfigError`] ([`exit_with`]: exit 2).
    pub fn load(&self) -> Result<ValidConfig> {
        self.load_checked(None)
    }

    /// [`load`](Self::load), and when `sha256` is given, only a file whose content has that
    /// sha256 (hex): `fuzzyloop run` hands each role the config by its hash, so a config.toml
    /// swapped in the run directory between the roles' starts is refused, not run (issue 24,
    /// item 9). The file is read once, not through a symlink, bounded.
    pub fn load_checked(&self, sha256: Option<&str>) -> Result<ValidConfig> {
        let cfg = match (&self.config, sha256) {
            (Some(p), Some(want)) => {
                let text = fuzzyloop_engine::safe_file::read_text_bounded(
                    p,
                    fuzzyloop_engine::safe_file::MAX_SMALL_FILE,
                )
                .with_context(|| format!("cannot read the config {}", p.display()))?;
                let got = sha256_hex(text.as_bytes());
                if !got.eq_ignore_ascii_case(want) {
                    anyhow::bail!(
                        "{} changed after `fuzzyloop run` wrote it: its sha256 is {got}, the run's config is {want}; refusing to run another configuration than the one reported (was the run directory modified?)",
                        p.display()
                    );
                }
                // `fuzzyloop run` logged this file's warnings when it wrote it.
                ValidConfig::from_file_text(&text, &p.display().to_string())?.0
            }
            (None, Some(_)) => anyhow::bail!("--config-sha256 needs --config"),
            (Some(p), None) => {
                let (cfg, warnings) = ValidConfig::load(p)?;
                for w in warnings {
                    tracing::warn!("{w}");
                }
                cfg
            }
            (None, None) => ValidConfig::default(),
        };
        if self.instance.is_none() && self.duration.is_none() {
            return Ok(cfg);
        }
        let (cfg, _) = cfg.modified(|cfg| {
            if let Some(i) = &self.instance {
                cfg.ipc.instance = i.clone();
            }
            if let Some(d) = self.duration {
                cfg.timing.duration = d;
            }
        })?;
        Ok(cfg)
    }
}

/// Command line common to fuzzyloop-plant, -controller and -logger.
#[derive(Args, Debug, Clone)]
pub struct ServiceArgs {
    /// --config, --instance, --duration.
    #[command(flatten)]
    pub config: ConfigArgs,
    /// Directory for the summary (<role>.json), readiness marker and, for the logger, the log.
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// Fail instead of running best-effort when SCHED_FIFO, pinning or mlockall are refused.
    #[arg(long)]
    pub require_rt: bool,
    /// Run until stopped (SIGTERM), ignoring timing.duration (plant; for systemd units).
    #[arg(long, conflicts_with = "duration")]
    pub forever: bool,
    /// Run only a --config file with this sha256 (hex); `fuzzyloop run` passes it, so that
    /// every role runs the configuration the report names.
    #[arg(long, value_name = "HEX", requires = "config")]
    pub config_sha256: Option<String>,
}

/// sha256 of bytes, lower-case hex (the report's `config_sha256`).
pub fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::Digest;
    use std::fmt::Write as _;
    sha2::Sha256::digest(bytes)
        .iter()
        .fold(String::with_capacity(64), |mut s, b| {
            let _ = write!(s, "{b:02x}");
            s
        })
}

/// A command-line duration: `fuzzyloop_config::parse_duration` (humantime), which requires a
/// unit, and > 0.
pub fn parse_duration(s: &str) -> Result<std::time::Duration, String> {
    let v = fuzzyloop_config::parse_duration(s)?;
    if v > std::time::Duration::ZERO {
        Ok(v)
    } else {
        Err(format!("invalid duration {s:?}: must be > 0"))
    }
}

impl ServiceArgs {
    /// Load the config with the command-line overrides applied, validated
    /// ([`ConfigArgs::load`], then `--require-rt`).
    pub fn load(&self) -> Result<ValidConfig> {
        let cfg = self.config.load_checked(self.config_sha256.as_deref())?;
        if !self.require_rt {
            return Ok(cfg);
        }
        Ok(cfg.modified(|cfg| cfg.rt.require = true)?.0)
    }

    /// Periods to run: `timing.duration / timing.period`, or unbounded with `--forever`.
    pub fn periods(&self, cfg: &ValidConfig) -> u64 {
        if self.forever {
            u64::MAX
        } else {
            cfg.periods()
        }
    }

    /// Where summaries go: --run-dir, or the current directory.
    pub fn run_dir(&self) -> PathBuf {
        self.run_dir.clone().unwrap_or_else(|| PathBuf::from("."))
    }
}

/// The process's SIGTERM / SIGINT flag ([`fuzzyloop_rt::Termination`]); the loops poll it.
pub fn termination_flag() -> Result<Termination> {
    Termination::install().context("cannot install signal handler")
}

/// The termination signal this process received first, and who sent it (None: none came).
pub fn termination_origin(term: &Termination) -> Option<crate::summary::EndedBy> {
    term.origin().map(|o| crate::summary::EndedBy {
        signal: o.signal,
        signal_name: fuzzyloop_rt::signal_name(o.signal).into(),
        sender_pid: o.sender_pid,
        sender_uid: o.sender_uid,
        sender_command: o
            .sender_pid
            .and_then(|pid| std::fs::read(format!("/proc/{pid}/cmdline")).ok())
            .map(|b| {
                String::from_utf8_lossy(&b)
                    .split('\0')
                    .filter(|s| !s.is_empty())
                    .collect::<Vec<_>>()
                    .join(" ")
            }),
    })
}

/// Mark this role as ready (ports set up) for a supervisor: `<run_dir>/<role>.ready` for
/// `fuzzyloop run`, and READY=1 to systemd when started by a `Type=notify` unit.
pub fn mark_ready(run_dir: &Path, role: &str, notify: &SdNotify) -> Result<()> {
    let p = run_dir.join(format!("{role}.ready"));
    std::fs::write(&p, std::process::id().to_string())
        .with_context(|| format!("cannot write {}", p.display()))?;
    notify.send("READY=1");
    Ok(())
}

/// systemd's notification socket ($NOTIFY_SOCKET), if the process was started by a unit.
/// Sending is a non-blocking datagram: it never stalls a loop, and errors are ignored
/// (systemd not listening must not stop the loop).
pub struct SdNotify {
    socket: Option<std::os::unix::net::UnixDatagram>,
    watchdog_ns: Option<u64>,
}

impl SdNotify {
    /// Connect to $NOTIFY_SOCKET (a path, or `@name` for the abstract namespace).
    pub fn from_env() -> Self {
        use std::os::linux::net::SocketAddrExt;
        let socket = std::env::var_os("NOTIFY_SOCKET").and_then(|addr| {
            let sock = std::os::unix::net::UnixDatagram::unbound().ok()?;
            let bytes = addr.as_encoded_bytes();
            let connected = if let Some(name) = bytes.strip_prefix(b"@") {
                std::os::unix::net::SocketAddr::from_abstract_name(name)
                    .and_then(|a| sock.connect_addr(&a))
            } else {
                sock.connect(Path::new(&addr))
            };
            connected.ok()?;
            sock.set_nonblocking(true).ok()?;
            Some(sock)
        });
        // WATCHDOG_USEC applies to us only if WATCHDOG_PID is unset or ours.
        let for_us = std::env::var("WATCHDOG_PID")
            .map(|p| p == std::process::id().to_string())
            .unwrap_or(true);
        let watchdog_ns = std::env::var("WATCHDOG_USEC")
            .ok()
            .and_then(|v| v.parse::<u64>().ok())
            .filter(|_| for_us)
            .map(|us| us * 1000);
        Self {
            socket,
            watchdog_ns,
        }
    }

    /// Send one notification (READY=1, WATCHDOG=1, STOPPING=1, STATUS=…).
    #[inline]
    pub fn send(&self, msg: &str) {
        if let Some(s) = &self.socket {
            let _ = s.send(msg.as_bytes());
        }
    }

    /// How often to send WATCHDOG=1 (a quarter of WatchdogSec=), if a watchdog is set.
    pub fn watchdog_ping_every_ns(&self) -> Option<u64> {
        self.watchdog_ns.map(|w| (w / 4).max(1))
    }
}

/// Sends WATCHDOG=1 at most every quarter of WatchdogSec=, called from a loop that is alive.
pub struct WatchdogFeeder<'a> {
    notify: &'a SdNotify,
    every_ns: u64,
    next_ns: u64,
}

impl<'a> WatchdogFeeder<'a> {
    /// A feeder; does nothing when no watchdog is configured.
    pub fn new(notify: &'a SdNotify) -> Self {
        Self {
            notify,
            every_ns: notify.watchdog_ping_every_ns().unwrap_or(u64::MAX),
            next_ns: 0,
        }
    }

    /// Call once per healthy loop iteration with the current time.
    #[inline]
    pub fn feed(&mut self, now_ns: u64) {
        if self.every_ns != u64::MAX && now_ns >= self.next_ns {
            self.notify.send("WATCHDOG=1");
            self.next_ns = now_ns.saturating_add(self.every_ns);
        }
    }
}

/// Name this process `name` for `top`, `ps -o comm`, `pgrep` (the kernel keeps 15 bytes:
/// `fuzzyloop-contr`, as the separate binaries of earlier builds had). One executable runs all
/// three roles; argv[0] (what `ps -f` and `systemctl status` show) is set by whoever starts it.
/// Call first thing: threads inherit the name of the thread that spawns them.
pub fn set_process_name(name: &str) {
    let mut buf = [0u8; 16];
    let n = name.len().min(15);
    buf[..n].copy_from_slice(&name.as_bytes()[..n]);
    // prctl(PR_SET_NAME); a name with a NUL is cut there (CStr stops at the first).
    if let Ok(name) = std::ffi::CStr::from_bytes_until_nul(&buf) {
        let _ = rustix::thread::set_name(name);
    }
}

/// tracing to stderr, level from RUST_LOG (default info).
pub fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        // No colour codes in the role logs `run` writes and in pipes.
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_target(false)
        .try_init();
}

/// CPU time (user + system, all threads) of this process so far, in seconds:
/// CLOCK_PROCESS_CPUTIME_ID, what getrusage(RUSAGE_SELF) sums, in ns instead of µs.
pub fn process_cpu_seconds() -> f64 {
    let t = rustix::time::clock_gettime(rustix::time::ClockId::ProcessCPUTime);
    t.tv_sec as f64 + t.tv_nsec as f64 * 1e-9
}

/// An outcome with an exit status of its own (README, "Exit status"): 3 for a run that breached
/// a `--max-…` threshold, 128 + signal for a run ended by SIGINT/SIGTERM.
/// Exit status of a plant or controller whose peer never came (`rt.connect_timeout`, the
/// controller's `--plant-timeout`): `fuzzyloop run` reports it as "no external … connected".
pub const EXIT_NO_PEER: u8 = 4;

#[derive(Debug, thiserror::Error)]
#[error("{message}")]
pub struct ExitStatusError {
    /// The exit status.
    pub code: u8,
    /// What happened (printed after "error: ").
    pub message: String,
}

/// Run a main and turn an error into a message and its exit status: 2 for a bad config or
/// command line, an [`ExitStatusError`]'s own code, 1 for anything else.
pub fn exit_with(result: Result<()>) -> std::process::ExitCode {
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            if let Some(s) = e.downcast_ref::<ExitStatusError>() {
                std::process::ExitCode::from(s.code)
            } else if e.downcast_ref::<fuzzyloop_config::ConfigError>().is_some() {
                std::process::ExitCode::from(2)
            } else {
                std::process::ExitCode::FAILURE
            }
        }
    }
}

/// Apply a process's real-time request (mlockall, SCHED_FIFO `priority`, pin to `cpu`; -1 =
/// not pinned) from `rt`, logging each setting that could not be applied (best effort) once.
pub fn apply_rt_logged(
    priority: u8,
    cpu: i32,
    rt: &fuzzyloop_config::RtConfig,
) -> Result<fuzzyloop_rt::RtReport> {
    let report = fuzzyloop_rt::apply_rt(&fuzzyloop_rt::RtRequest {
        priority,
        cpu: usize::try_from(cpu).ok(),
        lock_memory: rt.lock_memory,
        cpu_dma_latency_us: rt.cpu_dma_latency_us.us(),
        require: rt.require,
    })?;
    for w in &report.warnings {
        tracing::warn!("real-time setting not applied, running best effort: {w}");
    }
    Ok(report)
}

/// A role's process body, generic in n: what differs between plant, controller and logger.
/// [`role_main`] is the rest (process name, tracing, command line, config, dispatch on n,
/// exit code), written once.
pub trait RoleMain: clap::Parser {
    /// The process name (`fuzzyloop-plant` …).
    const NAME: &'static str;
    /// The role's common service arguments.
    fn service_args(&self) -> &ServiceArgs;
    /// Run the role for n = N on the loaded, validated config.
    fn run_n<const N: usize>(&self, cfg: &ValidConfig) -> Result<()>;
}

struct Visit<'a, R: RoleMain> {
    role: &'a R,
    cfg: &'a ValidConfig,
}

impl<R: RoleMain> fuzzyloop_engine::DofVisitor for Visit<'_, R> {
    type Output = Result<()>;
    fn visit<const N: usize>(self) -> Result<()> {
        self.role.run_n::<N>(self.cfg)
    }
}

/// The `main` of a role: `args` is its command line, program name first.
pub fn role_main<R: RoleMain>(args: Vec<std::ffi::OsString>) -> std::process::ExitCode {
    set_process_name(R::NAME);
    init_tracing();
    let role = R::parse_from(args);
    exit_with((|| {
        let cfg = role.service_args().load()?;
        fuzzyloop_engine::with_dof(
            cfg.dof(),
            Visit {
                role: &role,
                cfg: &cfg,
            },
        )?
    })())
}
