//! A Foxglove client that stops reading costs only itself (issue 26 item 1): `fuzzyloop live`
//! keeps a bounded queue per client in its gate, drops that client's oldest `messageData` when
//! its queue is full and counts the drops for it, while a client that reads gets every period
//! at the loop's rate and the loop does not notice either. Real processes (the loop's three
//! roles, `fuzzyloop live`) and real sockets; the clients are tungstenite WebSockets speaking
//! the Foxglove protocol v1.

mod common;

use common::*;
use serde_json::Value;
use std::collections::HashMap;
use std::net::{SocketAddr, TcpStream};
use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tungstenite::client::IntoClientRequest;
use tungstenite::{Message, WebSocket};

const T: Duration = Duration::from_secs(90);

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

/// A client of the live view on `port`, subprotocol foxglove.websocket.v1, subscribed to every
/// channel (subscription id 100 + channel id) once the advertise came. `rcvbuf` is set before
/// connect, so that the TCP window is small from the start. Returns the WebSocket and each
/// subscription's topic tail (state, command, status).
fn connect(port: u16, rcvbuf: Option<usize>) -> (WebSocket<TcpStream>, HashMap<u32, String>) {
    let deadline = Instant::now() + T;
    let addr: SocketAddr = ([127, 0, 0, 1], port).into();
    // The view may still be starting: retry until it serves.
    let (ws, _) = loop {
        let s = socket2::Socket::new(socket2::Domain::IPV4, socket2::Type::STREAM, None)
            .expect("a socket");
        if let Some(n) = rcvbuf {
            s.set_recv_buffer_size(n).expect("SO_RCVBUF");
        }
        let attempt = s
            .connect(&addr.into())
            .map_err(|e| e.to_string())
            .and_then(|()| {
                let stream = TcpStream::from(s);
                stream
                    .set_read_timeout(Some(Duration::from_secs(20)))
                    .map_err(|e| e.to_string())?;
                let mut req = format!("ws://127.0.0.1:{port}/")
                    .into_client_request()
                    .map_err(|e| e.to_string())?;
                req.headers_mut().insert(
                    "Sec-WebSocket-Protocol",
                    "foxglove.websocket.v1".parse().expect("header value"),
                );
                tungstenite::client(req, stream).map_err(|e| e.to_string())
            });
        match attempt {
            Ok(ok) => break ok,
            Err(e) => {
                assert!(Instant::now() < deadline, "live view not serving: {e}");
                std::thread::sleep(Duration::from_millis(50));
            }
        }
    };
    let mut ws = ws;
    let mut topics = HashMap::new();
    while topics.is_empty() {
        if let Message::Text(t) = ws.read().expect("serverInfo and advertise") {
            let v: Value = serde_json::from_str(&t).expect("JSON");
            if v["op"] == "advertise" {
                for c in v["channels"].as_array().expect("channels") {
                    let id = c["id"].as_u64().expect("channel id") as u32;
                    let topic = c["topic"].as_str().expect("topic");
                    topics.insert(100 + id, topic.rsplit('/').next().unwrap_or("").to_string());
                }
            }
        }
    }
    let subs: Vec<Value> = topics
        .keys()
        .map(|sub| serde_json::json!({"id": sub, "channelId": sub - 100}))
        .collect();
    let subscribe = serde_json::json!({"op": "subscribe", "subscriptions": subs});
    ws.send(Message::Text(subscribe.to_string().into()))
        .expect("subscribe");
    (ws, topics)
}

/// What the reading client saw: the k of every state message, and all messages.
struct Seen {
    ks: Vec<u64>,
    messages: u64,
}

/// Read everything until `stop`.
fn read_all(
    mut ws: WebSocket<TcpStream>,
    topics: HashMap<u32, String>,
    stop: Arc<AtomicBool>,
) -> Seen {
    ws.get_mut()
        .set_read_timeout(Some(Duration::from_millis(200)))
        .expect("read timeout");
    let mut seen = Seen {
        ks: Vec::new(),
        messages: 0,
    };
    while !stop.load(Ordering::Relaxed) {
        let m = match ws.read() {
            Ok(m) => m,
            Err(tungstenite::Error::Io(e))
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                continue
            }
            Err(e) => panic!("the reading client's connection failed: {e}"),
        };
        seen.messages += 1;
        let Message::Binary(b) = m else { continue };
        assert!(b.len() > 13 && b[0] == 1, "not a messageData: {b:?}");
        let sub = u32::from_le_bytes([b[1], b[2], b[3], b[4]]);
        if topics.get(&sub).map(String::as_str) == Some("state") {
            let v: Value = serde_json::from_slice(&b[13..]).expect("JSON payload");
            seen.ks.push(v["k"].as_u64().expect("k"));
        }
    }
    seen
}

/// The figures of `client` on the view's "client ADDR left: sent N, dropped D …, queue
/// high-water H of Q" line: (sent, dropped, high-water, queue bound).
fn left_figures(stderr: &str, client: &str) -> (u64, u64, u64, u64) {
    let prefix = format!("fuzzyloop live: client {client} left: ");
    let line = stderr
        .lines()
        .find_map(|l| l.strip_prefix(&prefix))
        .unwrap_or_else(|| panic!("no line {prefix:?} in:\n{stderr}"));
    let after = |word: &str| -> u64 {
        line.split(word)
            .nth(1)
            .and_then(|r| r.trim_start().split([',', ' ']).next())
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("no {word:?} figure in {line:?}"))
    };
    (
        after("sent"),
        after("dropped"),
        after("high-water"),
        after(" of "),
    )
}

#[test]
fn a_stalled_live_client_loses_only_its_own_messages_and_they_are_counted() {
    let dir = Scratch::new("livedrops");
    let inst = instance("livedrops");
    let port = free_port();
    let out = dir.path().join("out");
    let live = Guarded::spawn(
        Command::new(bin("fuzzyloop"))
            .args(["live", "--instance", &inst, "--duration", "60s"])
            .args(["--port", &port.to_string()]),
    );
    // Both clients connect before the run starts, so that the reader sees it from k = 0 on.
    let (fast, topics) = connect(port, None);
    let (stalled, _) = connect(port, Some(4096));
    let fast_addr = fast.get_ref().local_addr().expect("address").to_string();
    let stalled_addr = stalled.get_ref().local_addr().expect("address").to_string();
    let stop = Arc::new(AtomicBool::new(false));
    let reader = {
        let stop = Arc::clone(&stop);
        std::thread::spawn(move || read_all(fast, topics, stop))
    };
    // The stalled client never reads again; it holds its connection until the run is over.
    let ran = run(&mut loop_run(&bin("fuzzyloop"), &inst, "10s", &out), T);
    assert!(ran.status.success(), "{}", stderr(&ran));
    // What is still on its way to the reader.
    std::thread::sleep(Duration::from_millis(500));
    stop.store(true, Ordering::Relaxed);
    let seen = reader.join().expect("reader");
    drop(stalled);
    // Both connections' threads end within the gate's drain grace (1 s) and say their totals.
    std::thread::sleep(Duration::from_millis(2000));
    live.signal(libc::SIGTERM);
    let o = live.wait(T);
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");

    let (fast_sent, fast_dropped, fast_hw, _) = left_figures(&err, &fast_addr);
    let (stalled_sent, stalled_dropped, stalled_hw, bound) = left_figures(&err, &stalled_addr);
    println!(
        "reader {fast_addr}: received {} messages, {} states (k {}..={}); view: sent {fast_sent}, dropped {fast_dropped}, high-water {fast_hw}",
        seen.messages,
        seen.ks.len(),
        seen.ks.first().unwrap_or(&0),
        seen.ks.last().unwrap_or(&0)
    );
    println!(
        "stalled {stalled_addr}: view: sent {stalled_sent}, dropped {stalled_dropped}, high-water {stalled_hw}"
    );
    // The stalled client's queue filled to its bound (the message count: these messages are
    // far below the byte bound) and lost messages, counted for it.
    assert!(
        stalled_dropped > 0,
        "no drops counted for the stalled client:\n{err}"
    );
    assert_eq!(stalled_hw, bound, "{err}");
    // The reader lost nothing in the gate, got what was sent to it, ...
    assert_eq!(fast_dropped, 0, "{err}");
    assert!(
        fast_sent >= seen.messages,
        "sent {fast_sent} < received {}",
        seen.messages
    );
    // ... and every period: its only gaps are states the view itself did not read in time
    // from iceoryx2 (counted on its last "states" line), none from the stalled client.
    let not_read: u64 = err
        .lines()
        .rev()
        .find_map(|l| l.split("not read in time ").nth(1))
        .and_then(|r| r.split(')').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no \"not read in time\" figure in:\n{err}"));
    let ks = &seen.ks;
    assert!(ks.windows(2).all(|w| w[0] < w[1]), "k not increasing");
    let gaps: u64 = ks.windows(2).map(|w| w[1] - w[0] - 1).sum();
    let report = read_report(&run_dir_in(&out).join("report.json"));
    // The run's 10 s at its period: the reader saw nearly all of them (it subscribed before
    // the run started; the last few may be after its stop).
    let want = report.ticks * 9 / 10;
    assert!(
        ks.len() as u64 >= want,
        "the reader got {} states of {} periods",
        ks.len(),
        report.ticks
    );
    assert!(
        gaps <= not_read,
        "the reader missed {gaps} periods, the view did not read {not_read}"
    );
    // The loop did not notice the view or its clients.
    let misses = report.deadlines.misses;
    assert!(
        misses * 100 <= report.ticks,
        "{misses} misses in {} periods",
        report.ticks
    );
    // The periodic report named both clients while they were connected.
    for a in [&fast_addr, &stalled_addr] {
        assert!(
            err.contains(&format!("fuzzyloop live: client {a}: sent ")),
            "no periodic line for {a}:\n{err}"
        );
    }
    println!(
        "gaps {gaps} (not read in time {not_read}), misses {misses} of {} periods",
        report.ticks
    );
    for l in err.lines().filter(|l| l.starts_with("fuzzyloop live:")) {
        println!("{l}");
    }
}
