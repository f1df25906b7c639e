//! `fuzzyloop-netdelay`: a fixed one-way delay on a link whose kernel has no `sch_netem`
//! (docs/multihost.md "Delay without netem"). An iptables rule sends the packets that
//! arrive on the link to an NFQUEUE (`INPUT -i DEV -j NFQUEUE --queue-num Q`, built into
//! kernels that lack netem; on INPUT the kernel stamps a queued packet, on OUTPUT it does
//! not); this process reads each packet's id and that stamp, and gives the kernel its
//! verdict (accept) at stamp + delay, in order. The kernel then delivers the same packet:
//! one TCP connection end to end, nothing copied or rewritten, as netem's delay does (on the
//! sender's qdisc; a delay on arrival is the same to the round trip).
//!
//! It is an emulation, not netem: the release is a wake-up of this process and a system
//! call, and a wake-up's lateness is the error. So the last `--spin` of each wait is a busy
//! wait rather than a sleep, the wait's timer has 1 ns slack, and `--priority` puts it above
//! the loop's non-real-time processes. Starting the delay at the kernel's stamp (not at
//! receipt) keeps the wake-up on the packet's arrival out of it. Release lateness (verdict −
//! due) and the queue wait (stamp → receipt) are written to `--stats`; the whole
//! emulation's error is what a round trip over it gains beyond twice the delay (`fuzzyloop
//! bench multihost` reports it). Not a real-time process: it allocates and logs.

mod nfqueue;

use anyhow::{anyhow, bail, Context, Result};
use clap::Parser;
use fuzzyloop_rt::{now_ns, LatencyHistogram, Termination};
use nfqueue::{Event, Queue};
use std::collections::VecDeque;
use std::path::PathBuf;
use std::time::Duration;

#[derive(Debug, Parser)]
#[command(
    name = "fuzzyloop-netdelay",
    version,
    about = "Delay a link's packets by a fixed time through an NFQUEUE (netem's delay where the kernel has no sch_netem; docs/multihost.md)"
)]
struct Cli {
    /// The queue the iptables rule sends the packets to (`-j NFQUEUE --queue-num Q`).
    #[arg(long, default_value_t = 0)]
    queue: u16,
    /// The delay added to each packet, e.g. 100us, 1ms (0us: only the queue's own cost).
    #[arg(long, value_parser = humantime::parse_duration)]
    delay: Duration,
    /// The last part of each wait is a busy wait, not a sleep: a timer wake-up on a VM is
    /// 5–50 µs late. Costs this much CPU per packet.
    #[arg(long, default_value = "20us", value_parser = humantime::parse_duration)]
    spin: Duration,
    /// SCHED_FIFO priority (1..=99; 0: normal scheduling). netem's timer runs in the kernel,
    /// above every process; here, at least above the bridges and Zenoh's threads.
    #[arg(long, default_value_t = 0)]
    priority: u8,
    /// Packets the kernel holds for this queue at most; beyond, it drops them (counted in
    /// the stats: `kernel_dropped`).
    #[arg(long, default_value_t = 4096)]
    max_held: u32,
    /// Write the counters and the release lateness as JSON here at exit.
    #[arg(long)]
    stats: Option<PathBuf>,
    /// Where each packet's delay starts.
    #[arg(long, value_enum, default_value = "kernel")]
    start: Start,
}

/// Where a packet's delay starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Start {
    /// The kernel's stamp of the packet when it was queued (this process turns the kernel's
    /// receive stamps on for that); receipt where a packet has none.
    Kernel,
    /// When this process read it: the wake-up's lateness adds to the delay.
    Receipt,
}

/// A kernel stamp further back than this is not believed (a clock step): receipt instead.
const MAX_QUEUE_WAIT_NS: u64 = 100_000_000;

/// Netlink errors in a row after which the queue is taken to be broken.
const MAX_ERRORS_IN_A_ROW: u32 = 1000;

/// Longest sleep with nothing held: the termination flag is looked at this often.
const IDLE_WAIT: Duration = Duration::from_millis(50);

fn main() -> std::process::ExitCode {
    match real_main() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("fuzzyloop-netdelay: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

#[derive(Default)]
struct Counters {
    packets: u64,
    released: u64,
    /// Verdicts sent at exit without their full delay (the link is being torn down).
    released_early: u64,
    /// Netlink errors: a verdict for a packet the kernel no longer holds (its device went
    /// down) comes back as one; a receive buffer overflow (ENOBUFS) is one.
    netlink_errors: u64,
    max_held: usize,
    /// Packets with a usable kernel stamp.
    stamped: u64,
}

fn real_main() -> Result<()> {
    let cli = Cli::parse();
    let term = Termination::install().map_err(|e| anyhow!("{e}"))?;
    let delay_ns = u64::try_from(cli.delay.as_nanos()).context("--delay too long")?;
    let spin_ns = u64::try_from(cli.spin.as_nanos()).context("--spin too long")?;
    // A normal thread's timer is otherwise 50 µs late by design (the default slack).
    rustix::thread::set_current_timer_slack(std::num::NonZeroU64::new(1))
        .context("cannot set the timer slack")?;
    let mut warnings = Vec::new();
    if cli.priority > 0 {
        let rt = fuzzyloop_rt::apply_rt(&fuzzyloop_rt::RtRequest {
            priority: cli.priority,
            cpu: None,
            lock_memory: false,
            cpu_dma_latency_us: None,
            require: false,
        })?;
        for w in rt.warnings {
            eprintln!("fuzzyloop-netdelay: warning: {w}");
            warnings.push(w);
        }
    }
    // Kept open for the process's life: while one socket asks for receive stamps, the
    // kernel stamps every packet, also those it hands to the queue.
    let _stamps = match cli.start {
        Start::Kernel => Some(enable_kernel_stamps().context("cannot turn on the kernel's packet stamps (SO_TIMESTAMP); --start receipt does without")?),
        Start::Receipt => None,
    };
    let mut q = Queue::open(cli.queue, cli.max_held)?;
    // netns-pair waits for this line before it adds the iptables rule.
    eprintln!(
        "fuzzyloop-netdelay: queue {} bound, delay {} us, spin {} us",
        cli.queue,
        delay_ns as f64 / 1e3,
        spin_ns as f64 / 1e3
    );

    // (due, packet id), in arrival order.
    let mut held: VecDeque<(u64, u32)> = VecDeque::with_capacity(cli.max_held as usize);
    let mut late = LatencyHistogram::new();
    let mut queued = LatencyHistogram::new();
    let mut c = Counters::default();
    let mut errors_in_a_row = 0u32;
    while !term.requested() {
        // Everything queued, stamped on receipt.
        loop {
            let got = q.try_receive(|e| match e {
                Event::Packet { id, stamp_ns } => {
                    let now = now_ns();
                    // How long the packet waited for this process (the kernel's stamp is on
                    // the realtime clock, to the µs).
                    let waited = stamp_ns
                        .and_then(|st| realtime_ns().checked_sub(st))
                        .filter(|&w| w < MAX_QUEUE_WAIT_NS);
                    if let Some(w) = waited {
                        queued.record(w as i64);
                        c.stamped += 1;
                    }
                    let start = match cli.start {
                        Start::Kernel => now - waited.unwrap_or(0),
                        Start::Receipt => now,
                    };
                    held.push_back((start + delay_ns, id));
                    c.packets += 1;
                }
                Event::Ack { errno, .. } if errno != 0 => c.netlink_errors += 1,
                Event::Ack { .. } => {}
            });
            match got {
                Ok(true) => errors_in_a_row = 0,
                Ok(false) => break,
                Err(e) => {
                    c.netlink_errors += 1;
                    errors_in_a_row += 1;
                    if errors_in_a_row > MAX_ERRORS_IN_A_ROW {
                        bail!("the netfilter queue keeps failing: {e}");
                    }
                    break;
                }
            }
        }
        c.max_held = c.max_held.max(held.len());
        // Everything due, in order (one delay for all: the order is the arrival order).
        let now = now_ns();
        while held.front().is_some_and(|&(due, _)| due <= now) {
            let Some((due, id)) = held.pop_front() else {
                break;
            };
            let at = now_ns();
            q.accept(id).context("cannot send a verdict")?;
            late.record((at - due) as i64);
            c.released += 1;
        }
        match held.front() {
            None => wait(&q, IDLE_WAIT),
            Some(&(due, _)) => {
                let now = now_ns();
                if due > now + spin_ns {
                    wait(&q, Duration::from_nanos(due - now - spin_ns));
                } else {
                    std::hint::spin_loop();
                }
            }
        }
    }
    // Ending: the rest goes now (the link is torn down after this process).
    for (_, id) in held.drain(..) {
        if q.accept(id).is_ok() {
            c.released_early += 1;
        }
    }
    let (kernel_dropped, user_dropped) = kernel_drops(cli.queue).unwrap_or((0, 0));
    let stats = serde_json::json!({
        "queue": cli.queue,
        "delay_us": delay_ns as f64 / 1e3,
        "spin_us": spin_ns as f64 / 1e3,
        "priority": cli.priority,
        "warnings": warnings,
        "start": format!("{:?}", cli.start).to_lowercase(),
        "packets": c.packets,
        "kernel_stamped": c.stamped,
        "released": c.released,
        "released_early": c.released_early,
        "netlink_errors": c.netlink_errors,
        "max_held": c.max_held,
        "kernel_dropped": kernel_dropped,
        "user_dropped": user_dropped,
        // verdict sent − due [ns]: the release's own error (the queue's trip is not in it).
        "release_lateness_ns": late.percentiles(),
        // kernel's stamp → read here [ns]: the wake-up before this process sees a packet
        // (taken off the delay with --start kernel, added to it with --start receipt).
        "queue_wait_ns": (!queued.is_empty()).then(|| queued.percentiles()),
    });
    if let Some(p) = &cli.stats {
        std::fs::write(p, serde_json::to_string_pretty(&stats)?)
            .with_context(|| format!("cannot write {}", p.display()))?;
    }
    eprintln!("fuzzyloop-netdelay: done: {stats}");
    Ok(())
}

/// A UDP socket with SO_TIMESTAMP on: while it is open the kernel stamps every packet
/// (`netstamp_needed`, machine-wide; a clock read per packet), and a packet it queues to
/// netfilter carries that stamp (NFQA_TIMESTAMP).
fn enable_kernel_stamps() -> std::io::Result<rustix::fd::OwnedFd> {
    use rustix::fd::AsRawFd;
    let s = rustix::net::socket(
        rustix::net::AddressFamily::INET,
        rustix::net::SocketType::DGRAM,
        None,
    )?;
    let on: libc::c_int = 1;
    // SAFETY: a valid socket descriptor, an int option value and its size; rustix has no
    // SO_TIMESTAMP.
    let r = unsafe {
        libc::setsockopt(
            s.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_TIMESTAMP,
            (&on as *const libc::c_int).cast(),
            size_of::<libc::c_int>() as libc::socklen_t,
        )
    };
    if r != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(s)
}

/// CLOCK_REALTIME now [ns] (the kernel's packet stamps are on it).
fn realtime_ns() -> u64 {
    let t = rustix::time::clock_gettime(rustix::time::ClockId::Realtime);
    t.tv_sec as u64 * 1_000_000_000 + t.tv_nsec as u64
}

/// Sleep until the queue has a packet or `timeout` passed (ppoll: an hrtimer, exact to the ns
/// with the slack set above). EINTR (a signal) ends the wait; the caller looks at its flags.
fn wait(q: &Queue, timeout: Duration) {
    use rustix::event::{poll, PollFd, PollFlags, Timespec};
    let mut fds = [PollFd::new(q, PollFlags::IN)];
    let ts = Timespec {
        tv_sec: timeout.as_secs().min(i32::MAX as u64) as _,
        tv_nsec: timeout.subsec_nanos() as _,
    };
    let _ = poll(&mut fds, Some(&ts));
}

/// The kernel's drop counters of `queue` (queue full, and failed deliveries to this process)
/// from /proc/net/netfilter/nfnetlink_queue of this network namespace.
fn kernel_drops(queue: u16) -> Option<(u64, u64)> {
    let text = std::fs::read_to_string("/proc/net/netfilter/nfnetlink_queue").ok()?;
    parse_drops(&text, queue)
}

/// One line per bound queue: number, peer port id, total held, copy mode, copy range,
/// queue_dropped, user_dropped, last id, 1.
fn parse_drops(text: &str, queue: u16) -> Option<(u64, u64)> {
    text.lines().find_map(|l| {
        let f: Vec<&str> = l.split_whitespace().collect();
        if f.len() < 7 || f[0].parse::<u16>().ok()? != queue {
            return None;
        }
        Some((f[5].parse().ok()?, f[6].parse().ok()?))
    })
}

#[cfg(test)]
mod tests {
    use super::parse_drops;

    #[test]
    fn drop_counters_are_read_from_the_queues_line() {
        // As the kernel prints /proc/net/netfilter/nfnetlink_queue (padded columns).
        let text = "    0  12345     0 1     0     7     3      981  1\n    1  12346     2 1     0     0     0       10  1\n";
        assert_eq!(parse_drops(text, 0), Some((7, 3)));
        assert_eq!(parse_drops(text, 1), Some((0, 0)));
        assert_eq!(parse_drops(text, 2), None);
        assert_eq!(parse_drops("", 0), None);
    }
}
