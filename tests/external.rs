//! The user's own controller or plant in the loop (docs/interop.md "Writing a controller",
//! "Writing a plant"): `fuzzyloop run --controller external` / `--plant external` with the
//! shipped example peers as real processes over iceoryx2, each run in a private domain.
//!
//! - the Rust (`examples/pd_controller.rs`, crate fuzzyloop-client), C
//!   (`clients/c/examples/pd_controller.c`, built here with the machine's compiler against the
//!   peer helper fuzzyloop-client-c) and Python (`clients/python/examples/pd_controller.py`)
//!   PD controllers close the loop on the motor
//!   for 3 s and reach the baseline's RMS error over the same window (the PD is (5.5)
//!   rearranged: within 10 % of fuzzyloop's own baseline law simulated offline for the same
//!   3 s; the paper's ≈ 0.13 rad is the 10 s figure);
//! - the Python pendulum plant is driven by fuzzyloop's robust law for 3 s;
//! - an external controller killed mid-run puts the plant into the safe state, and a restarted
//!   one binds again;
//! - a second external controller is refused (one publisher per stream, the role's lock);
//! - a peer of the wrong n or sample version is refused with a message naming both, and a run
//!   whose peer never comes says so and exits 1.
//!
//! Needs python3 with `python3 -m pip install iceoryx2==0.10.0` (.ci/run installs it); without
//! it the Python tests fail naming that command.

mod common;

use common::{bin, read_json, read_report, run_dir_in, workspace_built, Guarded, Scratch};
use fuzzyloop::report::RunReport;
use fuzzyloop_config::{Config, LawKind};
use fuzzyloop_engine::{simulate_loop, MissSchedule};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

const PIP: &str = "python3 -m pip install iceoryx2==0.10.0";

fn client_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("clients/python")
}

fn require_bindings() {
    let out = Command::new("python3")
        .args(["-c", "import iceoryx2, sys; sys.exit(0)"])
        .output();
    match out {
        Ok(o) if o.status.success() => {}
        Ok(o) => panic!(
            "the Python peers need iceoryx2's Python bindings: run `{PIP}` ({})",
            String::from_utf8_lossy(&o.stderr)
                .lines()
                .last()
                .unwrap_or("")
        ),
        Err(e) => panic!("python3 is needed for the Python peers ({e}); then `{PIP}`"),
    }
}

/// The Rust example, built beside the fuzzyloop executable (`cargo test` builds examples; a
/// run of this file alone builds the workspace, once per test process through
/// `workspace_built`, and before a test starts the loop it joins: a build that has to
/// recompile took longer than the plant waits for its controller).
fn rust_example() -> PathBuf {
    let path = bin("fuzzyloop")
        .parent()
        .expect("target dir")
        .join("examples")
        .join("pd_controller");
    workspace_built(&path);
    path
}

/// The C example (`clients/c/examples/pd_controller.c`), built with the machine's C compiler
/// (`$CC`, else `cc`) against the peer helper's static library, the way clients/c/README.md
/// says: `cargo build --release -p fuzzyloop-client-c`, then `cc`. (The library is the one
/// `cargo test --workspace` builds for clients/c's own test, with the same build id as the
/// loop's processes, which the peer's join checks.)
fn c_example() -> PathBuf {
    // Built once per test process: tests run in parallel, and a second `cc -o` over the
    // binary while another test runs it fails with ETXTBSY.
    static BUILT: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    BUILT.get_or_init(build_c_example).clone()
}

fn build_c_example() -> PathBuf {
    let exe = bin("fuzzyloop");
    let release = exe.parent().expect("target dir");
    // Where `cargo test` leaves a dependency's libraries (clients/c/tests/exports.rs).
    let lib = release.join("deps").join("libfuzzyloop_client_c.a");
    workspace_built(&lib);
    let dir = release.join("examples");
    std::fs::create_dir_all(&dir).expect("examples dir");
    let out = dir.join("pd_controller_c");
    let c_dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("clients/c");
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let o = Command::new(&cc)
        .args([
            "-std=c11",
            "-O2",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-D_GNU_SOURCE",
            "-I",
        ])
        .arg(&c_dir)
        .arg(c_dir.join("examples/pd_controller.c"))
        .arg(&lib)
        .args(["-lpthread", "-ldl", "-lm", "-lrt", "-lgcc_s", "-o"])
        .arg(&out)
        .output()
        .unwrap_or_else(|e| {
            panic!("the C example needs a C compiler `{cc}` ({e}): `apt-get install gcc`")
        });
    ok(&o, &format!("{cc} clients/c/examples/pd_controller.c"));
    out
}

struct Bench {
    scratch: Scratch,
    root: PathBuf,
    out: PathBuf,
    inst: String,
}

impl Bench {
    fn new(tag: &str) -> Self {
        let scratch = Scratch::new(tag);
        let root = scratch.path().join("ipc");
        let out = scratch.path().join("runs");
        Self {
            root,
            out,
            inst: common::instance(tag),
            scratch,
        }
    }

    /// `fuzzyloop run <role flag> --duration D --json` in this bench's domain.
    fn run(&self, role: &[&str], duration: &str, extra: &[&str]) -> Guarded {
        let mut c = Command::new(bin("fuzzyloop"));
        c.args(["run", "--quiet", "--json", "--duration", duration])
            .args(role)
            .args(["--instance", &self.inst, "--out"])
            .arg(&self.out)
            .args(extra)
            .env("FUZZYLOOP_IPC_ROOT", &self.root);
        Guarded::spawn(&mut c)
    }

    fn peer(&self, program: &Path, python: bool, args: &[&str]) -> Guarded {
        let mut c = if python {
            let mut c = Command::new("python3");
            c.arg(program);
            c
        } else {
            Command::new(program)
        };
        c.args(["--instance", &self.inst])
            .args(args)
            .env("FUZZYLOOP_IPC_ROOT", &self.root);
        Guarded::spawn(&mut c)
    }

    fn report(&self) -> RunReport {
        read_report(&run_dir_in(&self.out).join("report.json"))
    }
}

fn ok(o: &Output, what: &str) {
    assert!(
        o.status.success(),
        "{what} failed ({}):\n{}\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        common::stderr(o)
    );
}

/// fuzzyloop's own baseline (5.5), simulated offline for `secs`: its RMS error after 2 s.
fn baseline_rms(secs: f64) -> f64 {
    let mut cfg = Config::default();
    cfg.timing.duration = fuzzyloop_config::from_seconds(secs).expect("a run length");
    let r = simulate_loop::<1>(
        &cfg.validated().expect("valid config"),
        LawKind::Baseline,
        &MissSchedule::none(),
    )
    .expect("sim");
    r.summary.rms_error_after_2s.expect("a period after 2 s")
}

/// The log has no NaN anywhere, and the robust law's diagnostics of an external law are 0.
fn log_is_clean(run_dir: &Path, external_law: bool) {
    let text = std::fs::read_to_string(run_dir.join("log.csv")).expect("log.csv");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    assert!(
        !text.contains("NaN") && !text.contains("inf"),
        "a NaN or inf in the log"
    );
    if external_law {
        let col = header
            .iter()
            .position(|h| *h == "rho_hat")
            .expect("rho_hat column");
        let mut rows = 0;
        for l in lines {
            let cells: Vec<&str> = l.split(',').collect();
            if let Some(v) = cells.get(col).filter(|v| !v.is_empty()) {
                assert_eq!(
                    v.parse::<f64>().expect("number"),
                    0.0,
                    "rho_hat of an external law"
                );
                rows += 1;
            }
        }
        // Every row the logger joined with a command was checked (not a vacuous pass).
        let l = read_json(&run_dir.join("logger.json"));
        let joined = l["rows"].as_u64().expect("rows")
            - l["rows_without_command"]
                .as_u64()
                .expect("rows_without_command");
        assert_eq!(rows, joined, "rows with a command");
        assert!(rows > 0, "no row with a command");
    }
}

fn closes_the_loop(tag: &str, program: &Path, python: bool) {
    let b = Bench::new(tag);
    let run = b.run(&["--controller", "external"], "3s", &[]);
    let peer = b.peer(program, python, &["--timeout", "60"]);
    let run_out = run.wait(Duration::from_secs(120));
    let peer_out = peer.wait(Duration::from_secs(60));
    ok(&run_out, "fuzzyloop run --controller external");
    ok(&peer_out, &format!("{}", program.display()));
    let r = b.report();
    assert_eq!(r.law, "external");
    assert_eq!(r.external.as_deref(), Some("controller"));
    assert_eq!(r.ticks, 3000);
    let rms = r
        .tracking
        .as_ref()
        .and_then(|t| t.rms_error_after_2s)
        .expect("an RMS error after 2 s");
    let base = baseline_rms(3.0);
    // Tolerance: 10 % of the offline baseline over the same window when the loop ran with
    // fewer than 1 % misses (the PD is the same law; a miss holds the last command, which the
    // offline run never does). A machine loaded by the whole suite can cost a few % of the
    // periods: then 25 %, and the misses are named.
    let misses = r.deadlines.misses;
    let tol = if misses < 30 { 0.10 } else { 0.25 };
    assert!(
        (rms - base).abs() <= tol * base,
        "{tag}: RMS {rms:.4} rad vs the baseline's {base:.4} rad (±{:.0} %); misses {misses}",
        tol * 100.0
    );
    log_is_clean(&run_dir_in(&b.out), true);
    eprintln!(
        "{tag}: RMS after 2 s {rms:.4} rad (baseline offline {base:.4}), misses {}, response p50 {} ns",
        r.deadlines.misses, r.latency_ns.response.p50
    );
    drop(b.scratch);
}

#[test]
fn rust_pd_controller_closes_the_loop() {
    closes_the_loop("ext-rust", &rust_example(), false);
}

#[test]
fn c_pd_controller_closes_the_loop() {
    closes_the_loop("ext-c", &c_example(), false);
}

/// The C helper's failures reach the C program as a code and a message that says what to do.
#[test]
fn the_c_example_without_a_plant_says_so_and_exits_1() {
    let b = Bench::new("ext-c-none");
    let o = b
        .peer(&c_example(), false, &["--timeout", "1", "--no-rt"])
        .wait(Duration::from_secs(30));
    assert_eq!(o.status.code(), Some(1), "{}", common::stderr(&o));
    let err = common::stderr(&o);
    assert!(
        err.contains("no plant published a state") && err.contains(&b.inst),
        "{err}"
    );
}

/// `fuzzyloop logger` and `fuzzyloop plant` started by hand serve the user's controller as
/// `run --controller external` does: the plant binds to it once, the loop runs its planned
/// periods on its commands, and the peer and both roles exit 0 at the plant's end of run.
#[test]
fn hand_started_logger_and_plant_serve_an_external_controller() {
    let b = Bench::new("ext-hand");
    let rd = b.scratch.path().join("roles");
    std::fs::create_dir_all(&rd).expect("run dir");
    let cfg = b.scratch.path().join("hand.toml");
    std::fs::write(&cfg, "[timing]\nduration = 3.0\n").expect("config");
    let role = |r: &str| {
        let mut c = common::role_cmd(r);
        c.args(["--instance", &b.inst, "--config"])
            .arg(&cfg)
            .arg("--run-dir")
            .arg(&rd)
            .env("FUZZYLOOP_IPC_ROOT", &b.root);
        Guarded::spawn(&mut c)
    };
    let example = rust_example();
    let logger = role("logger");
    common::wait_for_file(&rd.join("logger.ready"), Duration::from_secs(60));
    let plant = role("plant");
    let cfg_arg = cfg.display().to_string();
    let peer = b.peer(&example, false, &["--timeout", "60", "--config", &cfg_arg]);
    let plant_out = plant.wait(Duration::from_secs(120));
    let peer_out = peer.wait(Duration::from_secs(60));
    let logger_out = logger.wait(Duration::from_secs(60));
    ok(&plant_out, "fuzzyloop plant");
    ok(&peer_out, "pd_controller");
    ok(&logger_out, "fuzzyloop logger");
    let p: fuzzyloop_services::summary::PlantSummary =
        fuzzyloop_services::summary::read(&rd.join("plant.json")).expect("plant.json");
    assert_eq!(p.ticks, 3000, "{p:?}");
    assert_eq!(p.controller_binds, 1, "bound once, to the peer: {p:?}");
    assert_eq!(p.refused_sender_commands, 0, "{p:?}");
    // Every command the peer sent reached the log (how many came in time depends on the
    // machine: a VM with 8 ms stalls misses a third of the periods, with fuzzyloop's own
    // controller too).
    let sent: u64 = common::stderr(&peer_out)
        .split("pd_controller: ")
        .nth(1)
        .and_then(|t| t.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| {
            panic!(
                "no command count from the peer: {}",
                common::stderr(&peer_out)
            )
        });
    let l: serde_json::Value = read_json(&rd.join("logger.json"));
    assert_eq!(l["commands_received"].as_u64(), Some(sent), "{l}");
    assert_eq!(l["commands_lost"].as_u64(), Some(0), "{l}");
    assert!(sent > 0, "the peer sent no command");
    log_is_clean(&rd, true);
}

#[test]
fn python_pd_controller_closes_the_loop() {
    require_bindings();
    closes_the_loop(
        "ext-py",
        &client_dir().join("examples/pd_controller.py"),
        true,
    );
}

#[test]
fn python_pendulum_plant_is_driven_by_the_robust_law() {
    require_bindings();
    let b = Bench::new("ext-plant");
    let run = b.run(&["--plant", "external"], "3s", &[]);
    let plant = b.peer(
        &client_dir().join("examples/pendulum_plant.py"),
        true,
        &["--duration", "3", "--timeout", "60"],
    );
    let run_out = run.wait(Duration::from_secs(120));
    let plant_out = plant.wait(Duration::from_secs(90));
    ok(&plant_out, "pendulum_plant.py");
    ok(&run_out, "fuzzyloop run --plant external");
    let r = b.report();
    assert_eq!(r.law, "robust");
    assert_eq!(r.external.as_deref(), Some("plant"));
    assert_eq!(r.ticks, 3000, "states of the Python plant in the log");
    let rms = r
        .tracking
        .as_ref()
        .and_then(|t| t.rms_error_after_2s)
        .expect("RMS");
    eprintln!(
        "pendulum: RMS after 2 s {rms:.4} rad, misses {}, response p50 {} ns",
        r.deadlines.misses, r.latency_ns.response.p50
    );
    // The robust law on a plant it does not know (gravity, damping): it tracks the 1 rad sine
    // to well within a tenth of its amplitude.
    assert!(rms < 0.1, "pendulum RMS {rms} rad");
    log_is_clean(&run_dir_in(&b.out), false);
}

/// Wait until the log has at least `rows` rows (the loop runs).
fn wait_rows(out: &Path, rows: usize, timeout: Duration) {
    let start = Instant::now();
    loop {
        let n = std::fs::read_dir(out)
            .ok()
            .and_then(|mut d| d.find_map(|e| e.ok().map(|e| e.path()).filter(|p| p.is_dir())))
            .and_then(|d| std::fs::read_to_string(d.join("log.csv")).ok())
            .map(|t| t.lines().count())
            .unwrap_or(0);
        if n >= rows {
            return;
        }
        assert!(
            start.elapsed() < timeout,
            "only {n} log rows after {timeout:?}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn a_killed_external_controller_means_safe_state_and_a_restarted_one_binds() {
    let ex = rust_example();
    let b = Bench::new("ext-kill");
    let run = b.run(&["--controller", "external"], "8s", &[]);
    let first = b.peer(&ex, false, &["--timeout", "60"]);
    wait_rows(&b.out, 1500, Duration::from_secs(60));
    first.signal(libc::SIGKILL);
    let _ = first.wait(Duration::from_secs(10));
    // Longer than rt.watchdog_periods (10 ms): the plant enters the safe state.
    std::thread::sleep(Duration::from_millis(300));
    let second = b.peer(&ex, false, &["--timeout", "60"]);
    let run_out = run.wait(Duration::from_secs(120));
    let second_out = second.wait(Duration::from_secs(60));
    ok(&run_out, "fuzzyloop run --controller external");
    ok(&second_out, "the restarted pd_controller");
    let r = b.report();
    assert!(
        r.deadlines.safe_state_entries >= 1,
        "no safe state after the kill: {:?}",
        r.deadlines
    );
    let plant = read_json(&run_dir_in(&b.out).join("plant.json"));
    assert_eq!(
        plant["controller_binds"], 2,
        "the restarted controller bound: {plant}"
    );
    assert_eq!(r.ticks, 8000);
}

#[test]
fn a_second_external_controller_is_refused() {
    require_bindings();
    let ex = rust_example();
    let b = Bench::new("ext-two");
    let run = b.run(&["--controller", "external"], "4s", &[]);
    let first = b.peer(&ex, false, &["--timeout", "60"]);
    wait_rows(&b.out, 500, Duration::from_secs(60));
    // Another Rust client: the instance's controller role is taken.
    let second = b
        .peer(&ex, false, &["--timeout", "5"])
        .wait(Duration::from_secs(30));
    assert!(!second.status.success(), "a second Rust controller ran");
    let e = common::stderr(&second);
    assert!(e.contains("already has a running controller"), "{e}");
    // A Python one: the command stream already has its one publisher.
    let py = b
        .peer(
            &client_dir().join("examples/pd_controller.py"),
            true,
            &["--timeout", "5"],
        )
        .wait(Duration::from_secs(30));
    assert!(!py.status.success(), "a second (Python) controller ran");
    let e = common::stderr(&py);
    assert!(e.contains("already has its publisher"), "{e}");
    let run_out = run.wait(Duration::from_secs(120));
    ok(&run_out, "fuzzyloop run");
    ok(&first.wait(Duration::from_secs(30)), "the first controller");
    let r = b.report();
    assert_eq!(r.ticks, 4000);
    let plant = read_json(&run_dir_in(&b.out).join("plant.json"));
    assert_eq!(plant["controller_binds"], 1, "{plant}");
}

#[test]
fn a_peer_of_another_n_or_version_is_refused_naming_both_and_the_run_says_none_came() {
    require_bindings();
    let ex = rust_example();
    let b = Bench::new("ext-n");
    let run = b.run(
        &["--controller", "external"],
        "3s",
        &["--peer-timeout", "8s"],
    );
    // n = 2 against the motor's n = 1.
    let two = b
        .peer(&ex, false, &["--dof", "2", "--timeout", "5"])
        .wait(Duration::from_secs(30));
    assert!(
        !two.status.success(),
        "an n = 2 controller joined an n = 1 loop"
    );
    let e = common::stderr(&two);
    assert!(
        e.contains("n = 1, sample version 2") && e.contains("n = 2"),
        "the message names both n: {e}"
    );
    // Sample version 3 against 2.
    let v3 = b
        .peer(
            &client_dir().join("examples/pd_controller.py"),
            true,
            &["--sample-version", "3", "--timeout", "5"],
        )
        .wait(Duration::from_secs(30));
    assert!(!v3.status.success(), "a version-3 controller joined");
    let e = common::stderr(&v3);
    assert!(
        e.contains("sample version 2") && e.contains("sample version 3"),
        "the message names both versions: {e}"
    );
    // No valid controller came: the run says so and exits 1.
    let run_out = run.wait(Duration::from_secs(60));
    assert_eq!(
        run_out.status.code(),
        Some(1),
        "{}",
        common::stderr(&run_out)
    );
    let e = common::stderr(&run_out);
    assert!(e.contains("no external controller connected"), "{e}");
}

#[test]
fn a_run_whose_external_plant_never_comes_says_so() {
    let b = Bench::new("ext-noplant");
    let out = b
        .run(&["--plant", "external"], "3s", &["--peer-timeout", "2s"])
        .wait(Duration::from_secs(60));
    assert_eq!(out.status.code(), Some(1), "{}", common::stderr(&out));
    let e = common::stderr(&out);
    assert!(e.contains("no external plant connected"), "{e}");
}

/// `bench controllers` (deliverable 4's measurement) runs the built-in, the Rust and the Python
/// controller in one invocation and reports each one's response and misses (a smoke run: the
/// figures are for a quiet machine, docs/interop.md "Measuring an external controller").
#[test]
fn bench_controllers_runs_builtin_rust_c_and_python() {
    require_bindings();
    let ex = rust_example();
    let cex = c_example();
    let b = Bench::new("ext-bench");
    let out = b.scratch.path().join("bench");
    let py = client_dir().join("examples/pd_controller.py");
    let mut c = Command::new(bin("fuzzyloop"));
    c.args(["bench", "controllers", "--duration", "1s", "--rounds", "1"])
        .args(["--controller", "builtin"])
        .arg("--controller")
        .arg(format!("rust={}", ex.display()))
        .arg("--controller")
        .arg(format!("c={}", cex.display()))
        .arg("--controller")
        .arg(format!("python=python3 {}", py.display()))
        .arg("--out")
        .arg(&out)
        .env("FUZZYLOOP_IPC_ROOT", &b.root);
    let o = common::run(&mut c, Duration::from_secs(180));
    ok(&o, "fuzzyloop bench controllers");
    let v = common::read_bench_controllers_json(&out);
    let cs = v["controllers"].as_array().expect("controllers");
    let labels: Vec<&str> = cs.iter().filter_map(|c| c["label"].as_str()).collect();
    assert_eq!(labels, ["builtin", "rust", "c", "python"]);
    for c in cs {
        assert_eq!(c["rounds"][0]["ticks"], 1000, "{c}");
        assert!(c["response_p50_ns"].as_u64() > Some(0), "{c}");
    }
    let table = String::from_utf8_lossy(&o.stdout);
    assert!(
        table.contains("| rust |") && table.contains("| c |") && table.contains("| python |"),
        "{table}"
    );
    eprintln!("{table}");
}

/// A contender that exits before it joins (a wrong build, a bad option) is named with its exit
/// status and the first lines of its output, not only "no external controller connected".
#[test]
fn bench_controllers_says_why_a_controller_never_joined() {
    let b = Bench::new("ext-bench-dead");
    let out = b.scratch.path().join("bench");
    let script = b.scratch.path().join("dead.sh");
    std::fs::write(&script, "#!/bin/sh\necho refused by design >&2\nexit 7\n").expect("script");
    std::fs::set_permissions(&script, std::os::unix::fs::PermissionsExt::from_mode(0o755))
        .expect("chmod");
    let mut c = Command::new(bin("fuzzyloop"));
    c.args(["bench", "controllers", "--duration", "1s", "--rounds", "1"])
        .arg("--controller")
        .arg(format!("dead={}", script.display()))
        .arg("--out")
        .arg(&out)
        .env("FUZZYLOOP_IPC_ROOT", &b.root);
    let o = common::run(&mut c, Duration::from_secs(120));
    assert_eq!(o.status.code(), Some(1), "{}", common::stderr(&o));
    let err = common::stderr(&o);
    assert!(
        err.contains("round 1, dead: the controller exited (exit status: 7) before it joined")
            && err.contains("refused by design"),
        "{err}"
    );
}

/// A peer is bound by the wire contract (n, sample version, sample types), not by fuzzyloop's
/// commit: the Rust example of another build closes the loop (docs/interop.md: "the loop's own
/// processes require it, a client need not"). FUZZYLOOP_BUILD_ID gives the peer another build
/// id without building twice.
#[test]
fn a_peer_of_another_fuzzyloop_build_joins() {
    let b = Bench::new("ext-otherbuild");
    let example = rust_example();
    let run = b.run(&["--controller", "external"], "2s", &[]);
    let mut c = Command::new(example);
    c.args(["--instance", &b.inst, "--timeout", "60"])
        .env("FUZZYLOOP_IPC_ROOT", &b.root)
        .env("FUZZYLOOP_BUILD_ID", "0.0.1+a-users-own-checkout");
    let peer = Guarded::spawn(&mut c);
    let run_out = run.wait(Duration::from_secs(120));
    let peer_out = peer.wait(Duration::from_secs(60));
    ok(&run_out, "fuzzyloop run --controller external");
    ok(&peer_out, "pd_controller of another build");
    let r = b.report();
    assert_eq!(r.ticks, 2000);
    assert_eq!(r.external.as_deref(), Some("controller"));
}
