//! Plant and controller on two "hosts" over Zenoh (docs/multihost.md): `scripts/netns-pair`
//! makes two network namespaces joined by a veth pair, each with its own iceoryx2 domain, and
//! runs the loop across them with the two bridges (crates/bridge) for 5 s. Needs root (it
//! makes namespaces); the bridge executable is the one `cargo test --workspace` builds
//! beside fuzzyloop (see `bridge()`).

mod common;

use common::{bin, is_root, read_report, run, run_dir_in, skip, workspace_built, Scratch};
use fuzzyloop::report::RunReport;
use fuzzyloop_engine::{read_log, LogRow};
use fuzzyloop_samples::{STATE_FLAG_COMMAND_MISSED, STATE_FLAG_SAFE_STATE};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::Mutex;
use std::time::Duration;

/// One netns-pair run at a time: two loops across links at once on a 2-CPU machine would be
/// each other's load.
static PAIR: Mutex<()> = Mutex::new(());

/// The bridge executable beside fuzzyloop. `cargo test --workspace` builds it (the bridge
/// package has integration tests, so cargo builds its executable, with the workspace's
/// features); run alone (`cargo test --test multihost`), it is built here when stale, unless
/// `$FUZZYLOOP_BRIDGE` names one (as for scripts/netns-pair: e.g. that of `cargo build
/// --release -p fuzzyloop-bridge`, without the whole workspace's build).
fn bridge() -> PathBuf {
    if let Some(b) = std::env::var_os("FUZZYLOOP_BRIDGE") {
        return PathBuf::from(b);
    }
    let b = bin("fuzzyloop")
        .parent()
        .expect("target dir")
        .join("fuzzyloop-bridge");
    workspace_built(&b);
    b
}

/// Whether this process can make a network namespace (root, iproute2, a kernel that allows it).
fn can_make_netns() -> Result<(), String> {
    if !is_root() {
        return Err("network namespaces need root".into());
    }
    // Unique per call: the tests of this binary probe from parallel threads.
    static PROBE: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    let k = PROBE.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let name = format!("flprobe{}-{k}", std::process::id());
    let made = Command::new("ip").args(["netns", "add", &name]).output();
    match made {
        Ok(o) if o.status.success() => {
            let _ = Command::new("ip").args(["netns", "del", &name]).output();
            Ok(())
        }
        Ok(o) => Err(format!(
            "`ip netns add` failed: {}",
            String::from_utf8_lossy(&o.stderr).trim()
        )),
        Err(e) => Err(format!("cannot run ip (iproute2): {e}")),
    }
}

fn json(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn us(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

#[test]
fn loop_across_two_namespaces_answers_every_state() {
    if let Err(why) = can_make_netns() {
        return skip(&format!(
            "{why} (tests/multihost.rs makes two network namespaces)"
        ));
    }
    if !common::have("tc") {
        return skip("tc (iproute2) not installed (apt-get install iproute2)");
    }
    let bridge = bridge();
    let dir = Scratch::new("multihost");
    // The local reference: the same loop in one domain, same duration, same machine.
    let local_out = dir.path().join("local");
    let local = run(
        Command::new(bin("fuzzyloop"))
            .args(["run", "--duration", "5s", "--quiet", "--no-plots", "--out"])
            .arg(&local_out)
            .env("FUZZYLOOP_IPC_ROOT", dir.path().join("ipc-local")),
        Duration::from_secs(60),
    );
    assert!(
        local.status.success(),
        "local run: {}",
        common::stderr(&local)
    );
    let local = read_report(&run_dir_in(&local_out).join("report.json"));

    let out = dir.path().join("pair");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/netns-pair");
    let _one = PAIR.lock().unwrap_or_else(|e| e.into_inner());
    let pair = run(
        Command::new(&script)
            .args(["--duration", "5s", "--ping", "2000", "--out"])
            .arg(&out)
            .env("FUZZYLOOP_BIN", bin("fuzzyloop"))
            .env("FUZZYLOOP_BRIDGE", &bridge),
        Duration::from_secs(150),
    );
    let said = format!(
        "{}\n{}",
        String::from_utf8_lossy(&pair.stdout),
        common::stderr(&pair)
    );
    let side = |f: &str| std::fs::read_to_string(out.join(f)).unwrap_or_default();
    assert!(
        pair.status.success(),
        "netns-pair failed ({}):\n{said}\nplant bridge: {}\ncontroller bridge: {}\ncontroller run: {}",
        pair.status,
        side("bridge-plant.txt"),
        side("bridge-controller.txt"),
        side("controller/run.txt"),
    );
    assert!(said.contains("fuzzyloop run: "), "the run's report: {said}");
    let r = read_report(&run_dir_in(&out.join("plant")).join("report.json"));
    assert_eq!(r.external.as_deref(), Some("controller"), "{said}");
    assert_eq!(r.ticks, 5000, "{said}");
    // The log is complete: every state and command of the plant's host logged.
    assert_eq!(r.logged.states, r.logged.states_published, "{said}");
    assert_eq!(r.logged.states_lost + r.logged.commands_lost, 0, "{said}");

    // Every state crossed the link, every command the controller published came back, and
    // nothing was refused or lost on the way. A state the controller did not answer (it
    // answers the newest when it fell behind, docs/interop.md "Timing contract") is a counted
    // miss of the plant.
    let bp = json(&out.join("bridge-plant.json"));
    let bc = json(&out.join("bridge-controller.json"));
    let n = |b: &serde_json::Value, s: &str, k: &str| {
        b[s][k].as_u64().unwrap_or_else(|| panic!("{s}.{k} in {b}"))
    };
    assert_eq!(n(&bp, "states", "forwarded"), 5000, "{bp}");
    let answered = n(&bc, "commands", "forwarded");
    assert_accounted(&bp, &bc, &r, true, &said);
    // The logger's count is of commands it could pair with their state's row (a command
    // that arrives after the plant moved on is a late one, counted as a miss).
    assert!(r.logged.commands <= answered, "{answered} answered\n{said}");
    assert!(
        answered + r.deadlines.misses >= 5000,
        "{answered} answers and {} misses of 5000 states\n{said}",
        r.deadlines.misses
    );
    for (b, stream) in [
        (&bp, "commands"),
        (&bp, "states"),
        (&bc, "states"),
        (&bc, "commands"),
    ] {
        assert_eq!(
            b[stream]["refused"]["total"].as_u64(),
            b[stream]["refused"]["stale"].as_u64(),
            "only late samples are refused: {b}"
        );
        assert_eq!(b[stream]["gaps"].as_u64(), Some(0), "{b}");
    }

    // The response across the link is the local response plus the link's round trip (Zenoh's
    // own ping/pong over the same veth, same payload sizes) and the bridges' extra iceoryx2
    // hops, within the noise of a loaded 2-CPU machine.
    let ping = json(&out.join("ping.json"));
    let rtt = us(&ping["round_trip"]["p50_us"]);
    let local_p50 = local.latency_ns.response.p50 as f64 / 1e3;
    let pair_p50 = r.latency_ns.response.p50 as f64 / 1e3;
    let extra = pair_p50 - local_p50;
    eprintln!(
        "multihost: response p50 {pair_p50:.1} us (local {local_p50:.1} us, extra {extra:.1} us), Zenoh ping/pong p50 {rtt:.1} us, bridge round trip p50 {} us, misses {} (local {})",
        bp["commands"]["round_trip"]["p50_us"], r.deadlines.misses, local.deadlines.misses
    );
    assert!(
        extra > 0.5 * rtt && extra < 2.0 * rtt + 150.0,
        "extra response {extra:.1} us against Zenoh's round trip {rtt:.1} us\n{said}"
    );
}

/// A netns-pair run's outputs.
struct Pair {
    out: PathBuf,
    said: String,
    status: std::process::ExitStatus,
}

impl Pair {
    fn side(&self, f: &str) -> String {
        std::fs::read_to_string(self.out.join(f)).unwrap_or_default()
    }
    /// Everything the run printed and the bridges' outputs, for a failure's message.
    fn all(&self) -> String {
        format!(
            "netns-pair ({}):\n{}\nplant bridge: {}\ncontroller bridge: {}\ncontroller run: {}",
            self.status,
            self.said,
            self.side("bridge-plant.txt"),
            self.side("bridge-controller.txt"),
            self.side("controller/run.txt"),
        )
    }
    fn report(&self) -> RunReport {
        read_report(&run_dir_in(&self.out.join("plant")).join("report.json"))
    }
    fn rows(&self) -> Vec<LogRow<1>> {
        let rd = run_dir_in(&self.out.join("plant"));
        read_log(&rd.join("log.csv")).unwrap_or_else(|e| panic!("log.csv: {e}\n{}", self.all()))
    }
    fn stats(&self, f: &str) -> serde_json::Value {
        json(&self.out.join(f))
    }
    /// The plant's and the controller's bridge's stats.
    fn bridges(&self) -> (serde_json::Value, serde_json::Value) {
        (
            self.stats("bridge-plant.json"),
            self.stats("bridge-controller.json"),
        )
    }
    /// A 5 s run that ended well with every period logged and nothing lost on the plant's
    /// host (its logger has every state and every command its bridge published): its report
    /// and log.
    fn complete(&self, all: &str) -> (RunReport, Vec<LogRow<1>>) {
        assert!(self.status.success(), "{all}");
        let r = self.report();
        let rows = self.rows();
        assert_eq!(r.ticks, 5000, "{all}");
        assert_log_complete(&rows, r.ticks, all);
        assert_eq!(r.logged.states_lost + r.logged.commands_lost, 0, "{all}");
        (r, rows)
    }
}

/// Runs scripts/netns-pair for 5 s with `args`; None (after common::skip) where namespaces
/// cannot be made.
fn netns_pair(dir: &Scratch, tag: &str, args: &[&str]) -> Option<Pair> {
    if let Err(why) = can_make_netns() {
        skip(&format!(
            "{why} (tests/multihost.rs makes two network namespaces)"
        ));
        return None;
    }
    if !common::have("tc") {
        skip("tc (iproute2) not installed (apt-get install iproute2)");
        return None;
    }
    let bridge = bridge();
    let out = dir.path().join(tag);
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/netns-pair");
    let _one = PAIR.lock().unwrap_or_else(|e| e.into_inner());
    let o: Output = run(
        Command::new(&script)
            .args(["--duration", "5s", "--out"])
            .arg(&out)
            .args(args)
            .env("FUZZYLOOP_BIN", bin("fuzzyloop"))
            .env("FUZZYLOOP_BRIDGE", &bridge),
        Duration::from_secs(150),
    );
    let said = format!(
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        common::stderr(&o)
    );
    Some(Pair {
        out,
        said,
        status: o.status,
    })
}

fn count(b: &serde_json::Value, stream: &str, k: &str) -> u64 {
    b[stream][k]
        .as_u64()
        .unwrap_or_else(|| panic!("{stream}.{k} in {b}"))
}

fn refused(b: &serde_json::Value, stream: &str, k: &str) -> u64 {
    b[stream]["refused"][k]
        .as_u64()
        .unwrap_or_else(|| panic!("{stream}.refused.{k} in {b}"))
}

/// Nothing crossed the link unaccounted for: every command the controller's bridge put on the
/// link reached the plant's bridge and went to the plant, or was refused there as stale (its
/// period already closed); every state the plant's bridge put on the link went to the
/// controller or was refused as stale; and each of those late
/// samples is a period the plant counted as a miss (a stale state is never answered, a stale
/// command is for a period the plant closed without it: never both for one period).
fn assert_accounted(
    bp: &serde_json::Value,
    bc: &serde_json::Value,
    r: &RunReport,
    states_all_arrive: bool,
    all: &str,
) {
    let stale_commands = refused(bp, "commands", "stale");
    assert_eq!(
        count(bp, "commands", "forwarded") + stale_commands,
        count(bc, "commands", "forwarded"),
        "{bp}\n{bc}\n{all}"
    );
    let stale_states = refused(bc, "states", "stale");
    if states_all_arrive {
        assert_eq!(
            count(bc, "states", "forwarded") + stale_states,
            count(bp, "states", "forwarded"),
            "{bp}\n{bc}\n{all}"
        );
    }
    assert!(
        stale_commands + stale_states <= r.deadlines.misses,
        "{stale_commands} stale commands, {stale_states} stale states, {:?}\n{all}",
        r.deadlines
    );
}

/// Every period 0..ticks has exactly one row, in order.
fn assert_log_complete(rows: &[LogRow<1>], ticks: u64, all: &str) {
    assert_eq!(rows.len() as u64, ticks, "one row per period\n{all}");
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r.k, i as u64, "row {i} is period {}\n{all}", r.k);
    }
}

fn flags(r: &LogRow<1>) -> u32 {
    r.timing.as_ref().map_or(0, |t| t.plant_flags)
}

fn applied_u(r: &LogRow<1>) -> f64 {
    r.timing.as_ref().map_or(f64::NAN, |t| t.applied_u[0])
}

/// Down for 300 ms, 2 s after the loop's start: under the Zenoh lease (1 s), so the TCP
/// session survives and its queued samples arrive late: refused as stale, and the controller
/// rejoins bumplessly through a new state publisher (docs/multihost.md).
#[test]
fn link_down_sends_the_plant_to_its_safe_state_and_the_controller_rejoins_bumplessly() {
    link_down("5s", "300ms", false);
}

/// Down for 3 s, over the lease: both bridges notice the dead link and close the session
/// within the lease (a put blocked on the dead link gives up within it too), the connecting
/// side reconnects once the link is back, the streams resume on the same publishers and
/// subscribers, and the controller rejoins bumplessly.
#[test]
fn a_link_down_longer_than_the_lease_reconnects_and_the_controller_rejoins_bumplessly() {
    link_down("8s", "3s", true);
}

/// A `duration` run whose link goes down 2 s after the loop's start for `down` (a duration
/// with its unit), and its checks; `over_lease`: the session must have closed and reopened.
fn link_down(duration: &str, down: &str, over_lease: bool) {
    let dir = Scratch::new("mh-flap");
    let Some(p) = netns_pair(
        &dir,
        "flap",
        &[
            "--duration",
            duration,
            "--flap-at",
            "2s",
            "--flap-for",
            down,
        ],
    ) else {
        return;
    };
    let ticks = 1000
        * duration
            .trim_end_matches('s')
            .parse::<u64>()
            .expect("whole seconds");
    let down_periods = match down.strip_suffix("ms") {
        Some(ms) => ms.parse::<u64>().expect("ms"),
        None => {
            1000 * down
                .trim_end_matches('s')
                .parse::<u64>()
                .expect("whole seconds")
        }
    };
    let all = p.all();
    assert!(p.status.success(), "{all}");
    assert!(p.side("flap.txt").contains("up "), "the flap ran\n{all}");
    let r = p.report();
    let rows = p.rows();
    assert_eq!(r.ticks, ticks, "{all}");
    assert_log_complete(&rows, r.ticks, &all);
    let watchdog = 10u64; // rt.watchdog_periods of the built-in config netns-pair runs
                          // The outage: `down_periods` without a command, so the watchdog tripped.
    assert!(
        r.deadlines.safe_state_entries >= 1,
        "{:?}\n{all}",
        r.deadlines
    );
    assert!(
        r.deadlines.max_consecutive >= down_periods * 5 / 6,
        "{:?}\n{all}",
        r.deadlines
    );
    // The engine's safe-state rule, period by period: `watchdog` consecutive misses and the
    // plant is in the safe state (flagged) with u = 0 applied, until a valid command.
    let mut run = 0u64;
    for (k, x) in rows.iter().enumerate() {
        let f = flags(x);
        run = if f & STATE_FLAG_COMMAND_MISSED != 0 {
            run + 1
        } else {
            0
        };
        assert!(
            run < watchdog || f & STATE_FLAG_SAFE_STATE != 0,
            "period {k}: {run} misses in a row and not in the safe state"
        );
        if f & STATE_FLAG_SAFE_STATE != 0 {
            assert_eq!(applied_u(x), 0.0, "period {k} is in the safe state");
        }
        assert!(
            applied_u(x).is_finite() && x.state.qdot[0].is_finite(),
            "period {k}"
        );
        if let Some(c) = &x.command {
            assert!(c.u[0].is_finite(), "period {k}: u = {}", c.u[0]);
        }
    }
    // The longest run without a command is the outage; commands resume after it.
    let (mut best, mut len, mut end) = (0usize, 0usize, 0usize);
    for (k, x) in rows.iter().enumerate() {
        if x.command.is_none() {
            len += 1;
            if len > best {
                (best, end) = (len, k + 1);
            }
        } else {
            len = 0;
        }
    }
    let back = rows[end..].iter().filter(|x| x.command.is_some()).count();
    assert!(
        end < rows.len() && back > 0,
        "no command after the outage ending at {end}\n{all}"
    );
    // The 0.5 s after the first command back.
    let window = &rows[end..(end + 500).min(rows.len())];
    let peak = window
        .iter()
        .map(|x| x.state.qdot[0].abs())
        .fold(0.0, f64::max);
    eprintln!(
        "flap: outage {best} periods ending at {end}, {back} commands after it, peak |qdot| {peak:.3} rad/s in 0.5 s, deadlines {:?}",
        r.deadlines
    );
    // Every command the controller's bridge sent reached the plant's bridge (TCP: late, not
    // lost), and the late ones were refused as stale, never handed to the plant.
    let (bp, bc) = p.bridges();
    if !over_lease {
        assert_accounted(&bp, &bc, &r, true, &all);
    }
    assert_eq!(
        refused(&bp, "commands", "total"),
        refused(&bp, "commands", "stale"),
        "{bp}"
    );
    // The rejoin went the way of a restarted controller: the controller's bridge made a new
    // state publisher, the controller took it for a restarted plant and joined at its state.
    let ctrl = json(&run_dir_in(&p.out.join("controller")).join("controller.json"));
    eprintln!(
        "flap: controller bridge states {}, controller joins {} plant_restarts {}",
        bc["states"], ctrl["joins"], ctrl["plant_restarts"]
    );
    assert!(count(&bc, "states", "rejoins") >= 1, "{bc}\n{all}");
    assert!(ctrl["joins"].as_u64() >= Some(1), "{ctrl}\n{all}");
    if over_lease {
        // The lease closed the session (each bridge saw the other go) and it reopened.
        for side in ["bridge-plant.txt", "bridge-controller.txt"] {
            let said = p.side(side);
            assert!(said.contains("gone"), "{side}: {said}\n{all}");
            assert!(said.matches("joined").count() >= 2, "{side}: {said}\n{all}");
        }
    }
    // Bumpless rejoin, the rule of a restarted controller (tests/faults.rs): in the 0.5 s
    // after the first command, |q̇| stays below 2 rad/s (normal tracking: below 1.3).
    assert!(
        peak < 2.0,
        "transient after the rejoin: |qdot| {peak} rad/s\n{all}"
    );
}

#[test]
fn one_percent_loss_is_counted_misses_and_nothing_is_dropped_silently() {
    let dir = Scratch::new("mh-loss");
    // netns-pair's default transport, TCP: a lost segment is retransmitted (late), not lost.
    let Some(p) = netns_pair(&dir, "loss", &["--loss", "1%"]) else {
        return;
    };
    let all = p.all();
    let (r, rows) = p.complete(&all);
    let (bp, bc) = p.bridges();
    let cr = read_report(&run_dir_in(&p.out.join("controller")).join("report.json"));
    eprintln!(
        "loss: deadlines {:?}\nplant bridge {bp}\ncontroller bridge {bc}\ncontroller refused {:?}",
        r.deadlines, cr.refused
    );
    // Every state the plant published was put to the link and arrived (TCP: late, not lost).
    assert_eq!(count(&bp, "states", "forwarded"), 5000, "{bp}");
    assert_eq!(count(&bc, "states", "gaps"), 0, "{bc}");
    // Every command the controller published arrived at the plant's bridge and went to the
    // plant, or was refused there as stale (a retransmission made it late: the plant's miss);
    // every state went to the controller or was refused as stale. None lost, nothing else
    // refused.
    let answered = count(&bc, "commands", "forwarded");
    assert_accounted(&bp, &bc, &r, true, &all);
    assert_eq!(count(&bp, "commands", "gaps"), 0, "{bp}");
    for (b, s) in [(&bp, "commands"), (&bc, "states")] {
        assert_eq!(refused(b, s, "total"), refused(b, s, "stale"), "{b}");
    }
    // Each period without a command in time is a miss the plant counted and flagged: the
    // flagged rows are the misses, one each.
    let flagged = rows
        .iter()
        .filter(|x| flags(x) & STATE_FLAG_COMMAND_MISSED != 0)
        .count() as u64;
    let without = rows.iter().filter(|x| x.command.is_none()).count() as u64;
    eprintln!("loss: {flagged} rows flagged missed, {without} rows without a command, {answered} answered");
    assert!(
        r.deadlines.misses > 0,
        "1 % loss over TCP delays commands: {:?}\n{all}",
        r.deadlines
    );
}

/// How the samples of one stream fared between the bridge that put them on the link and the
/// one that received them (their `stats` JSON).
struct Lost {
    /// Never arrived: `gaps + head + tail`.
    lost: u64,
    /// Missing between the first and the last index received (the receiver's `gaps`).
    gaps: u64,
    /// Missing before the first index received.
    head: u64,
    /// Missing after the last index received (no later sample shows them as a gap).
    tail: u64,
}

impl std::fmt::Display for Lost {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} lost ({} in gaps, {} before the first received, {} after the last)",
            self.lost, self.gaps, self.head, self.tail
        )
    }
}

/// `stream`'s samples from the bridge `from` to the bridge `to`. The sender put each index of
/// its span (first_index..=last_index) once, with no gap of its own; the receiver's span lies
/// inside it, and each index of that span the receiver either forwarded, refused as stale, or
/// counted as a gap. What is left of the sender's span is lost before the first or after the
/// last index received.
fn lost_on_the_way(
    from: &serde_json::Value,
    to: &serde_json::Value,
    stream: &str,
    all: &str,
) -> Lost {
    let (s0, s1) = (
        count(from, stream, "first_index"),
        count(from, stream, "last_index"),
    );
    assert_eq!(count(from, stream, "gaps"), 0, "{from}\n{all}");
    assert_eq!(count(from, stream, "put_errors"), 0, "{from}\n{all}");
    assert_eq!(
        count(from, stream, "forwarded"),
        s1 - s0 + 1,
        "{stream}: the sender put each index of its span once: {from}\n{all}"
    );
    let (r0, r1) = (
        count(to, stream, "first_index"),
        count(to, stream, "last_index"),
    );
    assert!(
        s0 <= r0 && r1 <= s1,
        "{stream}: received {r0}..={r1} of {s0}..={s1}\n{from}\n{to}\n{all}"
    );
    let gaps = count(to, stream, "gaps");
    assert_eq!(
        count(to, stream, "forwarded") + refused(to, stream, "stale") + gaps,
        r1 - r0 + 1,
        "{stream}: each index received was forwarded or refused as stale, each other one a gap: {to}\n{all}"
    );
    let (head, tail) = (r0 - s0, s1 - r1);
    Lost {
        lost: gaps + head + tail,
        gaps,
        head,
        tail,
    }
}

/// Over UDP (`--proto udp`) nothing is retransmitted: each datagram the 1 % loss drops is a
/// sample lost, counted by the receiving bridge (a gap in the sequence, or before its first or
/// after its last sample), and its period one of the plant's counted misses.
#[test]
fn udp_under_one_percent_loss_loses_samples_and_counts_each_one() {
    let dir = Scratch::new("mh-udp");
    let args = ["--proto", "udp", "--loss", "1%"];
    let Some(mut p) = netns_pair(&dir, "udp", &args) else {
        return;
    };
    // Zenoh retransmits nothing over UDP, its declarations neither: a subscriber's
    // declaration lost on the link (once in a CI run of 2026-12-25) silences its stream until
    // the bridge declares it again, 2 s later (docs/multihost.md "A lost declaration"; tested
    // deterministically below). The samples lost meanwhile are not the per-sample loss this
    // test counts: the pair runs again, once, and says so. So does a run in which no state
    // reached the controller's bridge at all: a declaration lost before the start (the plant
    // bridge's command subscriber, whose match the controller's bridge waits for before it
    // shows its token) is not declared again, and the loop never starts.
    // A bridge that gave up waiting for its peer may have written no stats: that too.
    let lost_declaration = |p: &Pair| {
        let read = |f: &str| {
            std::fs::read_to_string(p.out.join(f))
                .ok()
                .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        };
        match (read("bridge-plant.json"), read("bridge-controller.json")) {
            (Some(bp), Some(bc)) => {
                count(&bc, "states", "redeclared") + count(&bp, "commands", "redeclared") > 0
                    || bc["states"]["first_index"].is_null()
            }
            _ => true,
        }
    };
    if lost_declaration(&p) {
        eprintln!(
            "udp: a bridge declared its subscriber again, or no state reached the controller's bridge (a declaration lost on the link); running the pair again\n{}",
            p.all()
        );
        let Some(again) = netns_pair(&dir, "udp-again", &args) else {
            return;
        };
        p = again;
    }
    let all = p.all();
    assert!(p.said.contains("link udp/10.199.0.1:7447"), "{all}");
    let (r, rows) = p.complete(&all);
    let (bp, bc) = p.bridges();
    let drops = p.stats("link-drops.json");
    let dropped = |end: &str| {
        drops[end]
            .as_u64()
            .unwrap_or_else(|| panic!("{end} in {drops}"))
    };
    assert_eq!(count(&bp, "states", "forwarded"), 5000, "{bp}");
    // Nothing refused for anything but lateness.
    for (b, s) in [(&bp, "commands"), (&bc, "states")] {
        assert_eq!(refused(b, s, "total"), refused(b, s, "stale"), "{b}\n{all}");
    }
    let states = lost_on_the_way(&bp, &bc, "states", &all);
    let commands = lost_on_the_way(&bc, &bp, "commands", &all);
    let (stale_states, stale_commands) = (
        refused(&bc, "states", "stale"),
        refused(&bp, "commands", "stale"),
    );
    let flagged = rows
        .iter()
        .filter(|x| flags(x) & STATE_FLAG_COMMAND_MISSED != 0)
        .count();
    eprintln!(
        "udp: states {states} ({stale_states} stale), commands {commands} ({stale_commands} stale), kernel dropped {drops}, deadlines {:?}, {flagged} rows flagged missed, controller bridge stopped by signal: {}",
        r.deadlines, bc["stopped_by_signal"]
    );
    // Lost, not late: Zenoh does not retransmit over UDP (over TCP the same loss loses none).
    assert!(
        states.lost > 0 && commands.lost > 0,
        "states {states}, commands {commands}\n{all}"
    );
    // Each lost sample is a datagram the kernel dropped on its way (a state or a command is
    // sent alone: express, not batched), so no more are lost than were dropped that way.
    assert!(
        states.lost <= dropped("to_controller") && commands.lost <= dropped("to_plant"),
        "states {states}, commands {commands}, dropped {drops}\n{all}"
    );
    // Each lost or stale sample is a period without its command: one of the plant's counted
    // misses (distinct periods: a lost or stale state is never answered, a command is lost or
    // stale only for a state that arrived).
    assert!(
        states.lost + stale_states + commands.lost + stale_commands <= r.deadlines.misses,
        "states {states} ({stale_states} stale), commands {commands} ({stale_commands} stale), {:?}\n{all}",
        r.deadlines
    );
}

/// A subscriber's declaration lost on a UDP link (docs/multihost.md "A lost declaration"):
/// `netns-pair --drop-first` drops the first datagram that reaches the plant's host with the
/// controller bridge's declaration of its state subscription (it carries its whole key, the
/// bridge's `$*fuzzyloop/<instance>/*`), and only that one. Once with the controller
/// bridge's lease at 60 s, so that it declares nothing again within the run: no state reaches
/// the controller all run, as seen once in CI at 1 % loss (the drop does what the test needs).
/// Then with the default lease: after two leases of silence the bridge declares its
/// subscriber again, counted, and every state from then on reaches the controller.
#[test]
fn a_lost_subscriber_declaration_is_declared_again_and_the_states_flow() {
    // netns-pair's --drop-first is an iptables rule (string and statistic matches).
    if !common::have("iptables") {
        return skip("iptables not installed (apt-get install iptables)");
    }
    let dir = Scratch::new("mh-redeclare");
    let instance = common::instance("redecl");
    let declaration = format!("$*fuzzyloop/{instance}/*");
    let args = |tag: &str, more: &[&str]| {
        let mut a = vec![
            "--proto",
            "udp",
            "--instance",
            instance.as_str(),
            "--drop-first",
            "plant",
            declaration.as_str(),
        ];
        a.extend_from_slice(more);
        netns_pair(&dir, tag, &a)
    };
    let dropped = |p: &Pair| {
        let d = p.stats("drop-first.json");
        d["dropped"]
            .as_u64()
            .unwrap_or_else(|| panic!("dropped in {d}\n{}", p.all()))
    };

    // 1. Without declaring again (2 x 60 s of silence first): the direction stays dead.
    let Some(p) = args(
        "never",
        &[
            "--duration",
            "2s",
            "--controller-bridge-arg",
            "--lease-ms",
            "--controller-bridge-arg",
            "60000",
        ],
    ) else {
        return;
    };
    let all = p.all();
    assert_eq!(dropped(&p), 1, "the declaration was dropped\n{all}");
    let (bp, bc) = p.bridges();
    eprintln!(
        "redeclare, never: plant bridge states {}\ncontroller bridge states {}",
        bp["states"], bc["states"]
    );
    assert!(count(&bp, "states", "forwarded") > 0, "{bp}\n{all}");
    assert!(
        bc["states"]["first_index"].is_null(),
        "a state reached the controller's bridge without a new declaration: the drop missed it?\n{bc}\n{all}"
    );
    assert_eq!(count(&bc, "states", "redeclared"), 0, "{bc}\n{all}");

    // 2. The bridge as it runs: the same drop, and it declares its subscriber again.
    let Some(p) = args("again", &[]) else {
        return;
    };
    let all = p.all();
    assert!(p.status.success(), "{all}");
    assert_eq!(dropped(&p), 1, "the declaration was dropped\n{all}");
    let r = p.report();
    assert_eq!(r.ticks, 5000, "{all}");
    let (bp, bc) = p.bridges();
    eprintln!(
        "redeclare: plant bridge states {}\ncommands {}\ncontroller bridge states {}\ndeadlines {:?}",
        bp["states"], bp["commands"], bc["states"], r.deadlines
    );
    assert_eq!(count(&bp, "states", "forwarded"), 5000, "{bp}");
    // Declared again once (one declaration was lost), after two leases (2 s) of silence, so
    // the states of the first ~2 s went nowhere and every later one arrived: the link
    // loses nothing else.
    assert_eq!(count(&bc, "states", "redeclared"), 1, "{bc}\n{all}");
    assert!(
        p.side("bridge-controller.txt")
            .contains("declared its subscriber again"),
        "{all}"
    );
    let states = lost_on_the_way(&bp, &bc, "states", &all);
    eprintln!("redeclare: states {states}");
    assert_eq!(states.gaps + states.tail, 0, "states {states}\n{all}");
    assert!(
        (1..=4000).contains(&states.head),
        "states {states}: the first ones are lost, the rest arrive\n{all}"
    );
    assert_eq!(
        bc["stopped_by_signal"], false,
        "the end of the run arrived\n{bc}"
    );
    // The plant's bridge heard no command while its states went nowhere: it may have declared
    // its own subscriber again too, at most once in that silence.
    assert!(count(&bp, "commands", "redeclared") <= 1, "{bp}\n{all}");
}

#[test]
fn a_foreign_zenoh_peer_is_refused_first_sender_bound_and_allow_list() {
    foreign_peer(false);
}

/// Fixed on 2026-12-25 (issue 22): the refused injector had cost the loop 309-481 misses and
/// 3-8 safe-state entries in 5000 periods, while the bridges ran at normal scheduling; at
/// SCHED_FIFO (`rt.bridge_priority`) it cost none measurable (docs/multihost.md).
#[test]
fn a_foreign_zenoh_peer_does_not_disturb_the_loop() {
    foreign_peer(true);
}

/// The two injector runs; the loop's own figures are checked only when `undisturbed`.
fn foreign_peer(undisturbed: bool) {
    let dir = Scratch::new("mh-foreign");
    // 1. No allow list: the controller's bridge is bound by its first command; the injector,
    // a third Zenoh session with well-formed commands under its own id, is foreign.
    let Some(p) = netns_pair(&dir, "bound", &["--inject", "500"]) else {
        return;
    };
    let all = p.all();
    eprintln!("{all}\ninject: {}", p.side("inject.txt"));
    assert!(p.status.success(), "{all}");
    assert_foreign_refused(&p, "foreign", None, undisturbed);

    // 2. An allow list naming the controller's bridge (its id fixed in its Zenoh config): the
    // injector is not allowed, whoever is bound.
    let id = "c0ffee01";
    let cfg = dir.path().join("zenoh-controller.json5");
    std::fs::write(&cfg, format!("{{ id: \"{id}\" }}\n")).expect("write the Zenoh config");
    let cfg = cfg.display().to_string();
    let Some(p) = netns_pair(
        &dir,
        "allow",
        &[
            "--inject",
            "500",
            "--plant-bridge-arg",
            "--allow-peer",
            "--plant-bridge-arg",
            id,
            "--controller-bridge-arg",
            "--zenoh-config",
            "--controller-bridge-arg",
            &cfg,
        ],
    ) else {
        return;
    };
    assert_foreign_refused(&p, "not_allowed", Some(id), undisturbed);
}

/// The injector's commands were all refused for `why` by the plant's bridge, named, and (if
/// `undisturbed`) the loop ran as without it.
fn assert_foreign_refused(p: &Pair, why: &str, bound: Option<&str>, undisturbed: bool) {
    let all = format!("{}\ninjector: {}", p.all(), p.side("inject.txt"));
    assert!(p.status.success(), "{all}");
    let inj = p.stats("inject.json");
    let (bp, bc) = p.bridges();
    let sent = inj["sent"].as_u64().unwrap_or_else(|| panic!("{inj}"));
    let zid = inj["zid"].as_str().unwrap_or_else(|| panic!("{inj}"));
    eprintln!(
        "{why}: injector {inj}\nplant bridge commands {}",
        bp["commands"]
    );
    assert_eq!(sent, 500, "the injector answered 500 states\n{all}");
    // Every injected command refused, for the reason expected, and nothing else refused.
    assert_eq!(refused(&bp, "commands", why), sent, "{bp}\n{all}");
    assert_eq!(
        refused(&bp, "commands", "total"),
        sent + refused(&bp, "commands", "stale"),
        "{bp}\n{all}"
    );
    assert_eq!(count(&bp, "commands", "binds"), 1, "{bp}");
    // Named: in the stats and once on stderr.
    assert_eq!(
        bp["commands"]["refused_senders"],
        serde_json::json!([zid]),
        "{bp}"
    );
    let said = p.side("bridge-plant.txt");
    assert_eq!(
        said.matches(&format!("refused commands from Zenoh session {zid}"))
            .count(),
        1,
        "{said}"
    );
    if let Some(b) = bound {
        assert!(
            said.contains(&format!("commands bound to Zenoh session {b}")),
            "{said}"
        );
    }
    // Only the controller's commands reached the plant.
    let r = p.report();
    assert_accounted(&bp, &bc, &r, true, &all);
    assert_eq!(r.ticks, 5000, "{all}");
    assert_eq!(r.refused.plant_foreign, 0, "{all}");
    let rows = p.rows();
    if undisturbed {
        assert_eq!(
            r.deadlines.safe_state_entries, 0,
            "{:?}\n{all}",
            r.deadlines
        );
        // The periods the injector was answering missed no more often than the others:
        // within 5 points of the rest of the run's share (a loaded machine raises both).
        let (first, last) = (inj["first_ns"].as_u64(), inj["last_ns"].as_u64());
        let (Some(first), Some(last)) = (first, last) else {
            panic!("the injector's times: {inj}");
        };
        let share = |inside: bool| {
            let of: Vec<_> = rows
                .iter()
                .filter(|x| {
                    let t = x.timing.as_ref().map_or(0, |t| t.t_tick_ns);
                    (first..=last).contains(&t) == inside
                })
                .collect();
            let missed = of
                .iter()
                .filter(|x| flags(x) & STATE_FLAG_COMMAND_MISSED != 0)
                .count();
            (missed, of.len(), missed as f64 / of.len().max(1) as f64)
        };
        let (during, rest) = (share(true), share(false));
        eprintln!(
            "{why}: missed {}/{} periods while injected, {}/{} otherwise",
            during.0, during.1, rest.0, rest.1
        );
        assert!(
            during.1 >= 400,
            "the injector's window holds {} periods\n{all}",
            during.1
        );
        assert!(
            during.2 <= rest.2 + 0.05,
            "missed {}/{} periods while the injector sent, {}/{} otherwise\n{all}",
            during.0,
            during.1,
            rest.0,
            rest.1
        );
    }
    assert_log_complete(&rows, r.ticks, &all);
}

/// A CA and a certificate it signed for each of `peers` (its name, the certificate's common
/// name, and its address: the plant, the listener, at 10.199.0.1; the connecting sides at
/// 10.199.0.2), made with openssl, and each one's Zenoh config for mutual TLS, in that order.
fn mtls_configs(dir: &Path, peers: &[(&str, &str)]) -> Result<Vec<PathBuf>, String> {
    let ssl = |args: &[&str]| -> Result<(), String> {
        let o = Command::new("openssl")
            .args(args)
            .current_dir(dir)
            .output()
            .map_err(|e| format!("cannot run openssl: {e}"))?;
        if o.status.success() {
            Ok(())
        } else {
            Err(format!(
                "openssl {args:?}: {}",
                String::from_utf8_lossy(&o.stderr)
            ))
        }
    };
    let ec = [
        "-newkey",
        "ec",
        "-pkeyopt",
        "ec_paramgen_curve:prime256v1",
        "-nodes",
    ];
    ssl(&[
        &["req", "-x509"][..],
        &ec,
        &[
            "-keyout",
            "ca.key",
            "-out",
            "ca.pem",
            "-days",
            "2",
            "-subj",
            "/CN=fuzzyloop test CA",
        ],
    ]
    .concat())?;
    for &(name, ip) in peers {
        let (key, csr, pem, ext) = (
            format!("{name}.key"),
            format!("{name}.csr"),
            format!("{name}.pem"),
            format!("{name}.ext"),
        );
        std::fs::write(dir.join(&ext), format!("subjectAltName=IP:{ip}\n"))
            .map_err(|e| e.to_string())?;
        ssl(&[
            &["req"][..],
            &ec,
            &[
                "-keyout",
                &key,
                "-out",
                &csr,
                "-subj",
                &format!("/CN={name}"),
            ],
        ]
        .concat())?;
        ssl(&[
            "x509",
            "-req",
            "-in",
            &csr,
            "-CA",
            "ca.pem",
            "-CAkey",
            "ca.key",
            "-CAcreateserial",
            "-out",
            &pem,
            "-days",
            "2",
            "-extfile",
            &ext,
        ])?;
    }
    let cfg = |name: &str| {
        let f = |x: &str| dir.join(x).display().to_string();
        let c = serde_json::json!({"transport": {"link": {"tls": {
            "root_ca_certificate": f("ca.pem"),
            "enable_mtls": true,
            "listen_private_key": f(&format!("{name}.key")),
            "listen_certificate": f(&format!("{name}.pem")),
            "connect_private_key": f(&format!("{name}.key")),
            "connect_certificate": f(&format!("{name}.pem")),
        }}}});
        let p = dir.join(format!("zenoh-{name}.json5"));
        std::fs::write(&p, c.to_string())
            .map(|_| p)
            .map_err(|e| e.to_string())
    };
    peers.iter().map(|(name, _)| cfg(name)).collect()
}

/// The plant's and the controller's mutual TLS configs ([`mtls_configs`]), and any more
/// connecting peers', as paths for the bridges' `--zenoh-config`.
fn mtls_pair(dir: &Path, more: &[&str]) -> Vec<String> {
    let mut peers = vec![("plant", "10.199.0.1"), ("controller", "10.199.0.2")];
    peers.extend(more.iter().map(|m| (*m, "10.199.0.2")));
    mtls_configs(dir, &peers)
        .unwrap_or_else(|e| panic!("{e}"))
        .iter()
        .map(|p| p.display().to_string())
        .collect()
}

/// Mutual TLS carries the loop on one session (it once died a few times a run: zenoh-link-tls's
/// data race, vendor/zenoh-link-tls), and a peer without a certificate gets nowhere.
#[test]
fn mutual_tls_carries_the_loop_and_keeps_a_peer_without_a_certificate_out() {
    let dir = Scratch::new("mh-tls");
    if !common::have("openssl") {
        return skip("openssl not installed (apt-get install openssl)");
    }
    let cfgs = mtls_pair(dir.path(), &[]);
    let (pc, cc) = (cfgs[0].as_str(), cfgs[1].as_str());
    let Some(p) = netns_pair(
        &dir,
        "tls",
        &[
            "--proto",
            "tls",
            "--inject",
            "500",
            "--plant-bridge-arg",
            "--zenoh-config",
            "--plant-bridge-arg",
            pc,
            "--controller-bridge-arg",
            "--zenoh-config",
            "--controller-bridge-arg",
            cc,
        ],
    ) else {
        return;
    };
    let all = format!("{}\ninjector: {}", p.all(), p.side("inject.txt"));
    assert!(p.status.success(), "{all}");
    assert!(p.said.contains("link tls/10.199.0.1:7447"), "{all}");
    let r = p.report();
    assert_eq!(r.ticks, 5000, "{all}");
    assert_log_complete(&p.rows(), r.ticks, &all);
    let (bp, bc) = p.bridges();
    assert_eq!(count(&bp, "states", "forwarded"), 5000, "{bp}");
    assert_accounted(&bp, &bc, &r, true, &all);
    // One session for the whole run: nothing lost on the way, and each bridge saw the other
    // join once and go once (at the end).
    for (b, stream) in [(&bp, "commands"), (&bc, "states")] {
        assert_eq!(count(b, stream, "gaps"), 0, "{b}\n{all}");
    }
    for side in ["bridge-plant.txt", "bridge-controller.txt"] {
        let said = p.side(side);
        assert_eq!(said.matches("joined").count(), 1, "{side}: {said}");
        assert!(said.matches("gone").count() <= 1, "{side}: {said}");
    }
    // The injector has no certificate: it never gets a session with the plant's bridge, so
    // it sees no state to answer and nothing reaches the bridge's checks.
    let inj = p.stats("inject.json");
    assert_eq!(inj["sent"].as_u64(), Some(0), "{inj}\n{all}");
    assert_eq!(
        refused(&bp, "commands", "total"),
        refused(&bp, "commands", "stale"),
        "{bp}"
    );
}

/// Zenoh's own access control over mutual TLS (the `access_control` section of the plant
/// bridge's `--zenoh-config`, docs/multihost.md "The allow list"): only the certificate whose
/// common name is the controller's may put on the command key. A third peer with a
/// certificate of the same CA under another common name gets a session, sees the states and
/// answers them; without the rule its commands reach the bridge and are refused there as
/// foreign, with it Zenoh drops them before the bridge sees them, and the loop runs on.
#[test]
fn zenoh_access_control_lets_only_the_controllers_certificate_put_commands() {
    let dir = Scratch::new("mh-acl");
    if !common::have("openssl") {
        return skip("openssl not installed (apt-get install openssl)");
    }
    let cfgs = mtls_pair(dir.path(), &["intruder"]);
    let instance = common::instance("acl");
    let command = format!("fuzzyloop/{instance}/command");
    // Puts on the command key are denied to every subject; a transport that also matches the
    // controller's common name is allowed (Zenoh takes the first subject that allows).
    let mut acl = json(Path::new(&cfgs[0]));
    acl["access_control"] = serde_json::json!({
        "enabled": true,
        "default_permission": "allow",
        "rules": [
            {"id": "no-commands", "permission": "deny", "flows": ["ingress"],
             "messages": ["put"], "key_exprs": [command]},
            {"id": "commands", "permission": "allow", "flows": ["ingress"],
             "messages": ["put"], "key_exprs": [command]},
        ],
        "subjects": [
            {"id": "anyone"},
            {"id": "the-controller", "cert_common_names": ["controller"]},
        ],
        "policies": [
            {"rules": ["no-commands"], "subjects": ["anyone"]},
            {"rules": ["commands"], "subjects": ["the-controller"]},
        ],
    });
    let acl_cfg = dir.path().join("zenoh-plant-acl.json5");
    std::fs::write(&acl_cfg, acl.to_string()).expect("write the Zenoh config");
    let acl_cfg = acl_cfg.display().to_string();
    let run = |tag: &str, plant_cfg: &str| {
        netns_pair(
            &dir,
            tag,
            &[
                "--proto",
                "tls",
                "--instance",
                &instance,
                "--inject",
                "500",
                "--plant-bridge-arg",
                "--zenoh-config",
                "--plant-bridge-arg",
                plant_cfg,
                "--controller-bridge-arg",
                "--zenoh-config",
                "--controller-bridge-arg",
                &cfgs[1],
                "--inject-arg",
                "--zenoh-config",
                "--inject-arg",
                &cfgs[2],
            ],
        )
    };
    // 1. Without the rule: the intruder's certificate is good, and its commands reach the
    // plant's bridge, which refuses them as foreign (the controller's bridge is bound).
    let Some(p) = run("no-acl", &cfgs[0]) else {
        return;
    };
    assert_foreign_refused(&p, "foreign", None, false);

    // 2. With it: the same intruder, and nothing of it reaches the bridge.
    let Some(p) = run("acl", &acl_cfg) else {
        return;
    };
    let all = format!("{}\ninjector: {}", p.all(), p.side("inject.txt"));
    assert!(p.status.success(), "{all}");
    assert!(p.said.contains("link tls/10.199.0.1:7447"), "{all}");
    let inj = p.stats("inject.json");
    let (bp, bc) = p.bridges();
    let r = p.report();
    eprintln!(
        "access control: injector {inj}\nplant bridge commands {}\ndeadlines {:?}",
        bp["commands"], r.deadlines
    );
    // It had its session and the states (only its puts on the command key are denied).
    assert_eq!(inj["sent"].as_u64(), Some(500), "{inj}\n{all}");
    assert_eq!(refused(&bp, "commands", "foreign"), 0, "{bp}\n{all}");
    assert_eq!(
        refused(&bp, "commands", "total"),
        refused(&bp, "commands", "stale"),
        "{bp}\n{all}"
    );
    assert_eq!(
        bp["commands"]["refused_senders"],
        serde_json::json!([]),
        "{bp}"
    );
    assert!(
        !p.side("bridge-plant.txt").contains("refused commands from"),
        "{all}"
    );
    assert_eq!(count(&bp, "commands", "binds"), 1, "{bp}");
    // The controller's commands are allowed: the loop ran on them, every one accounted for.
    assert_eq!(r.ticks, 5000, "{all}");
    assert_log_complete(&p.rows(), r.ticks, &all);
    assert_eq!(count(&bp, "states", "forwarded"), 5000, "{bp}");
    assert_accounted(&bp, &bc, &r, true, &all);
    assert_eq!(r.refused.plant_foreign, 0, "{all}");
}

/// `fuzzyloop status` during a netns-pair run, in each host's namespace and iceoryx2 domain
/// (`netns-pair --exec-at`): on the plant's host it reads the plant; on the controller's
/// host the status its bridge republishes (docs/multihost.md). Both show the running loop,
/// its ticks advancing.
#[test]
fn fuzzyloop_status_shows_the_running_loop_on_both_hosts() {
    let dir = Scratch::new("mh-status");
    let instance = common::instance("status");
    let status = format!(
        "'{}' status --instance \"$NETNS_PAIR_INSTANCE\" --json",
        bin("fuzzyloop").display()
    );
    let mut args = vec!["--instance", instance.as_str()];
    // exec-1, -2: at 1.5 s on the plant's and the controller's host; exec-3, -4: at 3 s.
    for at in ["1500ms", "3s"] {
        for side in ["plant", "controller"] {
            args.extend(["--exec-at", at, side, status.as_str()]);
        }
    }
    let Some(p) = netns_pair(&dir, "status", &args) else {
        return;
    };
    let all = p.all();
    assert!(p.status.success(), "{all}");
    let seen = |i: usize| -> serde_json::Value {
        let (out, err) = (
            p.side(&format!("exec-{i}.out")),
            p.side(&format!("exec-{i}.err")),
        );
        assert_eq!(
            p.side(&format!("exec-{i}.rc")).trim(),
            "0",
            "fuzzyloop status ({i}) failed: {err}\n{all}"
        );
        serde_json::from_str(&out).unwrap_or_else(|e| panic!("status ({i}): {e}: {out}\n{all}"))
    };
    let ticks = |v: &serde_json::Value| {
        v["ticks"]
            .as_u64()
            .unwrap_or_else(|| panic!("ticks in {v}"))
    };
    let seen = [1, 2, 3, 4].map(seen);
    eprintln!(
        "status: ticks at 1.5 s plant {} controller {}, at 3 s plant {} controller {}",
        ticks(&seen[0]),
        ticks(&seen[1]),
        ticks(&seen[2]),
        ticks(&seen[3])
    );
    for (v, side) in seen
        .iter()
        .zip(["plant", "controller", "plant", "controller"])
    {
        assert_eq!(v["instance"], instance.as_str(), "{v}");
        assert_eq!(v["planned_ticks"].as_u64(), Some(5000), "{v}");
        // Each host's own domain: on the controller's, the status came over the link.
        assert!(
            v["domain"]
                .as_str()
                .is_some_and(|d| d.ends_with(&format!("ipc-{side}"))),
            "{side}: {v}"
        );
        // All three roles run on each host (one of them is its bridge).
        for role in ["plant", "controller", "logger"] {
            assert!(v["pids"][role].as_i64().is_some(), "{side}: {role} in {v}");
        }
        assert!((1..=5000).contains(&ticks(v)), "{side}: {v}");
    }
    // The ticks advance on both hosts (1.5 s apart: about 1500), and the controller's host
    // shows the plant's count of the moment.
    for (a, b) in [(0, 2), (1, 3)] {
        assert!(
            ticks(&seen[b]) >= ticks(&seen[a]) + 750,
            "{} then {}\n{all}",
            seen[a],
            seen[b]
        );
    }
    for (a, b) in [(0, 1), (2, 3)] {
        assert!(
            ticks(&seen[a]).abs_diff(ticks(&seen[b])) <= 1000,
            "{} and {}\n{all}",
            seen[a],
            seen[b]
        );
    }
    let bc = p.stats("bridge-controller.json");
    assert!(count(&bc, "status", "forwarded") >= 2, "{bc}");
}

/// `fuzzyloop bench multihost` (docs/multihost.md "Benchmark") with short runs and two delay
/// points: it writes its JSON, Markdown and PNG, and the delay it adds (netem, or the NFQUEUE
/// emulation where the kernel has none) shows in the response and in Zenoh's round trip as
/// about twice the delay (each way). Speed figures are printed, not asserted.
#[test]
fn bench_multihost_writes_its_report_and_the_delay_shows_in_the_response() {
    if let Err(why) = can_make_netns() {
        return skip(&format!(
            "{why} (bench multihost makes two network namespaces)"
        ));
    }
    for tool in ["tc", "iptables"] {
        if !common::have(tool) {
            return skip(&format!(
                "{tool} not installed (apt-get install iproute2 iptables)"
            ));
        }
    }
    let bridge = bridge();
    let dir = Scratch::new("mh-bench");
    let out = dir.path().join("bench");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/netns-pair");
    let _one = PAIR.lock().unwrap_or_else(|e| e.into_inner());
    let o = run(
        Command::new(bin("fuzzyloop"))
            .args(["bench", "multihost", "--duration", "2s"])
            .args(["--delays", "0us,200us", "--loss", "0", "--ping", "500"])
            .arg("--no-break-search")
            .arg("--netns-pair")
            .arg(&script)
            .arg("--out")
            .arg(&out)
            .env("FUZZYLOOP_BRIDGE", &bridge),
        Duration::from_secs(150),
    );
    let said = format!(
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        common::stderr(&o)
    );
    assert!(
        o.status.success(),
        "bench multihost failed ({}):\n{said}",
        o.status
    );
    let file = |ext: &str| {
        std::fs::read_dir(&out)
            .expect("the bench's --out")
            .flatten()
            .map(|e| e.path())
            .find(|p| {
                p.is_file()
                    && p.extension().is_some_and(|e| e == ext)
                    && p.file_name()
                        .is_some_and(|n| n.to_string_lossy().starts_with("multihost-"))
            })
            .unwrap_or_else(|| panic!("no multihost-*.{ext} in {}\n{said}", out.display()))
    };
    let j = json(&file("json"));
    let md = std::fs::read_to_string(file("md")).expect("the Markdown");
    let png = std::fs::read(file("png")).expect("the PNG");
    assert!(png.starts_with(b"\x89PNG\r\n\x1a\n"), "not a PNG");
    assert!(md.contains("| delay each way [us] |"), "{md}");
    assert_eq!(j["local"].as_array().map(Vec::len), Some(2), "{j}");
    let points = j["points"].as_array().expect("points");
    assert_eq!(points.len(), 2, "{j}");
    let at = |d: f64| {
        points
            .iter()
            .find(|p| p["delay_us"].as_f64() == Some(d))
            .unwrap_or_else(|| panic!("no point at {d} us: {j}"))
    };
    let (p0, p1) = (at(0.0), at(200.0));
    for p in [p0, p1] {
        assert_eq!(p["ticks"].as_u64(), Some(2000), "{p}");
        assert!(us(&p["response_p50_us"]) > 0.0, "{p}");
        assert!(us(&p["zenoh_rtt_p50_us"]) > 0.0, "{p}");
        assert!(p["extra_over_rtt_p50"].as_f64().is_some(), "{p}");
    }
    assert_eq!(p0["delay_how"], "", "{p0}");
    let how = p1["delay_how"].as_str().unwrap_or_default();
    assert!(how == "netem" || how == "nfqueue", "{p1}");
    if how == "nfqueue" {
        // Both ends delayed every packet they sent, none dropped by the queue.
        let nd = p1["netdelay"].as_array().expect("netdelay stats");
        assert_eq!(nd.len(), 2, "{p1}");
        for s in nd {
            assert!(s["released"].as_u64().unwrap_or(0) > 1000, "{s}");
            assert_eq!(s["kernel_dropped"].as_u64(), Some(0), "{s}");
        }
    }
    // 200 us each way: a round trip gains 400 us. Wide bounds: the machine may be loaded.
    let rise = us(&p1["response_p50_us"]) - us(&p0["response_p50_us"]);
    let rtt_rise = us(&p1["zenoh_rtt_p50_us"]) - us(&p0["zenoh_rtt_p50_us"]);
    eprintln!(
        "bench multihost: response p50 rises {rise:.1} us, Zenoh RTT p50 {rtt_rise:.1} us for 2 x 200 us ({how})"
    );
    for (what, r) in [("response", rise), ("Zenoh RTT", rtt_rise)] {
        assert!(
            (240.0..640.0).contains(&r),
            "{what} p50 rose {r:.1} us for 2 x 200 us added\n{said}"
        );
    }
}
