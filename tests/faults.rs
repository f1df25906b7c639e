//! Faults a skeptical user provokes, each against the real executable over real iceoryx2:
//! foreign publishers, a second controller, crashed peers (SIGKILL), restarts, races of two
//! supervisors, and what the log and the summaries say afterwards. Every test asserts counts,
//! exit codes and log contents, not timings.

mod common;

use common::*;
use fuzzyloop_config::Config;
use fuzzyloop_engine::{read_log, LogRow};
use fuzzyloop_ipc::{Instance, PortsError, Role};
use fuzzyloop_samples::CommandSample;
use fuzzyloop_services::summary::{self, ControllerSummary, LoggerSummary, PlantSummary};
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

const T: Duration = Duration::from_secs(60);

fn exe() -> std::path::PathBuf {
    bin("fuzzyloop")
}

fn write_config(dir: &Path, text: &str) -> std::path::PathBuf {
    let p = dir.join("cfg.toml");
    std::fs::write(&p, text).unwrap();
    p
}

/// Start a supervised run in the background and wait until its plant ticks.
fn background_run(inst: &str, duration: &str, out: &Path, extra: &[&str]) -> Guarded {
    let g = Guarded::spawn(loop_run(&exe(), inst, duration, out).args(extra));
    let i = Instance::new(inst).unwrap();
    let start = Instant::now();
    while i.running(Role::Plant).is_none() {
        assert!(start.elapsed() < T, "the run's plant never started");
        std::thread::sleep(Duration::from_millis(10));
    }
    // The plant ticks once its controller is connected; give it a few periods.
    std::thread::sleep(Duration::from_millis(300));
    g
}

#[test]
fn a_foreign_process_cannot_publish_on_a_running_loops_streams() {
    let dir = Scratch::new("foreign");
    let inst = instance("foreign");
    let out = dir.path().join("runs");
    let run = background_run(&inst, "2s", &out, &[]);

    // The probe of the issue: a second publisher on the command service (u = 1e9, NaN, seq
    // k+1…k+1000, header 99) and a second publisher on the state service (fake x_{k+1}). Each
    // stream admits exactly one publisher, held by its owner: the ports cannot be created.
    let i = Instance::new(&inst).unwrap();
    let node = i.node(Role::Monitor).unwrap();
    match i.controller_ports::<1>(&node, Config::default().ipc.logger_buffer) {
        Err(PortsError::StreamTaken { service }) => {
            assert!(service.ends_with("/command"), "{service}")
        }
        Err(e) => panic!("expected StreamTaken for the command stream, got {e}"),
        Ok(_) => panic!("a second command publisher was admitted"),
    }
    match i.plant_ports::<1>(&node, Config::default().ipc.logger_buffer) {
        Err(PortsError::StreamTaken { service }) => {
            assert!(service.ends_with("/state"), "{service}")
        }
        Err(e) => panic!("expected StreamTaken for the state stream, got {e}"),
        Ok(_) => panic!("a second state publisher was admitted"),
    }
    let message = PortsError::StreamTaken {
        service: "x/command".into(),
    }
    .to_string();
    assert!(message.contains("exactly one"), "{message}");
    drop(node);

    let o = run.wait(T);
    assert!(o.status.success(), "{}", stderr(&o));
    let rd = run_dir_in(&out);
    let p: PlantSummary = summary::read(&rd.join("plant.json")).unwrap();
    let c: ControllerSummary = summary::read(&rd.join("controller.json")).unwrap();
    assert_eq!(p.refused_sender_commands, 0);
    assert_eq!(p.controller_binds, 1, "one controller, bound once");
    assert_eq!(c.refused_foreign, 0);
    assert_eq!(c.plant_restarts, 0);
    let rows: Vec<LogRow<1>> = read_log(&rd.join("log.csv")).unwrap();
    assert_eq!(
        rows.len() as u64,
        p.ticks,
        "one row per tick, no foreign row"
    );
}

/// The test process is the controller, twice over: controller A answers, then its port is
/// dropped and controller B takes the command stream while the plant still holds A's last
/// command. The plant refuses B (counted, flagged) until its watchdog puts it in the safe
/// state, then binds to B (a restarted controller) — and the logger joins no foreign row.
// Back in the default suite (issue 24 item 10). It was ignored because under the full suite's
// load 3 of ~9 runs saw controller B stop receiving states mid-run (after period ~1040) while
// the plant said nothing. Root cause: iceoryx2 0.10 sets SO_RCVTIMEO in whole µs, so the
// plant's event wait for a command, when woken within 1 µs of its deadline, had no timeout;
// the plant slept until a command event, and B (which answers only states) waited for a state.
// Fixed first by a 1 µs floor on the timeout, now by `fuzzyloop_ipc::wait_event` (ppoll, exact
// to the ns; crates/ipc/tests/event_wait.rs).
// Checked on 2026-12-18 at load average 8–10: with the floor reverted, 1 of 8 runs failed
// with "no states after 1083"; with it, 16 of 16 alone and 4 of 4 full `faults` binaries
// (every test in parallel) passed.
#[test]
fn the_plant_takes_commands_only_from_its_bound_controller() {
    let dir = Scratch::new("bind");
    let inst = instance("bind");
    // A long watchdog (1 s) so that B surely arrives before the safe state.
    let cfg = write_config(
        dir.path(),
        "[timing]\nduration = 3.0\n[rt]\nwatchdog_periods = 1000\n",
    );
    // The plant's stderr goes to a file, so that a failure below can show what it said.
    let plant_err = dir.path().join("plant.err");
    let plant = Guarded(Some(
        role_cmd("plant")
            .args(["--instance", &inst, "--config"])
            .arg(&cfg)
            .arg("--run-dir")
            .arg(dir.path())
            .stdin(std::process::Stdio::null())
            .stdout(std::process::Stdio::null())
            .stderr(std::fs::File::create(&plant_err).unwrap())
            .spawn()
            .unwrap(),
    ));
    let i = Instance::new(&inst).unwrap();
    let node = i.node(Role::Monitor).unwrap();
    let buf = Config::default().ipc.logger_buffer;
    let answer_until = |ports: &fuzzyloop_ipc::ControllerPorts<1>, until: u64| -> u64 {
        let start = Instant::now();
        let mut last = 0;
        loop {
            assert!(
                start.elapsed() < Duration::from_secs(10),
                "no states after {last}; the plant said:\n{}",
                std::fs::read_to_string(&plant_err).unwrap_or_default()
            );
            ports.wait_state_event(Duration::from_millis(20));
            while let Some((s, _)) = ports.try_receive_state().unwrap() {
                let mut c = CommandSample::<1>::zeroed(s.header.seq);
                c.command = [0.01];
                c.header.t_publish_ns = fuzzyloop_rt::now_ns();
                ports.publish_command(c).unwrap();
                last = s.header.seq;
            }
            if last >= until {
                return last;
            }
        }
    };
    let a = i.controller_ports::<1>(&node, buf).unwrap();
    let k_a = answer_until(&a, 200);
    drop(a);
    let b = i.controller_ports::<1>(&node, buf).unwrap();
    let k_b = answer_until(&b, 2900);
    assert!(k_b > k_a);
    // Keep answering until the plant finishes.
    let o = plant.wait(T);
    assert!(o.status.success(), "{}", stderr(&o));
    drop(b);
    let p: PlantSummary = summary::read(&dir.path().join("plant.json")).unwrap();
    assert!(
        p.refused_sender_commands > 0,
        "B's commands before the safe state must be refused: {p:?}"
    );
    assert_eq!(
        p.controller_binds, 2,
        "bound to A, then to B after the safe state"
    );
    assert_eq!(p.safe_state_entries, 1);
    assert!(
        p.refused_sender_commands <= 1000,
        "refused only until the safe state (watchdog 1000 periods): {}",
        p.refused_sender_commands
    );
}

#[test]
fn controller_and_logger_notice_a_killed_plant_and_exit() {
    let dir = Scratch::new("deadplant");
    let inst = instance("deadplant");
    let start_role = |role: &str| {
        Guarded::spawn(
            role_cmd(role)
                .args(["--instance", &inst, "--run-dir"])
                .arg(dir.path()),
        )
    };
    let logger = start_role("logger");
    wait_for_file(&dir.path().join("logger.ready"), T);
    let ctrl = start_role("controller");
    wait_for_file(&dir.path().join("controller.ready"), T);
    let plant = Guarded::spawn(
        role_cmd("plant")
            .args(["--instance", &inst, "--forever", "--run-dir"])
            .arg(dir.path()),
    );
    wait_for_file(&dir.path().join("plant.ready"), T);
    std::thread::sleep(Duration::from_millis(500));
    plant.signal(libc::SIGKILL);
    let killed = Instant::now();
    let c = ctrl.wait(Duration::from_secs(20));
    let l = logger.wait(Duration::from_secs(20));
    let bounded = killed.elapsed();
    // ipc.peer_timeout = 0.5 s: both notice within a few timeouts (the bound of the issue's
    // "> 60 s" probe; a hard limit, not a latency figure).
    assert!(bounded < Duration::from_secs(10), "took {bounded:?}");
    for (role, o) in [("controller", &c), ("logger", &l)] {
        assert_eq!(o.status.code(), Some(1), "{role}: {}", stderr(o));
        assert!(stderr(o).contains("died"), "{role}: {}", stderr(o));
    }
    let cs: ControllerSummary = summary::read(&dir.path().join("controller.json")).unwrap();
    assert!(cs.error.as_deref().unwrap_or("").contains("died"));
    let ls: LoggerSummary = summary::read(&dir.path().join("logger.json")).unwrap();
    let rows: Vec<LogRow<1>> = read_log(&dir.path().join("log.csv")).unwrap();
    assert_eq!(
        rows.len() as u64,
        ls.rows,
        "whole rows, as the summary says"
    );
    assert!(ls.rows > 100);
    // Nothing is left that blocks the instance: a new run starts and finishes.
    let out = dir.path().join("runs");
    let o = run(&mut loop_run(&exe(), &inst, "1s", &out), T);
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn a_restarted_controller_joins_the_running_plant_without_a_transient() {
    let dir = Scratch::new("ctrlrestart");
    let inst = instance("ctrlrestart");
    let args = |role: &str, sub: &str| {
        let d = dir.path().join(sub);
        std::fs::create_dir_all(&d).unwrap();
        let mut c = role_cmd(role);
        c.args(["--instance", &inst, "--run-dir"]).arg(d);
        c
    };
    let logger = Guarded::spawn(&mut args("logger", "l"));
    wait_for_file(&dir.path().join("l/logger.ready"), T);
    let ctrl = Guarded::spawn(&mut args("controller", "c1"));
    wait_for_file(&dir.path().join("c1/controller.ready"), T);
    let plant = Guarded::spawn(args("plant", "p").args(["--duration", "5s"]));
    wait_for_file(&dir.path().join("p/plant.ready"), T);
    std::thread::sleep(Duration::from_millis(1500));
    ctrl.signal(libc::SIGKILL);
    drop(ctrl);
    // Restart it (as systemd would, after RestartSec): the plant is in its safe state by now.
    std::thread::sleep(Duration::from_millis(300));
    let ctrl2 = Guarded::spawn(&mut args("controller", "c2"));
    let p = plant.wait(T);
    assert!(p.status.success(), "{}", stderr(&p));
    let c2 = ctrl2.wait(T);
    assert!(c2.status.success(), "{}", stderr(&c2));
    let l = logger.wait(T);
    assert!(l.status.success(), "{}", stderr(&l));

    let cs: ControllerSummary = summary::read(&dir.path().join("c2/controller.json")).unwrap();
    assert_eq!(cs.joins, 1, "the second controller joined a running plant");
    let ps: PlantSummary = summary::read(&dir.path().join("p/plant.json")).unwrap();
    assert_eq!(ps.controller_binds, 2);
    assert!(ps.safe_state_entries >= 1);
    let rows: Vec<LogRow<1>> = read_log(&dir.path().join("l/log.csv")).unwrap();
    // After the second controller's first command: no transient. In normal tracking |q̇|
    // stays below 1.3 rad/s; the old controller's restart drove it to 10.5 rad/s.
    // The gap the kill left: the first run of ≥ 100 periods without a command (single
    // deadline misses are shorter), the plant holding its safe state; then the second
    // controller's first command.
    let mut run_len = 0usize;
    let mut first_new = None;
    for (i, r) in rows.iter().enumerate().skip(1000) {
        if r.command.is_none() {
            run_len += 1;
        } else if run_len >= 100 {
            first_new = Some(i);
            break;
        } else {
            run_len = 0;
        }
    }
    let first_new = first_new.expect("a gap of >= 100 periods (the kill), then commands again");
    // The start itself (the first 0.5 s): what the join makes bumpless. Later, the fresh
    // controller re-adapts from ρ0, ε0 as at a run's start (its estimates are not handed
    // over), which can show a stick-slip event like the first seconds of any run.
    let window = &rows[first_new..(first_new + 500).min(rows.len())];
    let peak = window
        .iter()
        .map(|r| r.state.qdot[0].abs())
        .fold(0.0, f64::max);
    let later = rows[first_new..]
        .iter()
        .map(|r| r.state.qdot[0].abs())
        .fold(0.0, f64::max);
    println!(
        "restart at period {first_new}: peak |qdot| {peak:.3} rad/s in the 0.5 s after it, {later:.3} rad/s until the end"
    );
    assert!(
        peak < 2.0,
        "transient after the restart: |qdot| peaked at {peak} rad/s"
    );
}

/// Issue 25, item 5: plant (SCHED_FIFO 80) and controller (79) on one CPU, the controller
/// SIGKILLed and restarted beside the running plant, three times. With one CPU as the
/// default this test's single-restart sibling once hung the plant for 60 s. The plant must
/// keep its period through every restart: all its ticks within the run's time, never far
/// behind its clock, its waits for the missing commands ending at their deadlines, and
/// every restarted controller joined.
#[test]
fn controllers_restarted_on_the_plants_cpu_never_stall_the_plant() {
    if !is_root() {
        return skip("root: SCHED_FIFO priorities on a shared CPU (rt.require)");
    }
    const RESTARTS: usize = 3;
    let dir = Scratch::new("onecpu");
    let inst = instance("onecpu");
    let cfg = write_config(
        dir.path(),
        "[rt]\nplant_cpu = 0\ncontroller_cpu = 0\nrequire = true\n",
    );
    let args = |role: &str, sub: &str| {
        let d = dir.path().join(sub);
        std::fs::create_dir_all(&d).unwrap();
        let mut c = role_cmd(role);
        c.args(["--instance", &inst, "--config"])
            .arg(&cfg)
            .arg("--run-dir")
            .arg(d);
        c
    };
    let logger = Guarded::spawn(&mut args("logger", "l"));
    wait_for_file(&dir.path().join("l/logger.ready"), T);
    let mut ctrl = Guarded::spawn(&mut args("controller", "c0"));
    wait_for_file(&dir.path().join("c0/controller.ready"), T);
    let plant = Guarded::spawn(args("plant", "p").args(["--duration", "6s"]));
    wait_for_file(&dir.path().join("p/plant.ready"), T);
    for i in 1..=RESTARTS {
        std::thread::sleep(Duration::from_millis(1000));
        ctrl.signal(libc::SIGKILL);
        drop(ctrl);
        std::thread::sleep(Duration::from_millis(300));
        ctrl = Guarded::spawn(&mut args("controller", &format!("c{i}")));
    }
    // A hung plant takes 60 s more than its 6 s; T is 60 s.
    let p = plant.wait(T);
    assert!(p.status.success(), "{}", stderr(&p));
    let c = ctrl.wait(T);
    assert!(c.status.success(), "{}", stderr(&c));
    let l = logger.wait(T);
    assert!(l.status.success(), "{}", stderr(&l));

    let ps: PlantSummary = summary::read(&dir.path().join("p/plant.json")).unwrap();
    assert_eq!(ps.ticks, 6000, "{ps:?}");
    assert_eq!(
        ps.controller_binds,
        1 + RESTARTS as u64,
        "every restarted controller bound"
    );
    assert!(
        ps.wall_time_s < 6.5,
        "the plant took {} s for its 6 s: it stalled",
        ps.wall_time_s
    );
    let rows: Vec<LogRow<1>> = read_log(&dir.path().join("l/log.csv")).unwrap();
    let behind_ms = rows
        .iter()
        .filter_map(|r| r.timing.as_ref())
        .map(|t| t.t_wake_ns.saturating_sub(t.t_tick_ns) as f64 / 1e6)
        .fold(0.0, f64::max);
    println!(
        "one CPU, {RESTARTS} controller restarts: {} ticks in {:.3} s, {} misses, at most {behind_ms:.1} ms behind the clock",
        ps.ticks, ps.wall_time_s, ps.deadline_misses
    );
    assert!(
        behind_ms < 200.0,
        "the plant fell {behind_ms} ms behind its clock"
    );
    // Without its controller the plant waits for a command until each deadline: a wait that
    // ends late (the socket's jiffy timeout, 4–10 ms at HZ = 250) leaves ticks to run back to
    // back. About 1000 such ticks in this run before the waits were made exact; since then
    // 46 in stop 31's CI and 223 in a clean-clone `.ci/run` of 2026-12-21 (the other tests of
    // this binary run beside it on the same CPUs): the bound sits well below the regression.
    assert!(
        ps.overdue_ticks <= 500,
        "{} ticks ran late without sleeping: the plant's waits overslept its deadlines",
        ps.overdue_ticks
    );
}

#[test]
fn two_runs_of_one_instance_never_both_run() {
    let dir = Scratch::new("race");
    for trial in 0..3 {
        let inst = instance("race");
        let outs = [
            dir.path().join(format!("a{trial}")),
            dir.path().join(format!("b{trial}")),
        ];
        // 3 s each: long enough that the two surely overlap, however late one starts.
        let a = Guarded::spawn(&mut loop_run(&exe(), &inst, "3s", &outs[0]));
        let b = Guarded::spawn(&mut loop_run(&exe(), &inst, "3s", &outs[1]));
        let (oa, ob) = (a.wait(T), b.wait(T));
        let ok = [oa.status.success(), ob.status.success()];
        assert_eq!(
            ok.iter().filter(|&&s| s).count(),
            1,
            "trial {trial}: exactly one run may run:\n--- a:\n{}\n--- b:\n{}",
            stderr(&oa),
            stderr(&ob)
        );
        let loser = if ok[0] { &ob } else { &oa };
        assert!(
            stderr(loser).contains("already"),
            "the refused run says why: {}",
            stderr(loser)
        );
        let winner = if ok[0] { &outs[0] } else { &outs[1] };
        let rd = run_dir_in(winner);
        let c: ControllerSummary = summary::read(&rd.join("controller.json")).unwrap();
        let p: PlantSummary = summary::read(&rd.join("plant.json")).unwrap();
        assert!(
            c.states_received <= p.states_published,
            "one plant per controller"
        );
    }
}

#[test]
fn a_killed_logger_is_restarted_and_every_state_is_accounted_for() {
    let dir = Scratch::new("loggerkill");
    let inst = instance("loggerkill");
    let out = dir.path().join("runs");
    let run = Guarded::spawn(Command::new(exe()).args([
        "run",
        "--no-plots",
        "--duration",
        "3s",
        "--instance",
        &inst,
        "--out",
        out.to_str().unwrap(),
    ]));
    let i = Instance::new(&inst).unwrap();
    let start = Instant::now();
    let pid = loop {
        if let (Some(p), Some(_)) = (i.running(Role::Logger), i.running(Role::Plant)) {
            break p;
        }
        assert!(start.elapsed() < T, "no logger");
        std::thread::sleep(Duration::from_millis(10));
    };
    std::thread::sleep(Duration::from_millis(1000));
    unsafe { libc::kill(pid, libc::SIGKILL) };
    let o = run.wait(T);
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        o.status.success(),
        "the healthy loop runs on: {}\n{text}",
        stderr(&o)
    );
    assert!(text.contains("restarted"), "the report says so:\n{text}");
    let rd = run_dir_in(&out);
    let p: PlantSummary = summary::read(&rd.join("plant.json")).unwrap();
    assert_eq!(p.ticks, 3000, "the loop was not stopped");
    let first: Vec<LogRow<1>> = read_log(&rd.join("log.csv")).unwrap();
    let second: Vec<LogRow<1>> = read_log(&rd.join("log-2.csv")).unwrap();
    assert!(!first.is_empty() && !second.is_empty());
    // Every state is in a file or counted lost, exactly: the files hold consecutive seqs,
    // the gap between them is what nobody logged.
    for rows in [&first, &second] {
        for w in rows.windows(2) {
            assert_eq!(w[1].k, w[0].k + 1, "no gap inside a file");
        }
    }
    let gap = second[0].k - first.last().unwrap().k - 1;
    let logged = (first.len() + second.len()) as u64;
    assert_eq!(
        logged + gap,
        p.states_published,
        "logged + lost = published"
    );
    let l2: LoggerSummary = summary::read(&rd.join("logger-2.json")).unwrap();
    assert_eq!(l2.first_state_seq, Some(second[0].k));
    assert_eq!(
        l2.states_lost, 0,
        "the new logger lost nothing after it began"
    );
    assert!(
        text.contains(&format!("published (lost {gap})")),
        "the report's loss is the real gap {gap}:\n{text}"
    );
}

/// The probe "…sends seq k+1 … k+1000": the test is the controller and sends, with each
/// answer, commands for periods no state has reached. The plant never applies them; the logger
/// joins none of them into the log (each row's u is the answer to its own state).
#[test]
fn commands_for_future_periods_are_never_logged() {
    let dir = Scratch::new("future");
    let inst = instance("future");
    let cfg = write_config(dir.path(), "[timing]\nduration = 1.0\n");
    let start_role = |role: &str| {
        Guarded::spawn(
            role_cmd(role)
                .args(["--instance", &inst, "--config"])
                .arg(&cfg)
                .arg("--run-dir")
                .arg(dir.path()),
        )
    };
    let logger = start_role("logger");
    wait_for_file(&dir.path().join("logger.ready"), T);
    let plant = start_role("plant");
    let i = Instance::new(&inst).unwrap();
    let node = i.node(Role::Monitor).unwrap();
    let ports = i
        .controller_ports::<1>(&node, Config::default().ipc.logger_buffer)
        .unwrap();
    let mut future_sent = 0u64;
    let mut last = 0u64;
    let start = Instant::now();
    while last + 1 < 1000 {
        assert!(start.elapsed() < T, "the plant did not finish");
        ports.wait_state_event(Duration::from_millis(20));
        while let Some((s, _)) = ports.try_receive_state().unwrap() {
            let k = s.header.seq;
            last = k;
            let mut c = CommandSample::<1>::zeroed(k);
            c.command = [1e-3 * (k % 7) as f64];
            c.t_state_publish_ns = s.header.t_publish_ns;
            c.publish_index = k;
            c.header.t_publish_ns = fuzzyloop_rt::now_ns();
            ports.publish_command(c).unwrap();
            let mut f = CommandSample::<1>::zeroed(k + 1 + k % 1000);
            f.command = [4.0];
            // Its state is not out yet: whatever it quotes cannot be that state's time.
            f.t_state_publish_ns = s.header.t_publish_ns;
            f.publish_index = k;
            f.header.t_publish_ns = fuzzyloop_rt::now_ns();
            ports.publish_command(f).unwrap();
            future_sent += 1;
        }
    }
    let p = plant.wait(T);
    assert!(p.status.success(), "{}", stderr(&p));
    let l = logger.wait(T);
    assert!(l.status.success(), "{}", stderr(&l));
    drop(ports);
    let ls: LoggerSummary = summary::read(&dir.path().join("logger.json")).unwrap();
    // Every future command refused (a real command can add to the count only if this
    // non-real-time test process stalled past the logger's 100-period window).
    assert!(
        ls.refused_commands >= future_sent,
        "{} refused of {future_sent} future commands",
        ls.refused_commands
    );
    let rows: Vec<LogRow<1>> = read_log(&dir.path().join("log.csv")).unwrap();
    assert_eq!(rows.len(), 1000);
    for r in &rows {
        if let Some(c) = &r.command {
            assert_eq!(
                c.u[0],
                1e-3 * (r.k % 7) as f64,
                "row {} joined a foreign command",
                r.k
            );
        }
    }
}

#[test]
fn logging_dir_is_where_run_writes_and_an_unusable_one_is_a_clear_error() {
    let dir = Scratch::new("logdir");
    let inst = instance("logdir");
    let target = dir.path().join("custom-runs");
    let cfg = write_config(
        dir.path(),
        &format!("[logging]\ndir = {:?}\n", target.display().to_string()),
    );
    let o = run(
        Command::new(exe())
            .args([
                "run",
                "--quiet",
                "--no-plots",
                "--duration",
                "1s",
                "--instance",
                &inst,
            ])
            .arg("--config")
            .arg(&cfg),
        T,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(run_dir_in(&target).join("log.csv").exists());
    // A file where the directory should be: refused, naming the path.
    let blocker = dir.path().join("not-a-dir");
    std::fs::write(&blocker, "x").unwrap();
    let cfg = write_config(
        dir.path(),
        &format!("[logging]\ndir = {:?}\n", blocker.display().to_string()),
    );
    let o = run(
        Command::new(exe())
            .args(["run", "--quiet", "--duration", "1s", "--instance", &inst])
            .arg("--config")
            .arg(&cfg),
        T,
    );
    assert!(!o.status.success());
    assert!(stderr(&o).contains("not-a-dir"), "{}", stderr(&o));
}

/// After a root run, an unprivileged user's run works: each user has its own iceoryx2 domain
/// (/tmp/fuzzyloop-<uid>, prefix fl<uid>_), so root's files neither block nor expose it.
#[test]
fn an_unprivileged_run_after_a_root_run_works() {
    if !is_root() || !have("setpriv") {
        skip("needs root and setpriv to act as another user");
        return;
    }
    let dir = Scratch::new("multiuser");
    let inst = instance("multiuser");
    let o = run(
        &mut loop_run(&exe(), &inst, "1s", &dir.path().join("root")),
        T,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    // The executable and a writable output directory for uid 65534 (nobody).
    let out = dir.path().join("nobody");
    std::fs::create_dir_all(&out).unwrap();
    let bin_copy = dir.path().join("fuzzyloop");
    std::fs::copy(exe(), &bin_copy).unwrap();
    Command::new("chmod")
        .args(["-R", "a+rwX"])
        .arg(dir.path())
        .status()
        .unwrap();
    let mut c = Command::new("setpriv");
    c.args(["--reuid=65534", "--regid=65534", "--clear-groups", "--"])
        .arg(&bin_copy)
        .args(["run", "--quiet", "--no-plots", "--duration", "1s"])
        .args(["--instance", &inst, "--out"])
        .arg(&out)
        .env("HOME", dir.path());
    let o = run(&mut c, T);
    assert!(o.status.success(), "as nobody: {}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("SCHED_OTHER (best effort)"), "{text}");
    let meta = std::fs::metadata("/tmp/fuzzyloop-65534").unwrap();
    use std::os::unix::fs::{MetadataExt, PermissionsExt};
    assert_eq!(meta.uid(), 65534);
    assert_eq!(
        meta.permissions().mode() & 0o777,
        0o700,
        "private to its user"
    );
    // A directory of another user as the root is refused, naming it.
    let mut c = Command::new("setpriv");
    c.args(["--reuid=65534", "--regid=65534", "--clear-groups", "--"])
        .arg(&bin_copy)
        .args(["run", "--quiet", "--duration", "1s", "--instance", &inst])
        .env("FUZZYLOOP_IPC_ROOT", "/tmp/fuzzyloop-0");
    let o = run(&mut c, T);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("/tmp/fuzzyloop-0"), "{}", stderr(&o));
}

/// Issue 24 item 3: the user nobody runs a loop in a domain whose name claims another uid
/// (`/tmp/fuzzyloop-0<pid>`, as the probe's `/tmp/fuzzyloop-00`). Root's `status` and
/// `status --list` look only into root's own domain and the units': they neither show nor list
/// nobody's loop, and `FUZZYLOOP_IPC_ROOT` naming it is refused. Named with `--ipc-root`, it is
/// shown, and the lines say whose domain it is.
#[test]
fn root_sees_another_users_loop_only_in_a_domain_it_names() {
    if !is_root() || !have("setpriv") {
        skip("needs root and setpriv to act as another user");
        return;
    }
    let dir = Scratch::new("otherdomain");
    let inst = instance("otherdomain");
    let domain = std::path::PathBuf::from(format!("/tmp/fuzzyloop-0{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&domain);
    let bin_copy = dir.path().join("fuzzyloop");
    std::fs::copy(exe(), &bin_copy).unwrap();
    std::fs::create_dir_all(dir.path().join("out")).unwrap();
    run_ok(
        Command::new("chmod").args(["-R", "a+rwX"]).arg(dir.path()),
        T,
    );
    let mut c = Command::new("setpriv");
    c.args(["--reuid=65534", "--regid=65534", "--clear-groups", "--"])
        .arg(&bin_copy)
        .args(["run", "--quiet", "--no-plots", "--duration", "6s"])
        .args(["--instance", &inst, "--out"])
        .arg(dir.path().join("out"))
        .env("HOME", dir.path())
        .env("FUZZYLOOP_IPC_ROOT", &domain);
    let mut nobody = Guarded::spawn(&mut c);
    let status = |args: &[&str], env_root: Option<&Path>| {
        let mut c = Command::new(exe());
        c.arg("status").args(args).env_remove("FUZZYLOOP_IPC_ROOT");
        if let Some(r) = env_root {
            c.env("FUZZYLOOP_IPC_ROOT", r);
        }
        let o = run(&mut c, T);
        let out = String::from_utf8_lossy(&o.stdout).into_owned();
        (o.status.success(), format!("{out}{}", stderr(&o)), out)
    };
    let named = ["--ipc-root", domain.to_str().unwrap()];
    // Named: the instance is listed with its owner, once its plant runs.
    let start = Instant::now();
    let listed = loop {
        let (ok, text, out) = status(&[&["--list", "--json"][..], &named[..]].concat(), None);
        let v: serde_json::Value = serde_json::from_str(&out).unwrap_or_default();
        let plant = v.as_array().and_then(|a| {
            a.iter()
                .find(|e| e["instance"] == inst.as_str())
                .and_then(|e| e["pids"]["plant"].as_i64())
        });
        if let (true, Some(pid)) = (ok, plant) {
            break (pid, text);
        }
        let ended = nobody.0.as_mut().and_then(|c| c.try_wait().ok().flatten());
        if ended.is_some() || start.elapsed() > Duration::from_secs(20) {
            let o = nobody.wait(T);
            panic!(
                "nobody's loop never showed in its named domain: {text}\nnobody's run ({}): {}{}",
                o.status,
                String::from_utf8_lossy(&o.stdout),
                stderr(&o)
            );
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    let (plant_pid, text) = listed;
    assert!(
        text.contains("belongs to uid 65534") && text.contains("shown because you named it"),
        "the name's claim is flagged: {text}"
    );
    let (ok, text, _) = status(&[&["--list"][..], &named[..]].concat(), None);
    assert!(ok, "{text}");
    let line = text
        .lines()
        .find(|l| l.starts_with(inst.as_str()))
        .unwrap_or("");
    assert!(
        line.contains(&format!(
            "domain {} (owner nobody, uid 65534)",
            domain.display()
        )),
        "the line names whose domain: {text}"
    );
    let (ok, text, _) = status(&[&["--instance", &inst][..], &named[..]].concat(), None);
    assert!(ok, "named, its status is shown: {text}");
    assert!(
        text.contains("(owner nobody, uid 65534)"),
        "and says whose: {text}"
    );
    // Not named: root's own domain (and the units') only.
    for (args, env_root) in [
        (&["--list"][..], None),
        (&["--list", "--json"][..], None),
        (&["--instance", &inst][..], None),
        (&["--list"][..], Some(domain.as_path())),
        (&["--instance", &inst][..], Some(domain.as_path())),
    ] {
        let (ok, text, _) = status(args, env_root);
        assert!(
            !text.contains(&inst) || !ok,
            "status {args:?} (FUZZYLOOP_IPC_ROOT {env_root:?}) listed nobody's instance: {text}"
        );
        assert!(
            !text.contains(&format!("pid {plant_pid}"))
                && !text.contains(&format!("\"plant\": {plant_pid}"))
                && !text.contains("uid 65534)"),
            "status {args:?} (FUZZYLOOP_IPC_ROOT {env_root:?}) showed nobody's loop: {text}"
        );
        if args[0] == "--instance" {
            assert!(!ok, "no such instance in root's domains: {text}");
        }
        if env_root.is_some() {
            assert!(
                text.contains(domain.to_str().unwrap()),
                "the refused root is named: {text}"
            );
        }
    }
    let o = nobody.wait(T);
    assert!(o.status.success(), "nobody's run: {}", stderr(&o));
    let _ = std::fs::remove_dir_all(&domain);
}

/// The probe "iceoryx2's …global_mgmt is -rw-rw-rw-: an unprivileged user overwrote it and every
/// later start failed": a corrupted node counter of the domain is replaced and the loop starts;
/// one planted by another user is refused, naming the file and its owner. Each in a private
/// domain (its own root, so its own /dev/shm prefix), so no other test is disturbed.
#[test]
fn a_corrupted_node_counter_is_replaced_and_a_planted_one_is_named() {
    use std::os::unix::fs::PermissionsExt;
    let dir = Scratch::new("nodecounter");
    let root = dir.path().join("ipc");
    std::fs::create_dir(&root).unwrap();
    std::fs::set_permissions(&root, std::fs::Permissions::from_mode(0o700)).unwrap();
    let inst = instance("nodecounter");
    let run_in = |out: &str| {
        let mut c = loop_run(&exe(), &inst, "1s", &dir.path().join(out));
        c.env("FUZZYLOOP_IPC_ROOT", &root);
        run(&mut c, T)
    };
    let o = run_in("a");
    assert!(o.status.success(), "{}", stderr(&o));
    let prefix = fuzzyloop_ipc::Domain::at(&root).unwrap().prefix();
    let counters = || -> Vec<std::path::PathBuf> {
        std::fs::read_dir("/dev/shm")
            .unwrap()
            .flatten()
            .map(|e| e.path())
            .filter(|p| {
                let n = p.file_name().unwrap().to_string_lossy().into_owned();
                n.starts_with(&prefix) && n.ends_with(".global_mgmt")
            })
            .collect()
    };
    let found = counters();
    assert_eq!(found.len(), 1, "this domain's node counter: {found:?}");
    // Another user (or anything) truncates it: every node creation would fail.
    std::fs::OpenOptions::new()
        .write(true)
        .open(&found[0])
        .unwrap()
        .set_len(0)
        .unwrap();
    let o = run_in("b");
    assert!(o.status.success(), "repaired and ran: {}", stderr(&o));
    assert_eq!(
        std::fs::metadata(&counters()[0]).unwrap().len(),
        16,
        "a fresh counter"
    );
    let _ = std::fs::remove_file(&counters()[0]);
    if !is_root() {
        return;
    }
    // Planted by another user (uid 65534), and corrupt: refused with the file and the owner.
    let planted = found[0].clone();
    std::fs::write(&planted, b"").unwrap();
    std::os::unix::fs::chown(&planted, Some(65534), Some(65534)).unwrap();
    let o = run_in("c");
    let _ = std::fs::remove_file(&planted);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(
        e.contains(&planted.display().to_string()) && e.contains("uid 65534"),
        "{e}"
    );
}
