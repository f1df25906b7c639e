//! `fuzzyloop live`: the Foxglove WebSocket view of a running loop (docs/foxglove.md).
//!
//! A non-real-time process with plain iceoryx2 subscribers — the logger's QoS (safe overflow:
//! the plant and controller overwrite what this process has not read, they never wait for it)
//! — that logs the MCAP log's messages (`fuzzyloop_telemetry`: one encoding for both) and the
//! plant's live status to three channels of Foxglove's SDK (the `foxglove` crate), whose
//! WebSocket server speaks the protocol: `serverInfo`, `advertise`, subscriptions, binary
//! `messageData`, and the loop's parameters (the effective config, read-only).
//!
//! Every client has the SDK's bounded queue ([`CLIENT_QUEUE`] messages, the oldest dropped when
//! full): a slow client loses messages and never holds back the subscriber loop (logging is a
//! `try_send` per client) or the other clients.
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
//! the name it offered. After the handshake it copies bytes both ways.

use anyhow::{bail, Context, Result};
use fuzzyloop_config::ValidConfig;
use fuzzyloop_engine::{DofVisitor, LogRow};
use fuzzyloop_ipc::{Instance, Role};
use fuzzyloop_samples::StateSample;
use fuzzyloop_telemetry as tm;
use std::collections::VecDeque;
use std::io::{Read, Write};
use std::net::{Ipv4Addr, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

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
/// Messages queued per client before the oldest are dropped (≈ 0.3 s of all channels at
/// 1 kHz): the SDK's `message_backlog_size`.
const CLIENT_QUEUE: usize = 1024;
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
    // The SDK says what it does with clients (connected, refused, "outbox … full": the only
    // word of its drops) through tracing.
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
        forwarded: AtomicU64::new(0),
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
            report(&server, &gate, states, states_lost, commands, unjoined);
        }
        if !got {
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    report(&server, &gate, states, states_lost, commands, unjoined);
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

fn report(
    server: &foxglove::WebSocketServerHandle,
    gate: &Gate,
    states: u64,
    lost: u64,
    commands: u64,
    unjoined: u64,
) {
    // The SDK drops a slow client's oldest messages without counting them: what is known
    // per client is the bytes the gate forwarded to all clients.
    say!(
        "fuzzyloop live: states {states} (not read in time {lost}), commands {commands} (without their state {unjoined}); clients: {} connected, {} kB sent",
        server.client_count(),
        gate.forwarded.load(Ordering::Relaxed) / 1000
    );
}

/// The gate in front of the SDK's server (see the module's doc).
struct Gate {
    admission: Admission,
    /// The SDK's server.
    sdk: SocketAddr,
    /// Connections with a thread (in handshake or connected): at most max_clients.
    active: AtomicUsize,
    max_clients: usize,
    /// Bytes sent to clients (all of them, since the start).
    forwarded: AtomicU64,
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
            let keep = passthrough || !h.name.eq_ignore_ascii_case("Sec-WebSocket-Protocol");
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
        sdk.write_all(&buf[len..])?;
        let (rlen, rbuf) = read_head(&mut sdk, deadline)?;
        let mut response = String::new();
        for line in String::from_utf8_lossy(&rbuf[..rlen]).split("\r\n") {
            let is_proto = line
                .split_once(':')
                .is_some_and(|(k, _)| k.trim().eq_ignore_ascii_case("Sec-WebSocket-Protocol"));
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
        client.write_all(&rbuf[rlen..])?;
        // Connected: no more timeouts (an idle viewer is fine); each direction has a thread.
        for s in [&client, &sdk] {
            s.set_read_timeout(None)?;
            s.set_write_timeout(None)?;
        }
        let (mut c2, mut s2) = (client.try_clone()?, sdk.try_clone()?);
        let upstream = std::thread::Builder::new()
            .name("live-gate-up".into())
            .stack_size(GATE_STACK)
            .spawn(move || {
                let _ = std::io::copy(&mut c2, &mut s2);
                let _ = s2.shutdown(std::net::Shutdown::Both);
            })?;
        let mut counted = Counted(&mut client, &self.forwarded);
        let _ = std::io::copy(&mut sdk, &mut counted);
        let _ = client.shutdown(std::net::Shutdown::Both);
        let _ = upstream.join();
        Ok(())
    }
}

/// A writer that counts the bytes written into `.1`.
struct Counted<'a>(&'a mut TcpStream, &'a AtomicU64);

impl Write for Counted<'_> {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        let n = self.0.write(b)?;
        self.1.fetch_add(n as u64, Ordering::Relaxed);
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.0.flush()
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
