//! `fuzzyloop bench ipc`: latency of a fixed-size sample between two processes over iceoryx2,
//! busy-wait and event (sleeping) modes, against a same-process two-thread busy-wait floor.
//! The echo peer is this executable again (`bench ipc-peer`).

use anyhow::{bail, Context, Result};
use fuzzyloop_ipc::Svc;
use fuzzyloop_rt::{apply_rt, now_ns, LatencyHistogram, RtRequest};
use iceoryx2::prelude::*;
use serde_json::json;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The outbound sample: as large as the loop's state sample (`StateSample<1>`, plant →
/// controller), so the one-way figure is that of the loop's own hand-over.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
pub struct Ping {
    seq: u64,
    t_send_ns: u64,
    t_peer_receive_ns: u64,
    payload: [u64; 11],
}

/// The echo: as large as the loop's command sample (`CommandSample<1>`, controller → plant),
/// so the round trip is the loop's state-out, command-back exchange.
#[repr(C)]
#[derive(Debug, Clone, Copy, ZeroCopySend)]
pub struct Pong {
    seq: u64,
    t_send_ns: u64,
    t_peer_receive_ns: u64,
    payload: [u64; 16],
}

// The sizes follow the real samples (112 and 152 bytes for n = 1 today).
const _: () = assert!(
    std::mem::size_of::<Ping>() == std::mem::size_of::<fuzzyloop_samples::StateSample<1>>()
);
const _: () = assert!(
    std::mem::size_of::<Pong>() == std::mem::size_of::<fuzzyloop_samples::CommandSample<1>>()
);

/// What the bench's ports carry.
trait Sample: std::fmt::Debug + Copy + ZeroCopySend + 'static {}
impl Sample for Ping {}
impl Sample for Pong {}

/// Wait mode of the receiving side.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Mode {
    /// Spin on the subscriber.
    Busy,
    /// Sleep on an iceoryx2 event listener.
    Event,
    /// Spin on the subscriber, one round trip per period, as the loop's spin strategy does
    /// it: the main side sleeps to each tick and then sends, the peer sleeps to `lead` before
    /// the tick and then polls. Both sides wake from sleep for every exchange (cold caches,
    /// a just-woken CPU), where `Busy` exchanges back to back.
    Paced,
    /// Sleep on iceoryx2 events, one round trip per period, as the loop's event strategy does
    /// it: the main side sleeps to each tick and then sends and notifies, the peer sleeps on
    /// its event the whole period. On a VM the hand-over's cost depends on how long the woken
    /// CPU has been idle (a host may poll a halted vCPU for a while before it deschedules
    /// it), so `Event`'s 200 µs between round trips is not the loop's 1 ms.
    PacedEvent,
}

impl Mode {
    /// One round trip per period, the main side sleeping to each tick.
    fn paced(self) -> bool {
        matches!(self, Mode::Paced | Mode::PacedEvent)
    }

    /// The receiver sleeps on the event (and the sender notifies it).
    fn event(self) -> bool {
        matches!(self, Mode::Event | Mode::PacedEvent)
    }
}

/// When `Mode::Paced` exchanges: one ping per `period_ns`, the peer polling from `lead_ns`
/// before it (the loop's `timing.period` and `rt.spin_lead`). The ping carries them, so the
/// peer needs no options of its own.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Pacing {
    pub period_ns: u64,
    pub lead_ns: u64,
}

impl Pacing {
    /// The loop's defaults: 1 ms, 20 µs.
    pub const LOOP_DEFAULT: Pacing = Pacing {
        period_ns: 1_000_000,
        lead_ns: 20_000,
    };
}

/// Where a paced ping says its schedule is: payload[0] its tick, [1] the period, [2] the lead.
const PACED_TICK: usize = 0;
const PACED_PERIOD: usize = 1;
const PACED_LEAD: usize = 2;

struct Ports<O: Sample, I: Sample> {
    publisher: iceoryx2::port::publisher::Publisher<Svc, O, ()>,
    /// The paced modes loan the next sample ahead, as the loop's plant and controller do.
    next: fuzzyloop_ipc::Preloan<O>,
    subscriber: iceoryx2::port::subscriber::Subscriber<Svc, I, ()>,
    notifier: iceoryx2::port::notifier::Notifier<Svc>,
    listener: iceoryx2::port::listener::Listener<Svc>,
    out_service: iceoryx2::service::port_factory::publish_subscribe::PortFactory<Svc, O, ()>,
}

fn pubsub<T: Sample>(
    node: &Node<Svc>,
    instance: &str,
    name: &str,
) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<Svc, T, ()>> {
    let n: ServiceName = format!("fuzzyloop-bench/{instance}/{name}")
        .as_str()
        .try_into()
        .map_err(|e| anyhow::anyhow!("{e:?}"))?;
    node.service_builder(&n)
        .publish_subscribe::<T>()
        .subscriber_max_buffer_size(4)
        .open_or_create()
        .map_err(|e| anyhow::anyhow!("service {name}: {e:?}"))
}

fn ports<O: Sample, I: Sample>(
    node: &Node<Svc>,
    instance: &str,
    outbound: &str,
    inbound: &str,
) -> Result<Ports<O, I>> {
    set_log_level(LogLevel::Error);
    let event = |name: &str| -> Result<_> {
        let n: ServiceName = format!("fuzzyloop-bench/{instance}/{name}-event")
            .as_str()
            .try_into()
            .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        node.service_builder(&n)
            .event()
            .open_or_create()
            .map_err(|e| anyhow::anyhow!("event {name}: {e:?}"))
    };
    let out_service = pubsub::<O>(node, instance, outbound)?;
    let in_service = pubsub::<I>(node, instance, inbound)?;
    Ok(Ports {
        publisher: out_service
            .publisher_builder()
            .create()
            .map_err(|e| anyhow::anyhow!("{e:?}"))?,
        subscriber: in_service
            .subscriber_builder()
            .buffer_size(4)
            .create()
            .map_err(|e| anyhow::anyhow!("{e:?}"))?,
        notifier: event(outbound)?
            .notifier_builder()
            .create()
            .map_err(|e| anyhow::anyhow!("{e:?}"))?,
        listener: event(inbound)?
            .listener_builder()
            .create()
            .map_err(|e| anyhow::anyhow!("{e:?}"))?,
        next: fuzzyloop_ipc::Preloan::new(),
        out_service,
    })
}

impl<O: Sample, I: Sample> Ports<O, I> {
    /// Loan the next sample now (the paced modes, where the loop's side would).
    fn preloan(&self) {
        self.next.fill(&self.publisher);
    }

    fn send(&self, p: O, mode: Mode) -> Result<()> {
        // The sample loaned ahead if any (the paced modes), else one loaned now.
        self.next
            .publish(&self.publisher, p, "bench")
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        if mode.event() {
            self.notifier
                .notify()
                .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        }
        Ok(())
    }

    /// Next sample, waiting per `mode`, up to `timeout`.
    fn receive(&self, mode: Mode, timeout: Duration) -> Result<Option<I>> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(s) = self
                .subscriber
                .receive()
                .map_err(|e| anyhow::anyhow!("{e:?}"))?
            {
                return Ok(Some(*s));
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            if mode.event() {
                fuzzyloop_ipc::wait_event(
                    &self.listener,
                    (deadline - now).min(Duration::from_millis(100)),
                );
            } else {
                std::hint::spin_loop();
            }
        }
    }
}

/// Where the two sides of a hand-over run: the main side (the plant's part: it sends and
/// waits for the echo) and the echo peer (the controller's part), each a CPU and a SCHED_FIFO
/// priority (where permitted).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Placement {
    pub main_cpu: usize,
    pub main_priority: u8,
    pub peer_cpu: usize,
    pub peer_priority: u8,
}

impl Placement {
    /// `bench ipc`'s own: CPUs 0 and 1, both at FIFO 80.
    pub const BENCH_IPC: Placement = Placement {
        main_cpu: 0,
        main_priority: 80,
        peer_cpu: 1,
        peer_priority: 80,
    };
}

fn rt(cpu: usize, priority: u8) -> Vec<String> {
    apply_rt(&RtRequest {
        priority,
        cpu: Some(cpu),
        lock_memory: true,
        // The bench holds the PM QoS itself, for exactly the conditions it measures.
        cpu_dma_latency_us: None,
        require: false,
    })
    .map(|r| r.warnings)
    .unwrap_or_default()
}

/// A node in this user's private iceoryx2 domain (crates/ipc `Domain`), as the loop uses: the
/// shared default root of iceoryx2 may belong to another user.
fn bench_node() -> Result<Node<Svc>> {
    let domain = fuzzyloop_ipc::Domain::from_env()?;
    NodeBuilder::new()
        .config(domain.iceoryx2_config())
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Svc>()
        .map_err(|e| anyhow::anyhow!("cannot create the bench's iceoryx2 node: {e:?}"))
}

/// The echo peer: receive, stamp, send back, `iterations` times (hidden subcommand).
pub fn peer(instance: &str, mode: Mode, iterations: u64, cpu: usize, priority: u8) -> Result<()> {
    let _ = rt(cpu, priority);
    set_log_level(LogLevel::Error);
    let node = bench_node()?;
    let p = ports::<Pong, Ping>(&node, instance, "pong", "ping")?;
    // Paced: where the next ping is due, from the last one (none known before the first).
    let mut next_poll_ns: Option<u64> = None;
    for _ in 0..iterations {
        if let Some(t) = next_poll_ns {
            fuzzyloop_rt::sleep_until_ns(t);
            // As the loop's controller after its lead sleep.
            p.preloan();
        }
        let Some(s) = p.receive(mode, Duration::from_secs(10))? else {
            bail!("peer: no ping within 10 s")
        };
        if mode == Mode::Paced {
            let (tick, period, lead) = (
                s.payload[PACED_TICK],
                s.payload[PACED_PERIOD],
                s.payload[PACED_LEAD],
            );
            next_poll_ns = Some((tick + period).saturating_sub(lead));
        }
        let t_peer_receive_ns = now_ns();
        p.send(
            Pong {
                seq: s.seq,
                t_send_ns: s.t_send_ns,
                t_peer_receive_ns,
                payload: [0; 16],
            },
            mode,
        )?;
        if mode == Mode::PacedEvent {
            // As the loop's controller with event waits, right after its publish.
            p.preloan();
        }
    }
    Ok(())
}

/// The hand-over of one wait kind between two processes placed as the loop's plant and
/// controller, measured in a thread of its own (pinned and prioritised as the plant, so the
/// caller's thread keeps its own scheduling): (one-way, round trip, warnings of the RT setup).
/// The floor of the loop's response in `bench jitter` (issue 25 item 1); PM QoS is the
/// caller's to hold.
pub(crate) fn hand_over(
    mode: Mode,
    iterations: u64,
    placement: Placement,
    pacing: Pacing,
) -> Result<(LatencyHistogram, LatencyHistogram, Vec<String>)> {
    std::thread::scope(|s| {
        s.spawn(|| {
            let warnings = rt(placement.main_cpu, placement.main_priority);
            two_process(mode, iterations, placement, pacing).map(|(ow, rtt)| (ow, rtt, warnings))
        })
        .join()
        .unwrap_or_else(|_| Err(anyhow::anyhow!("the hand-over measurement panicked")))
    })
}

fn two_process(
    mode: Mode,
    iterations: u64,
    placement: Placement,
    pacing: Pacing,
) -> Result<(LatencyHistogram, LatencyHistogram)> {
    let instance = format!("ipc{}-{:?}", std::process::id(), mode).to_lowercase();
    // Paced: one exchange more, the first, which the peer meets before it knows the schedule
    // (busy) or after the 20 ms start-up wait (event): not recorded, so that `iterations`
    // are recorded as in the other modes.
    let exchanges = iterations + u64::from(mode.paced());
    set_log_level(LogLevel::Error);
    let node = bench_node()?;
    let p = ports::<Ping, Pong>(&node, &instance, "ping", "pong")?;
    let exe = std::env::current_exe()?;
    let mut child = Command::new(exe)
        .args([
            "bench",
            "ipc-peer",
            "--instance",
            &instance,
            "--mode",
            clap::ValueEnum::to_possible_value(&mode)
                .expect("every Mode has a command-line name")
                .get_name(),
            "--iterations",
            &exchanges.to_string(),
            "--cpu",
            &placement.peer_cpu.to_string(),
            "--priority",
            &placement.peer_priority.to_string(),
        ])
        .stdin(Stdio::null())
        .spawn()
        .context("cannot start the echo peer")?;
    let start = Instant::now();
    while p.out_service.dynamic_config().number_of_subscribers() == 0 {
        if start.elapsed() > Duration::from_secs(10) {
            let _ = child.kill();
            bail!("echo peer did not connect within 10 s");
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    std::thread::sleep(Duration::from_millis(20));
    let (mut one_way, mut rtt) = (LatencyHistogram::new(), LatencyHistogram::new());
    let first_tick = now_ns() + pacing.period_ns;
    for seq in 0..exchanges {
        let mut payload = [0; 11];
        if mode.paced() {
            let tick = first_tick + seq * pacing.period_ns;
            // As the loop's plant before its sleep to the tick.
            p.preloan();
            fuzzyloop_rt::sleep_until_ns(tick);
            payload[PACED_TICK] = tick;
            payload[PACED_PERIOD] = pacing.period_ns;
            payload[PACED_LEAD] = pacing.lead_ns;
        }
        let t0 = now_ns();
        p.send(
            Ping {
                seq,
                t_send_ns: t0,
                t_peer_receive_ns: 0,
                payload,
            },
            mode,
        )?;
        let Some(back) = p.receive(mode, Duration::from_secs(10))? else {
            let _ = child.kill();
            bail!("no pong for ping {seq} within 10 s");
        };
        let t3 = now_ns();
        // Paced: the peer met the first ping polling from its start (busy) or after a wait of
        // 20 ms, not one period (event): not an exchange like the others.
        if mode.paced() && seq == 0 {
            continue;
        }
        one_way.record(back.t_peer_receive_ns as i64 - t0 as i64);
        rtt.record(t3 as i64 - t0 as i64);
        if mode == Mode::Event {
            // Let both sides go to sleep, so every wake-up is a real one.
            std::thread::sleep(Duration::from_micros(200));
        }
    }
    let status = child.wait()?;
    if !status.success() {
        bail!("echo peer failed: {status}");
    }
    Ok((one_way, rtt))
}

fn threads_floor(iterations: u64) -> (LatencyHistogram, LatencyHistogram) {
    let ping = Arc::new(AtomicU64::new(0));
    let pong = Arc::new(AtomicU64::new(0));
    let stamp = Arc::new(AtomicU64::new(0));
    let ready = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let (pi, po, st, rd) = (ping.clone(), pong.clone(), stamp.clone(), ready.clone());
    let echo = std::thread::spawn(move || {
        // Born with the caller's CPU and FIFO priority: move to CPU 1 first.
        let _ = rt(
            Placement::BENCH_IPC.peer_cpu,
            Placement::BENCH_IPC.peer_priority,
        );
        rd.store(true, Ordering::Release);
        for seq in 1..=iterations {
            while pi.load(Ordering::Acquire) != seq {
                std::hint::spin_loop();
            }
            st.store(now_ns(), Ordering::Relaxed);
            po.store(seq, Ordering::Release);
        }
    });
    // Sleep (not spin) until it has moved: spinning at equal FIFO priority on CPU 0 would
    // never let it run.
    while !ready.load(Ordering::Acquire) {
        std::thread::sleep(Duration::from_millis(1));
    }
    let (mut one_way, mut rtt) = (LatencyHistogram::new(), LatencyHistogram::new());
    for seq in 1..=iterations {
        let t0 = now_ns();
        ping.store(seq, Ordering::Release);
        while pong.load(Ordering::Acquire) != seq {
            std::hint::spin_loop();
        }
        let t3 = now_ns();
        one_way.record(stamp.load(Ordering::Relaxed) as i64 - t0 as i64);
        rtt.record(t3 as i64 - t0 as i64);
    }
    let _ = echo.join();
    (one_way, rtt)
}

/// iceoryx2's own benchmarks (`benchmark-event`, `benchmark-publish-subscribe` of the
/// iceoryx2 repository, built by the user) run under the same PM QoS hold: their figure is the
/// mean one-way time of back-to-back hand-overs between two threads (total / 2 / iterations).
fn iceoryx2_reference(dir: &std::path::Path, iterations: u64) -> Result<Vec<(String, f64)>> {
    let mut out = Vec::new();
    for (bin, label) in [
        (
            "benchmark-publish-subscribe",
            "iceoryx2 benchmark-publish-subscribe (threads, busy)",
        ),
        (
            "benchmark-event",
            "iceoryx2 benchmark-event (threads, event)",
        ),
    ] {
        let exe = dir.join(bin);
        let o = Command::new(&exe)
            .args(["--bench-ipc", "-i", &iterations.to_string()])
            .stdin(Stdio::null())
            .output()
            .with_context(|| format!("cannot run {}", exe.display()))?;
        let text = String::from_utf8_lossy(&o.stdout);
        let ns = text
            .lines()
            .find(|l| l.starts_with("iceoryx2::service::ipc::Service "))
            .and_then(|l| l.split("Latency: ").nth(1))
            .and_then(|r| r.split(' ').next())
            .and_then(|v| v.parse::<f64>().ok())
            .with_context(|| {
                format!("{} printed no ipc::Service latency: {text}", exe.display())
            })?;
        out.push((label.to_string(), ns));
    }
    Ok(out)
}

/// Run all three cases under each PM QoS choice and write JSON + Markdown to `out`.
pub fn run(
    iterations: u64,
    qos_list: &[fuzzyloop_config::CpuDmaLatency],
    iceoryx2_bench_dir: Option<&std::path::Path>,
    out: PathBuf,
) -> Result<PathBuf> {
    let placement = Placement::BENCH_IPC;
    let warnings = rt(placement.main_cpu, placement.main_priority);
    for w in &warnings {
        eprintln!("warning: {w}");
    }
    let mut conditions = Vec::new();
    let mut md = format!(
        "# IPC latency: {iterations} round trips, a {}-byte sample out and a {}-byte one back (the loop's state and command samples, n = 1)\n\n| PM QoS | case | one-way p50 | p99 | p99.9 | max | round-trip p50 | p99 | max |\n|---|---|---|---|---|---|---|---|---|\n",
        std::mem::size_of::<Ping>(),
        std::mem::size_of::<Pong>()
    );
    let names = [
        "threads_busy_wait_floor",
        "iceoryx2_two_process_busy_wait",
        "iceoryx2_two_process_event",
    ];
    let mut reference_md = String::new();
    for &qos in qos_list {
        // System-wide while held: both processes of a case (and iceoryx2's benchmark) see it.
        let _hold = match qos.us().map(fuzzyloop_rt::CpuDmaLatencyHold::new) {
            Some(Err(e)) => {
                // Without root the other conditions are still a result: say why this one is
                // missing instead of failing the bench.
                let reason = format!(
                    "cannot hold {} at {qos}: {e} (root needed)",
                    fuzzyloop_rt::CPU_DMA_LATENCY
                );
                eprintln!("warning: {reason}; skipping that condition");
                md += &format!("| {qos} | not run: {reason} | | | | | | | |\n");
                conditions.push(json!({ "cpu_dma_latency_us": qos, "skipped": reason }));
                continue;
            }
            hold => hold.and_then(Result::ok),
        };
        let mut results = serde_json::Map::new();
        for name in names {
            let (ow, rt) = match name {
                "threads_busy_wait_floor" => threads_floor(iterations),
                "iceoryx2_two_process_busy_wait" => {
                    two_process(Mode::Busy, iterations, placement, Pacing::LOOP_DEFAULT)?
                }
                _ => two_process(Mode::Event, iterations, placement, Pacing::LOOP_DEFAULT)?,
            };
            let us = |v: u64| format!("{:.2}", v as f64 / 1000.0);
            md += &format!(
                "| {qos} | {name} | {} | {} | {} | {} | {} | {} | {} |\n",
                us(ow.quantile(0.5)),
                us(ow.quantile(0.99)),
                us(ow.quantile(0.999)),
                us(ow.max()),
                us(rt.quantile(0.5)),
                us(rt.quantile(0.99)),
                us(rt.max())
            );
            results.insert(
                name.into(),
                json!({ "one_way_ns": ow.to_json(), "round_trip_ns": rt.to_json() }),
            );
        }
        let mut reference = serde_json::Map::new();
        if let Some(dir) = iceoryx2_bench_dir {
            for (label, ns) in iceoryx2_reference(dir, iterations.max(10_000))? {
                reference_md += &format!("| {qos} | {label} | {:.2} |\n", ns / 1000.0);
                reference.insert(label, json!(ns));
            }
        }
        conditions.push(json!({
            "cpu_dma_latency_us": qos,
            "cases": results,
            "iceoryx2_own_benchmarks_mean_one_way_ns": reference,
        }));
    }
    md += "\nAll figures in µs. One-way: receive stamp of the peer − send stamp (same CLOCK_MONOTONIC). Main side pinned to CPU 0, peer to CPU 1, SCHED_FIFO 80 where permitted. In event mode each round trip is followed by 200 µs of sleep, so that every wake-up is from a really idle CPU, as in the loop (a back-to-back benchmark wakes CPUs that are still polling in the idle governor). PM QoS: /dev/cpu_dma_latency held by the bench during the row's cases.\n";
    if !reference_md.is_empty() {
        md += &format!("\niceoryx2's own benchmarks, same PM QoS hold (`--bench-ipc`, two threads of one process on CPUs 0 and 1, back to back, mean one-way = total time / 2 / iterations; not percentiles):\n\n| PM QoS | benchmark | mean one-way [µs] |\n|---|---|---|\n{reference_md}");
    }
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let stamp = crate::outdir::utc_stamp(std::time::SystemTime::now());
    let path = out.join(format!("ipc-{stamp}.json"));
    let report = json!({ "benchmark": "ipc", "build": fuzzyloop_ipc::build_id(), "iterations": iterations, "sample_bytes": std::mem::size_of::<Ping>(), "echo_bytes": std::mem::size_of::<Pong>(), "rt_warnings": warnings, "conditions": conditions });
    std::fs::write(&path, serde_json::to_string_pretty(&report)?)?;
    std::fs::write(out.join(format!("ipc-{stamp}.md")), &md)?;
    print!("{md}");
    println!("\nreport: {}", path.display());
    Ok(path)
}
