//! `fuzzyloop live`: the Foxglove WebSocket view of a running loop (docs/foxglove.md).
//!
//! A non-real-time process with plain iceoryx2 subscribers — the logger's QoS (safe overflow:
//! the plant and controller overwrite what this process has not read, they never wait for it)
//! — that logs the MCAP log's messages (`fuzzyloop_telemetry`: one encoding for both) and the
//! plant's live status to three channels of Foxglove's SDK (the `foxglove` crate), whose
//! WebSocket server speaks the protocol: `serverInfo`, `advertise`, subscriptions, binary
//! `messageData`, and the loop's parameters (the effective config, read-only).
//!
//! Every client has a bounded queue of its own in the gate (below: [`CLIENT_QUEUE`] messages,
//! [`CLIENT_QUEUE_BYTES`] bytes): a slow client loses its oldest `messageData` messages, counted
//! for it (per topic), and never holds back the subscriber loop (logging is a `try_send` per
//! client into the SDK, whose own queue the gate empties at once) or the other clients.
//!
//! The SDK has no hook into its accept loop or handshake, so the hardening of issue 24 item 8
//! is a gate in front of it: the port the user names is this process's own listener, which
//! reads each client's HTTP upgrade request (within [`HANDSHAKE_TIMEOUT`], at most
//! `--max-clients` at once, backing off when accept fails), checks its Origin and token, and
//! only then connects it to the SDK's server, which listens on a random loopback address
//! (127.a.b.c, a random port: not guessable by a web page, which is what the Origin check is
//! against). The gate also names the subprotocol: the SDK 0.30 accepts only
//! `foxglove.sdk.v1`, the protocol's new name, while Foxglove's own client library
//! (`@foxglove/ws-protocol`), Lichtblick and older apps offer `foxglove.websocket.v1` — the same
//! protocol v1 — so the gate asks the SDK for `foxglove.sdk.v1` and answers the client with
//! the name it offered. After the handshake one thread per direction passes the WebSocket frames
//! on: the client's to the SDK as they come, the SDK's into the client's queue, which a third
//! thread writes to the client.

use anyhow::{bail, Context, Result};
use fuzzyloop_config::ValidConfig;
use fuzzyloop_engine::{DofVisitor, LogRow};
use fuzzyloop_ipc::{Instance, Role};
use fuzzyloop_samples::StateSample;
use fuzzyloop_telemetry as tm;
use std::collections::{BTreeMap, HashMap, VecDeque};
use std::io::{Read, Write};
use std::net::{Ipv4Addr, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};
use tungstenite::protocol::frame::coding::{Data, OpCode};
use tungstenite::protocol::frame::FrameSocket;

/// A line on stderr; a closed stderr (`run --live` stops reading it) is not an error of the view.
macro_rules! say {
    ($($t:tt)*) => {{
        let _ = writeln!(std::io::stderr(), $($t)*);
    }};
}

/// The Foxglove WebSocket subprotocol served (protocol v1 under its original name).
pub const SUBPROTOCOL: &str = "foxglove.websocket.v1";
/// The same protocol under the name the SDK's server accepts.
const SDK_SUBPROTOCOL: &str = "foxglove.sdk.v1";
/// Messages queued per client in the gate before the oldest `messageData` is dropped (≈ 0.5 s
/// of the state and command channels at 1 kHz). The SDK's own queue (`message_backlog_size`) has the same size
/// but does not fill: the gate reads it as fast as it comes.
const CLIENT_QUEUE: usize = 1024;
/// Bytes queued per client in the gate, the second bound (a message from the n = 6 chain is
/// about 1.5 kB: the message bound is met first).
const CLIENT_QUEUE_BYTES: usize = 4 << 20;
/// Largest WebSocket message (all its frames) the gate passes in either direction.
const MAX_MESSAGE: usize = CLIENT_QUEUE_BYTES;
/// Most bytes the client's writer hands the kernel in one write.
const WRITE_BATCH: usize = 64 << 10;
/// Time the client's writer has to send what is queued once the SDK has closed the connection
/// (its close frame, say); a client that does not read by then is cut off.
const DRAIN_GRACE: Duration = Duration::from_secs(1);
/// The first payload byte of the protocol's binary `messageData` (then the subscription id,
/// u32 LE): the only messages the gate may drop.
const OP_MESSAGE_DATA: u8 = 0x01;
/// States kept to join the commands that answer them (the loop is one period deep).
const STATE_RING: usize = 64;
/// A connection that has not completed its WebSocket handshake within this is closed (338
/// half-open TCP connections were held open forever, issue 24 item 8).
pub const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(5);
/// Connections served at once (in handshake or connected) by default; more are answered
/// with HTTP 503 and closed.
pub const DEFAULT_MAX_CLIENTS: usize = 16;
/// Stack of a gate thread (it copies one direction of one connection).
const GATE_STACK: usize = 128 << 10;
/// After a failed accept (EMFILE, ENFILE, ENOBUFS …) the accept loop waits this long.
const ACCEPT_BACKOFF: Duration = Duration::from_millis(200);
/// Largest HTTP request or response head the gate reads.
const HEAD_MAX: usize = 16 << 10;

/// `fuzzyloop live` options.
pub struct LiveOptions {
    pub config: ValidConfig,
    pub port: u16,
    pub bind: String,
    /// Stop after this long (tests; None = until SIGINT/SIGTERM).
    pub duration: Option<Duration>,
    /// Required of every client (`?token=…` in the URL or `Authorization: Bearer …`); must be
    /// set for a bind address other than the loopback.
    pub token: Option<String>,
    /// Browser origins allowed besides the loopback's own (`http://localhost:…`,
    /// `http://127.0.0.1:…`); a client without an Origin header (not a browser) is allowed.
    pub allow_origins: Vec<String>,
    /// Connections served at once.
    pub max_clients: usize,
}

/// Who may connect: checked on the upgrade request, before the SDK sees the connection.
struct Admission {
    token: Option<String>,
    allow_origins: Vec<String>,
}

/// The parts of a client's upgrade request the gate reads.
struct Upgrade<'a> {
    path: &'a str,
    headers: &'a [httparse::Header<'a>],
}

impl Upgrade<'_> {
    fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|h| h.name.eq_ignore_ascii_case(name))
            .and_then(|h| std::str::from_utf8(h.value).ok())
    }

    /// The subprotocols the client offered.
    fn offered(&self) -> impl Iterator<Item = &str> {
        self.headers
            .iter()
            .filter(|h| h.name.eq_ignore_ascii_case("Sec-WebSocket-Protocol"))
            .filter_map(|h| std::str::from_utf8(h.value).ok())
            .flat_map(|v| v.split(',').map(str::trim))
    }
}

impl Admission {
    /// None if `req` may connect, else the HTTP status and why.
    fn refuse(&self, req: &Upgrade) -> Option<(u16, String)> {
        // A web page in the user's browser can open ws://127.0.0.1; the browser then sends
        // its Origin, which we check (issue 24, item 8). Tools that are not browsers send none.
        if let Some(origin) = req.header("Origin") {
            let o = origin.trim().to_ascii_lowercase();
            if !origin_allowed(&o, &self.allow_origins) {
                return Some((
                    403,
                    format!(
                        "origin {o:?} is not allowed: fuzzyloop live serves browser pages from the loopback only; start it with --allow-origin {o} to allow this one"
                    ),
                ));
            }
        }
        if let Some(want) = &self.token {
            let from_query = req.path.split_once('?').and_then(|(_, q)| {
                q.split('&')
                    .find_map(|kv| kv.strip_prefix("token="))
                    .map(str::to_string)
            });
            let from_header = req
                .header("Authorization")
                .and_then(|v| v.strip_prefix("Bearer "))
                .map(|v| v.trim().to_string());
            let ok = [from_query, from_header]
                .into_iter()
                .flatten()
                .any(|got| same_secret(got.as_bytes(), want.as_bytes()));
            if !ok {
                return Some((
                    401,
                    "a token is required: connect to ws://HOST:PORT/?token=TOKEN (or send Authorization: Bearer TOKEN)".into(),
                ));
            }
        }
        None
    }
}

/// Whether a browser origin may connect: one served from the loopback, or listed.
fn origin_allowed(origin: &str, allowed: &[String]) -> bool {
    if allowed
        .iter()
        .any(|a| a == "*" || a.trim_end_matches('/').eq_ignore_ascii_case(origin))
    {
        return true;
    }
    let Some(rest) = origin
        .strip_prefix("http://")
        .or_else(|| origin.strip_prefix("https://"))
    else {
        return false;
    };
    let host = if let Some(v6) = rest.strip_prefix('[') {
        v6.split(']').next().unwrap_or("")
    } else {
        rest.split(':').next().unwrap_or("")
    };
    matches!(host, "localhost" | "127.0.0.1" | "::1")
}

/// Equal secrets, in time independent of where they differ.
fn same_secret(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// Whether `bind` is a loopback address (or `localhost`).
pub fn is_loopback_bind(bind: &str) -> bool {
    bind.eq_ignore_ascii_case("localhost")
        || bind
            .trim_start_matches('[')
            .trim_end_matches(']')
            .parse::<std::net::IpAddr>()
            .is_ok_and(|ip| ip.is_loopback())
}

/// Run the live view until SIGINT/SIGTERM (or `duration`).
pub fn live(opts: LiveOptions) -> Result<()> {
    // The SDK says what it does with clients (connected, refused) through tracing.
    fuzzyloop_services::common::init_tracing();
    fuzzyloop_engine::with_dof(opts.config.dof(), Live(opts))?
}

struct Live(LiveOptions);

impl DofVisitor for Live {
    type Output = Result<()>;
    fn visit<const N: usize>(self) -> Result<()> {
        serve::<N>(self.0)
    }
}

/// The loop's parameters as Foxglove parameters: every key of the effective config
/// (`timing.period`, `controller.law`, …), read-only.
fn parameters(config: &ValidConfig) -> Result<Vec<foxglove::websocket::Parameter>> {
    use foxglove::websocket::Parameter;
    fn walk(prefix: &str, v: &toml::Value, out: &mut Vec<Parameter>) {
        let name = prefix.to_string();
        match v {
            toml::Value::Table(t) => {
                for (k, v) in t {
                    let key = if prefix.is_empty() {
                        k.clone()
                    } else {
                        format!("{prefix}.{k}")
                    };
                    walk(&key, v, out);
                }
            }
            toml::Value::Integer(i) => out.push(Parameter::integer(name, *i)),
            toml::Value::Float(f) => out.push(Parameter::float64(name, *f)),
            toml::Value::Boolean(b) => out.push(Parameter::bool(name, *b)),
            toml::Value::String(s) => out.push(Parameter::string(name, s.clone())),
            toml::Value::Array(a) if a.iter().all(|x| x.is_float() || x.is_integer()) => {
                let xs = a
                    .iter()
                    .filter_map(|x| x.as_float().or_else(|| x.as_integer().map(|i| i as f64)));
                out.push(Parameter::float64_array(name, xs));
            }
            other => out.push(Parameter::string(name, other.to_string())),
        }
    }
    let v: toml::Value = toml::from_str(&config.to_toml_string())?;
    let mut out = Vec::new();
    walk("", &v, &mut out);
    Ok(out)
}

/// The parameter handler: answers gets, refuses sets (the loop's parameters are its config).
struct ReadOnly(Vec<foxglove::websocket::Parameter>);

impl foxglove::websocket::ParameterHandler for ReadOnly {
    fn get(
        &self,
        _client: foxglove::websocket::AnyClient,
        names: Vec<String>,
        _request_id: Option<String>,
        responder: foxglove::websocket::GetParametersResponder,
    ) {
        responder.respond(
            self.0
                .iter()
                .filter(|p| names.is_empty() || names.contains(&p.name))
                .cloned()
                .collect(),
        );
    }

    fn set(
        &self,
        client: foxglove::websocket::AnyClient,
        parameters: Vec<foxglove::websocket::Parameter>,
        _request_id: Option<String>,
        responder: foxglove::websocket::SetParametersResponder,
    ) {
        client.send_error(
            "the loop's parameters are read-only here: set them in the config and start a new run",
        );
        // The values in force, unchanged.
        responder.respond(
            self.0
                .iter()
                .filter(|p| parameters.iter().any(|q| q.name == p.name))
                .cloned()
                .collect(),
        );
    }
}

/// A loopback address no web page can guess: 127.a.b.c, a, b, c random (1..=254).
fn private_loopback() -> Ipv4Addr {
    use std::hash::BuildHasher;
    let r = std::collections::hash_map::RandomState::new().hash_one(fuzzyloop_rt::now_ns());
    let octet = |shift: u32| ((r >> shift) % 254 + 1) as u8;
    Ipv4Addr::new(127, octet(0), octet(8), octet(16))
}

fn serve<const N: usize>(opts: LiveOptions) -> Result<()> {
    let cfg = &opts.config;
    if !is_loopback_bind(&opts.bind) && opts.token.is_none() {
        bail!(
            "--bind {} serves the telemetry beyond this machine: give --token TOKEN (or $FUZZYLOOP_LIVE_TOKEN), which every client must present (ws://HOST:PORT/?token=TOKEN)",
            opts.bind
        );
    }
    if opts.max_clients == 0 {
        bail!("--max-clients must be >= 1");
    }
    let instance = Instance::new(&cfg.ipc.instance)?;
    let listener = TcpListener::bind((opts.bind.as_str(), opts.port))
        .with_context(|| format!("cannot listen on {}:{}", opts.bind, opts.port))?;
    let addr = listener.local_addr()?;
    let term = fuzzyloop_rt::Termination::install()?;
    // A monitor node: no role lock, any number of them beside the loop.
    let node = instance.node(Role::Monitor)?;
    // The logger's QoS and buffer (the services are created with ipc.logger_buffer).
    let ports = instance.logger_ports::<N>(&node, cfg.ipc.logger_buffer)?;
    let status = instance.status_subscriber(&node)?;

    // The SDK's server, on a private loopback address, with channels of its own context.
    let ctx = foxglove::Context::new();
    let channel = |what: &str, schema: tm::MessageSchema| {
        foxglove::ChannelBuilder::new(tm::topic(instance.name(), what))
            .context(&ctx)
            .message_encoding(tm::MESSAGE_ENCODING)
            .schema(foxglove::Schema::new(
                schema.name,
                tm::SCHEMA_ENCODING,
                schema.data.into_bytes(),
            ))
            .build_raw()
            .with_context(|| format!("cannot create the {what} channel"))
    };
    let state_ch = channel("state", tm::state_schema(N))?;
    let command_ch = channel("command", tm::command_schema(N))?;
    let status_ch = channel("status", tm::status_schema())?;
    let sdk_ip = private_loopback();
    let server = foxglove::WebSocketServer::new()
        .name(format!(
            "fuzzyloop live {} ({})",
            instance.name(),
            fuzzyloop_ipc::build_id()
        ))
        .bind(sdk_ip.to_string(), 0)
        .context(&ctx)
        .message_backlog_size(CLIENT_QUEUE)
        .server_info(
            [
                ("instance".to_string(), instance.name().to_string()),
                ("dof".to_string(), N.to_string()),
            ]
            .into(),
        )
        .session_id(format!("{}-{}", std::process::id(), fuzzyloop_rt::now_ns()))
        .parameter_handler(Arc::new(ReadOnly(parameters(cfg)?)))
        .start_blocking()
        .context("cannot start the Foxglove WebSocket server")?;
    let sdk = SocketAddr::new(sdk_ip.into(), server.port());
    say!(
        "fuzzyloop live: instance {:?} on ws://{addr} (Foxglove: Open connection -> Foxglove WebSocket)",
        instance.name()
    );

    let gate = Arc::new(Gate {
        admission: Admission {
            token: opts.token.clone(),
            allow_origins: opts.allow_origins.clone(),
        },
        sdk,
        active: AtomicUsize::new(0),
        max_clients: opts.max_clients,
        clients: Mutex::new(Vec::new()),
    });
    {
        let gate = Arc::clone(&gate);
        std::thread::Builder::new()
            .name("live-accept".into())
            .spawn(move || gate.accept(listener, term))?;
    }

    // The rows' t = k·Ts in f64 seconds, as the logger computes it.
    let period = cfg.timing.period.as_secs_f64();
    let mut ring: VecDeque<StateSample<N>> = VecDeque::with_capacity(STATE_RING);
    let mut next_seq: Option<u64> = None;
    let (mut states, mut states_lost, mut commands, mut unjoined) = (0u64, 0u64, 0u64, 0u64);
    let start = Instant::now();
    let mut last_report = Instant::now();
    let mut buf = Vec::with_capacity(1024);
    let log = |ch: &foxglove::RawChannel, t: u64, buf: &[u8]| {
        ch.log_with_meta(buf, foxglove::PartialMetadata::with_log_time(t));
    };
    while !term.requested() && opts.duration.is_none_or(|d| start.elapsed() < d) {
        let mut got = false;
        while let Some((s, _)) = ports.try_receive_state()? {
            if s.header.check::<N>().is_err() {
                continue;
            }
            got = true;
            states += 1;
            // Gaps: what this process did not read in time (its buffer overflowed) or a
            // restarted plant (seq back to 0: a new count).
            if let Some(n) = next_seq {
                if s.header.seq > n {
                    states_lost += s.header.seq - n;
                }
            }
            next_seq = Some(s.header.seq + 1);
            if ring.len() == STATE_RING {
                ring.pop_front();
            }
            ring.push_back(s);
            let row = row_of(period, &s, None);
            buf.clear();
            tm::write_state(&mut buf, &row);
            log(&state_ch, tm::state_log_time(&row), &buf);
        }
        while let Some((c, _)) = ports.try_receive_command()? {
            if c.header.check::<N>().is_err() {
                continue;
            }
            got = true;
            commands += 1;
            // Joined with the state it answers, as the logger does (the row's command half).
            let Some(s) = ring.iter().rev().find(|s| {
                s.header.seq == c.header.seq && s.header.t_publish_ns == c.t_state_publish_ns
            }) else {
                unjoined += 1;
                continue;
            };
            let row = row_of(period, s, Some(&c));
            buf.clear();
            if tm::write_command(&mut buf, &row) {
                log(&command_ch, tm::command_log_time(&row), &buf);
            }
        }
        while let Ok(Some(st)) = status.receive() {
            buf.clear();
            tm::write_status(&mut buf, &st);
            log(&status_ch, fuzzyloop_rt::now_ns(), &buf);
        }
        if last_report.elapsed() > Duration::from_secs(5) {
            last_report = Instant::now();
            report(&gate, states, states_lost, commands, unjoined);
        }
        if !got {
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    report(&gate, states, states_lost, commands, unjoined);
    server.stop().wait_blocking();
    Ok(())
}

/// The row the logger would write for `s` (and `c`), so that a live message equals the
/// log's message of the same period.
fn row_of<const N: usize>(
    period: f64,
    s: &StateSample<N>,
    c: Option<&fuzzyloop_samples::CommandSample<N>>,
) -> LogRow<N> {
    LogRow::from_samples(period, s, c).with_timing(s, c)
}

fn report(gate: &Gate, states: u64, lost: u64, commands: u64, unjoined: u64) {
    let clients = gate.clients.lock().map(|c| c.clone()).unwrap_or_default();
    say!(
        "fuzzyloop live: states {states} (not read in time {lost}), commands {commands} (without their state {unjoined}); clients: {} connected",
        clients.len()
    );
    for c in clients {
        say!("fuzzyloop live: client {}: {}", c.peer, c.figures());
    }
}

/// The gate in front of the SDK's server (see the module's doc).
struct Gate {
    admission: Admission,
    /// The SDK's server.
    sdk: SocketAddr,
    /// Connections with a thread (in handshake or connected): at most max_clients.
    active: AtomicUsize,
    max_clients: usize,
    /// The connected clients' queues, for the periodic report.
    clients: Mutex<Vec<Arc<Outbox>>>,
}

/// One connected client's queue in the gate: whole WebSocket messages from the SDK, written to
/// the client by a thread of its own. Outside the loop's real-time path (this is a monitor
/// process), hence a plain Mutex and Condvar.
struct Outbox {
    peer: String,
    q: Mutex<Queue>,
    /// Signalled when a message is queued, the queue is closed or the writer ends.
    changed: Condvar,
}

#[derive(Default)]
struct Queue {
    msgs: VecDeque<Msg>,
    bytes: usize,
    /// Nothing more will be queued (the SDK's side ended, or the writer did).
    closed: bool,
    /// The writer has ended (the client's side failed or everything was written).
    writer_done: bool,
    /// Messages written to the client's socket.
    sent: u64,
    /// messageData dropped for this client, in all and per subscription id.
    dropped: u64,
    dropped_by_sub: BTreeMap<u32, u64>,
    /// Most messages queued at once.
    high_water: usize,
    /// The topics the SDK advertised (channel id -> topic) and the client's subscriptions
    /// (subscription id -> channel id), to name the dropped messages' topics.
    topics: HashMap<u64, String>,
    subs: HashMap<u32, u64>,
}

/// A whole WebSocket message as it goes on the wire (all its frames), or one control frame.
struct Msg {
    wire: Vec<u8>,
    /// The subscription of a `messageData`: only those may be dropped. Text messages
    /// (serverInfo, advertise, parameter answers, status), other binary messages, control
    /// frames (close, ping, pong) are always delivered; a message is queued whole or not at all.
    sub: Option<u32>,
}

/// The queue is full of messages that may not be dropped.
struct Overflow;

impl Queue {
    fn push(&mut self, m: Msg) -> std::result::Result<(), Overflow> {
        let over =
            |q: &Queue| q.msgs.len() >= CLIENT_QUEUE || q.bytes + m.wire.len() > CLIENT_QUEUE_BYTES;
        // Make room: the oldest messageData first (usually at the front, so this is cheap).
        while over(self) {
            let Some(old) = self
                .msgs
                .iter()
                .position(|m| m.sub.is_some())
                .and_then(|i| self.msgs.remove(i))
            else {
                break;
            };
            self.bytes -= old.wire.len();
            self.count_drop(old.sub);
        }
        if over(self) {
            if m.sub.is_some() {
                // Everything queued must be delivered: this one is the oldest that may go.
                self.count_drop(m.sub);
                return Ok(());
            }
            return Err(Overflow);
        }
        self.bytes += m.wire.len();
        self.msgs.push_back(m);
        self.high_water = self.high_water.max(self.msgs.len());
        Ok(())
    }

    fn count_drop(&mut self, sub: Option<u32>) {
        self.dropped += 1;
        if let Some(s) = sub {
            *self.dropped_by_sub.entry(s).or_default() += 1;
        }
    }
}

impl Outbox {
    fn new(peer: String) -> Self {
        Outbox {
            peer,
            q: Mutex::new(Queue::default()),
            changed: Condvar::new(),
        }
    }

    /// The queue; a poisoned lock (a panicked gate thread) still holds valid counters.
    fn lock(&self) -> std::sync::MutexGuard<'_, Queue> {
        self.q.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Queue `m` for the client; false once the queue is closed (the client is gone).
    fn push(&self, m: Msg) -> Result<bool> {
        let mut q = self.lock();
        if q.closed {
            return Ok(false);
        }
        if q.push(m).is_err() {
            bail!(
                "its queue holds {} messages ({} bytes) that may not be dropped (no messageData among them): disconnected",
                q.msgs.len(),
                q.bytes
            );
        }
        drop(q);
        self.changed.notify_all();
        Ok(true)
    }

    /// No more messages: the writer sends what is queued, then ends.
    fn close(&self) {
        self.lock().closed = true;
        self.changed.notify_all();
    }

    /// "sent N, dropped D (topic d, …), queue high-water H of CLIENT_QUEUE".
    fn figures(&self) -> String {
        let q = self.lock();
        let mut s = format!("sent {}, dropped {}", q.sent, q.dropped);
        if !q.dropped_by_sub.is_empty() {
            let per: Vec<String> = q
                .dropped_by_sub
                .iter()
                .map(
                    |(sub, n)| match q.subs.get(sub).and_then(|c| q.topics.get(c)) {
                        Some(topic) => format!("{topic} {n}"),
                        None => format!("subscription {sub} {n}"),
                    },
                )
                .collect();
            s.push_str(&format!(" ({})", per.join(", ")));
        }
        s.push_str(&format!(
            ", queue high-water {} of {CLIENT_QUEUE}",
            q.high_water
        ));
        s
    }

    /// Write the queue to the client until it is closed and empty, or the client fails: what
    /// is queued at once goes in one write (up to [`WRITE_BATCH`] bytes), and counts as sent
    /// when the kernel has taken it.
    fn write_to(&self, client: &mut TcpStream) {
        let mut batch = Vec::with_capacity(WRITE_BATCH);
        loop {
            let n = {
                let mut q = self.lock();
                while q.msgs.is_empty() && !q.closed {
                    q = self.changed.wait(q).unwrap_or_else(|e| e.into_inner());
                }
                batch.clear();
                let mut n = 0u64;
                while let Some(m) = q.msgs.front() {
                    if n > 0 && batch.len() + m.wire.len() > WRITE_BATCH {
                        break;
                    }
                    if let Some(m) = q.msgs.pop_front() {
                        q.bytes -= m.wire.len();
                        batch.extend_from_slice(&m.wire);
                        n += 1;
                    }
                }
                n
            };
            if n == 0 || client.write_all(&batch).is_err() {
                break;
            }
            self.lock().sent += n;
        }
        let mut q = self.lock();
        q.closed = true;
        q.writer_done = true;
        drop(q);
        self.changed.notify_all();
    }

    /// Note the channels of an `advertise` from the SDK.
    fn note_advertise(&self, text: &[u8]) {
        #[derive(serde::Deserialize)]
        struct Channel {
            id: u64,
            topic: String,
        }
        #[derive(serde::Deserialize)]
        struct Advertise {
            op: String,
            #[serde(default)]
            channels: Vec<Channel>,
        }
        if let Ok(a) = serde_json::from_slice::<Advertise>(text) {
            if a.op == "advertise" {
                let mut q = self.lock();
                for c in a.channels {
                    q.topics.insert(c.id, c.topic);
                }
            }
        }
    }

    /// Note the subscriptions of a client's `subscribe`.
    fn note_subscribe(&self, text: &[u8]) {
        #[derive(serde::Deserialize)]
        struct Subscription {
            id: u32,
            #[serde(rename = "channelId")]
            channel_id: u64,
        }
        #[derive(serde::Deserialize)]
        struct Subscribe {
            op: String,
            #[serde(default)]
            subscriptions: Vec<Subscription>,
        }
        if let Ok(s) = serde_json::from_slice::<Subscribe>(text) {
            if s.op == "subscribe" {
                let mut q = self.lock();
                for x in s.subscriptions {
                    q.subs.insert(x.id, x.channel_id);
                }
            }
        }
    }
}

// The frames are read and written with tungstenite's frame codec (`FrameSocket`, already in
// the tree under the SDK), which works on a raw stream without taking over the handshake (the
// gate does that itself, for admission and the subprotocol's name): it parses the 7/16/64-bit
// lengths, the mask and opcodes, refuses reserved opcodes and bounds a frame's size. The gate
// neither unmasks (client to SDK) nor reassembles a message's payload; it only needs to know
// where a message ends and what its first bytes say.

/// The SDK's frames into the client's queue, one whole message at a time, until the SDK
/// closes (Ok) or sends what the gate cannot pass on (Err).
fn from_sdk(frames: &mut FrameSocket<TcpStream>, out: &Outbox) -> Result<()> {
    // The message being read: its frames as on the wire, its first payload bytes (opcode and
    // subscription id of a messageData), its text (to read an advertise), its kind.
    let mut wire = Vec::new();
    let mut head: Vec<u8> = Vec::with_capacity(5);
    let mut text = Vec::new();
    let mut kind: Option<Data> = None;
    loop {
        let f = match frames.read(Some(MAX_MESSAGE)) {
            Ok(Some(f)) => f,
            // The SDK closed (or reset) the connection: the end of this client, not an error.
            Ok(None) | Err(tungstenite::Error::Io(_)) => return Ok(()),
            Err(e) => return Err(e).context("the Foxglove server's frames"),
        };
        let h = f.header();
        // No extension is negotiated (the gate strips Sec-WebSocket-Extensions from the
        // upgrade), so no RSV bit may be set; a server never masks.
        if h.rsv1 || h.rsv2 || h.rsv3 || h.mask.is_some() {
            bail!("the Foxglove server sent a frame with RSV bits or a mask, which no negotiated extension allows");
        }
        let fin = h.is_final;
        match (h.opcode, kind) {
            // Control frames may come between a message's fragments: a unit of their own.
            (OpCode::Control(_), _) => {
                let mut w = Vec::with_capacity(f.len());
                f.format(&mut w)?;
                if !out.push(Msg { wire: w, sub: None })? {
                    return Ok(());
                }
                continue;
            }
            (OpCode::Data(Data::Continue), None) => {
                bail!("the Foxglove server sent a continuation frame outside a message")
            }
            (OpCode::Data(Data::Continue), Some(_)) => {}
            (OpCode::Data(_), Some(_)) => {
                bail!("the Foxglove server began a message inside a fragmented one")
            }
            (OpCode::Data(d), None) => kind = Some(d),
        }
        if wire.len() + f.len() > MAX_MESSAGE {
            bail!("the Foxglove server sent a message over {MAX_MESSAGE} bytes");
        }
        let p = f.payload();
        head.extend_from_slice(&p[..p.len().min(5 - head.len())]);
        if kind == Some(Data::Text) {
            text.extend_from_slice(p);
        }
        f.format(&mut wire)?;
        if !fin {
            continue;
        }
        let sub = match (kind, head.as_slice()) {
            (Some(Data::Binary), [OP_MESSAGE_DATA, a, b, c, d]) => {
                Some(u32::from_le_bytes([*a, *b, *c, *d]))
            }
            _ => None,
        };
        if kind == Some(Data::Text) {
            out.note_advertise(&text);
        }
        let m = Msg {
            wire: std::mem::take(&mut wire),
            sub,
        };
        if !out.push(m)? {
            return Ok(());
        }
        head.clear();
        text.clear();
        kind = None;
    }
}

/// The client's frames to the SDK as they come (still masked), noting its subscriptions,
/// until the client closes.
fn to_sdk(frames: &mut FrameSocket<TcpStream>, sdk: &mut TcpStream, out: &Outbox) -> Result<()> {
    let mut w = Vec::new();
    loop {
        let f = match frames.read(Some(MAX_MESSAGE)) {
            Ok(Some(f)) => f,
            // The client closed (or reset) the connection, or the gate shut it down.
            Ok(None) | Err(tungstenite::Error::Io(_)) => return Ok(()),
            Err(e) => return Err(e).context("the client's frames"),
        };
        let h = f.header();
        if let (OpCode::Data(Data::Text), true, Some(mask)) = (h.opcode, h.is_final, h.mask) {
            // A whole text message: a subscribe names the channels of its subscription ids.
            let text: Vec<u8> = f
                .payload()
                .iter()
                .zip(mask.iter().cycle())
                .map(|(b, m)| b ^ m)
                .collect();
            out.note_subscribe(&text);
        }
        w.clear();
        h.format(f.payload().len() as u64, &mut w)?;
        w.extend_from_slice(f.payload());
        if sdk.write_all(&w).is_err() {
            // The SDK's side is closed: the connection is ending.
            return Ok(());
        }
    }
}

/// An HTTP answer that refuses a connection, then a lingering close: take what the client
/// sent (one read, at most 100 ms) before closing, so that its unread request does not turn
/// the close into a reset that discards the answer before the client reads it.
fn refuse(mut s: TcpStream, code: u16, why: &str) {
    let reason = match code {
        401 => "Unauthorized",
        403 => "Forbidden",
        503 => "Service Unavailable",
        _ => "Bad Request",
    };
    let _ = s.set_write_timeout(Some(Duration::from_millis(100)));
    // One write: a client that reads once gets the whole status line.
    let answer = format!(
        "HTTP/1.1 {code} {reason}\r\nConnection: close\r\nContent-Type: text/plain\r\nContent-Length: {}\r\n\r\n{why}",
        why.len()
    );
    let _ = s.write_all(answer.as_bytes());
    let _ = s.shutdown(std::net::Shutdown::Write);
    let _ = s.set_read_timeout(Some(Duration::from_millis(100)));
    let _ = s.read(&mut [0u8; 1024]);
}

/// Read an HTTP head (through the blank line) from `s` by `deadline`: the head's length and
/// the bytes read (the head and whatever followed it).
fn read_head(s: &mut TcpStream, deadline: Instant) -> Result<(usize, Vec<u8>)> {
    let mut buf = Vec::with_capacity(1024);
    let mut chunk = [0u8; 2048];
    loop {
        if let Some(i) = buf.windows(4).position(|w| w == b"\r\n\r\n") {
            return Ok((i + 4, buf));
        }
        if buf.len() > HEAD_MAX {
            bail!("HTTP head over {HEAD_MAX} bytes");
        }
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            bail!("no complete handshake within {HANDSHAKE_TIMEOUT:?}");
        }
        s.set_read_timeout(Some(left))?;
        let n = s.read(&mut chunk)?;
        if n == 0 {
            bail!("closed during the handshake");
        }
        buf.extend_from_slice(&chunk[..n]);
    }
}

impl Gate {
    fn accept(self: Arc<Self>, listener: TcpListener, term: fuzzyloop_rt::Termination) {
        let mut accept_errors = 0u64;
        for stream in listener.incoming() {
            if term.requested() {
                break;
            }
            let stream = match stream {
                Ok(s) => s,
                Err(e) => {
                    // EMFILE and the like persist while the condition lasts: back off instead
                    // of spinning on accept(2), and say so (once per 100).
                    if accept_errors.is_multiple_of(100) {
                        say!("fuzzyloop live: accept failed ({e}); retrying every {ACCEPT_BACKOFF:?}");
                    }
                    accept_errors += 1;
                    std::thread::sleep(ACCEPT_BACKOFF);
                    continue;
                }
            };
            if self.active.load(Ordering::Relaxed) >= self.max_clients {
                refuse(stream, 503, "");
                continue;
            }
            self.active.fetch_add(1, Ordering::Relaxed);
            let gate = Arc::clone(&self);
            let spawned = std::thread::Builder::new()
                .name("live-gate".into())
                .stack_size(GATE_STACK)
                .spawn(move || {
                    let peer = stream
                        .peer_addr()
                        .map(|a| a.to_string())
                        .unwrap_or_else(|_| "?".into());
                    if let Err(e) = gate.connection(stream) {
                        say!("fuzzyloop live: client {peer}: {e:#}");
                    }
                    gate.active.fetch_sub(1, Ordering::Relaxed);
                });
            if let Err(e) = spawned {
                self.active.fetch_sub(1, Ordering::Relaxed);
                say!("fuzzyloop live: cannot start a client thread: {e}");
            }
        }
    }

    /// One client: admission, the handshake through to the SDK, then bytes both ways.
    fn connection(&self, mut client: TcpStream) -> Result<()> {
        client.set_nodelay(true)?;
        // The handshake is bounded before it reads anything: a peer that connects and sends
        // nothing (or a byte a minute) is dropped after HANDSHAKE_TIMEOUT.
        let deadline = Instant::now() + HANDSHAKE_TIMEOUT;
        client.set_write_timeout(Some(HANDSHAKE_TIMEOUT))?;
        let (len, buf) = read_head(&mut client, deadline)?;
        let mut headers = [httparse::EMPTY_HEADER; 64];
        let mut req = httparse::Request::new(&mut headers);
        if !matches!(req.parse(&buf[..len]), Ok(httparse::Status::Complete(_))) {
            refuse(client, 400, "not an HTTP request");
            return Ok(());
        }
        let path = req.path.unwrap_or("/");
        let up = Upgrade {
            path,
            headers: req.headers,
        };
        if let Some((code, why)) = self.admission.refuse(&up) {
            refuse(client, code, &why);
            return Ok(());
        }
        // The subprotocol the client gets back: the SDK's own names pass through; protocol v1
        // under its original name is asked of the SDK under the new one; a client that offers
        // neither (or none at all) still gets the data, without a subprotocol.
        let offered: Vec<&str> = up.offered().collect();
        let passthrough = offered.iter().any(|p| p.starts_with("foxglove.sdk."));
        let answer = (!passthrough && offered.contains(&SUBPROTOCOL)).then_some(SUBPROTOCOL);
        let mut head = format!("GET {path} HTTP/1.1\r\n");
        for h in up.headers {
            // No extension reaches the SDK (browsers offer permessage-deflate; tungstenite 0.30
            // implements none): the gate reads the SDK's frames and could not read compressed
            // ones.
            let keep = !h.name.eq_ignore_ascii_case("Sec-WebSocket-Extensions")
                && (passthrough || !h.name.eq_ignore_ascii_case("Sec-WebSocket-Protocol"));
            if keep {
                head.push_str(h.name);
                head.push_str(": ");
                head.push_str(&String::from_utf8_lossy(h.value));
                head.push_str("\r\n");
            }
        }
        if !passthrough {
            head.push_str(&format!("Sec-WebSocket-Protocol: {SDK_SUBPROTOCOL}\r\n"));
        }
        head.push_str("\r\n");
        let mut sdk = TcpStream::connect_timeout(&self.sdk, HANDSHAKE_TIMEOUT)
            .context("cannot reach the Foxglove WebSocket server")?;
        sdk.set_nodelay(true)?;
        sdk.set_write_timeout(Some(HANDSHAKE_TIMEOUT))?;
        sdk.write_all(head.as_bytes())?;
        let (rlen, rbuf) = read_head(&mut sdk, deadline)?;
        if !rbuf.starts_with(b"HTTP/1.1 101") {
            // The SDK refused the upgrade: its answer as it is, then the end.
            client.write_all(&rbuf)?;
            let _ = std::io::copy(&mut sdk, &mut client);
            return Ok(());
        }
        let mut response = String::new();
        for line in String::from_utf8_lossy(&rbuf[..rlen]).split("\r\n") {
            let name = line.split_once(':').map(|(k, _)| k.trim());
            let is_proto = name.is_some_and(|k| k.eq_ignore_ascii_case("Sec-WebSocket-Protocol"));
            if name.is_some_and(|k| k.eq_ignore_ascii_case("Sec-WebSocket-Extensions")) {
                bail!("the Foxglove server accepted an extension it was not offered: {line}");
            }
            if !is_proto || passthrough {
                response.push_str(line);
                response.push_str("\r\n");
            } else if let Some(a) = answer {
                response.push_str(&format!("Sec-WebSocket-Protocol: {a}\r\n"));
            }
        }
        // `split` gave the head's two final empty lines one "\r\n" each; drop one pair.
        response.truncate(response.len() - 2);
        client.write_all(response.as_bytes())?;
        // Connected: no more timeouts (an idle viewer is fine). Three threads: this one reads
        // the SDK into the client's queue, one writes the queue to the client, one passes the
        // client's frames to the SDK; whichever side ends, the others are shut down.
        for s in [&client, &sdk] {
            s.set_read_timeout(None)?;
            s.set_write_timeout(None)?;
        }
        let peer = client
            .peer_addr()
            .map(|a| a.to_string())
            .unwrap_or_else(|_| "?".into());
        let out = Arc::new(Outbox::new(peer));
        if let Ok(mut c) = self.clients.lock() {
            c.push(Arc::clone(&out));
        }
        let (mut c2, s2) = (client.try_clone()?, sdk.try_clone()?);
        let (c3, mut s3) = (client.try_clone()?, sdk.try_clone()?);
        let o2 = Arc::clone(&out);
        let writer = std::thread::Builder::new()
            .name("live-gate-out".into())
            .stack_size(GATE_STACK)
            .spawn(move || {
                o2.write_to(&mut c2);
                // The client is gone (or everything was sent): the SDK's side ends too.
                let _ = s2.shutdown(std::net::Shutdown::Both);
                let _ = c2.shutdown(std::net::Shutdown::Both);
            })?;
        let o3 = Arc::clone(&out);
        // What the client sent after its upgrade request is the start of its first frame.
        let early = buf[len..].to_vec();
        let upstream = std::thread::Builder::new()
            .name("live-gate-up".into())
            .stack_size(GATE_STACK)
            .spawn(move || {
                if let Err(e) = to_sdk(
                    &mut FrameSocket::from_partially_read(c3, early),
                    &mut s3,
                    &o3,
                ) {
                    say!("fuzzyloop live: client {}: {e:#}", o3.peer);
                }
                let _ = s3.shutdown(std::net::Shutdown::Both);
            })?;
        let result = from_sdk(
            &mut FrameSocket::from_partially_read(sdk.try_clone()?, rbuf[rlen..].to_vec()),
            &out,
        );
        // The writer sends what is queued (the SDK's close frame, say) within DRAIN_GRACE; a
        // client that does not read is then cut off.
        out.close();
        {
            let q = out.lock();
            let _ = out
                .changed
                .wait_timeout_while(q, DRAIN_GRACE, |q| !q.writer_done);
        }
        let _ = client.shutdown(std::net::Shutdown::Both);
        let _ = sdk.shutdown(std::net::Shutdown::Both);
        let _ = writer.join();
        let _ = upstream.join();
        if let Ok(mut c) = self.clients.lock() {
            c.retain(|c| !Arc::ptr_eq(c, &out));
        }
        say!(
            "fuzzyloop live: client {} left: {}",
            out.peer,
            out.figures()
        );
        result
    }
}

/// The live view a `fuzzyloop run --live` started beside its loop.
pub struct Beside(std::process::Child);

/// Start `fuzzyloop live` for the run's config and instance on `port` (127.0.0.1), its output
/// discarded (it would cut through the progress bar); warns when it exits at once (a port in
/// use, say). The loop does not depend on it.
pub fn spawn_beside_run(
    config: &fuzzyloop_services::common::ConfigArgs,
    port: u16,
    quiet: bool,
) -> Result<Beside> {
    let exe = std::env::current_exe().context("cannot find the fuzzyloop executable")?;
    let mut cmd = std::process::Command::new(exe);
    cmd.args(["live", "--port", &port.to_string()]);
    if let Some(c) = &config.config {
        cmd.arg("--config").arg(c);
    }
    if let Some(i) = &config.instance {
        cmd.args(["--instance", i]);
    }
    let mut child = cmd
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .context("cannot start fuzzyloop live")?;
    std::thread::sleep(Duration::from_millis(300));
    if let Ok(Some(st)) = child.try_wait() {
        let mut err = String::new();
        if let Some(mut e) = child.stderr.take() {
            let _ = std::io::Read::read_to_string(&mut e, &mut err);
        }
        eprintln!("warning: the live view exited ({st}): {}", err.trim());
    } else {
        // Its periodic counters are not shown beside the run's report: read and discarded, not
        // closed (a closed pipe would make its last message fail and the view exit before it
        // had removed its iceoryx2 node).
        if let Some(mut e) = child.stderr.take() {
            std::thread::spawn(move || {
                let _ = std::io::copy(&mut e, &mut std::io::sink());
            });
        }
        if !quiet {
            eprintln!("live view: ws://127.0.0.1:{port} (Foxglove: Open connection -> Foxglove WebSocket)");
        }
    }
    Ok(Beside(child))
}

impl Beside {
    /// SIGTERM, then wait (it stops within a few ms).
    pub fn stop(mut self) {
        if let Ok(None) = self.0.try_wait() {
            // A child we spawned and have not reaped: its pid is still ours.
            let _ = rustix::process::kill_process(
                rustix::process::Pid::from_child(&self.0),
                rustix::process::Signal::TERM,
            );
            let deadline = Instant::now() + Duration::from_secs(2);
            while matches!(self.0.try_wait(), Ok(None)) && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(10));
            }
            let _ = self.0.kill();
        }
        let _ = self.0.wait();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn data(sub: u32, len: usize) -> Msg {
        Msg {
            wire: vec![0; len],
            sub: Some(sub),
        }
    }

    fn text(len: usize) -> Msg {
        Msg {
            wire: vec![1; len],
            sub: None,
        }
    }

    #[test]
    fn a_full_queue_drops_its_oldest_message_data_and_never_a_text_message() {
        let mut q = Queue::default();
        q.push(text(10)).map_err(|_| "overflow").unwrap();
        for i in 0..CLIENT_QUEUE - 1 {
            q.push(data(1 + (i % 2) as u32, 10))
                .map_err(|_| "overflow")
                .unwrap();
        }
        assert_eq!((q.msgs.len(), q.dropped), (CLIENT_QUEUE, 0));
        // Full: each new message costs the oldest messageData, the text at the front stays.
        q.push(text(10)).map_err(|_| "overflow").unwrap();
        q.push(data(2, 10)).map_err(|_| "overflow").unwrap();
        assert_eq!((q.msgs.len(), q.dropped), (CLIENT_QUEUE, 2));
        assert_eq!(q.dropped_by_sub, BTreeMap::from([(1, 1), (2, 1)]));
        assert!(q.msgs.front().is_some_and(|m| m.sub.is_none()));
        assert_eq!(q.msgs.iter().filter(|m| m.sub.is_none()).count(), 2);
        assert_eq!(q.high_water, CLIENT_QUEUE);
        assert_eq!(q.bytes, CLIENT_QUEUE * 10);
    }

    #[test]
    fn the_byte_bound_holds_and_a_queue_of_text_overflows() {
        let mut q = Queue::default();
        let big = CLIENT_QUEUE_BYTES / 4;
        for _ in 0..4 {
            q.push(data(7, big)).map_err(|_| "overflow").unwrap();
        }
        // A text message takes the room of the oldest messageData.
        q.push(text(100)).map_err(|_| "overflow").unwrap();
        assert_eq!((q.msgs.len(), q.dropped), (4, 1));
        assert!(q.bytes <= CLIENT_QUEUE_BYTES);
        // Nothing droppable left: a messageData that does not fit is dropped itself, a text
        // message is an overflow.
        let mut q = Queue::default();
        q.push(text(CLIENT_QUEUE_BYTES - 10))
            .map_err(|_| "overflow")
            .unwrap();
        q.push(data(3, 20)).map_err(|_| "overflow").unwrap();
        assert_eq!((q.msgs.len(), q.dropped), (1, 1));
        assert!(q.push(text(20)).is_err());
    }
}
