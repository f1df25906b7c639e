//! Issue 24, "what a tester still breaks": each test is one probe of the issue against the
//! real executable over real iceoryx2 (foreign nodes and ports are made with the iceoryx2 API in
//! this test process, as a hostile same-user client would), real signals and real files. Each
//! fails on 0b77387.

mod common;

use common::*;
use fuzzyloop::report::RunReport;
use fuzzyloop_ipc::{Instance, Role, Svc};
use fuzzyloop_services::summary::{self, PlantSummary};
use iceoryx2::prelude::*;
use std::io::{Read, Write};
use std::net::TcpStream;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

const T: Duration = Duration::from_secs(60);

fn exe() -> std::path::PathBuf {
    bin("fuzzyloop")
}

fn write(dir: &Path, name: &str, text: &str) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// A node of this test process in the instance's domain, named `name`.
fn foreign_node(inst: &Instance, name: &str) -> Node<Svc> {
    let n: NodeName = name.try_into().unwrap();
    NodeBuilder::new()
        .name(&n)
        .config(inst.domain().iceoryx2_config())
        .create::<Svc>()
        .unwrap()
}

fn wait_running(i: &Instance, role: Role) -> i32 {
    let start = Instant::now();
    loop {
        if let Some(pid) = i.running(role) {
            return pid;
        }
        assert!(start.elapsed() < T, "no {role:?} started");
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn report_of(out: &Path) -> RunReport {
    read_report(&run_dir_in(out).join("report.json"))
}

// ---- item 1 -------------------------------------------------------------------------------

/// A same-user process opens the running loop's `command-event` and tries to become a
/// notifier (16 M notifications in 5 s burned the plant's CPU): the service admits one
/// notifier, the controller's.
#[test]
fn a_foreign_notifier_cannot_join_the_command_event() {
    let dir = Scratch::new("notifier");
    let inst = instance("notifier");
    let out = dir.path().join("runs");
    let run = Guarded::spawn(&mut loop_run(&exe(), &inst, "3s", &out));
    let i = Instance::new(&inst).unwrap();
    wait_running(&i, Role::Controller);
    wait_for_file(&run_dir_in(&out).join("plant.ready"), T);
    let node = foreign_node(&i, "probe");
    let sname: ServiceName = format!("fuzzyloop/{inst}/command-event")
        .as_str()
        .try_into()
        .unwrap();
    let ev = node.service_builder(&sname).event().open().unwrap();
    assert_eq!(ev.static_config().max_notifiers(), 1);
    assert!(
        ev.notifier_builder().create().is_err(),
        "a second notifier was admitted on the command event"
    );
    let o = run.wait(T);
    assert!(o.status.success(), "{}", stderr(&o));
}

/// An event service pre-created by another program with a deadline is refused on open,
/// naming what differs, as a publish-subscribe service with other QoS is.
#[test]
fn an_event_service_created_with_a_deadline_is_refused_naming_it() {
    let dir = Scratch::new("deadline");
    let inst = instance("deadline");
    let i = Instance::new(&inst).unwrap();
    let node = foreign_node(&i, "squatter");
    let sname: ServiceName = format!("fuzzyloop/{inst}/state-event")
        .as_str()
        .try_into()
        .unwrap();
    let _ev = node
        .service_builder(&sname)
        .event()
        .max_notifiers(1)
        .deadline(Duration::from_secs(1))
        .create()
        .unwrap();
    let o = run(
        &mut loop_run(&exe(), &inst, "1s", &dir.path().join("runs")),
        T,
    );
    assert!(!o.status.success(), "the run used a foreign event service");
    let e = stderr(&o);
    assert!(e.contains("state-event") && e.contains("deadline"), "{e}");
}

/// The period's wake-ups are bounded: a link that wakes the plant endlessly without a valid
/// command costs at most MAX_WAKEUPS_PER_PERIOD event waits, then a sleep to the deadline.
#[test]
fn a_flood_of_wakeups_costs_a_bounded_number_of_waits_per_period() {
    use fuzzyloop_engine::{PlantLink, PlantNode, MAX_WAKEUPS_PER_PERIOD};
    use fuzzyloop_samples::{CommandSample, SenderId, StateSample};
    struct Flood {
        now: u64,
        waits: u32,
        sleeps_to: Vec<u64>,
    }
    impl PlantLink<1> for Flood {
        type Error = ();
        fn now_ns(&mut self) -> u64 {
            self.now += 1_000; // 1 us per look at the clock
            self.now
        }
        fn sleep_until_ns(&mut self, t: u64) {
            self.sleeps_to.push(t);
            self.now = self.now.max(t);
        }
        fn publish_state(&mut self, _: &StateSample<1>, _: bool) -> Result<(), ()> {
            Ok(())
        }
        fn try_receive_command(&mut self) -> Result<Option<(CommandSample<1>, SenderId)>, ()> {
            Ok(None)
        }
        fn wait_command(&mut self, _: u64) {
            // Woken at once, as by a notifier in a loop.
            self.waits += 1;
        }
    }
    let cfg = fuzzyloop_config::ValidConfig::default();
    let mut plant = PlantNode::<1>::from_config(&cfg).unwrap();
    let mut link = Flood {
        now: 0,
        waits: 0,
        sleeps_to: Vec::new(),
    };
    let period = 1_000_000;
    let r = plant
        .period(0, 10_000, period, &mut link, &|| false)
        .unwrap();
    assert!(r.wakeups_bounded, "{r:?}");
    assert_eq!(link.waits, MAX_WAKEUPS_PER_PERIOD, "{r:?}");
    assert_eq!(
        link.sleeps_to.last(),
        Some(&(10_000 + period)),
        "slept to the deadline"
    );
}

/// The report counts the periods whose wake-ups the plant bounded: an external "controller"
/// that floods the plant with refused (non-finite) commands, each publish a notification,
/// makes most periods floods, and `report.json` / the printed report say how many.
#[test]
fn the_report_counts_the_periods_of_a_wakeup_flood() {
    use fuzzyloop_samples::CommandSample;
    let dir = Scratch::new("flood");
    let inst = instance("flood");
    let out = dir.path().join("runs");
    // Not --quiet: the printed report is checked too.
    let run = Guarded::spawn(
        Command::new(exe())
            .args([
                "run",
                "--no-plots",
                "--duration",
                "2s",
                "--controller",
                "external",
            ])
            .args(["--instance", &inst, "--out"])
            .arg(&out),
    );
    let i = Instance::new(&inst).unwrap();
    let started = Instant::now();
    let want = ["state", "command"].map(|w| format!("fuzzyloop/{inst}/{w}"));
    while !want.iter().all(|w| i.services().contains(w)) {
        assert!(started.elapsed() < T, "the run made no services");
        std::thread::sleep(Duration::from_millis(10));
    }
    let node = i.node(Role::Controller).unwrap();
    let ports = i
        .controller_ports::<1>(&node, fuzzyloop_config::Config::default().ipc.logger_buffer)
        .unwrap();
    let mut c = CommandSample::<1>::zeroed(0);
    c.command = [f64::NAN];
    let mut sent = 0u64;
    // Until the run is over (its plant gone) or 20 s: as fast as the publisher allows.
    let mut seen_plant = false;
    while started.elapsed() < Duration::from_secs(20) {
        // Each for the newest state's period: a command for a period already over is stale and
        // ignored, so a flood of period 0's alone would count no non-finite command if this
        // thread was descheduled past period 0 (seen under CI load: 1989 floods, 0 counted).
        while let Ok(Some((s, _))) = ports.try_receive_state() {
            c.header.seq = s.header.seq;
        }
        for _ in 0..1000 {
            let _ = ports.publish_command(c);
            sent += 1;
        }
        match i.running(Role::Plant) {
            Some(_) => seen_plant = true,
            None if seen_plant => break,
            None => {}
        }
    }
    drop(ports);
    drop(node);
    let o = run.wait(T);
    let r = report_of(&out);
    let floods = r.refused.wakeup_flood_periods;
    let ticks = r.ticks;
    eprintln!("{sent} refused commands sent; {floods} of {ticks} periods were floods");
    assert!(ticks >= 1000, "{ticks} ticks: {}", stderr(&o));
    // Each period the flood lasted is counted; it lasted the whole run but for its start.
    assert!(
        floods * 2 > ticks,
        "{floods} flood periods of {ticks} ({sent} commands sent)"
    );
    assert!(r.refused.plant_non_finite > 0, "{:?}", r.refused);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains(&format!(
            "wake-up floods (slept to the deadline): {floods} periods"
        )),
        "{text}"
    );
}

// ---- item 2 -------------------------------------------------------------------------------

/// A process that makes an iceoryx2 node named like the instance's plant blocks no run, and
/// hides no death: after a real plant SIGKILL, controller and logger notice it although a
/// live node of that name exists.
#[test]
fn a_node_named_like_the_plant_neither_blocks_a_run_nor_hides_its_death() {
    let dir = Scratch::new("nodename");
    let inst = instance("nodename");
    let i = Instance::new(&inst).unwrap();
    let _impostor = foreign_node(&i, &format!("fuzzyloop.{inst}.plant"));
    assert_eq!(
        i.running(Role::Plant),
        None,
        "a name is not a running plant"
    );
    let o = run(
        &mut loop_run(&exe(), &inst, "1s", &dir.path().join("runs")),
        T,
    );
    assert!(o.status.success(), "{}", stderr(&o));

    let rd = dir.path().join("roles");
    std::fs::create_dir_all(&rd).unwrap();
    let start_role = |role: &str| {
        Guarded::spawn(
            role_cmd(role)
                .args(["--instance", &inst, "--run-dir"])
                .arg(&rd),
        )
    };
    let logger = start_role("logger");
    wait_for_file(&rd.join("logger.ready"), T);
    let ctrl = start_role("controller");
    wait_for_file(&rd.join("controller.ready"), T);
    let plant = Guarded::spawn(
        role_cmd("plant")
            .args(["--instance", &inst, "--forever", "--run-dir"])
            .arg(&rd),
    );
    wait_for_file(&rd.join("plant.ready"), T);
    assert_eq!(
        i.running(Role::Plant),
        Some(plant.pid()),
        "the lock holder's pid"
    );
    std::thread::sleep(Duration::from_millis(500));
    plant.signal(libc::SIGKILL);
    let c = ctrl.wait(Duration::from_secs(20));
    let l = logger.wait(Duration::from_secs(20));
    for (role, o) in [("controller", &c), ("logger", &l)] {
        assert_eq!(o.status.code(), Some(1), "{role}: {}", stderr(o));
        assert!(stderr(o).contains("died"), "{role}: {}", stderr(o));
    }
}

// ---- item 4 -------------------------------------------------------------------------------

/// SIGTERM to the plant from outside cuts the run short: exit 3 under a threshold, 1 without,
/// and the report names the signal and its sender (this test's pid).
#[test]
fn a_plant_terminated_from_outside_fails_the_run_and_the_report_names_the_sender() {
    let me = std::process::id() as i32;
    for (extra, code) in [(&["--max-misses", "1000"][..], 3), (&[][..], 1)] {
        let dir = Scratch::new("truncated");
        let inst = instance("truncated");
        let out = dir.path().join("runs");
        let run = Guarded::spawn(loop_run(&exe(), &inst, "20s", &out).args(extra));
        let i = Instance::new(&inst).unwrap();
        let pid = wait_running(&i, Role::Plant);
        wait_for_file(&run_dir_in(&out).join("plant.ready"), T);
        std::thread::sleep(Duration::from_millis(800));
        unsafe { libc::kill(pid, libc::SIGTERM) };
        let o = run.wait(T);
        let text = String::from_utf8_lossy(&o.stdout).into_owned();
        assert_eq!(
            o.status.code(),
            Some(code),
            "{extra:?}: {text}\n{}",
            stderr(&o)
        );
        assert!(text.contains("TRUNCATED"), "{text}");
        assert!(text.contains(&format!("SIGTERM from pid {me}")), "{text}");
        let r = report_of(&out);
        assert_eq!(r.end.reason, "truncated", "{:?}", r.end);
        assert_eq!(
            r.end.plant_signal.as_ref().and_then(|s| s.sender_pid),
            Some(me),
            "{:?}",
            r.end
        );
        assert!(r.ticks < r.planned_ticks);
    }
}

// ---- item 5 -------------------------------------------------------------------------------

/// Parameters no machine has are refused naming the key; a run with plant faults exits 3
/// unless --max-plant-faults allows them.
#[test]
fn unphysical_parameters_are_refused_and_plant_faults_fail_the_run() {
    let dir = Scratch::new("physical");
    for (text, key) in [
        ("[plant.motor]\ninertia = 1e-30\n", "plant.motor.inertia"),
        (
            "[plant.motor.friction]\nsigma0 = 1e300\n",
            "plant.motor.friction.sigma0",
        ),
        (
            "[plant.motor.friction]\nstribeck_velocity = 1e-300\n",
            "plant.motor.friction.stribeck_velocity",
        ),
        (
            "arm:[plant.arm]\nmass = [1e-30, 1.0]\n",
            "plant.arm.mass[0]",
        ),
        (
            "arm:[plant.arm]\nlength = [1e9, 0.26]\n",
            "plant.arm.length[0]",
        ),
        (
            "chain:[plant.chain]\ninertia = [1e-30, 0.08, 0.06, 0.04, 0.03, 0.02]\n",
            "plant.chain.inertia[0]",
        ),
    ] {
        // "arm:" / "chain:": appended to the shipped configs/arm.toml / chain.toml.
        let text = match text.split_once(':') {
            Some((model, table)) if !model.contains('[') => {
                let base =
                    Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("configs/{model}.toml"));
                std::fs::read_to_string(base).unwrap() + "\n" + table
            }
            _ => text.to_string(),
        };
        let p = write(dir.path(), "c.toml", &text);
        let o = run(Command::new(exe()).args(["config", "check"]).arg(&p), T);
        assert_eq!(o.status.code(), Some(2), "{text}: {}", stderr(&o));
        assert!(
            stderr(&o).contains(&format!("`{key}`")) && stderr(&o).contains("physical"),
            "{text}: {}",
            stderr(&o)
        );
    }
    // Within the bounds, but the integrator cannot advance it at 1 kHz: every period faults.
    let p = write(
        dir.path(),
        "f.toml",
        "[plant.motor]\ninertia = 1e-8\n[plant.motor.friction]\nsigma1 = 1e5\n",
    );
    let out = dir.path().join("runs");
    let o = run(
        loop_run(&exe(), &instance("faults"), "1s", &out)
            .arg("--config")
            .arg(&p),
        T,
    );
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("--max-plant-faults 0"),
        "{}",
        stderr(&o)
    );
    let faults = report_of(&out).limits.plant_faults;
    assert!(faults > 0);
    let out2 = dir.path().join("runs2");
    let o = run(
        loop_run(&exe(), &instance("faults"), "1s", &out2)
            .arg("--config")
            .arg(&p)
            .args(["--max-plant-faults", "100000"]),
        T,
    );
    assert!(o.status.success(), "allowed: {}", stderr(&o));
}

// ---- item 6 -------------------------------------------------------------------------------

/// The configs of the issue that were accepted: refused naming the key; a frequency above
/// 1/(20 Ts) but below Nyquist is a warning.
#[test]
fn aliased_references_huge_gains_and_huge_initial_states_are_refused() {
    let dir = Scratch::new("configs");
    for (text, key) in [
        ("[trajectory]\nfrequency = 1e9\n", "trajectory.frequency"),
        ("[trajectory]\nfrequency = 501.0\n", "trajectory.frequency"),
        (
            "[controller.robust]\ngamma1 = 1e300\n",
            "controller.robust.gamma1",
        ),
        (
            "[controller.robust]\ngamma2 = 1e300\n",
            "controller.robust.gamma2",
        ),
        (
            "[plant]\ninitial_position = [1e308]\n",
            "plant.initial_position[0]",
        ),
        (
            "[plant]\ninitial_velocity = [1e308]\n",
            "plant.initial_velocity[0]",
        ),
    ] {
        let p = write(dir.path(), "c.toml", text);
        let o = run(Command::new(exe()).args(["config", "check"]).arg(&p), T);
        assert_eq!(o.status.code(), Some(2), "{text}: {}", stderr(&o));
        assert!(
            stderr(&o).contains(&format!("`{key}`")),
            "{text}: {}",
            stderr(&o)
        );
    }
    let p = write(dir.path(), "w.toml", "[trajectory]\nfrequency = 100.0\n");
    let o = run(Command::new(exe()).args(["config", "check"]).arg(&p), T);
    assert!(o.status.success(), "{}", stderr(&o));
    let all = format!("{}{}", String::from_utf8_lossy(&o.stdout), stderr(&o));
    assert!(
        all.contains("trajectory.frequency") && all.contains("20"),
        "{all}"
    );
}

/// A summary holding NaN and infinities (written by a run whose figures overflowed) is read
/// back by `run`'s reader: the report is not lost.
#[test]
fn summaries_with_non_finite_values_are_written_and_read_back() {
    let dir = Scratch::new("nonfinite");
    let mut s = PlantSummary {
        final_position: vec![f64::INFINITY],
        final_velocity: vec![f64::NAN],
        wall_time_s: f64::NAN,
        ..Default::default()
    };
    s.role = "plant".into();
    let p = summary::write(dir.path(), "plant", &s).unwrap();
    let text = std::fs::read_to_string(&p).unwrap();
    assert!(
        text.contains("\"inf\"") && text.contains("\"NaN\""),
        "{text}"
    );
    let back: PlantSummary = summary::read(&p).unwrap();
    assert_eq!(back.final_position, [f64::INFINITY]);
    assert!(back.final_velocity[0].is_nan() && back.wall_time_s.is_nan());
    // What builds before this one wrote (serde_json's null) is read too.
    let old = text.replace("\"NaN\"", "null");
    std::fs::write(&p, old).unwrap();
    let back: PlantSummary = summary::read(&p).unwrap();
    assert!(back.final_velocity[0].is_nan());
}

// ---- item 7 -------------------------------------------------------------------------------

/// After a logger restart the report's commands are those of both loggers' segments (the
/// first logger, killed, left no summary but its rows).
#[test]
fn the_report_counts_the_commands_of_every_logger() {
    let dir = Scratch::new("cmdcount");
    let inst = instance("cmdcount");
    let out = dir.path().join("runs");
    let run = Guarded::spawn(&mut loop_run(&exe(), &inst, "3s", &out));
    let i = Instance::new(&inst).unwrap();
    wait_running(&i, Role::Plant);
    let pid = wait_running(&i, Role::Logger);
    std::thread::sleep(Duration::from_millis(1000));
    unsafe { libc::kill(pid, libc::SIGKILL) };
    let o = run.wait(T);
    assert!(o.status.success(), "{}", stderr(&o));
    let rd = run_dir_in(&out);
    let mut with_command = 0u64;
    for seg in fuzzyloop_engine::log_segments(&rd).unwrap() {
        let rows: Vec<fuzzyloop_engine::LogRow<1>> = fuzzyloop_engine::read_log(&seg).unwrap();
        with_command += rows.iter().filter(|r| r.command.is_some()).count() as u64;
    }
    let r = report_of(&out);
    assert!(r.logged.loggers >= 2, "{:?}", r.logged);
    assert!(with_command > 2000, "{with_command}");
    assert_eq!(r.logged.commands, with_command, "{:?}", r.logged);
}

// ---- item 8 -------------------------------------------------------------------------------

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .unwrap()
}

/// The HTTP status line of a WebSocket upgrade to `path` with extra `headers`.
fn upgrade(port: u16, path: &str, headers: &str) -> String {
    let mut s = TcpStream::connect(("127.0.0.1", port)).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    // A refusing server may already have answered and closed: a failed write is not the
    // test's failure, the status line read below decides.
    let _ = write!(
        s,
        "GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n{headers}\r\n"
    );
    let mut buf = [0u8; 512];
    let n = s.read(&mut buf).unwrap_or(0);
    String::from_utf8_lossy(&buf[..n])
        .lines()
        .next()
        .unwrap_or("")
        .to_string()
}

fn start_live(inst: &str, port: u16, extra: &[&str]) -> Guarded {
    let g = Guarded::spawn(
        Command::new(exe())
            .args(["live", "--instance", inst, "--duration", "40s"])
            .args(["--port", &port.to_string()])
            .args(extra),
    );
    // Ready when its accept thread serves: a request that is not an upgrade is closed by the
    // view. A probe that only connected (as this did before) waits in the listen backlog while
    // the view still opens its iceoryx2 ports, and is then taken as a client ahead of the
    // test's own connections, holding one of --max-clients' slots for a moment: the
    // client-limit test then saw its fourth idle connection refused and its fifth admitted.
    let start = Instant::now();
    loop {
        assert!(start.elapsed() < T, "live view not serving");
        if let Ok(mut s) = TcpStream::connect(("127.0.0.1", port)) {
            s.set_read_timeout(Some(T)).unwrap();
            let _ = s.write_all(b"GET / HTTP/1.1\r\nHost: localhost\r\n\r\n");
            if s.read_to_end(&mut Vec::new()).is_ok() {
                break;
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    // The probe's slot is given back just after the view closes it.
    std::thread::sleep(Duration::from_millis(200));
    g
}

/// A web page's origin is refused (a browser sends it); loopback pages, listed origins and
/// clients without an Origin are served.
#[test]
fn the_live_view_refuses_foreign_origins() {
    let inst = instance("origin");
    let port = free_port();
    let live = start_live(&inst, port, &["--allow-origin", "https://app.foxglove.dev"]);
    assert!(upgrade(port, "/", "Origin: https://evil.example\r\n").contains(" 403"));
    assert!(upgrade(port, "/", "").contains(" 101"));
    assert!(upgrade(port, "/", "Origin: http://localhost:3000\r\n").contains(" 101"));
    assert!(upgrade(port, "/", "Origin: https://app.foxglove.dev\r\n").contains(" 101"));
    live.signal(libc::SIGTERM);
    live.wait(T);
}

/// Half-open connections are closed after the handshake timeout, connections beyond
/// --max-clients get 503 at once, and the view serves again once they are gone.
#[test]
fn the_live_view_bounds_half_open_connections_and_clients() {
    let inst = instance("halfopen");
    let port = free_port();
    let live = start_live(&inst, port, &["--max-clients", "4"]);
    let idle: Vec<TcpStream> = (0..4)
        .map(|_| TcpStream::connect(("127.0.0.1", port)).unwrap())
        .collect();
    std::thread::sleep(Duration::from_millis(300));
    let fifth = upgrade(port, "/", "");
    assert!(
        fifth.contains(" 503"),
        "a fifth client is refused: {fifth:?}"
    );
    // Each idle one is closed by the view within the handshake timeout (5 s).
    let start = Instant::now();
    for mut s in idle {
        s.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
        let mut b = [0u8; 16];
        let n = s.read(&mut b).unwrap_or(0);
        assert_eq!(n, 0, "closed without a reply");
    }
    assert!(
        start.elapsed() < Duration::from_secs(15),
        "{:?}",
        start.elapsed()
    );
    std::thread::sleep(Duration::from_millis(200));
    assert!(upgrade(port, "/", "").contains(" 101"), "served again");
    live.signal(libc::SIGTERM);
    let o = live.wait(T);
    assert!(o.status.success(), "{}", stderr(&o));
}

/// A non-loopback bind needs a token; with one, a client without it gets 401.
#[test]
fn a_non_loopback_live_view_needs_a_token() {
    let inst = instance("token");
    let port = free_port();
    let o = run(
        Command::new(exe()).args([
            "live",
            "--instance",
            &inst,
            "--duration",
            "5s",
            "--bind",
            "0.0.0.0",
            "--port",
            &port.to_string(),
        ]),
        T,
    );
    assert!(!o.status.success());
    assert!(stderr(&o).contains("--token"), "{}", stderr(&o));
    let live = start_live(&inst, port, &["--bind", "0.0.0.0", "--token", "s3cret"]);
    assert!(upgrade(port, "/", "").contains(" 401"));
    assert!(upgrade(port, "/?token=wrong", "").contains(" 401"));
    assert!(upgrade(port, "/?token=s3cret", "").contains(" 101"));
    assert!(upgrade(port, "/", "Authorization: Bearer s3cret\r\n").contains(" 101"));
    live.signal(libc::SIGTERM);
    live.wait(T);
}

// ---- item 9 -------------------------------------------------------------------------------

/// A role handed the config by its sha256 refuses a file with other content; the report's
/// hash is that of the config the roles ran.
#[test]
fn a_swapped_config_is_refused_by_the_roles() {
    let dir = Scratch::new("swap");
    let inst = instance("swap");
    let out = dir.path().join("runs");
    let o = run(&mut loop_run(&exe(), &inst, "1s", &out), T);
    assert!(o.status.success(), "{}", stderr(&o));
    let rd = run_dir_in(&out);
    let text = std::fs::read_to_string(rd.join("config.toml")).unwrap();
    let r = report_of(&out);
    let sha = fuzzyloop_services::common::sha256_hex(text.as_bytes());
    assert_eq!(r.config_sha256, sha);
    // The swap: another config under the same name, the role started with the run's hash.
    let swapped = write(
        dir.path(),
        "config.toml",
        &text.replace("duration = 1.0", "duration = 2.0"),
    );
    let o = run(
        role_cmd("logger")
            .args(["--instance", &inst, "--config"])
            .arg(&swapped)
            .args(["--config-sha256", &sha, "--run-dir"])
            .arg(dir.path()),
        T,
    );
    assert!(!o.status.success());
    assert!(stderr(&o).contains("changed after"), "{}", stderr(&o));
}

/// A segment planted as a symlink to /dev/zero is refused, not read without end; the run
/// ends with an error that names it.
#[test]
fn a_symlinked_log_segment_is_refused_not_followed() {
    let dir = Scratch::new("symlink");
    let inst = instance("symlink");
    let out = dir.path().join("runs");
    let run = Guarded::spawn(&mut loop_run(&exe(), &inst, "2s", &out));
    let i = Instance::new(&inst).unwrap();
    wait_running(&i, Role::Plant);
    let rd = run_dir_in(&out);
    std::os::unix::fs::symlink("/dev/zero", rd.join("log-9.csv")).unwrap();
    let o = run.wait(T);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("log-9.csv") && stderr(&o).contains("symbolic link"),
        "{}",
        stderr(&o)
    );
}

/// A killed logger's newest segment is repaired, but a symlink planted as that segment is not
/// followed: its target is left as it was.
#[test]
fn the_repair_never_truncates_a_symlinks_target() {
    let dir = Scratch::new("repair");
    let inst = instance("repair");
    let out = dir.path().join("runs");
    let victim = write(
        dir.path(),
        "victim.txt",
        "keep me whole, no newline at the end",
    );
    let before = std::fs::read(&victim).unwrap();
    let run = Guarded::spawn(&mut loop_run(&exe(), &inst, "3s", &out));
    let i = Instance::new(&inst).unwrap();
    wait_running(&i, Role::Plant);
    let pid = wait_running(&i, Role::Logger);
    std::thread::sleep(Duration::from_millis(500));
    std::os::unix::fs::symlink(&victim, run_dir_in(&out).join("log-9.csv")).unwrap();
    unsafe { libc::kill(pid, libc::SIGKILL) };
    let o = run.wait(T);
    let _ = o;
    assert_eq!(
        std::fs::read(&victim).unwrap(),
        before,
        "the link's target was changed"
    );
}

// ---- item 6: every key ----------------------------------------------------------------------

/// Every numeric key of the effective config (`config print`), as (dotted key, TOML value).
fn numeric_keys() -> Vec<(String, toml::Value)> {
    let o = run_ok(Command::new(exe()).args(["config", "print"]), T);
    let v: toml::Value = toml::from_str(&String::from_utf8_lossy(&o.stdout)).unwrap();
    fn walk(prefix: &str, v: &toml::Value, out: &mut Vec<(String, toml::Value)>) {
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
            toml::Value::Integer(_) | toml::Value::Float(_) => out.push((prefix.into(), v.clone())),
            toml::Value::Array(a) if a.iter().all(|x| x.is_float() || x.is_integer()) => {
                out.push((prefix.into(), v.clone()))
            }
            _ => {}
        }
    }
    let mut out = Vec::new();
    walk("", &v, &mut out);
    out
}

/// The config with `key` set to `value` (written into the printed default config).
fn with_key(key: &str, value: toml::Value) -> String {
    let o = run_ok(Command::new(exe()).args(["config", "print"]), T);
    let mut v: toml::Value = toml::from_str(&String::from_utf8_lossy(&o.stdout)).unwrap();
    let mut t = &mut v;
    let parts: Vec<&str> = key.split('.').collect();
    for p in &parts[..parts.len() - 1] {
        t = t.get_mut(*p).unwrap();
    }
    t.as_table_mut()
        .unwrap()
        .insert(parts[parts.len() - 1].into(), value);
    toml::to_string(&v).unwrap()
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig { cases: 40, ..Default::default() })]
    /// Random values on random numeric keys: each config is either refused naming the key, or
    /// runs (a short run) and its report is written.
    #[test]
    fn every_key_is_refused_by_name_or_runs_with_a_report(
        pick in 0usize..1000,
        which in 0usize..12,
        int_like in proptest::bool::ANY,
    ) {
        let keys = numeric_keys();
        let (key, orig) = &keys[pick % keys.len()];
        let nasty = [1e308, -1e308, 1e-308, 0.0, -1.0, 1e9, f64::NAN, f64::INFINITY, -0.5, 3.0, 1e300, 65536.0];
        let x = nasty[which];
        let scalar = |x: f64| match orig {
            toml::Value::Integer(_) if int_like && x.is_finite() && x.abs() < 9e18 => toml::Value::Integer(x as i64),
            toml::Value::Array(a) if a.first().is_some_and(|v| v.is_integer()) && x.is_finite() && x.abs() < 9e18 => toml::Value::Integer(x as i64),
            _ => toml::Value::Float(x),
        };
        let value = match orig {
            toml::Value::Array(a) => toml::Value::Array(vec![scalar(x); a.len().max(1)]),
            _ => scalar(x),
        };
        let dir = Scratch::new("prop");
        let p = write(dir.path(), "c.toml", &with_key(key, value.clone()));
        let o = run(Command::new(exe()).args(["config", "check"]).arg(&p), T);
        if o.status.success() {
            let out = dir.path().join("runs");
            let r = run(loop_run(&exe(), &instance("prop"), "200ms", &out).arg("--config").arg(&p), T);
            let rd = run_dir_in(&out);
            proptest::prop_assert!(
                rd.join("report.json").exists(),
                "{key} = {value}: accepted, but the run wrote no report (exit {:?}): {}",
                r.status.code(),
                stderr(&r)
            );
            let _: RunReport = read_report(&rd.join("report.json"));
        } else {
            proptest::prop_assert_eq!(o.status.code(), Some(2), "{} = {}: {}", key, value, stderr(&o));
            // Named as the refused key, or in the rule of a key it is checked against
            // ("`plant.motor.friction.stiction` = 0.34: must be >= plant.motor.friction.coulomb (1e9)").
            proptest::prop_assert!(
                stderr(&o).contains(key.as_str()),
                "{key} = {value}: refused without naming the key: {}",
                stderr(&o)
            );
        }
    }
}
