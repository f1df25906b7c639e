//! `fuzzyloop-bridge`: plant and controller on two hosts (docs/multihost.md). One bridge per
//! host forwards the loop's `state`, `command` and `status` between the local iceoryx2
//! services and Zenoh key expressions `fuzzyloop/<instance>/{state,command,status}`:
//!
//! - `--side plant` runs beside the plant (`fuzzyloop run --controller external`): it is the
//!   plant's external controller (it holds the controller role and the `command` publisher),
//!   forwards states and status to the link and the link's commands to the plant;
//! - `--side controller` runs beside the controller (`fuzzyloop run --plant external`): it is
//!   the controller's external plant (the plant role and the `state` publisher).
//!
//! The bridge is never inside a real-time process, and it leaves timing to the plant: a
//! command that crosses the link late is the plant's deadline miss, judged by its unchanged
//! logic. Every payload from the link is checked (sender, size, header, seq, finiteness)
//! before it is published into iceoryx2, and each refusal is counted.

mod ping;
mod redeclare;
mod wire;

use anyhow::{anyhow, bail, Context, Result};
use clap::{Parser, ValueEnum};
use fuzzyloop_config::{with_dof, DofVisitor, ValidConfig};
use fuzzyloop_ipc::{service, Instance, Role};
use fuzzyloop_rt::now_ns;
use fuzzyloop_samples::{
    CommandSample, LoopStatus, StateSample, STATE_FLAG_END_OF_RUN, STATE_FLAG_SAFE_STATE,
};
use redeclare::Redeclare;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};
use wire::{Binding, Refusal, Refused};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::Locality;
use zenoh::Wait;

/// Which host this bridge serves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Side {
    /// Beside the plant: the plant's external controller.
    Plant,
    /// Beside the controller: the controller's external plant.
    Controller,
    /// Zenoh's own round trip on the same crate and link, for the benchmark: sends --count
    /// payloads of the state's size at the loop's period and waits for each echo.
    Ping,
    /// The echo of `ping`: answers each payload with one of the command's size.
    Pong,
    /// A foreign peer, to test the refusal rules (docs/multihost.md "Threat model"): answers
    /// up to --count states it sees on the link with well-formed commands (u = 0) under its
    /// own Zenoh session id, as a rogue controller on the network would.
    Inject,
}

/// How the bridge's threads wait for the local loop's samples (`--wait`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum LocalWait {
    /// Poll where a sample is due, for at most `rt.spin_window`, then the event wait: the
    /// plant's bridge from `rt.spin_lead` before the plant's next tick, the controller's
    /// bridge from the moment it gave the controller a state. Takes the two iceoryx2 wake-ups
    /// that the bridges add to the loop off its path (docs/multihost.md "Real time").
    Spin,
    /// Sleep on the iceoryx2 event (no CPU while waiting; each bridge adds one OS wake-up to
    /// the loop's response).
    Event,
}

/// How the two hosts' CLOCK_MONOTONIC relate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Clock {
    /// One clock (two network namespaces of one machine): timestamps cross unchanged and
    /// one-way delays are measured.
    Shared,
    /// Two clocks: the controller side shifts the states' times onto its clock by the offset
    /// of the first state (less one period, so that no tick lands in its future) and shifts
    /// the commands' times back; only round trips are measured.
    Offset,
}

#[derive(Debug, Parser)]
#[command(
    name = "fuzzyloop-bridge",
    version,
    about = "Forward a fuzzyloop instance's state, command and status between iceoryx2 and Zenoh (docs/multihost.md)"
)]
struct Cli {
    /// Which host this is: beside the plant or beside the controller.
    #[arg(long, value_enum)]
    side: Side,
    /// Instance name (overrides ipc.instance of --config).
    #[arg(long)]
    instance: Option<String>,
    /// The run's configuration (n, period, watchdog, buffers); the built-in defaults when absent.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Zenoh endpoint to listen on, e.g. tcp/10.0.0.1:7447 (repeatable).
    #[arg(long)]
    listen: Vec<String>,
    /// Zenoh endpoint to connect to, e.g. tcp/10.0.0.1:7447 (repeatable; retried until it answers).
    #[arg(long)]
    connect: Vec<String>,
    /// A Zenoh JSON5 config file read first (TLS/mTLS, access control, ...); --listen,
    /// --connect and the bridge's own settings are applied over it.
    #[arg(long)]
    zenoh_config: Option<PathBuf>,
    /// Accept samples only from these Zenoh session ids (hex, repeatable; the peer bridge
    /// prints its id at start). Without it the first sender is bound.
    #[arg(long = "allow-peer")]
    allow_peer: Vec<String>,
    /// The two hosts' clocks.
    #[arg(long, value_enum, default_value = "offset")]
    clock: Clock,
    /// Seconds to wait for the peer bridge and the local loop.
    #[arg(long, default_value_t = 30.0)]
    peer_timeout: f64,
    /// Zenoh link lease [ms]: a dead link is noticed within it.
    #[arg(long, default_value_t = 1000)]
    lease_ms: u64,
    /// Controller side: an outage of at least this long [ms] (no state reached the
    /// controller) that sent the plant into its safe state makes the controller rejoin it as
    /// a restarted controller does (docs/multihost.md, "Link down").
    #[arg(long, default_value_t = 100)]
    rejoin_after_ms: u64,
    /// Write the bridge's counters and delays as JSON here at exit.
    #[arg(long)]
    stats: Option<PathBuf>,
    /// `ping`: round trips to measure; `inject`: commands to publish.
    #[arg(long, default_value_t = 2000)]
    count: u64,
    /// SCHED_FIFO priority of the bridge and all its threads (0: normal scheduling); default
    /// `rt.bridge_priority` of --config. `inject` always runs at normal scheduling (a rogue
    /// peer gets no real-time help).
    #[arg(long)]
    priority: Option<u8>,
    /// How the bridge waits for the local plant's states (plant side) or the local
    /// controller's commands (controller side).
    #[arg(long, value_enum, default_value = "spin")]
    wait: LocalWait,
}

fn z<T>(r: zenoh::Result<T>, what: &str) -> Result<T> {
    r.map_err(|e| anyhow!("{what}: {e}"))
}

fn zenoh_config(cli: &Cli) -> Result<zenoh::Config> {
    let mut c = match &cli.zenoh_config {
        Some(p) => z(
            zenoh::Config::from_file(p),
            &format!("cannot read the Zenoh config {}", p.display()),
        )?,
        None => zenoh::Config::default(),
    };
    let json = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
    let mut set = |k: &str, v: String| z(c.insert_json5(k, &v), &format!("Zenoh config {k}"));
    set("mode", "\"peer\"".into())?;
    if !cli.listen.is_empty() {
        set("listen/endpoints", json(&cli.listen))?;
    }
    if !cli.connect.is_empty() {
        set("connect/endpoints", json(&cli.connect))?;
    }
    // Only the endpoints given: no multicast discovery, no gossip of other peers.
    set("scouting/multicast/enabled", "false".into())?;
    set("scouting/gossip/enabled", "false".into())?;
    set("transport/link/tx/lease", cli.lease_ms.to_string())?;
    set("transport/link/tx/keep_alive", "4".into())?;
    // A put that blocks (congestion control "block", below) holds its priority queue until
    // this deadline, and the link's teardown waits for that queue: with Zenoh's 5 s default,
    // a link down for longer than the lease was closed only 5 s later, and no sample flowed
    // until then. A queue blocked for a whole lease is a dead link, as a silent one is.
    set(
        "transport/link/tx/queue/congestion_control/block/wait_before_close",
        cli.lease_ms.saturating_mul(1000).to_string(),
    )?;
    // Reconnect soon after the link is back.
    set(
        "connect/retry",
        "{period_init_ms: 100, period_max_ms: 500, period_increase_factor: 2}".into(),
    )?;
    Ok(c)
}

/// Percentiles of a sample of delays [ns].
fn percentiles(mut v: Vec<u64>) -> serde_json::Value {
    if v.is_empty() {
        return serde_json::Value::Null;
    }
    v.sort_unstable();
    let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize] as f64 / 1e3;
    serde_json::json!({"count": v.len(), "p50_us": q(0.5), "p99_us": q(0.99), "max_us": q(1.0)})
}

/// Delays kept for the stats; bounded so a bridge that runs for days does not grow.
#[derive(Default)]
struct Delays(Vec<u64>);

impl Delays {
    const CAP: usize = 1 << 20;
    fn push(&mut self, ns: u64) {
        if self.0.len() < Self::CAP {
            self.0.push(ns);
        }
    }
}

/// What the threads share.
struct Shared {
    /// seq of the newest state forwarded (u64::MAX: none yet).
    newest_state: AtomicU64,
    /// When it was forwarded (plant side: put to the link; controller side: published to the
    /// controller).
    newest_state_at: AtomicU64,
    /// Controller side: the thread that forwards the controller's commands, woken (unparked)
    /// when the controller is given a state so that it polls for the answer (`--wait spin`).
    command_thread: std::sync::OnceLock<std::thread::Thread>,
    /// seq of the END_OF_RUN state (u64::MAX: not seen).
    end_seq: AtomicU64,
    /// Everything is done: the threads return.
    stop: AtomicBool,
    /// Controller side, --clock offset: plant clock + offset = this host's clock (i64 as u64).
    offset: AtomicU64,
    offset_known: AtomicBool,
    /// Controller side: the local controller's command publisher exists.
    local_ready: AtomicBool,
    /// Times the peer bridge's liveliness token was lost (the binding's epoch).
    peer_losses: AtomicU64,
    /// Controller side: this bridge's liveliness token is declared, so the plant's bridge may
    /// start the plant and states may come.
    announced: AtomicBool,
}

const NONE: u64 = u64::MAX;

/// The process's termination flag (`fuzzyloop_rt::Termination`, SIGTERM or SIGINT:
/// scripts/netns-pair's teardown, systemd's stop), once [`stop_on_signals`] installed it: the
/// forwarding threads end as at the end of a run, so the stats of a bridge that was stopped
/// early are still written (marked `stopped_by_signal`), not lost with the process.
static TERM: std::sync::OnceLock<fuzzyloop_rt::Termination> = std::sync::OnceLock::new();

/// From here on SIGTERM and SIGINT stop the forwarding threads instead of the process.
fn stop_on_signals() -> Result<()> {
    let term = fuzzyloop_rt::Termination::install()?;
    let _ = TERM.set(term);
    Ok(())
}

/// A termination signal came (after [`stop_on_signals`]).
fn signalled() -> bool {
    TERM.get().is_some_and(|t| t.requested())
}

/// Runs one forwarding thread's body; if it fails, the other thread is stopped too (it would
/// otherwise wait for an end of run that this one can no longer bring).
fn stop_on_error<T>(sh: &Shared, r: Result<T>) -> Result<T> {
    if r.is_err() {
        sh.stop.store(true, Ordering::Release);
    }
    r
}

impl Shared {
    fn new() -> Self {
        Self {
            newest_state: AtomicU64::new(NONE),
            newest_state_at: AtomicU64::new(0),
            command_thread: std::sync::OnceLock::new(),
            end_seq: AtomicU64::new(NONE),
            stop: AtomicBool::new(false),
            offset: AtomicU64::new(0),
            offset_known: AtomicBool::new(false),
            local_ready: AtomicBool::new(false),
            peer_losses: AtomicU64::new(0),
            announced: AtomicBool::new(false),
        }
    }
    /// The run is over, or a signal asked the bridge to stop.
    fn stopping(&self) -> bool {
        self.stop.load(Ordering::Acquire) || signalled()
    }
    /// A signal, not the end of the run, stopped the threads.
    fn signalled(&self) -> bool {
        signalled() && !self.stop.load(Ordering::Acquire)
    }
    fn newest(&self) -> Option<u64> {
        Some(self.newest_state.load(Ordering::Acquire)).filter(|&s| s != NONE)
    }
    fn end(&self) -> Option<u64> {
        Some(self.end_seq.load(Ordering::Acquire)).filter(|&s| s != NONE)
    }
}

struct Ctx {
    cli: Cli,
    cfg: ValidConfig,
    instance: String,
    session: zenoh::Session,
    zid: [u8; 16],
    allow: Vec<[u8; 16]>,
    shared: Arc<Shared>,
}

impl Ctx {
    fn key(&self, what: &str) -> String {
        format!("fuzzyloop/{}/{what}", self.instance)
    }
    /// The key expression this bridge subscribes with for `what` (a stream, or `*`): that of
    /// [`Ctx::key`] with a wildcard in its first chunk, which matches `fuzzyloop` and the
    /// (refused, `key`) chunks that end in it. Zenoh sends a subscriber's declaration as a
    /// numeric alias of its key's prefix up to the first wildcard chunk, declared once per
    /// session and never again; lost on UDP, that alias makes every later declaration on the
    /// prefix unreadable to the peer, so declaring the subscriber again would not help. A
    /// first chunk with a wildcard has no such prefix: each declaration carries its whole key.
    fn sub_key(&self, what: &str) -> String {
        format!("$*fuzzyloop/{}/{what}", self.instance)
    }
    /// A subscription silent this long while its peer is there and has something to send is
    /// declared again (`Redeclare`) [ns]: two link leases. Within one lease a dead link closes
    /// the session and the peer's liveliness token goes (then Zenoh declares everything again
    /// on the next session); a subscription silent for two while the token stays is on a live
    /// link that routes nothing to it.
    fn redeclare_after_ns(&self) -> u64 {
        self.cli.lease_ms.saturating_mul(2_000_000)
    }
    fn rebind_after_ns(&self) -> u64 {
        let p = self.cfg.timing.period.as_nanos();
        u64::try_from(p.saturating_mul(u128::from(self.cfg.rt.watchdog_periods.max(1))))
            .unwrap_or(u64::MAX)
    }
    fn period_ns(&self) -> u64 {
        nanos(self.cfg.timing.period)
    }
    fn timeout(&self) -> Duration {
        Duration::from_secs_f64(self.cli.peer_timeout.max(0.0))
    }
}

/// Counters of one direction.
#[derive(Default)]
struct Flow {
    forwarded: u64,
    refused: Refused,
    /// Local samples refused for their header (a local peer of another n or version).
    refused_local: u64,
    put_errors: u64,
    /// Samples missing in the sequence received (seq of states, publish_index of commands):
    /// lost before this bridge got them (locally: a full buffer; from the link: the link).
    gaps: u64,
    /// The first and the last index of that sequence received: with the sender's, they give
    /// the samples lost before the first and after the last, which no gap can show.
    first_index: Option<u64>,
    last_index: Option<u64>,
    binds: u64,
    /// The longest a put to the link took [ns] (it blocks while the link's queue is full).
    put_max_ns: u64,
    /// Puts that took longer than a period: the link held this bridge up.
    slow_puts: u64,
    /// Controller side: times the controller was made to rejoin the plant after its safe
    /// state (a new state publisher, as a restarted plant).
    rejoins: u64,
    /// Times this stream's subscriber was declared again after a silence (`Redeclare`):
    /// states at the controller's bridge, commands at the plant's.
    redeclared: u64,
    /// One-way delays (one clock only): sent by the far side → here.
    one_way: Delays,
    /// Round trips at the plant's bridge: state put to the link → its command back.
    round_trip: Delays,
    /// The local hop into the bridge: the local process published the sample → this bridge
    /// took it (plant side: states, controller side: commands). The hop `--wait` decides.
    local_hop: Delays,
    /// The senders whose samples were refused for who they are (not allowed, foreign).
    refused_senders: Vec<String>,
}

impl Flow {
    /// Count the gap before `index` after `last` (a restart, index below last, is none).
    fn gap(&mut self, last: &mut Option<u64>, index: u64) {
        if let Some(l) = *last {
            if index > l + 1 {
                self.gaps += index - l - 1;
            }
        }
        *last = Some(index);
        self.first_index.get_or_insert(index);
        self.last_index = Some(index);
    }

    /// A put that began at `since` [ns] has returned.
    fn put_took(&mut self, since: u64, period_ns: u64) {
        let took = now_ns().saturating_sub(since);
        self.put_max_ns = self.put_max_ns.max(took);
        self.slow_puts += u64::from(took > period_ns);
    }

    fn take_json(&mut self) -> serde_json::Value {
        serde_json::json!({
            "forwarded": self.forwarded,
            "refused": self.refused.to_json(),
            "refused_local": self.refused_local,
            "put_errors": self.put_errors,
            "put_max_us": self.put_max_ns as f64 / 1e3,
            "slow_puts": self.slow_puts,
            "gaps": self.gaps,
            "first_index": self.first_index,
            "last_index": self.last_index,
            "binds": self.binds,
            "rejoins": self.rejoins,
            "redeclared": self.redeclared,
            "one_way": percentiles(std::mem::take(&mut self.one_way.0)),
            "round_trip": percentiles(std::mem::take(&mut self.round_trip.0)),
            "local_hop": percentiles(std::mem::take(&mut self.local_hop.0)),
            "refused_senders": self.refused_senders,
        })
    }
}

fn main() -> std::process::ExitCode {
    match real_main() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("fuzzyloop-bridge: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn real_main() -> Result<()> {
    // Zenoh's own log, only where RUST_LOG asks for it (e.g. RUST_LOG=zenoh_transport=debug:
    // why a link closed).
    zenoh::try_init_log_from_env();
    let cli = Cli::parse();
    let cfg = match &cli.config {
        Some(p) => ValidConfig::load(p).map(|(c, _)| c)?,
        None => ValidConfig::default(),
    };
    let instance = cli
        .instance
        .clone()
        .unwrap_or_else(|| cfg.ipc.instance.clone());
    let allow = cli
        .allow_peer
        .iter()
        .map(|s| {
            s.parse::<zenoh::session::ZenohId>()
                .map(|id| id.to_le_bytes())
                .map_err(|e| anyhow!("--allow-peer {s}: not a Zenoh session id: {e}"))
        })
        .collect::<Result<Vec<_>>>()?;
    if cli.listen.is_empty() && cli.connect.is_empty() && cli.zenoh_config.is_none() {
        bail!("give --listen or --connect (or --zenoh-config): the bridge uses only the endpoints it is told");
    }
    let rt = real_time(&cli, &cfg)?;
    let session = z(
        zenoh::open(zenoh_config(&cli)?).wait(),
        "cannot open the Zenoh session",
    )?;
    let zid = session.zid();
    eprintln!(
        "fuzzyloop-bridge: {} side of instance {instance:?}, Zenoh session {zid}, {}",
        format!("{:?}", cli.side).to_lowercase(),
        match rt.fifo_priority {
            0 => "normal scheduling".to_string(),
            p => format!("SCHED_FIFO {p}"),
        }
    );
    let ctx = Ctx {
        zid: zid.to_le_bytes(),
        cli,
        cfg,
        instance,
        session,
        allow,
        shared: Arc::new(Shared::new()),
    };
    let n = ctx.cfg.dof();
    let mut stats = with_dof(n, Run(&ctx)).ok_or_else(|| anyhow!("no model has n = {n}"))??;
    if let Some(o) = stats.as_object_mut() {
        o.insert(
            "rt".into(),
            serde_json::json!({
                "fifo_priority": rt.fifo_priority,
                "wait": format!("{:?}", ctx.cli.wait).to_lowercase(),
                "warnings": rt.warnings,
            }),
        );
    }
    if let Some(p) = &ctx.cli.stats {
        std::fs::write(p, serde_json::to_string_pretty(&stats)?)
            .with_context(|| format!("cannot write {}", p.display()))?;
    }
    eprintln!("fuzzyloop-bridge: done: {stats}");
    let _ = ctx.session.close().wait();
    if ctx.shared.signalled() {
        bail!("stopped by a signal before the end of the run (its stats are written)");
    }
    Ok(())
}

/// SCHED_FIFO for the whole process, before the Zenoh session exists: its runtime's threads
/// (receive, transmit, timers) inherit the policy when they are made, and they are on the
/// loop's path as much as the forwarding threads are. A normal-priority bridge missed 1.9 % of
/// the periods across an idle veth pair (docs/multihost.md "Real time"). No mlockall: Zenoh
/// allocates as it goes (buffers, tasks), and past the 8 MiB of a normal memlock limit a
/// locked process's allocations fail instead of paging. No pin: the loop holds its CPUs.
fn real_time(cli: &Cli, cfg: &ValidConfig) -> Result<fuzzyloop_rt::RtReport> {
    let priority = match cli.side {
        Side::Inject => 0,
        _ => cli.priority.unwrap_or(cfg.rt.bridge_priority),
    };
    // The config's own rule for rt.bridge_priority, for --priority too.
    cfg.rt
        .check_bridge_priority(priority)
        .map_err(|rule| anyhow!("--priority {priority}: {rule}"))?;
    if priority == 0 {
        // Normal scheduling means normal, also when started from a real-time parent (whose
        // policy a child inherits). Leaving SCHED_FIFO needs no privilege.
        let param = libc::sched_param { sched_priority: 0 };
        // SAFETY: a valid sched_param for the calling thread (pid 0).
        if unsafe { libc::sched_setscheduler(0, libc::SCHED_OTHER, &param) } != 0 {
            bail!(
                "cannot return to normal scheduling: {}",
                std::io::Error::last_os_error()
            );
        }
    }
    let rt = fuzzyloop_rt::apply_rt(&fuzzyloop_rt::RtRequest {
        priority,
        cpu: None,
        lock_memory: false,
        cpu_dma_latency_us: None,
        require: cfg.rt.require,
    })?;
    for w in &rt.warnings {
        eprintln!("fuzzyloop-bridge: warning: {w}; running at normal scheduling");
    }
    Ok(rt)
}

struct Run<'a>(&'a Ctx);

impl DofVisitor for Run<'_> {
    type Output = Result<serde_json::Value>;
    fn visit<const N: usize>(self) -> Result<serde_json::Value> {
        match self.0.cli.side {
            Side::Plant => plant_side::<N>(self.0),
            Side::Controller => controller_side::<N>(self.0),
            Side::Ping => ping::<N>(self.0),
            Side::Pong => pong::<N>(self.0),
            Side::Inject => inject::<N>(self.0),
        }
    }
}

/// Polls `receive` until it gives a sample or `until_ns` (CLOCK_MONOTONIC) has passed. It
/// yields between polls: at SCHED_FIFO a plain spin would keep the bridge's other threads and
/// Zenoh's, which share its priority, off this CPU for the whole window.
fn spin_until<T>(
    until_ns: u64,
    mut receive: impl FnMut() -> Result<Option<T>>,
) -> Result<Option<T>> {
    loop {
        if let Some(x) = receive()? {
            return Ok(Some(x));
        }
        if now_ns() >= until_ns {
            return Ok(None);
        }
        std::thread::yield_now();
    }
}

fn nanos(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

/// Wait until the loop's services of this instance exist (the local processes make them: a
/// bridge, like any peer, never creates them).
fn wait_services(ctx: &Ctx, inst: &Instance) -> Result<()> {
    let want = [
        service::STATE,
        service::COMMAND,
        service::STATE_EVENT,
        service::COMMAND_EVENT,
    ]
    .map(|w| ctx.key(w));
    let started = Instant::now();
    while !want.iter().all(|w| inst.services().contains(w)) {
        if started.elapsed() > ctx.timeout() {
            bail!(
                "the local loop of instance {:?} did not appear within {:.0} s",
                ctx.instance,
                ctx.timeout().as_secs_f64()
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    Ok(())
}

/// Wait until the remote bridge's liveliness token is there; afterwards `alive` follows it.
fn watch_peer(ctx: &Ctx, token: &str, alive: Arc<AtomicBool>) -> Result<impl Sized> {
    let a = alive.clone();
    let sh = ctx.shared.clone();
    let instance = ctx.instance.clone();
    let sub = z(
        ctx.session
            .liveliness()
            .declare_subscriber(token)
            .history(true)
            .callback(move |s| {
                let up = s.kind() == zenoh::sample::SampleKind::Put;
                let was = a.swap(up, Ordering::AcqRel);
                if was && !up {
                    sh.peer_losses.fetch_add(1, Ordering::AcqRel);
                }
                if was != up {
                    eprintln!(
                        "fuzzyloop-bridge: peer bridge of {instance:?} {}",
                        if up { "joined" } else { "gone (link down?)" }
                    );
                }
            })
            .wait(),
        "cannot watch the peer bridge",
    )?;
    let started = Instant::now();
    while !alive.load(Ordering::Acquire) {
        if started.elapsed() > ctx.timeout() {
            bail!(
                "no peer bridge for instance {:?} within {:.0} s: start `fuzzyloop-bridge --side {}` on the other host and check the endpoints",
                ctx.instance,
                ctx.timeout().as_secs_f64(),
                if ctx.cli.side == Side::Plant {
                    "controller"
                } else {
                    "plant"
                }
            );
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    Ok(sub)
}

fn publisher<'a>(
    ctx: &'a Ctx,
    key: String,
    realtime: bool,
) -> Result<zenoh::pubsub::Publisher<'a>> {
    z(
        ctx.session
            .declare_publisher(key)
            // Block, not drop: Zenoh's "drop" discards a sample that waits over 1 ms for the
            // link (a stall of this loaded bridge, a retransmission), silently. Blocking
            // stalls only this thread, never the plant: a late sample is a counted miss.
            .congestion_control(CongestionControl::Block)
            .priority(if realtime {
                Priority::RealTime
            } else {
                Priority::Data
            })
            // Not batched: each sample leaves at once.
            .express(realtime)
            .allowed_destination(Locality::Remote)
            .wait(),
        "cannot declare a Zenoh publisher",
    )
}

/// A subscriber on the link: its samples wait in a FIFO that the forwarding thread reads.
type LinkSubscriber =
    zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>;

fn subscribe(ctx: &Ctx, key: &str, what: &str) -> Result<LinkSubscriber> {
    z(
        ctx.session
            .declare_subscriber(key.to_string())
            .allowed_origin(Locality::Remote)
            .wait(),
        &format!("cannot subscribe to {what}"),
    )
}

/// Declares `old`'s subscription on `key` again after `silent_ns` without a sample
/// (`Redeclare`), counted in `times` (the stream's `redeclared`). Only after a silence, so
/// nothing waits on this thread meanwhile.
fn redeclare(
    ctx: &Ctx,
    old: LinkSubscriber,
    key: &str,
    what: &str,
    silent_ns: u64,
    times: &mut u64,
) -> Result<LinkSubscriber> {
    *times += 1;
    let nth = *times;
    // Undeclared first: a second subscriber on the same key would share the first one's
    // declaration (a Zenoh session declares a key once), and nothing would go out.
    z(
        old.undeclare().wait(),
        &format!("cannot undeclare the subscriber to {what}"),
    )?;
    let new = subscribe(ctx, key, what)?;
    eprintln!(
        "fuzzyloop-bridge: nothing on {key} for {:.1} s while the peer bridge is there: declared its subscriber again (time {nth}; its declaration lost on the link?)",
        silent_ns as f64 / 1e9
    );
    Ok(new)
}

fn thread_result<T>(h: std::thread::ScopedJoinHandle<'_, Result<T>>, what: &str) -> Result<T> {
    h.join()
        .map_err(|_| anyhow!("the {what} thread panicked"))?
}

fn zid_hex(id: &[u8; 16]) -> String {
    zenoh::session::ZenohId::try_from(&id[..])
        .map(|z| z.to_string())
        .unwrap_or_else(|_| id.iter().map(|b| format!("{b:02x}")).collect())
}

/// Senders refused for who they are, each named once on stderr (bounded: a flood of forged
/// ids must not grow the bridge or its log without end).
#[derive(Default)]
struct RefusedSenders(Vec<String>);

impl RefusedSenders {
    const CAP: usize = 16;
    fn note(
        &mut self,
        sample: &zenoh::sample::Sample,
        r: Refusal,
        what: &str,
        bound: Option<[u8; 16]>,
    ) {
        if !matches!(r, Refusal::Foreign | Refusal::NotAllowed) || self.0.len() >= Self::CAP {
            return;
        }
        let a = sample.attachment().map(|a| a.to_bytes());
        let Some(from) = wire::sender(a.as_deref()) else {
            return;
        };
        let id = zid_hex(&from);
        if self.0.contains(&id) {
            return;
        }
        let why = match (r, bound) {
            (Refusal::NotAllowed, _) => "not in --allow-peer".to_string(),
            (_, Some(b)) => format!("bound to Zenoh session {}", zid_hex(&b)),
            _ => "another sender is bound".to_string(),
        };
        eprintln!(
            "fuzzyloop-bridge: refused {what}s from Zenoh session {id} on {} ({why}); further refusals are only counted",
            sample.key_expr()
        );
        self.0.push(id);
    }
}

/// The sender of a Zenoh sample and its bytes, or why not.
fn received(
    sample: &zenoh::sample::Sample,
    key: &str,
    binding: &Binding,
    now: u64,
    epoch: u64,
) -> Result<([u8; 16], Vec<u8>), Refusal> {
    if sample.key_expr().as_str() != key || sample.kind() != zenoh::sample::SampleKind::Put {
        return Err(Refusal::Key);
    }
    let a = sample.attachment().map(|a| a.to_bytes());
    let from = wire::sender(a.as_deref()).ok_or(Refusal::Attachment)?;
    binding.admit(from, now, epoch)?;
    Ok((from, sample.payload().to_bytes().into_owned()))
}

// ---- beside the plant ----------------------------------------------------------------------

fn plant_side<const N: usize>(ctx: &Ctx) -> Result<serde_json::Value> {
    let inst = Instance::new(&ctx.instance)?.any_build();
    // Our own token first, so that the peer sees us while we wait for it.
    let _token = z(
        ctx.session
            .liveliness()
            .declare_token(ctx.key("bridge/plant"))
            .wait(),
        "cannot declare the bridge's liveliness token",
    )?;
    // Take the controller role only once the remote controller is there: the plant starts its
    // clock when a command publisher appears, and every period before the first command would
    // be a miss.
    // Subscribed before the peer can see us ready: its bridge waits until its command
    // publisher matches this subscriber, so that no command of the run is sent to nobody.
    let commands = subscribe(ctx, &ctx.sub_key(service::COMMAND), "the link's commands")?;
    let peer = Arc::new(AtomicBool::new(false));
    let _watch = watch_peer(ctx, &ctx.key("bridge/controller"), peer.clone())?;
    wait_services(ctx, &inst)?;
    let (ready_tx, ready_rx) = mpsc::channel::<()>();
    stop_on_signals()?;
    let sh = &ctx.shared;
    std::thread::scope(|s| {
        let up = std::thread::Builder::new()
            .name("state-up".into())
            .spawn_scoped(s, || stop_on_error(sh, plant_up::<N>(ctx, &inst, ready_tx)))?;
        // The state tap exists before the plant can start (it starts on our publisher).
        let down = match ready_rx.recv() {
            Ok(()) => Some(
                std::thread::Builder::new()
                    .name("command-down".into())
                    .spawn_scoped(s, || {
                        stop_on_error(sh, plant_down::<N>(ctx, &inst, commands, &peer))
                    })?,
            ),
            Err(_) => None,
        };
        let mut up = thread_result(up, "state")?;
        let mut down = match down {
            Some(d) => thread_result(d, "command")?,
            None => bail!("the state thread ended before it was ready"),
        };
        Ok(serde_json::json!({
            "side": "plant",
            "instance": ctx.instance,
            "stopped_by_signal": sh.signalled(),
            "clock": format!("{:?}", ctx.cli.clock).to_lowercase(),
            "states": up.0.take_json(),
            "status": up.1.take_json(),
            "commands": down.take_json(),
        }))
    })
}

/// Local states and status → the link.
fn plant_up<const N: usize>(
    ctx: &Ctx,
    inst: &Instance,
    ready: mpsc::Sender<()>,
) -> Result<(Flow, Flow)> {
    let node = inst.node(Role::Monitor)?;
    let tap = inst.state_tap::<N>(&node, ctx.cfg.ipc.logger_buffer)?;
    let status = inst.status_subscriber(&node)?;
    let pub_state = publisher(ctx, ctx.key(service::STATE), true)?;
    let pub_status = publisher(ctx, ctx.key(service::STATUS), false)?;
    let att = wire::attachment(ctx.zid);
    let _ = ready.send(());
    let (mut states, mut st) = (Flow::default(), Flow::default());
    let sh = &ctx.shared;
    let mut last_state = Instant::now();
    let mut last_seq = None;
    let (lead, window) = (nanos(ctx.cfg.rt.spin_lead), nanos(ctx.cfg.rt.spin_window));
    // `--wait spin`: the plant's next tick, from the last state (this host's clock is the
    // plant's).
    let mut next_tick: Option<u64> = None;
    while !sh.stopping() {
        let mut next = None;
        // A sample was taken without the event wait: take its event afterwards.
        let mut drain = false;
        if let Some(t) = next_tick.take() {
            // Until the poll starts, the event wait: a state that comes early (a restarted
            // plant on a new phase, a shorter period than --config's) is taken at once, and
            // a wrong tick time costs at most one period.
            let now = now_ns();
            let from = t
                .saturating_sub(lead)
                .min(now.saturating_add(ctx.period_ns()));
            if from > now {
                tap.wait(Duration::from_nanos(from - now));
            }
            next = spin_until(from.saturating_add(window), || Ok(tap.try_receive()?))?;
            drain = next.is_some();
        }
        if next.is_none() {
            tap.wait(Duration::from_millis(20));
            next = tap.try_receive()?;
        }
        while let Some((s, _)) = next.take() {
            if s.header.check::<N>().is_err() {
                states.refused_local += 1;
                next = tap.try_receive()?;
                continue;
            }
            states.gap(&mut last_seq, s.header.seq);
            last_state = Instant::now();
            let now = now_ns();
            states
                .local_hop
                .push(now.saturating_sub(s.header.t_publish_ns));
            sh.newest_state_at.store(now, Ordering::Release);
            sh.newest_state.store(s.header.seq, Ordering::Release);
            if s.flags & STATE_FLAG_END_OF_RUN != 0 {
                sh.end_seq.store(s.header.seq, Ordering::Release);
            }
            let r = pub_state
                .put(wire::bytes_of(&s))
                .attachment(&att[..])
                .wait();
            states.put_took(now, ctx.period_ns());
            match r {
                Ok(()) => states.forwarded += 1,
                Err(_) => states.put_errors += 1,
            }
            if ctx.cli.wait == LocalWait::Spin && s.flags & STATE_FLAG_END_OF_RUN == 0 {
                next_tick = Some(s.t_tick_ns.saturating_add(ctx.period_ns()));
            }
            next = tap.try_receive()?;
        }
        if drain {
            // The state came by polling: take its event now, off the path, so that events
            // never pile up in the listener.
            tap.wait(Duration::ZERO);
        }
        while let Ok(Some(s)) = status.receive() {
            let s: LoopStatus = *s;
            match pub_status
                .put(wire::bytes_of(&s))
                .attachment(&att[..])
                .wait()
            {
                Ok(()) => st.forwarded += 1,
                Err(_) => st.put_errors += 1,
            }
        }
        if sh.end().is_some() && last_state.elapsed() > Duration::from_secs(1) {
            // The last state's answer never came (the link is down): the run is over anyway.
            sh.stop.store(true, Ordering::Release);
        }
        if sh.end().is_none() && last_state.elapsed() > ctx.timeout() {
            sh.stop.store(true, Ordering::Release);
            bail!(
                "the plant of instance {:?} went silent for {:.0} s without its end-of-run state",
                ctx.instance,
                ctx.timeout().as_secs_f64()
            );
        }
    }
    Ok((states, st))
}

/// The link's commands → the plant.
fn plant_down<const N: usize>(
    ctx: &Ctx,
    inst: &Instance,
    mut sub: LinkSubscriber,
    peer: &AtomicBool,
) -> Result<Flow> {
    let sh = &ctx.shared;
    let node = match inst.node(Role::Controller) {
        Ok(n) => n,
        Err(e) => {
            sh.stop.store(true, Ordering::Release);
            return Err(e.into());
        }
    };
    let ports = inst.controller_ports::<N>(&node, ctx.cfg.ipc.logger_buffer);
    let ports = match ports {
        Ok(p) => p,
        Err(e) => {
            sh.stop.store(true, Ordering::Release);
            return Err(e.into());
        }
    };
    let key = ctx.key(service::COMMAND);
    let mut flow = Flow::default();
    let mut binding = Binding::new(ctx.allow.clone(), ctx.rebind_after_ns());
    let mut last: Option<u64> = None;
    let mut last_index = None;
    let mut published = 0u64;
    let mut refused_from = RefusedSenders::default();
    let sub_key = ctx.sub_key(service::COMMAND);
    let mut quiet = Redeclare::new(ctx.redeclare_after_ns(), now_ns());
    while !sh.stopping() {
        // The controller ports' own state subscriber is unused: empty it (it overflows
        // safely anyway, but a full buffer is work for nothing).
        while let Ok(Some(_)) = ports.try_receive_state() {}
        let Ok(got) = sub.recv_timeout(Duration::from_millis(20)) else {
            break;
        };
        let Some(sample) = got else {
            // Commands answer states: the silence counts only while states go out to a peer.
            let asked = sh.newest_state_at.load(Ordering::Acquire) > quiet.since();
            let expected = peer.load(Ordering::Acquire) && asked;
            if let Some(silent) = quiet.silent(expected, now_ns()) {
                let what = "the link's commands";
                sub = redeclare(ctx, sub, &sub_key, what, silent, &mut flow.redeclared)?;
            }
            continue;
        };
        let now = now_ns();
        quiet.heard(now);
        let epoch = sh.peer_losses.load(Ordering::Acquire);
        let checked = received(&sample, &key, &binding, now, epoch).and_then(|(from, b)| {
            let c = wire::from_bytes::<CommandSample<N>>(&b).ok_or(Refusal::Size)?;
            wire::check_command(&c, sh.newest(), last)?;
            Ok((from, c))
        });
        let (from, c) = match checked {
            Ok(v) => v,
            Err(r) => {
                flow.refused.count(r);
                refused_from.note(&sample, r, "command", binding.bound());
                continue;
            }
        };
        if binding.take(from, now, epoch) {
            flow.binds += 1;
            eprintln!(
                "fuzzyloop-bridge: commands bound to Zenoh session {}",
                zid_hex(&from)
            );
        }
        // Counted on receipt: a stale command crossed the link, it is no gap.
        flow.gap(&mut last_index, c.publish_index);
        if wire::stale_command(&c, sh.newest()) {
            flow.refused.count(Refusal::Stale);
            last = Some(c.header.seq);
            continue;
        }
        // On this host the bridge is the command publisher, and publish_index its own count:
        // the logger here counts a gap in it as a command lost on this host, which a stale
        // refusal (counted above) is not.
        let mut c = c;
        c.publish_index = published;
        published += 1;
        ports.publish_command(c)?;
        flow.forwarded += 1;
        last = Some(c.header.seq);
        if ctx.cli.clock == Clock::Shared {
            // One clock: controller published → here, over the link and both bridges' hops.
            flow.one_way.push(now.saturating_sub(c.header.t_publish_ns));
        }
        if sh.newest() == Some(c.header.seq) {
            let sent = sh.newest_state_at.load(Ordering::Acquire);
            flow.round_trip.push(now.saturating_sub(sent));
        }
        if sh.end() == Some(c.header.seq) {
            sh.stop.store(true, Ordering::Release);
        }
    }
    flow.refused_senders = refused_from.0;
    Ok(flow)
}

// ---- beside the controller -----------------------------------------------------------------

fn controller_side<const N: usize>(ctx: &Ctx) -> Result<serde_json::Value> {
    let inst = Instance::new(&ctx.instance)?.any_build();
    wait_services(ctx, &inst)?;
    let (ready_tx, ready_rx) = mpsc::channel::<()>();
    stop_on_signals()?;
    let sh = &ctx.shared;
    std::thread::scope(|s| {
        let up = std::thread::Builder::new()
            .name("command-up".into())
            .spawn_scoped(s, || {
                stop_on_error(sh, controller_up::<N>(ctx, &inst, ready_tx))
            })?;
        let down = match ready_rx.recv() {
            Ok(()) => Some(
                std::thread::Builder::new()
                    .name("state-down".into())
                    .spawn_scoped(s, || stop_on_error(sh, controller_down::<N>(ctx, &inst)))?,
            ),
            Err(_) => None,
        };
        let mut up = thread_result(up, "command")?;
        let mut down = match down {
            Some(d) => thread_result(d, "state")?,
            None => bail!("the command thread ended before it was ready"),
        };
        Ok(serde_json::json!({
            "side": "controller",
            "instance": ctx.instance,
            "stopped_by_signal": sh.signalled(),
            "clock": format!("{:?}", ctx.cli.clock).to_lowercase(),
            "states": down.0.take_json(),
            "status": down.1.take_json(),
            "commands": up.take_json(),
        }))
    })
}

/// Local commands → the link.
fn controller_up<const N: usize>(
    ctx: &Ctx,
    inst: &Instance,
    ready: mpsc::Sender<()>,
) -> Result<Flow> {
    let node = inst.node(Role::Monitor)?;
    let tap = inst.command_tap::<N>(&node, ctx.cfg.ipc.logger_buffer)?;
    let pub_command = publisher(ctx, ctx.key(service::COMMAND), true)?;
    let att = wire::attachment(ctx.zid);
    let _ = ready.send(());
    let sh = &ctx.shared;
    let mut flow = Flow::default();
    let mut end_since: Option<Instant> = None;
    let mut token = None;
    let mut last_index = None;
    let spin = ctx.cli.wait == LocalWait::Spin;
    if spin {
        let _ = sh.command_thread.set(std::thread::current());
    }
    let window = nanos(ctx.cfg.rt.spin_window);
    // seq of the last command forwarded: a newer state given to the controller is unanswered.
    let mut answered: Option<u64> = None;
    while !sh.stopping() {
        // Tell the plant's bridge once the controller is there (its command publisher) and
        // our command publisher reaches the plant's bridge: it then takes the controller role
        // and the plant starts.
        if token.is_none()
            && sh.local_ready.load(Ordering::Acquire)
            && pub_command
                .matching_status()
                .wait()
                .is_ok_and(|m| m.matching())
        {
            token = Some(z(
                ctx.session
                    .liveliness()
                    .declare_token(ctx.key("bridge/controller"))
                    .wait(),
                "cannot declare the bridge's liveliness token",
            )?);
            sh.announced.store(true, Ordering::Release);
        }
        let idle = Duration::from_millis(if token.is_none() { 5 } else { 20 });
        let mut next;
        let mut drain = false;
        let unanswered = || sh.newest().is_some() && sh.newest() != answered;
        if !spin {
            tap.wait(idle);
            next = tap.try_receive()?;
        } else {
            // Woken by the state thread when it gives the controller a state (or after `idle`).
            if !unanswered() {
                std::thread::park_timeout(idle);
            }
            if unanswered() {
                let from = sh.newest_state_at.load(Ordering::Acquire);
                next = spin_until(from.saturating_add(window), || Ok(tap.try_receive()?))?;
                drain = true;
                if next.is_none() {
                    // The controller takes longer than the window: its event.
                    tap.wait(Duration::from_millis(1));
                    next = tap.try_receive()?;
                    drain = false;
                }
            } else {
                // Idle, or woken by a leftover unpark (a state given while this thread was
                // in the event wait): nothing to wait for, so park again rather than fall
                // into the event wait, where the next state's unpark could not reach it.
                next = tap.try_receive()?;
                drain = true;
            }
        }
        while let Some((mut c, _)) = next.take() {
            if c.header.check::<N>().is_err() {
                flow.refused_local += 1;
                next = tap.try_receive()?;
                continue;
            }
            flow.gap(&mut last_index, c.publish_index);
            flow.local_hop
                .push(now_ns().saturating_sub(c.header.t_publish_ns));
            if sh.offset_known.load(Ordering::Acquire) {
                // Back onto the plant's clock: the quoted state time exactly, ours roughly.
                let off = sh.offset.load(Ordering::Acquire);
                c.t_state_publish_ns = c.t_state_publish_ns.wrapping_sub(off);
                c.t_receive_ns = c.t_receive_ns.wrapping_sub(off);
                c.header.t_publish_ns = c.header.t_publish_ns.wrapping_sub(off);
            }
            let t = now_ns();
            let r = pub_command
                .put(wire::bytes_of(&c))
                .attachment(&att[..])
                .wait();
            flow.put_took(t, ctx.period_ns());
            match r {
                Ok(()) => flow.forwarded += 1,
                Err(_) => flow.put_errors += 1,
            }
            answered = Some(c.header.seq);
            if sh.end() == Some(c.header.seq) {
                sh.stop.store(true, Ordering::Release);
            }
            next = tap.try_receive()?;
        }
        if drain {
            tap.wait(Duration::ZERO);
        }
        // The answer to END_OF_RUN never came: the run is over anyway.
        if sh.end().is_some() {
            let t = *end_since.get_or_insert_with(Instant::now);
            if t.elapsed() > Duration::from_secs(1) {
                sh.stop.store(true, Ordering::Release);
            }
        }
    }
    Ok(flow)
}

/// The link's states and status → the controller.
///
/// Only the newest state in hand is forwarded: an older one's period is closed on the plant
/// (it published the newer state only after deciding that period), so an answer to it could
/// only be late; it is refused as `stale` (counted), as is, with one clock, a state whose next
/// tick (its command's deadline) has passed before it arrived. After the plant reports its
/// safe state after an outage (no state reached the controller for `--rejoin-after-ms`), the
/// controller is made to join it afresh, the way a restarted local controller joins a running
/// plant (tests/faults.rs): the bridge publishes from a new state publisher, which the
/// controller, silent for longer than `rt.watchdog_periods` periods, takes for a restarted
/// plant: it starts a fresh law
/// and trajectory and joins at the measured state (docs/interop.md, "Binding and refusal
/// rules"; `ControllerCore::join`) instead of answering with the integrators, filters and
/// trajectory it carried across the outage.
fn controller_down<const N: usize>(ctx: &Ctx, inst: &Instance) -> Result<(Flow, Flow)> {
    let sh = &ctx.shared;
    let fail = |e: anyhow::Error| {
        sh.stop.store(true, Ordering::Release);
        e
    };
    let node = inst.node(Role::Plant).map_err(|e| fail(e.into()))?;
    let make_ports = || {
        inst.plant_ports::<N>(&node, ctx.cfg.ipc.logger_buffer)
            .map_err(|e| fail(e.into()))
    };
    // An Option so that a rejoin can drop the old ports before it makes new ones (the stream
    // admits one publisher).
    let mut ports = Some(make_ports()?);
    let (key_state, key_status) = (ctx.key(service::STATE), ctx.key(service::STATUS));
    // One subscriber for both: one blocking receive serves the two streams.
    let sub_key = ctx.sub_key("*");
    let mut sub = subscribe(ctx, &sub_key, "the link's states").map_err(fail)?;
    let peer = Arc::new(AtomicBool::new(false));
    let _watch = watch_peer(ctx, &ctx.key("bridge/plant"), peer.clone()).map_err(fail)?;
    let (mut states, mut status) = (Flow::default(), Flow::default());
    let mut binding = Binding::new(ctx.allow.clone(), ctx.rebind_after_ns());
    // seq of the last state that passed the checks (forwarded or refused as stale).
    let (mut last, mut last_status) = (None::<u64>, None::<u64>);
    let mut last_index = None;
    let mut refused_from = RefusedSenders::default();
    let period = ctx.period_ns();
    // At least the silence after which the controller takes a new state publisher (its own
    // rule: `rt.watchdog_periods` periods), with two periods to spare for its wake-up.
    let rejoin_after = (ctx.cli.rejoin_after_ms.saturating_mul(1_000_000))
        .max(ctx.rebind_after_ns().saturating_add(2 * period));
    // When the last state went to the controller (this host's clock).
    let mut last_forwarded: Option<u64> = None;
    let started = Instant::now();
    let mut quiet = Redeclare::new(ctx.redeclare_after_ns(), now_ns());
    while !sh.stopping() {
        let Some(p) = ports.as_ref() else {
            bail!("the state ports are gone");
        };
        if !sh.local_ready.load(Ordering::Acquire) {
            if p.command_publishers() >= 1 {
                sh.local_ready.store(true, Ordering::Release);
            } else if started.elapsed() > ctx.timeout() {
                sh.stop.store(true, Ordering::Release);
                bail!(
                    "no local controller on instance {:?} within {:.0} s",
                    ctx.instance,
                    ctx.timeout().as_secs_f64()
                );
            }
        }
        while let Ok(Some(_)) = p.try_receive_command() {}
        let Ok(got) = sub.recv_timeout(Duration::from_millis(20)) else {
            break;
        };
        let Some(first) = got else {
            // States come once the plant's bridge has seen our liveliness token: the silence
            // counts only from then, while the peer is there.
            let expected = peer.load(Ordering::Acquire) && sh.announced.load(Ordering::Acquire);
            if let Some(silent) = quiet.silent(expected, now_ns()) {
                let what = "the link's states";
                sub = redeclare(ctx, sub, &sub_key, what, silent, &mut states.redeclared)
                    .map_err(fail)?;
            }
            continue;
        };
        quiet.heard(now_ns());
        // Everything that has arrived (bounded: a flood cannot keep this loop from forwarding):
        // status goes on at once, of the states only the newest is kept.
        let mut newest: Option<StateSample<N>> = None;
        let mut next = Some(first);
        let mut taken = 0;
        while let Some(sample) = next.take() {
            taken += 1;
            if taken < 256 {
                next = sub.try_recv().ok().flatten();
            }
            let now = now_ns();
            let epoch = sh.peer_losses.load(Ordering::Acquire);
            if sample.key_expr().as_str() == key_status {
                let r = received(&sample, &key_status, &binding, now, epoch).and_then(|(_, b)| {
                    let s = wire::from_bytes::<LoopStatus>(&b).ok_or(Refusal::Size)?;
                    wire::check_status::<N>(&s, last_status)?;
                    Ok(s)
                });
                match r {
                    Ok(s) => {
                        last_status = Some(s.header.seq);
                        if p.publish_status(s).is_ok() {
                            status.forwarded += 1;
                        }
                    }
                    Err(r) => status.refused.count(r),
                }
                continue;
            }
            let checked =
                received(&sample, &key_state, &binding, now, epoch).and_then(|(from, b)| {
                    let s = wire::from_bytes::<StateSample<N>>(&b).ok_or(Refusal::Size)?;
                    wire::check_state(&s, last)?;
                    Ok((from, s))
                });
            let (from, s) = match checked {
                Ok(v) => v,
                Err(r) => {
                    states.refused.count(r);
                    refused_from.note(&sample, r, "state", binding.bound());
                    continue;
                }
            };
            if binding.take(from, now, epoch) {
                states.binds += 1;
            }
            states.gap(&mut last_index, s.header.seq);
            last = Some(s.header.seq);
            if newest.replace(s).is_some() {
                states.refused.count(Refusal::Stale);
            }
        }
        let Some(mut s) = newest else { continue };
        let now = now_ns();
        let end = s.flags & STATE_FLAG_END_OF_RUN != 0;
        // A state whose period's deadline (its next tick) passed before it got here can only
        // be answered late. With one clock that is exact; with two, the offset (fixed at the
        // first state) is only as good as that state's delay, so a state counts as stale only
        // when it crossed `rt.watchdog_periods` periods slower than the first one did. The end
        // of the run always goes on: the controller must see it to finish.
        let deadline = match ctx.cli.clock {
            Clock::Shared => Some(s.t_tick_ns.saturating_add(period)),
            Clock::Offset => sh.offset_known.load(Ordering::Acquire).then(|| {
                s.t_tick_ns
                    .wrapping_add(sh.offset.load(Ordering::Acquire))
                    .saturating_add(ctx.rebind_after_ns() + period)
            }),
        };
        if !end && deadline.is_some_and(|d| now >= d) {
            states.refused.count(Refusal::Stale);
            continue;
        }
        if s.flags & STATE_FLAG_SAFE_STATE != 0 {
            // The plant went to its safe state while no state reached the controller for
            // `--rejoin-after-ms` (the link was down): the controller's trajectory and law are
            // those of before the outage, the plant is elsewhere. A shorter silence (a loaded
            // machine's stall) is ridden through as it is on one host. After a rejoin states
            // flow again, so the silence, not the flag, makes it once per outage.
            if last_forwarded.is_some_and(|t| now.saturating_sub(t) >= rejoin_after) {
                drop(ports.take());
                let fresh = make_ports()?;
                fresh.connect_peers();
                ports = Some(fresh);
                states.rejoins += 1;
                eprintln!(
                    "fuzzyloop-bridge: the plant is in its safe state (state {}) after {:.0} ms without a state for the controller: it rejoins through a new state publisher, as after a restart",
                    s.header.seq,
                    last_forwarded.map_or(0.0, |t| now.saturating_sub(t) as f64 / 1e6)
                );
            }
        }
        let Some(p) = ports.as_ref() else {
            bail!("the state ports are gone");
        };
        match ctx.cli.clock {
            Clock::Shared => states
                .one_way
                .push(now.saturating_sub(s.header.t_publish_ns)),
            Clock::Offset => {
                // Fixed at the first state (or a restarted plant's): the controller requires
                // t_tick = t0 + k·Ts on one origin, not in its future.
                if !sh.offset_known.load(Ordering::Acquire) || s.header.seq == 0 {
                    let off = now.wrapping_sub(s.header.t_publish_ns).wrapping_sub(period);
                    sh.offset.store(off, Ordering::Release);
                    sh.offset_known.store(true, Ordering::Release);
                }
                let off = sh.offset.load(Ordering::Acquire);
                s.header.t_publish_ns = s.header.t_publish_ns.wrapping_add(off);
                s.t_tick_ns = s.t_tick_ns.wrapping_add(off);
                s.t_wake_ns = s.t_wake_ns.wrapping_add(off);
            }
        }
        sh.newest_state_at.store(now_ns(), Ordering::Release);
        sh.newest_state.store(s.header.seq, Ordering::Release);
        if end {
            sh.end_seq.store(s.header.seq, Ordering::Release);
        }
        p.publish_state(s)?;
        if let Some(t) = sh.command_thread.get() {
            t.unpark();
        }
        last_forwarded = Some(now);
        states.forwarded += 1;
    }
    states.refused_senders = refused_from.0;
    Ok((states, status))
}

// ---- Zenoh's own round trip -----------------------------------------------------------------

/// The loop's round trip without the loop: a state-sized payload out, a command-sized one
/// back, on the same crate, QoS (express, real-time priority) and link, paced at the period.
fn ping<const N: usize>(ctx: &Ctx) -> Result<serde_json::Value> {
    let mut out = vec![0u8; size_of::<StateSample<N>>()];
    let publ = publisher(ctx, ctx.key("ping/out"), true)?;
    let sub = z(
        ctx.session
            .declare_subscriber(ctx.key("ping/back"))
            .allowed_origin(Locality::Remote)
            .wait(),
        "cannot subscribe to the echoes",
    )?;
    let peer = Arc::new(AtomicBool::new(false));
    let _watch = watch_peer(ctx, &ctx.key("bridge/pong"), peer)?;
    let period = Duration::from_nanos(ctx.period_ns());
    let mut rtt = Delays::default();
    let mut book = ping::Book::default();
    const WARMUP: u64 = 10;
    const TIMEOUT: Duration = Duration::from_millis(100);
    let start = Instant::now();
    // The period slot of the next ping.
    let mut slot = 0u32;
    // A few unmeasured round trips first: the first ones set up routes.
    for k in 0..ctx.cli.count + WARMUP {
        // Each ping at the next period boundary still ahead, as the loop's states come: after
        // a lost ping's 100 ms timeout the pings once caught up back to back, on CPUs that
        // never went idle, and at 1 % loss measured 120-147 us against 171-213 us without.
        while start + period * slot < Instant::now() {
            slot += 1;
        }
        let due = start + period * slot;
        if let Some(d) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(d);
        }
        ping::stamp(&mut out, k);
        let t0 = now_ns();
        z(publ.put(&out[..]).wait(), "ping put")?;
        book.sent(k, t0);
        let until = Instant::now() + TIMEOUT;
        // Until its own echo: an earlier ping's, late after its timeout, is counted and
        // skipped (docs/results: taken for this one's, it gave "round trips" of 10 us).
        while book.waiting() {
            let Some(left) = until.checked_duration_since(Instant::now()) else {
                book.timed_out();
                break;
            };
            match sub.recv_timeout(left) {
                Ok(Some(s)) => {
                    let at = now_ns();
                    let seq = ping::seq_of(&s.payload().to_bytes());
                    if let Some(d) = book.echo(seq, at) {
                        if k >= WARMUP {
                            rtt.push(d);
                        }
                    }
                }
                Ok(None) => book.timed_out(),
                Err(e) => bail!("the echoes' subscriber closed: {e}"),
            }
        }
    }
    Ok(serde_json::json!({
        "side": "ping",
        "bytes_out": size_of::<StateSample<N>>(),
        "bytes_back": size_of::<CommandSample<N>>(),
        "sent": ctx.cli.count + WARMUP,
        "warmup": WARMUP,
        "lost": book.lost,
        "late": book.late,
        "unexpected": book.unexpected,
        "round_trip": percentiles(rtt.0),
    }))
}

fn pong<const N: usize>(ctx: &Ctx) -> Result<serde_json::Value> {
    let mut back = vec![0u8; size_of::<CommandSample<N>>()];
    let publ = publisher(ctx, ctx.key("ping/back"), true)?;
    let sub = z(
        ctx.session
            .declare_subscriber(ctx.key("ping/out"))
            .allowed_origin(Locality::Remote)
            .wait(),
        "cannot subscribe to the pings",
    )?;
    let _token = z(
        ctx.session
            .liveliness()
            .declare_token(ctx.key("bridge/pong"))
            .wait(),
        "cannot declare the liveliness token",
    )?;
    let (mut answered, mut unnumbered) = (0u64, 0u64);
    let mut idle = Instant::now();
    // Until the pinger has been silent for the timeout.
    while idle.elapsed() < ctx.timeout() {
        if let Ok(Some(s)) = sub.recv_timeout(Duration::from_millis(100)) {
            idle = Instant::now();
            // The echo carries the ping's number: the pinger matches it to its own ping.
            let Some(seq) = ping::seq_of(&s.payload().to_bytes()) else {
                unnumbered += 1;
                continue;
            };
            ping::stamp(&mut back, seq);
            z(publ.put(&back[..]).wait(), "pong put")?;
            answered += 1;
        }
    }
    Ok(serde_json::json!({"side": "pong", "answered": answered, "unnumbered": unnumbered}))
}

/// A foreign peer: answers states on the link with well-formed commands under its own id.
fn inject<const N: usize>(ctx: &Ctx) -> Result<serde_json::Value> {
    let publ = publisher(ctx, ctx.key(service::COMMAND), true)?;
    let sub = z(
        ctx.session
            .declare_subscriber(ctx.key(service::STATE))
            .allowed_origin(Locality::Remote)
            .wait(),
        "cannot subscribe to the link's states",
    )?;
    let att = wire::attachment(ctx.zid);
    let (mut sent, mut index) = (0u64, 0u64);
    // When it sent its first and last command (this host's clock, as the run's log).
    let (mut first_ns, mut last_ns) = (None, None);
    let mut idle = Instant::now();
    while sent < ctx.cli.count && idle.elapsed() < ctx.timeout() {
        let Ok(Some(sample)) = sub.recv_timeout(Duration::from_millis(100)) else {
            continue;
        };
        let Some(s) = wire::from_bytes::<StateSample<N>>(&sample.payload().to_bytes()) else {
            continue;
        };
        idle = Instant::now();
        let mut c = CommandSample::<N>::zeroed(s.header.seq);
        c.t_state_publish_ns = s.header.t_publish_ns;
        c.header.t_publish_ns = now_ns();
        c.t_receive_ns = c.header.t_publish_ns;
        c.publish_index = index;
        index += 1;
        z(
            publ.put(wire::bytes_of(&c)).attachment(&att[..]).wait(),
            "inject put",
        )?;
        sent += 1;
        first_ns.get_or_insert(c.header.t_publish_ns);
        last_ns = Some(c.header.t_publish_ns);
    }
    Ok(serde_json::json!({
        "side": "inject",
        "zid": zid_hex(&ctx.zid),
        "sent": sent,
        "first_ns": first_ns,
        "last_ns": last_ns,
    }))
}
