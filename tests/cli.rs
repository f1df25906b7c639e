//! The CLI as a user runs it: `sim` writes CSV, PNG and JSON; `config print` round-trips;
//! `run` reports from the typed summaries and the log; `status` reads a running loop; exit
//! codes are those of the processes (2 for a bad config, 1 otherwise).

mod common;

use common::*;
use fuzzyloop_services::summary::{self, ControllerSummary, LoggerSummary, PlantSummary};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

const T: Duration = Duration::from_secs(60);

#[test]
fn sim_writes_csv_plots_and_summary() {
    let dir = Scratch::new("sim");
    let out = run(
        Command::new(bin("fuzzyloop"))
            .args(["sim", "--out"])
            .arg(dir.path()),
        T,
    );
    assert!(out.status.success(), "{}", stderr(&out));
    for f in [
        "baseline.csv",
        "robust.csv",
        "robust_states.png",
        "robust_error_friction.png",
        "robust_bounds.png",
        "baseline_states.png",
        "summary.json",
    ] {
        let p = dir.path().join(f);
        let min = if f.ends_with(".json") { 100 } else { 1000 };
        assert!(
            p.metadata().map(|m| m.len() > min).unwrap_or(false),
            "{f} missing or tiny"
        );
    }
    let png = std::fs::read(dir.path().join("robust_states.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let csv = std::fs::read_to_string(dir.path().join("robust.csv")).unwrap();
    assert_eq!(csv.lines().count(), 10_001);
    assert!(csv.starts_with(&format!("{}\n", fuzzyloop_engine::log_header::<1>(false))));
    // The one log reader reads the simulator's log back.
    let rows = fuzzyloop_engine::read_log::<1>(&dir.path().join("robust.csv")).unwrap();
    assert_eq!(rows.len(), 10_000);
    assert!(rows
        .iter()
        .all(|r| r.command.is_some() && r.timing.is_none()));
    let s = read_json(&dir.path().join("summary.json"));
    let rms = s["robust"]["rms_error_after_2s_rad"].as_f64().unwrap();
    assert!(rms > 0.0 && rms <= 3.5e-3, "{rms}");
    // The same figure from the rows read back (serde_json's default float parsing may be one
    // ulp off the shortest round-trip text it reads, so not bit for bit here).
    let from_rows = fuzzyloop_engine::RunSummary::from_rows(&rows)
        .rms_error_after_2s
        .unwrap();
    assert!(
        (from_rows - rms).abs() <= 1e-15 * rms,
        "{from_rows} vs {rms}"
    );
    assert_eq!(s["robust"]["periods_after_2s"].as_u64(), Some(8000));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("baseline / robust RMS error"), "{stdout}");
}

#[test]
fn config_print_feeds_back_into_the_same_run() {
    let dir = Scratch::new("cfg");
    let printed = run(Command::new(bin("fuzzyloop")).args(["config", "print"]), T);
    assert!(printed.status.success());
    let path = dir.path().join("printed.toml");
    std::fs::write(&path, &printed.stdout).unwrap();
    let parsed = fuzzyloop_config::Config::load(&path).unwrap().0;
    assert_eq!(
        parsed,
        fuzzyloop_config::ValidConfig::default().into_inner()
    );
    // Same run, same bytes.
    let a = dir.path().join("a");
    let b = dir.path().join("b");
    assert!(run(
        Command::new(bin("fuzzyloop"))
            .args(["sim", "--no-plots", "--controller", "robust", "--out"])
            .arg(&a),
        T
    )
    .status
    .success());
    assert!(run(
        Command::new(bin("fuzzyloop"))
            .args(["sim", "--no-plots", "--controller", "robust", "--config"])
            .arg(&path)
            .arg("--out")
            .arg(&b),
        T
    )
    .status
    .success());
    assert_eq!(
        std::fs::read(a.join("robust.csv")).unwrap(),
        std::fs::read(b.join("robust.csv")).unwrap()
    );
}

/// `config keys` is the reference of every key (meaning, unit, default, bound); `config print
/// --explain` is the same config with those as comments, and still the same config.
#[test]
fn config_keys_and_print_explain_document_every_key() {
    let dir = Scratch::new("cfgkeys");
    let all = run(Command::new(bin("fuzzyloop")).args(["config", "keys"]), T);
    assert!(all.status.success(), "{}", stderr(&all));
    let text = String::from_utf8_lossy(&all.stdout);
    for (key, shown) in [
        (
            "controller.robust.rho_w",
            "(number, default 0.5, 0 ..= 1e6)",
        ),
        (
            "controller.robust.freeze_adaptation_on_miss",
            "(boolean, default true)",
        ),
        (
            "plant.motor.friction.sigma1",
            "(number, default 0.6, 0 ..= 1e6)",
        ),
        (
            "plant.arm.friction[].kind",
            "(one of lugre | viscous_coulomb, default \"lugre\")",
        ),
    ] {
        assert!(
            text.contains(&format!("{key}  {shown}")),
            "{key} {shown} not in:\n{text}"
        );
    }
    // sigma1 is two things, and says which.
    assert!(text.contains("Not the controller's σ1") && text.contains("Not the plant's LuGre σ1"));
    // A prefix narrows it to whole segments; an unknown one is a usage error.
    let robust = run(
        Command::new(bin("fuzzyloop")).args(["config", "keys", "controller.robust"]),
        T,
    );
    let r = String::from_utf8_lossy(&robust.stdout);
    assert!(
        r.contains("controller.robust.delta1") && !r.lines().any(|l| l.starts_with("plant.")),
        "{r}"
    );
    let none = run(
        Command::new(bin("fuzzyloop")).args(["config", "keys", "plant.motorx"]),
        T,
    );
    assert_eq!(none.status.code(), Some(2));
    assert!(stderr(&none)
        .contains("no key is called or starts with `plant.motorx`; the tables are timing, plant"));

    let explained = run(
        Command::new(bin("fuzzyloop")).args([
            "config",
            "print",
            "--explain",
            "--config",
            "configs/arm.toml",
        ]),
        T,
    );
    assert!(explained.status.success(), "{}", stderr(&explained));
    let e = String::from_utf8_lossy(&explained.stdout);
    assert!(
        e.contains("# Link masses mᵢ [kg].\nmass = [6.5225, 2.0458]\n"),
        "{e}"
    );
    assert_eq!(
        e.matches("# One friction table per joint.").count(),
        1,
        "{e}"
    );
    let path = dir.path().join("explained.toml");
    std::fs::write(&path, explained.stdout.as_slice()).unwrap();
    assert_eq!(
        fuzzyloop_config::Config::load(&path).unwrap().0,
        fuzzyloop_config::Config::load(Path::new("configs/arm.toml"))
            .unwrap()
            .0,
        "the explained config is the same config"
    );
}

#[test]
fn roles_run_from_the_one_executable_with_their_own_options() {
    // As a human types it: `fuzzyloop plant --help` is the plant's own help.
    for (role, option) in [
        ("plant", "--forever"),
        ("controller", "--peer-grace"),
        ("logger", "--peer-grace"),
    ] {
        let out = run_ok(Command::new(bin("fuzzyloop")).args([role, "--help"]), T);
        let help = String::from_utf8_lossy(&out.stdout);
        assert!(
            help.contains(&format!("Usage: fuzzyloop {role} [OPTIONS]"))
                && help.contains(option)
                && help.contains("--run-dir"),
            "{role}: {help}"
        );
        // As `fuzzyloop run` and the units start it: argv[0] selects the role.
        let out = run_ok(role_cmd(role).arg("--help"), T);
        let help = String::from_utf8_lossy(&out.stdout);
        assert!(
            help.contains(&format!("Usage: fuzzyloop-{role} [OPTIONS]")) && help.contains(option),
            "fuzzyloop-{role}: {help}"
        );
        // A role's own parser rejects what it does not know, naming it.
        let out = run(role_cmd(role).arg("--bogus"), T);
        assert_eq!(out.status.code(), Some(2));
        assert!(stderr(&out).contains("--bogus"), "{}", stderr(&out));
    }
    // The version says which build this is (the build id the processes compare).
    let out = run_ok(Command::new(bin("fuzzyloop")).arg("--version"), T);
    let v = String::from_utf8_lossy(&out.stdout);
    assert!(v.contains(fuzzyloop_ipc::BUILD_ID), "{v}");
    let out = run_ok(role_cmd("controller").arg("--version"), T);
    let v = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        v.trim(),
        format!("fuzzyloop-controller {}", fuzzyloop_ipc::BUILD_ID)
    );
}

#[test]
fn run_starts_three_processes_named_like_separate_binaries() {
    // FUZZYLOOP_DURATION (documented in the README) is the default for --duration.
    let dir = Scratch::new("names");
    let inst = instance("names");
    let exe = std::fs::canonicalize(bin("fuzzyloop")).unwrap();
    let sup = Guarded::spawn(
        Command::new(bin("fuzzyloop"))
            .env("FUZZYLOOP_DURATION", "3s")
            .args(["run", "--quiet", "--no-plots", "--instance", &inst, "--out"])
            .arg(dir.path()),
    );
    let i = fuzzyloop_ipc::Instance::new(&inst).unwrap();
    let roles = [
        (
            fuzzyloop_ipc::Role::Logger,
            "fuzzyloop-logger",
            "fuzzyloop-logge",
        ),
        (
            fuzzyloop_ipc::Role::Controller,
            "fuzzyloop-controller",
            "fuzzyloop-contr",
        ),
        (
            fuzzyloop_ipc::Role::Plant,
            "fuzzyloop-plant",
            "fuzzyloop-plant",
        ),
    ];
    let start = std::time::Instant::now();
    let pids: Vec<i32> = roles
        .iter()
        .map(|(role, name, _)| loop {
            if let Some(pid) = i.running(*role) {
                break pid;
            }
            assert!(start.elapsed() < T, "{name} never came up");
            std::thread::sleep(Duration::from_millis(20));
        })
        .collect();
    for ((_, name, comm), pid) in roles.iter().zip(&pids) {
        // comm (top, ps -o comm, pgrep): the role's name, truncated by the kernel to 15 bytes.
        let c = std::fs::read_to_string(format!("/proc/{pid}/comm")).unwrap();
        assert_eq!(c.trim(), *comm, "comm of {name}");
        // argv[0] (ps -f, systemctl status): the full name, then the role's own options.
        let cmdline = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap();
        let argv: Vec<String> = cmdline
            .split(|&b| b == 0)
            .map(|a| String::from_utf8_lossy(a).into_owned())
            .collect();
        assert_eq!(argv[0], *name, "{argv:?}");
        assert!(argv.iter().any(|a| a == "--run-dir"), "{argv:?}");
        // …and it is the very executable the supervisor runs.
        let e = std::fs::read_link(format!("/proc/{pid}/exe")).unwrap();
        assert_eq!(e, exe, "{name}");
    }
    let out = sup.wait(T);
    assert!(out.status.success(), "{}", stderr(&out));
    let report = String::from_utf8_lossy(&out.stdout);
    assert!(report.contains("3000 of 3000 planned"), "{report}");
}

#[test]
fn a_sim_shorter_than_2s_says_it_has_no_error_figure() {
    let dir = Scratch::new("short");
    let cfg = dir.path().join("short.toml");
    std::fs::write(&cfg, "[timing]\nduration = 1.5\n").unwrap();
    let out = run_ok(
        Command::new(bin("fuzzyloop"))
            .args(["sim", "--no-plots", "--config"])
            .arg(&cfg)
            .arg("--out")
            // A folder of its own: sim refuses one that holds the config file.
            .arg(dir.path().join("out")),
        T,
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("RMS error after 2 s: none (no period at t >= 2 s in 1500 periods)"),
        "{stdout}"
    );
    assert!(!stdout.contains("NaN"), "{stdout}");
    assert!(!stdout.contains("baseline / robust"), "{stdout}");
    let s = read_json(&dir.path().join("out").join("summary.json"));
    for law in ["baseline", "robust"] {
        assert!(s[law]["rms_error_after_2s_rad"].is_null(), "{}", s[law]);
        assert_eq!(s[law]["periods_after_2s"].as_u64(), Some(0));
        assert_eq!(s[law]["periods"].as_u64(), Some(1500));
    }
}

#[test]
fn a_bad_config_exits_2_like_the_processes_other_errors_1() {
    let dir = Scratch::new("exit");
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "[controller.robust]\ndelta1 = 0.0\n").unwrap();
    let fl = || {
        let mut c = Command::new(bin("fuzzyloop"));
        c.current_dir(dir.path());
        c
    };
    for args in [
        vec!["config", "check"],
        vec!["config", "print", "--config"],
        vec!["sim", "--no-plots", "--config"],
        vec!["run", "--quiet", "--config"],
        vec!["bench", "jitter", "--config"],
    ] {
        let out = run(fl().args(&args).arg(&bad), T);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", stderr(&out));
        assert!(
            stderr(&out).contains("controller.robust.delta1"),
            "{args:?}: {}",
            stderr(&out)
        );
    }
    // The value error names the file and the line, as a parse error does.
    let out = run(fl().args(["config", "check"]).arg(&bad), T);
    assert!(
        stderr(&out).contains(&format!(
            "{} line 2: `controller.robust.delta1`",
            bad.display()
        )),
        "{}",
        stderr(&out)
    );
    // Comment lines count: the line is the one in the editor.
    std::fs::write(
        &bad,
        "[controller.robust]\n# a comment\nbounds = \"known\"\nrho_w = -1.0\n",
    )
    .unwrap();
    let out = run(fl().args(["config", "check"]).arg(&bad), T);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("line 4"), "{}", stderr(&out));
    std::fs::write(&bad, "[controller.robust]\ndelta1 = 0.0\n").unwrap();
    // config check knows this machine: a CPU beyond the online ones is valid but warned.
    let many = dir.path().join("cpu.toml");
    std::fs::write(&many, "[rt]\nplant_cpu = 4096\n").unwrap();
    let out = run_ok(fl().args(["config", "check"]).arg(&many), T);
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("valid, but 1 warning(s) for this machine"),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    assert!(
        stderr(&out).contains("`rt.plant_cpu` = 4096: this machine has"),
        "{}",
        stderr(&out)
    );
    // The plant says the same for the same file (one loader).
    let out = run(role_cmd("plant").arg("--config").arg(&bad), T);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    // An override is validated by the same loader: a bad instance name is a config error.
    let out = run(fl().args(["run", "--quiet", "--instance", "no/slash"]), T);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("ipc.instance"), "{}", stderr(&out));
    let out = run(
        fl().args(["run", "--quiet", "--instance", "no/slash"])
            .env("FUZZYLOOP_DURATION", "-1s"),
        T,
    );
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("invalid duration"),
        "{}",
        stderr(&out)
    );
    // A missing file is a config error too (it names the file).
    let out = run(fl().args(["sim", "--config", "/nonexistent/f.toml"]), T);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    // Anything else is 1: here, the status of an instance that does not run.
    let out = run(fl().args(["status", "--instance", &instance("none")]), T);
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("no running plant"),
        "{}",
        stderr(&out)
    );
    // `run --help` says so.
    let out = run_ok(fl().args(["run", "--help"]), T);
    let help = String::from_utf8_lossy(&out.stdout);
    assert!(
        help.contains("Exit status: 0") && help.contains("FUZZYLOOP_DURATION"),
        "{help}"
    );
}

/// The only run directory under `out`.
fn run_dir_in(out: &Path) -> PathBuf {
    let dirs: Vec<PathBuf> = std::fs::read_dir(out)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        // `latest` is a link to the same folder.
        .filter(|p| p.is_dir() && !p.is_symlink())
        .collect();
    assert_eq!(dirs.len(), 1, "{dirs:?}");
    dirs[0].clone()
}

/// The report line starting with `label` (after the two-space indent).
fn report_line<'a>(report: &'a str, label: &str) -> &'a str {
    report
        .lines()
        .find(|l| l.starts_with(&format!("  {label}")))
        .unwrap_or_else(|| panic!("no line {label:?} in\n{report}"))
}

#[test]
fn the_run_report_is_the_typed_summaries_and_the_log_and_status_reads_the_live_loop() {
    let dir = Scratch::new("report");
    let inst = instance("report");
    let sup = Guarded::spawn(
        Command::new(bin("fuzzyloop"))
            .args([
                "run",
                "--quiet",
                "--duration",
                "4s",
                "--instance",
                &inst,
                "--out",
            ])
            .arg(dir.path()),
    );
    // While it runs: `status --json`, then the text form.
    let start = std::time::Instant::now();
    let status = loop {
        let out = run(
            Command::new(bin("fuzzyloop")).args(["status", "--json", "--instance", &inst]),
            T,
        );
        if out.status.success() {
            let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
            if v["ticks"].as_u64().unwrap_or(0) > 0 {
                break v;
            }
        }
        assert!(start.elapsed() < T, "no status: {}", stderr(&out));
        std::thread::sleep(Duration::from_millis(100));
    };
    assert_eq!(status["dof"].as_u64(), Some(1), "{status}");
    assert_eq!(status["planned_ticks"].as_u64(), Some(4000), "{status}");
    assert_eq!(status["safe_state"].as_bool(), Some(false), "{status}");
    assert!(status["quantiles"]
        .as_str()
        .unwrap()
        .contains("upper edges"));
    for h in ["response_ns", "wakeup_ns"] {
        let q: Vec<u64> = ["p50", "p99", "p99_9", "max"]
            .iter()
            .map(|k| status[h][*k].as_u64().unwrap())
            .collect();
        assert!(q.windows(2).all(|w| w[0] <= w[1]), "{h}: {status}");
        assert!(status[h]["count"].as_u64().unwrap() > 0, "{h}: {status}");
    }
    let text = run_ok(
        Command::new(bin("fuzzyloop")).args(["status", "--instance", &inst]),
        T,
    );
    let text = String::from_utf8_lossy(&text.stdout);
    assert!(
        text.contains("of 4000  deadline misses") && text.contains("response latency  p50 <= "),
        "{text}"
    );

    let out = sup.wait(T);
    assert!(out.status.success(), "{}", stderr(&out));
    let report = String::from_utf8_lossy(&out.stdout);
    let run_dir = run_dir_in(dir.path());
    let plant: PlantSummary = summary::read(&run_dir.join("plant.json")).unwrap();
    let ctrl: ControllerSummary = summary::read(&run_dir.join("controller.json")).unwrap();
    let logger: LoggerSummary = summary::read(&run_dir.join("logger.json")).unwrap();
    let rows = fuzzyloop_engine::read_log::<1>(&run_dir.join("log.csv")).unwrap();
    assert_eq!(rows.len() as u64, logger.rows);
    let s = fuzzyloop_engine::RunSummary::from_rows(&rows);

    assert_eq!(
        report_line(&report, "ticks"),
        format!("  ticks                 {} of 4000 planned", plant.ticks)
    );
    assert_eq!(
        report_line(&report, "tracking RMS error"),
        format!(
            "  tracking RMS error    {:.4e} rad after 2 s ({} periods)",
            s.rms_error_after_2s.unwrap(),
            s.periods_after_2s
        )
    );
    assert_eq!(
        report_line(&report, "refused samples"),
        format!(
            "  refused samples       plant: 0 commands (header 0, non-finite 0, not its controller 0), controller: {} states (header {}, stale {}, off-clock {}, catching up {}, not its plant 0), logger: {} commands; non-finite states answered with u = 0: 0; wake-up floods (slept to the deadline): {} periods",
            ctrl.refused_header + ctrl.refused_stale + ctrl.refused_off_clock + ctrl.catching_up,
            ctrl.refused_header,
            ctrl.refused_stale,
            ctrl.refused_off_clock,
            ctrl.catching_up,
            logger.refused_commands,
            plant.wakeup_flood_periods
        )
    );
    assert_eq!(
        report_line(&report, "drive/integrator"),
        format!(
            "  drive/integrator      {} periods at the drive limit, {} over the substep budget, 0 plant faults",
            plant.drive_limited_periods, plant.substep_budget_periods
        )
    );
    assert_eq!(
        report_line(&report, "samples logged"),
        format!(
            "  samples logged        states {} of {} published (lost {}), commands {} (lost {}), rows {}",
            logger.rows,
            plant.states_published,
            plant.states_published - logger.rows,
            logger.commands_received,
            logger.commands_lost,
            logger.rows
        )
    );
    assert!(
        report_line(&report, "loop allocations").starts_with(&format!(
            "  loop allocations      plant {}, controller {} ",
            plant.loop_allocations, ctrl.loop_allocations
        ))
    );
    assert_eq!(
        report_line(&report, "log"),
        format!(
            "  log                   {}",
            run_dir.join("log.csv").display()
        )
    );
    for png in [
        "run_tracking.png",
        "run_latency.png",
        "run_states.png",
        "run_friction.png",
    ] {
        let p = run_dir.join(png);
        assert!(report.contains(&p.display().to_string()), "{report}");
        assert!(
            p.metadata().map(|m| m.len() > 1000).unwrap_or(false),
            "{png}"
        );
    }
}

#[test]
fn a_run_shorter_than_2s_says_it_has_no_error_figure() {
    let dir = Scratch::new("shortrun");
    let inst = instance("shortrun");
    let out = run_ok(&mut loop_run(&bin("fuzzyloop"), &inst, "1s", dir.path()), T);
    let report = String::from_utf8_lossy(&out.stdout);
    assert!(
        report_line(&report, "tracking RMS error")
            .starts_with("  tracking RMS error    none: no period after 2 s"),
        "{report}"
    );
    assert!(!report.contains("NaN"), "{report}");
}
