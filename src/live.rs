//! `fuzzyloop live`: the Foxglove WebSocket view of a running loop (docs/foxglove.md).
//!
//! A non-real-time process with plain iceoryx2 subscribers — the logger's QoS (safe overflow:
//! the plant and controller overwrite what this process has not read, they never wait for it)
//! — that serves the subset of the Foxglove WebSocket protocol v1 (subprotocol
//! `foxglove.websocket.v1`) a viewer needs: `serverInfo`, `advertise`, `subscribe`,
//! `unsubscribe` and binary `messageData`. The messages are the MCAP log's
//! (`fuzzyloop_telemetry`: one encoding for both) plus the plant's live status.
//!
//! Every client has its own thread and a bounded queue: a slow client loses messages (counted,
//! reported) and never holds back the subscriber loop or the other clients.

use anyhow::{bail, Context, Result};
use fuzzyloop_config::ValidConfig;
use fuzzyloop_engine::{DofVisitor, LogRow};
use fuzzyloop_ipc::{Instance, Role};
use fuzzyloop_samples::StateSample;
use fuzzyloop_telemetry as tm;
use std::collections::VecDeque;
use std::net::{TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tungstenite::handshake::server::{Request, Response};
use tungstenite::protocol::WebSocketConfig;
use tungstenite::{Message, WebSocket};

/// A line on stderr; a closed stderr (`run --live` stops reading it) is not an error of the view.
macro_rules! say {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), $($t)*);
    }};
}

/// The Foxglove WebSocket subprotocol served.
pub const SUBPROTOCOL: &str = "foxglove.websocket.v1";
/// Messages queued per client before new ones are dropped (≈ 0.3 s of all channels at 1 kHz).
const CLIENT_QUEUE: usize = 1024;
/// Bytes tungstenite may hold for a client whose socket does not drain.
const CLIENT_WRITE_BUFFER: usize = 4 << 20;
/// States kept to join the commands that answer them (the loop is one period deep).
const STATE_RING: usize = 64;
/// A connection that has not completed its WebSocket handshake within this is closed (338
/// half-open TCP connections were held open forever, issue 24 item 8).
pub const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(5);
/// Connections served at once (in handshake or connected) by default; more are answered
/// with HTTP 503 and closed.
pub const DEFAULT_MAX_CLIENTS: usize = 16;
/// Stack of a client's thread (it holds a WebSocket and a few buffers, not 8 MiB).
const CLIENT_STACK: usize = 256 << 10;
/// After a failed accept (EMFILE, ENFILE, ENOBUFS …) the accept loop waits this long.
const ACCEPT_BACKOFF: Duration = Duration::from_millis(200);

/// Channel ids advertised (fixed: one set of channels per process).
const STATE: u32 = 1;
const COMMAND: u32 = 2;
const STATUS: u32 = 3;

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

/// Who may connect: checked in the handshake, before any telemetry is sent.
struct Admission {
    token: Option<String>,
    allow_origins: Vec<String>,
}

impl Admission {
    /// None if `req` may connect, else the HTTP status and why.
    fn refuse(&self, req: &Request) -> Option<(u16, String)> {
        // A web page in the user's browser can open ws://127.0.0.1; the browser then sends
        // its Origin, which we check (issue 24, item 8). Tools that are not browsers send none.
        if let Some(origin) = req.headers().get("Origin") {
            let o = origin.to_str().unwrap_or("").trim().to_ascii_lowercase();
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
            let from_query = req.uri().query().and_then(|q| {
                q.split('&')
                    .find_map(|kv| kv.strip_prefix("token="))
                    .map(str::to_string)
            });
            let from_header = req
                .headers()
                .get("Authorization")
                .and_then(|v| v.to_str().ok())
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

/// One message for the clients: channel, log time [ns], JSON payload.
struct Frame {
    channel: u32,
    time_ns: u64,
    payload: Vec<u8>,
}

/// What the subscriber loop sees of a client.
struct Client {
    tx: SyncSender<Arc<Frame>>,
    /// Subscribed channels (index = channel id).
    wants: Arc<[AtomicBool; 4]>,
    dropped: Arc<AtomicU64>,
    gone: Arc<AtomicBool>,
    peer: String,
}

type Clients = Arc<Mutex<Vec<Client>>>;

/// Messages dropped for clients that have since disconnected (the report keeps them).
static DROPPED_BY_GONE: AtomicU64 = AtomicU64::new(0);

/// Run the live view until SIGINT/SIGTERM (or `duration`).
pub fn live(opts: LiveOptions) -> Result<()> {
    fuzzyloop_engine::with_dof(opts.config.dof(), Live(opts))?
}

struct Live(LiveOptions);

impl DofVisitor for Live {
    type Output = Result<()>;
    fn visit<const N: usize>(self) -> Result<()> {
        serve::<N>(self.0)
    }
}

fn advertise(instance: &str, n: usize) -> String {
    let ch = |id: u32, what: &str, schema: tm::MessageSchema| {
        serde_json::json!({
            "id": id,
            "topic": tm::topic(instance, what),
            "encoding": tm::MESSAGE_ENCODING,
            "schemaName": schema.name,
            "schema": schema.data,
            "schemaEncoding": tm::SCHEMA_ENCODING,
        })
    };
    serde_json::json!({
        "op": "advertise",
        "channels": [
            ch(STATE, "state", tm::state_schema(n)),
            ch(COMMAND, "command", tm::command_schema(n)),
            ch(STATUS, "status", tm::status_schema()),
        ],
    })
    .to_string()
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
    say!(
        "fuzzyloop live: instance {:?} on ws://{addr} (Foxglove: Open connection -> Foxglove WebSocket)",
        instance.name()
    );

    let clients: Clients = Arc::new(Mutex::new(Vec::new()));
    let hello = Arc::new((
        serde_json::json!({
            "op": "serverInfo",
            "name": format!("fuzzyloop live {} ({})", instance.name(), fuzzyloop_ipc::build_id()),
            "capabilities": [],
            "metadata": {"instance": instance.name(), "dof": N.to_string()},
            "sessionId": format!("{}-{}", std::process::id(), fuzzyloop_rt::now_ns()),
        })
        .to_string(),
        advertise(instance.name(), N),
    ));
    {
        let clients = Arc::clone(&clients);
        let admission = Arc::new(Admission {
            token: opts.token.clone(),
            allow_origins: opts.allow_origins.clone(),
        });
        let max = opts.max_clients;
        std::thread::Builder::new()
            .name("live-accept".into())
            .spawn(move || accept(listener, clients, hello, term, admission, max))?;
    }

    let period = cfg.timing.period;
    let mut ring: VecDeque<StateSample<N>> = VecDeque::with_capacity(STATE_RING);
    let mut next_seq: Option<u64> = None;
    let (mut states, mut states_lost, mut commands, mut unjoined) = (0u64, 0u64, 0u64, 0u64);
    let start = Instant::now();
    let mut last_report = Instant::now();
    let mut buf = Vec::with_capacity(1024);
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
            broadcast(&clients, STATE, tm::state_log_time(&row), &buf);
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
                broadcast(&clients, COMMAND, tm::command_log_time(&row), &buf);
            }
        }
        while let Ok(Some(st)) = status.receive() {
            buf.clear();
            tm::write_status(&mut buf, &st);
            broadcast(&clients, STATUS, fuzzyloop_rt::now_ns(), &buf);
        }
        if last_report.elapsed() > Duration::from_secs(5) {
            last_report = Instant::now();
            report(&clients, states, states_lost, commands, unjoined);
        }
        if !got {
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    report(&clients, states, states_lost, commands, unjoined);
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

fn report(clients: &Clients, states: u64, lost: u64, commands: u64, unjoined: u64) {
    let list = clients.lock().map(|c| {
        c.iter()
            .map(|c| format!("{} dropped {}", c.peer, c.dropped.load(Ordering::Relaxed)))
            .collect::<Vec<_>>()
    });
    say!(
        "fuzzyloop live: states {states} (not read in time {lost}), commands {commands} (without their state {unjoined}); dropped for clients gone {}; clients: {}",
        DROPPED_BY_GONE.load(Ordering::Relaxed),
        match list {
            Ok(l) if l.is_empty() => "none".to_string(),
            Ok(l) => l.join(", "),
            Err(_) => "?".into(),
        }
    );
}

/// Hand a message to every client subscribed to `channel`; a full queue drops it (counted).
fn broadcast(clients: &Clients, channel: u32, time_ns: u64, payload: &[u8]) {
    let Ok(mut list) = clients.lock() else {
        return;
    };
    list.retain(|c| {
        let gone = c.gone.load(Ordering::Relaxed);
        if gone {
            DROPPED_BY_GONE.fetch_add(c.dropped.load(Ordering::Relaxed), Ordering::Relaxed);
        }
        !gone
    });
    let mut frame: Option<Arc<Frame>> = None;
    for c in list.iter() {
        if !c.wants[channel as usize].load(Ordering::Relaxed) {
            continue;
        }
        let f = frame
            .get_or_insert_with(|| {
                Arc::new(Frame {
                    channel,
                    time_ns,
                    payload: payload.to_vec(),
                })
            })
            .clone();
        match c.tx.try_send(f) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) => {
                c.dropped.fetch_add(1, Ordering::Relaxed);
            }
            Err(TrySendError::Disconnected(_)) => c.gone.store(true, Ordering::Relaxed),
        }
    }
}

fn accept(
    listener: TcpListener,
    clients: Clients,
    hello: Arc<(String, String)>,
    term: fuzzyloop_rt::Termination,
    admission: Arc<Admission>,
    max_clients: usize,
) {
    // Connections with a thread (in handshake or connected): at most max_clients.
    let active = Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let mut accept_errors = 0u64;
    for stream in listener.incoming() {
        if term.requested() {
            break;
        }
        let mut stream = match stream {
            Ok(s) => s,
            Err(e) => {
                // EMFILE and the like persist while the condition lasts: back off instead of
                // spinning on accept(2), and say so (once per 100).
                if accept_errors.is_multiple_of(100) {
                    say!("fuzzyloop live: accept failed ({e}); retrying every {ACCEPT_BACKOFF:?}");
                }
                accept_errors += 1;
                std::thread::sleep(ACCEPT_BACKOFF);
                continue;
            }
        };
        if active.load(Ordering::Relaxed) >= max_clients {
            use std::io::Write as _;
            let _ = stream.set_write_timeout(Some(Duration::from_millis(100)));
            let _ = stream.write_all(
                b"HTTP/1.1 503 Service Unavailable\r\nConnection: close\r\nContent-Length: 0\r\n\r\n",
            );
            // Lingering close: take what the client sent (one read, at most 100 ms) before
            // closing, so that its unread request does not turn the close into a reset that
            // discards the 503 before the client reads it.
            let _ = stream.shutdown(std::net::Shutdown::Write);
            let _ = stream.set_read_timeout(Some(Duration::from_millis(100)));
            let _ = std::io::Read::read(&mut stream, &mut [0u8; 1024]);
            continue;
        }
        let peer = stream
            .peer_addr()
            .map(|a| a.to_string())
            .unwrap_or_else(|_| "?".into());
        let (tx, rx) = mpsc::sync_channel(CLIENT_QUEUE);
        let wants: Arc<[AtomicBool; 4]> = Arc::new(Default::default());
        let dropped = Arc::new(AtomicU64::new(0));
        let gone = Arc::new(AtomicBool::new(false));
        if let Ok(mut l) = clients.lock() {
            l.push(Client {
                tx,
                wants: Arc::clone(&wants),
                dropped: Arc::clone(&dropped),
                gone: Arc::clone(&gone),
                peer: peer.clone(),
            });
        }
        let hello = Arc::clone(&hello);
        let admission = Arc::clone(&admission);
        let slot = Arc::clone(&active);
        slot.fetch_add(1, Ordering::Relaxed);
        let spawned = std::thread::Builder::new()
            .name("live-client".into())
            .stack_size(CLIENT_STACK)
            .spawn(move || {
                if let Err(e) = client(stream, &hello, &admission, rx, &wants, &dropped) {
                    say!("fuzzyloop live: client {peer}: {e:#}");
                }
                gone.store(true, Ordering::Relaxed);
                slot.fetch_sub(1, Ordering::Relaxed);
            });
        if let Err(e) = spawned {
            active.fetch_sub(1, Ordering::Relaxed);
            say!("fuzzyloop live: cannot start a client thread: {e}");
        }
    }
}

/// One client: handshake, serverInfo + advertise, then its subscriptions and messages.
fn client(
    stream: TcpStream,
    hello: &(String, String),
    admission: &Admission,
    rx: Receiver<Arc<Frame>>,
    wants: &[AtomicBool; 4],
    dropped: &AtomicU64,
) -> Result<()> {
    stream.set_nodelay(true)?;
    // The handshake is bounded before it reads anything: a peer that connects and sends
    // nothing (or a byte a minute) is dropped after HANDSHAKE_TIMEOUT.
    stream.set_read_timeout(Some(HANDSHAKE_TIMEOUT))?;
    stream.set_write_timeout(Some(HANDSHAKE_TIMEOUT))?;
    let select = |req: &Request, mut resp: Response| {
        if let Some((code, why)) = admission.refuse(req) {
            let mut r = tungstenite::handshake::server::ErrorResponse::new(Some(why));
            *r.status_mut() = tungstenite::http::StatusCode::from_u16(code)
                .unwrap_or(tungstenite::http::StatusCode::FORBIDDEN);
            return Err(r);
        }
        let offered = req
            .headers()
            .get_all("Sec-WebSocket-Protocol")
            .iter()
            .filter_map(|v| v.to_str().ok())
            .flat_map(|v| v.split(',').map(str::trim))
            .any(|p| p == SUBPROTOCOL);
        // The server must select the subprotocol (Foxglove closes otherwise); a client that
        // offers none still gets the data.
        if offered {
            resp.headers_mut().insert(
                "Sec-WebSocket-Protocol",
                tungstenite::http::HeaderValue::from_static(SUBPROTOCOL),
            );
        }
        Ok(resp)
    };
    let config = WebSocketConfig::default().max_write_buffer_size(CLIENT_WRITE_BUFFER);
    let mut ws = tungstenite::accept_hdr_with_config(stream, select, Some(config))
        .map_err(|e| anyhow::anyhow!("handshake failed: {e}"))?;
    ws.get_ref()
        .set_read_timeout(Some(Duration::from_millis(5)))?;
    ws.get_ref()
        .set_write_timeout(Some(Duration::from_secs(1)))?;
    ws.send(Message::text(hello.0.clone()))?;
    ws.send(Message::text(hello.1.clone()))?;
    // subscription id per channel id
    let mut subs: [Option<u32>; 4] = [None; 4];
    loop {
        match ws.read() {
            Ok(Message::Text(t)) => on_text(&mut ws, t.as_str(), &mut subs, wants)?,
            Ok(Message::Close(_)) => return Ok(()),
            Ok(_) => {}
            Err(e) => match ws_outcome(e)? {
                WsOutcome::Retry => {}
                WsOutcome::Closed => return Ok(()),
            },
        }
        let mut wrote = false;
        while let Ok(f) = rx.try_recv() {
            let Some(sub) = subs[f.channel as usize] else {
                continue;
            };
            let mut b = Vec::with_capacity(13 + f.payload.len());
            b.push(0x01); // messageData
            b.extend_from_slice(&sub.to_le_bytes());
            b.extend_from_slice(&f.time_ns.to_le_bytes());
            b.extend_from_slice(&f.payload);
            match ws.write(Message::binary(b)) {
                Ok(()) => wrote = true,
                // The socket does not drain: this message is lost for this client (counted).
                Err(tungstenite::Error::WriteBufferFull(_)) => {
                    dropped.fetch_add(1, Ordering::Relaxed);
                }
                Err(e) => match ws_outcome(e)? {
                    // Queued in tungstenite's buffer: flushed below.
                    WsOutcome::Retry => wrote = true,
                    WsOutcome::Closed => return Ok(()),
                },
            }
        }
        if wrote {
            if let Err(e) = ws.flush() {
                if ws_outcome(e)? == WsOutcome::Closed {
                    return Ok(());
                }
            }
        }
    }
}

/// A client's JSON message: subscribe / unsubscribe (anything else is answered with a status).
fn on_text(
    ws: &mut WebSocket<TcpStream>,
    text: &str,
    subs: &mut [Option<u32>; 4],
    wants: &[AtomicBool; 4],
) -> Result<()> {
    let v: serde_json::Value = match serde_json::from_str(text) {
        Ok(v) => v,
        Err(e) => return status(ws, 2, &format!("not JSON: {e}")),
    };
    match v["op"].as_str() {
        Some("subscribe") => {
            for s in v["subscriptions"].as_array().into_iter().flatten() {
                let (Some(id), Some(ch)) = (s["id"].as_u64(), s["channelId"].as_u64()) else {
                    continue;
                };
                match usize::try_from(ch).ok().filter(|&c| (1..4).contains(&c)) {
                    Some(c) => {
                        subs[c] = Some(id as u32);
                        wants[c].store(true, Ordering::Relaxed);
                    }
                    None => status(ws, 1, &format!("no channel {ch}"))?,
                }
            }
        }
        Some("unsubscribe") => {
            for id in v["subscriptionIds"].as_array().into_iter().flatten() {
                for c in 1..4 {
                    if subs[c].is_some() && subs[c].map(u64::from) == id.as_u64() {
                        subs[c] = None;
                        wants[c].store(false, Ordering::Relaxed);
                    }
                }
            }
        }
        other => status(ws, 1, &format!("unsupported op {other:?}"))?,
    }
    Ok(())
}

fn status(ws: &mut WebSocket<TcpStream>, level: u8, message: &str) -> Result<()> {
    ws.send(Message::text(
        serde_json::json!({"op": "status", "level": level, "message": message}).to_string(),
    ))?;
    Ok(())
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
            // SAFETY: kill(2) on a child we spawned and have not reaped.
            unsafe { libc::kill(self.0.id() as i32, libc::SIGTERM) };
            let deadline = Instant::now() + Duration::from_secs(2);
            while matches!(self.0.try_wait(), Ok(None)) && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(10));
            }
            let _ = self.0.kill();
        }
        let _ = self.0.wait();
    }
}

/// What a WebSocket error means for a client's thread.
#[derive(Debug, PartialEq, Eq)]
enum WsOutcome {
    /// The non-blocking socket is not ready (read timeout, full send buffer): go on.
    Retry,
    /// The client went away.
    Closed,
}

/// Classify an error of `read`, `write` or `flush` once for all three; anything else ends the
/// client's thread with the error.
fn ws_outcome(e: tungstenite::Error) -> Result<WsOutcome> {
    match e {
        tungstenite::Error::Io(e)
            if matches!(
                e.kind(),
                std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
            ) =>
        {
            Ok(WsOutcome::Retry)
        }
        tungstenite::Error::ConnectionClosed | tungstenite::Error::AlreadyClosed => {
            Ok(WsOutcome::Closed)
        }
        e => bail!("{e}"),
    }
}
