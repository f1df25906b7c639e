//! Helpers for tests that start the real executable and its roles: unique instance names,
//! scratch directories, children with a hard timeout that are killed on drop, shared-memory
//! checks.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

/// `artifact` (an executable or library in the target directory), made sure of by
/// `cargo test --workspace --no-run` in this test's profile: the README's test command, which
/// builds the workspace's executables, examples and C libraries (each such package has an
/// integration test). Under that command everything is already built, so this is cargo's
/// up-to-date check (a second or two). A test file run alone builds only its package, and a
/// `cargo build -p …` has its own feature set, which recompiles part of the dependencies
/// (4 min 43 s for the bridge on a warm tree): the workspace's feature set is the one that is
/// already built. Once per test process; panics, naming the artifact, if it is still missing.
pub fn workspace_built(artifact: &Path) {
    static BUILT: std::sync::OnceLock<()> = std::sync::OnceLock::new();
    BUILT.get_or_init(|| {
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let mut args = vec!["test", "--workspace", "--no-run", "--quiet"];
        let release = bin("fuzzyloop")
            .parent()
            .is_some_and(|d| d.ends_with("release"));
        if release {
            args.push("--release");
        }
        let what = format!("cargo {}", args.join(" "));
        let st = Command::new(cargo)
            .args(&args)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .status()
            .unwrap_or_else(|e| panic!("{what}: {e}"));
        assert!(st.success(), "{what} failed");
    });
    assert!(
        artifact.exists(),
        "{} missing after `cargo test --workspace --no-run`",
        artifact.display()
    );
}

/// The one executable (CLI and the three processes).
pub fn bin(name: &str) -> PathBuf {
    match name {
        "fuzzyloop" => PathBuf::from(env!("CARGO_BIN_EXE_fuzzyloop")),
        other => panic!("unknown binary {other}: the roles are `role_cmd(\"plant\")` etc."),
    }
}

/// A command starting `role` (plant, controller, logger) the way `fuzzyloop run` and the
/// systemd units do: the fuzzyloop executable with argv[0] `fuzzyloop-<role>`.
pub fn role_cmd(role: &str) -> Command {
    use std::os::unix::process::CommandExt;
    assert!(
        ["plant", "controller", "logger"].contains(&role),
        "unknown role {role}"
    );
    let mut c = Command::new(bin("fuzzyloop"));
    c.arg0(format!("fuzzyloop-{role}"));
    c
}

/// A fresh instance name per call, so parallel tests never share services.
pub fn instance(tag: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!(
        "t{}-{tag}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    )
}

/// A scratch directory (removed on drop unless the test failed, to keep evidence).
pub struct Scratch(pub PathBuf);

impl Scratch {
    pub fn new(tag: &str) -> Self {
        let p = std::env::temp_dir().join(format!("fuzzyloop-test-{}", instance(tag)));
        std::fs::create_dir_all(&p).expect("create scratch dir");
        Scratch(p)
    }
    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// A child process killed on drop (so a failing test never leaves processes behind).
pub struct Guarded(pub Option<Child>);

impl Guarded {
    pub fn spawn(cmd: &mut Command) -> Self {
        Guarded(Some(
            cmd.stdin(Stdio::null())
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .expect("spawn"),
        ))
    }
    pub fn pid(&self) -> i32 {
        self.0.as_ref().map(|c| c.id() as i32).unwrap_or(-1)
    }
    pub fn signal(&self, sig: i32) {
        unsafe { libc::kill(self.pid(), sig) };
    }
    /// Wait with a hard timeout; panics (after killing) if it is exceeded.
    pub fn wait(mut self, timeout: Duration) -> Output {
        let mut child = self.0.take().expect("child");
        let start = Instant::now();
        loop {
            if child.try_wait().expect("try_wait").is_some() {
                return child.wait_with_output().expect("output");
            }
            if start.elapsed() > timeout {
                let _ = child.kill();
                let out = child.wait_with_output().expect("output");
                panic!(
                    "process timed out after {timeout:?}; stderr:\n{}",
                    String::from_utf8_lossy(&out.stderr)
                );
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

impl Drop for Guarded {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Run a command to completion under a hard timeout.
pub fn run(cmd: &mut Command, timeout: Duration) -> Output {
    Guarded::spawn(cmd).wait(timeout)
}

/// [`run`], asserting a zero exit; a failure shows both output streams.
pub fn run_ok(cmd: &mut Command, timeout: Duration) -> Output {
    let out = run(cmd, timeout);
    assert!(
        out.status.success(),
        "{cmd:?} failed ({}):\n{}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        stderr(&out)
    );
    out
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// iceoryx2 services of an instance still registered (must be none after a clean exit).
pub fn services_of(instance: &str) -> Vec<String> {
    fuzzyloop_ipc::Instance::new(instance)
        .expect("instance name")
        .services()
}

/// Wait until `path` exists (a readiness marker), with a hard timeout.
pub fn wait_for_file(path: &Path, timeout: Duration) {
    let start = Instant::now();
    while !path.exists() {
        assert!(
            start.elapsed() < timeout,
            "{} did not appear within {timeout:?}",
            path.display()
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

pub fn read_json(path: &Path) -> serde_json::Value {
    serde_json::from_str(
        &std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())),
    )
    .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The JSON report `fuzzyloop bench controllers --out DIR` wrote (`controllers-<stamp>.json`).
pub fn read_bench_controllers_json(out: &Path) -> serde_json::Value {
    let json = std::fs::read_dir(out)
        .unwrap_or_else(|e| panic!("{}: {e}", out.display()))
        .flatten()
        .map(|e| e.path())
        .find(|p| p.extension().is_some_and(|e| e == "json"))
        .unwrap_or_else(|| panic!("no controllers-*.json in {}", out.display()));
    read_json(&json)
}

/// A run's `report.json` as the typed report: the file must match `RunReport`, and a test
/// reading a renamed field fails to compile.
pub fn read_report(path: &Path) -> fuzzyloop::report::RunReport {
    fuzzyloop::report::RunReport::read(path).unwrap_or_else(|e| panic!("{e:#}"))
}

/// True when running as root (tests that mount or boot namespaces need it).
pub fn is_root() -> bool {
    // SAFETY: geteuid has no preconditions.
    unsafe { libc::geteuid() == 0 }
}

/// True when `cmd` is on PATH.
pub fn have(cmd: &str) -> bool {
    Command::new("sh")
        .args(["-c", &format!("command -v {cmd} >/dev/null 2>&1")])
        .status()
        .map(|s| s.success())
        .unwrap_or(false)
}

/// Rows of a HIL log identical to the offline run required before the first miss. One: every
/// row, misses included, is checked bit for bit by [`replay_hil_log`] (the closed-loop replay
/// of the recorded schedule), so the loss-free prefix only has to exist. A longer minimum was a
/// timing assertion in disguise: under the suite's load the 6-joint chain's first miss came at
/// k = 1 (CI, 2026-12-17), and its replay still reproduced all 2000 rows.
pub const MIN_IDENTICAL_ROWS_RT: usize = 1;
/// See [`MIN_IDENTICAL_ROWS_RT`].
pub const MIN_IDENTICAL_ROWS_BEST_EFFORT: usize = 1;

/// The HIL log of a run equals the offline loop (same config, no losses) in state and command
/// columns until its first counted miss (row k's state depends on commands 0..k−1; the first
/// flagged row is the first that may differ), and that prefix is long enough. Returns it.
pub fn assert_identical_until_first_miss<const N: usize>(
    cfg: &fuzzyloop_config::ValidConfig,
    log: &[fuzzyloop_engine::LogRow<N>],
    real_time: bool,
) -> usize {
    use fuzzyloop_engine::{simulate_loop, MissSchedule};
    let sim = simulate_loop::<N>(cfg, cfg.controller.law, &MissSchedule::none()).expect("sim");
    assert_eq!(log.len(), sim.rows.len(), "one row per period");
    let missed = |r: &fuzzyloop_engine::LogRow<N>| {
        r.timing.expect("a HIL row has timing").plant_flags
            & fuzzyloop_samples::STATE_FLAG_COMMAND_MISSED
            != 0
    };
    let first_miss = log.iter().position(missed).unwrap_or(log.len());
    let mut identical = 0;
    for (h, s) in log.iter().zip(&sim.rows).take(first_miss) {
        assert_eq!((h.k, h.t), (s.k, s.t));
        // Shortest round-trip floats in the log: equal values are equal text.
        assert_eq!(h.state, s.state, "state at period {} differs from sim", h.k);
        assert_eq!(
            h.measured, s.measured,
            "measurement at period {} differs",
            h.k
        );
        if h.command.is_some() {
            assert_eq!(h.command, s.command, "command at period {} differs", h.k);
        }
        identical += 1;
    }
    println!(
        "n = {N}: bit-identical to sim for the first {identical} of {} periods",
        log.len()
    );
    let min = if real_time {
        MIN_IDENTICAL_ROWS_RT
    } else {
        println!("best effort (no SCHED_FIFO): requiring {MIN_IDENTICAL_ROWS_BEST_EFFORT} row(s)");
        MIN_IDENTICAL_ROWS_BEST_EFFORT
    };
    assert!(
        identical >= min,
        "only {identical} periods before the first miss: too few to show bit-identity"
    );
    identical
}

/// Replay a whole HIL log, misses included, through the engine's own nodes with
/// `fuzzyloop_replay` (what `fuzzyloop replay` runs): the log's schedule — which states the
/// controller answered and when, which commands reached the plant in time, which samples the
/// plant refused — drives the plant and controller nodes in closed loop, and every logged row
/// (state, measurement, command, plant flags, applied torque) must come out bit for bit. The
/// drive and sensor models may be on (seeded; the drive runs inside the plant node). Returns
/// the number of answered states replayed.
pub fn replay_hil_log<const N: usize>(
    cfg: &fuzzyloop_config::ValidConfig,
    log: &[fuzzyloop_engine::LogRow<N>],
) -> usize {
    let schedule = fuzzyloop_replay::Schedule::from_log(cfg, log).expect("the log's schedule");
    let run = fuzzyloop_replay::replay::<N>(cfg, &schedule).expect("replay");
    let v = fuzzyloop_replay::verify(log, &schedule, &run);
    assert!(v.identical(), "{}", v.line());
    println!("n = {N}: {}", v.line());
    let answered = log.iter().filter(|r| r.command.is_some()).count();
    assert!(
        answered > log.len() / 2,
        "controller answered only {answered} of {} states",
        log.len()
    );
    answered
}

/// `EXE run --quiet --no-plots --duration D --instance I --out OUT`: a short supervised run
/// of the three processes (more options may be appended).
pub fn loop_run(exe: &Path, instance: &str, duration: &str, out: &Path) -> Command {
    let mut c = Command::new(exe);
    c.args(["run", "--quiet", "--no-plots", "--duration", duration])
        .args(["--instance", instance, "--out"])
        .arg(out);
    c
}

/// The run directory `fuzzyloop run` made in `out` (the only directory there).
pub fn run_dir_in(out: &Path) -> PathBuf {
    std::fs::read_dir(out)
        .expect("run output directory")
        .flatten()
        .map(|e| e.path())
        // `latest` links to the same folder.
        .find(|p| p.is_dir() && !p.is_symlink())
        .expect("run dir")
}

/// A test whose prerequisite is missing: under `CI=true` that is a failure naming it (a
/// skipped test is not a pass, and .ci/run installs every prerequisite); elsewhere the test
/// prints "skipped: …" and the caller returns. Use as `if !ok { return skip("…") }`.
pub fn skip(prerequisite: &str) {
    if std::env::var("CI").is_ok_and(|v| v == "true" || v == "1") {
        panic!(
            "CI=true and a prerequisite of this test is missing: {prerequisite} (.ci/run installs it)"
        );
    }
    eprintln!("skipped: {prerequisite}");
}

/// The per-joint RMS figures of a summary (`rms_error_after_2s_per_joint` of report.json's
/// `tracking`, `rms_error_after_2s_per_joint_rad` of summary.json) for n joints: n finite,
/// positive values whose root mean square is the overall `rms` (the same rows per joint).
pub fn assert_rms_per_joint(per: &serde_json::Value, rms: f64, n: usize) -> Vec<f64> {
    let per: Vec<f64> = per
        .as_array()
        .unwrap_or_else(|| panic!("per-joint RMS: {per}"))
        .iter()
        .map(|v| v.as_f64().unwrap_or_else(|| panic!("per-joint RMS {v}")))
        .collect();
    assert_eq!(per.len(), n, "{per:?}");
    assert!(per.iter().all(|r| r.is_finite() && *r > 0.0), "{per:?}");
    let combined = (per.iter().map(|r| r * r).sum::<f64>() / n as f64).sqrt();
    assert!(
        (combined - rms).abs() <= 1e-12,
        "{per:?}: {combined} vs {rms}"
    );
    per
}
