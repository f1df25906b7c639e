//! `fuzzyloop replay` and `fuzzyloop compare` on real runs of the three processes over real
//! iceoryx2: a run with misses injected by stopping the controller (SIGSTOP for 50 ms) is
//! reproduced bit for bit, for every plant model × law; what-ifs against `fuzzyloop sim`;
//! damaged logs, rotated segments, a restarted logger; --set errors; a sweep.

mod common;

use common::*;
use fuzzyloop_config::ValidConfig;
use fuzzyloop_engine::{read_run_log, simulate_loop, LogRow, MissSchedule};
use fuzzyloop_ipc::{Instance, Role};
use fuzzyloop_replay::{replay, verify, Schedule};
use fuzzyloop_services::summary::{self, PlantSummary};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

const T: Duration = Duration::from_secs(120);

fn exe() -> PathBuf {
    bin("fuzzyloop")
}

fn configs() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("configs")
}

/// A finished run of the three processes whose controller was stopped (SIGSTOP) for 50 ms
/// `stall_after` into the run: the plant misses its commands meanwhile.
struct StalledRun {
    dir: PathBuf,
    _scratch: Scratch,
}

fn stalled_run(tag: &str, duration: &str, args: &[&str], stall_after: Duration) -> StalledRun {
    let scratch = Scratch::new(tag);
    let inst = instance(tag);
    let out = scratch.path().join("runs");
    let run = Guarded::spawn(loop_run(&exe(), &inst, duration, &out).args(args));
    let i = Instance::new(&inst).unwrap();
    let start = Instant::now();
    let ctrl = loop {
        if let (Some(c), Some(_)) = (i.running(Role::Controller), i.running(Role::Plant)) {
            break c;
        }
        assert!(start.elapsed() < T, "the run never started");
        std::thread::sleep(Duration::from_millis(10));
    };
    std::thread::sleep(stall_after);
    // SAFETY: signals to the run's own controller process, by its pid.
    unsafe { libc::kill(ctrl, libc::SIGSTOP) };
    std::thread::sleep(Duration::from_millis(50));
    unsafe { libc::kill(ctrl, libc::SIGCONT) };
    let o = run.wait(T);
    assert!(
        o.status.success(),
        "run failed: {}\n{}",
        String::from_utf8_lossy(&o.stdout),
        stderr(&o)
    );
    let dir = run_dir_in(&out);
    let p: PlantSummary = summary::read(&dir.join("plant.json")).unwrap();
    assert!(
        p.deadline_misses >= 10,
        "a 50 ms stop of the controller must make the plant miss: {} misses",
        p.deadline_misses
    );
    StalledRun {
        dir,
        _scratch: scratch,
    }
}

/// The shared 3 s motor run (robust law) with a stall at 1 s.
fn motor_run() -> &'static StalledRun {
    static RUN: OnceLock<StalledRun> = OnceLock::new();
    RUN.get_or_init(|| stalled_run("rp-motor", "3s", &[], Duration::from_millis(1000)))
}

fn fuzzyloop(args: &[&std::ffi::OsStr]) -> Output {
    run(Command::new(exe()).args(args), T)
}

fn replay_cli(dir: &Path, extra: &[&str]) -> Output {
    let mut c = Command::new(exe());
    c.arg("replay").arg(dir).args(extra);
    run(&mut c, T)
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn config_of(dir: &Path) -> ValidConfig {
    ValidConfig::load(&dir.join("config.toml")).unwrap().0
}

/// Every model × law: a real run with a stall, replayed bit for bit by the CLI and by the
/// library. A new model or law is one more line here.
const MATRIX: &[(&str, Option<&str>, &str)] = &[
    ("motor-robust", None, "robust"),
    ("motor-baseline", None, "baseline"),
    ("arm-robust", Some("arm.toml"), "robust"),
    ("arm-baseline", Some("arm.toml"), "baseline"),
    ("chain-robust", Some("chain.toml"), "robust"),
    ("chain-baseline", Some("chain.toml"), "baseline"),
    ("motor-pid", Some("pid.toml"), "pid"),
    ("pendulum-robust", Some("pendulum.toml"), "robust"),
    ("pendulum-pid", Some("pendulum.toml"), "pid"),
];

fn assert_reproduced(dir: &Path, periods: u64) {
    let o = replay_cli(dir, &[]);
    let text = stdout(&o);
    assert!(
        text.contains(&format!(
            "reproduced {periods} of {periods} periods bit for bit"
        )),
        "{}:\n{text}\n{}",
        dir.display(),
        stderr(&o)
    );
    assert_eq!(o.status.code(), Some(0), "{text}");
}

#[test]
fn every_model_and_law_with_injected_misses_is_reproduced_bit_for_bit() {
    for (tag, config, law) in MATRIX {
        let mut args = vec!["--controller", law];
        let cfg_path;
        if let Some(c) = config {
            cfg_path = configs().join(c);
            args.extend(["--config", cfg_path.to_str().unwrap()]);
        }
        let run = stalled_run(tag, "1500ms", &args, Duration::from_millis(600));
        let cfg = config_of(&run.dir);
        assert_eq!(format!("{:?}", cfg.controller.law).to_lowercase(), *law);
        assert_reproduced(&run.dir, 1500);
        println!("{tag}: reproduced");
    }
}

#[test]
fn a_run_with_injected_misses_is_reproduced_bit_for_bit() {
    let run = motor_run();
    assert_reproduced(&run.dir, 3000);
    // The library: the schedule holds the stall's misses and the safe state the watchdog
    // entered, and the replay has the same counters as the run's plant.
    let cfg = config_of(&run.dir);
    let log = read_run_log::<1>(&run.dir).unwrap();
    let schedule = Schedule::from_log(&cfg, &log).unwrap();
    let p: PlantSummary = summary::read(&run.dir.join("plant.json")).unwrap();
    assert_eq!(schedule.misses().len() as u64, p.deadline_misses);
    let r = replay::<1>(&cfg, &schedule).unwrap();
    assert_eq!(r.arbiter.misses, p.deadline_misses);
    assert_eq!(r.arbiter.safe_state_entries, p.safe_state_entries);
    let v = verify(&log, &schedule, &r);
    assert!(v.identical(), "{}", v.line());
    // Not a tautology: the same config without the schedule's misses differs from the log.
    let clean = replay::<1>(&cfg, &schedule.clean_like()).unwrap();
    let v = verify(&log, &schedule, &clean);
    let d = v
        .first_difference
        .clone()
        .expect("the misses changed the run");
    // The first recorded miss is command k lost: if the controller never answered x_k (it was
    // stopped), the loss-free replay differs in row k's command; if it answered late, in
    // x_{k+1}, the first state made without it.
    let k = schedule.misses()[0];
    let answered = log.iter().find(|r| r.k == k).unwrap().command.is_some();
    if answered {
        assert_eq!(d.k, k + 1, "{}", v.line());
    } else {
        assert_eq!((d.k, d.field.as_str()), (k, "command"), "{}", v.line());
    }
}

fn sim_rows(cfg: &ValidConfig, dir: &Path) -> Vec<LogRow<1>> {
    let _ = dir;
    simulate_loop::<1>(cfg, cfg.controller.law, &MissSchedule::none())
        .unwrap()
        .rows
}

#[test]
fn a_no_misses_what_if_equals_sim_of_the_same_config() {
    let run = motor_run();
    let scratch = Scratch::new("rp-nomiss");
    let out = scratch.path().join("whatif");
    let o = replay_cli(
        &run.dir,
        &["--no-misses", "--no-plots", "--out", out.to_str().unwrap()],
    );
    assert!(o.status.success(), "{}\n{}", stdout(&o), stderr(&o));
    let whatif = read_run_log::<1>(&out).unwrap();
    let cfg = config_of(&run.dir);
    let sim = sim_rows(&cfg, &run.dir);
    assert_eq!(whatif.len(), sim.len());
    for (w, s) in whatif.iter().zip(&sim) {
        assert_eq!(
            (w.k, w.state, w.command),
            (s.k, s.state, s.command),
            "period {}",
            w.k
        );
    }
    // And against the `fuzzyloop sim` command's own CSV.
    let sim_out = scratch.path().join("sim");
    let o = fuzzyloop(&[
        "sim".as_ref(),
        "--config".as_ref(),
        run.dir.join("config.toml").as_os_str(),
        "--controller".as_ref(),
        "robust".as_ref(),
        "--no-plots".as_ref(),
        "--out".as_ref(),
        sim_out.as_os_str(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let csv = fuzzyloop_engine::read_log::<1>(&sim_out.join("robust.csv")).unwrap();
    assert_eq!(csv.len(), whatif.len());
    for (w, s) in whatif.iter().zip(&csv) {
        assert_eq!((w.state, w.command), (s.state, s.command), "period {}", w.k);
    }
    let report = read_json(&out.join("report.json"));
    assert_eq!(report["no_misses"], true);
    assert_eq!(report["what_if_misses"], 0);
    assert!(report["recorded_misses"].as_u64().unwrap() >= 10);
}

#[test]
fn a_baseline_what_if_of_a_robust_run_has_the_baseline_rms_of_sim() {
    let run = motor_run();
    let scratch = Scratch::new("rp-base");
    let out = scratch.path().join("whatif");
    let o = replay_cli(
        &run.dir,
        &["--controller", "baseline", "--out", out.to_str().unwrap()],
    );
    assert!(o.status.success(), "{}\n{}", stdout(&o), stderr(&o));
    let text = stdout(&o);
    assert!(text.contains("RMS error t>=2s [rad]"), "{text}");
    let cmp = read_json(&out.join("comparison.json"));
    let whatif_rms = cmp["b"]["rms_error_rad"][0].as_f64().unwrap();
    let recorded_rms = cmp["a"]["rms_error_rad"][0].as_f64().unwrap();
    let cfg = config_of(&run.dir);
    let sim = simulate_loop::<1>(
        &cfg,
        fuzzyloop_config::LawKind::Baseline,
        &MissSchedule::none(),
    )
    .unwrap();
    let sim_rms = sim.summary.rms_error_after_2s.unwrap();
    // The recorded misses (a 50 ms stall at 1 s) leave the baseline's error after 2 s within
    // a few per cent of the loss-free simulation's; the robust law's is ~3x lower.
    let rel = (whatif_rms - sim_rms).abs() / sim_rms;
    println!("baseline what-if RMS {whatif_rms:.4e}, sim {sim_rms:.4e} ({:.2} %), recorded robust {recorded_rms:.4e}", rel * 100.0);
    assert!(rel < 0.05, "what-if {whatif_rms} vs sim {sim_rms}");
    assert!(
        whatif_rms > 1.5 * recorded_rms,
        "baseline {whatif_rms} vs robust {recorded_rms}"
    );
    let report = read_json(&out.join("report.json"));
    assert_eq!(report["controller"], "baseline");
    for f in [
        "tracking_error.png",
        "u.png",
        "bounds.png",
        "log.csv",
        "config.toml",
    ] {
        assert!(out.join(f).is_file(), "{f}");
    }
    // `compare` of the run and its what-if gives the same table.
    let cmp_out = scratch.path().join("cmp");
    let o = fuzzyloop(&[
        "compare".as_ref(),
        run.dir.as_os_str(),
        out.as_os_str(),
        "--no-plots".as_ref(),
        "--out".as_ref(),
        cmp_out.as_os_str(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let c2 = read_json(&cmp_out.join("comparison.json"));
    assert_eq!(c2["a"]["rms_error_rad"], cmp["a"]["rms_error_rad"]);
    assert_eq!(c2["b"]["rms_error_rad"], cmp["b"]["rms_error_rad"]);
    assert_eq!(c2["b"]["max_abs_u_nm"], cmp["b"]["max_abs_u_nm"]);
}

/// A copy of the shared run's config and log, to damage.
fn copy_run(tag: &str) -> (Scratch, PathBuf) {
    let s = Scratch::new(tag);
    let d = s.path().join("run");
    std::fs::create_dir_all(&d).unwrap();
    for f in ["config.toml", "log.csv"] {
        std::fs::copy(motor_run().dir.join(f), d.join(f)).unwrap();
    }
    (s, d)
}

#[test]
fn a_truncated_log_is_reproduced_up_to_the_cut() {
    let (_s, d) = copy_run("rp-trunc");
    let text = std::fs::read_to_string(d.join("log.csv")).unwrap();
    // Cut in the middle of data row 1700 (line 1702 counting the header as line 1).
    let lines: Vec<&str> = text.lines().collect();
    let mut cut = lines[..1701].join("\n");
    cut.push('\n');
    cut.push_str(&lines[1701][..lines[1701].len() / 2]);
    std::fs::write(d.join("log.csv"), cut).unwrap();
    let o = replay_cli(&d, &[]);
    let out = stdout(&o);
    assert!(
        out.contains("reproduced 1700 of 3000 periods bit for bit"),
        "{out}"
    );
    assert!(out.contains("log damaged"), "{out}");
    assert!(out.contains("truncated"), "{out}");
    assert_eq!(o.status.code(), Some(4), "{out}\n{}", stderr(&o));
    // Cut at a row boundary: the same, without damage.
    std::fs::write(d.join("log.csv"), lines[..1201].join("\n") + "\n").unwrap();
    let o = replay_cli(&d, &[]);
    let out = stdout(&o);
    assert!(
        out.contains("reproduced 1200 of 3000 periods bit for bit"),
        "{out}"
    );
    assert_eq!(o.status.code(), Some(4));
}

#[test]
fn an_edited_row_is_reported_at_its_period_and_field() {
    let (_s, d) = copy_run("rp-edit");
    let text = std::fs::read_to_string(d.join("log.csv")).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let header: Vec<String> = lines[0].split(',').map(String::from).collect();
    let col = header.iter().position(|c| *c == "u").unwrap();
    // The u of period 2345 (or the next period with a command), changed in its last digits.
    let row = (2345 + 1..lines.len())
        .find(|&r| !lines[r].split(',').nth(col).unwrap().is_empty())
        .unwrap();
    let k = row - 1;
    let mut fields: Vec<String> = lines[row].split(',').map(String::from).collect();
    let u: f64 = fields[col].parse().unwrap();
    fields[col] = (u * (1.0 + 1e-12)).to_string();
    lines[row] = fields.join(",");
    std::fs::write(d.join("log.csv"), lines.join("\n") + "\n").unwrap();
    let o = replay_cli(&d, &[]);
    let out = stdout(&o);
    assert!(
        out.contains(&format!(
            "reproduced {k} of 3000 periods bit for bit; first difference at period {k}, field `u`"
        )),
        "{out}"
    );
    assert_eq!(o.status.code(), Some(3));
    // A state edited: reported at that period's q.
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let qcol = header.iter().position(|c| *c == "q").unwrap();
    let mut fields: Vec<String> = lines[501].split(',').map(String::from).collect();
    fields[qcol] = "0.5".into();
    lines[501] = fields.join(",");
    std::fs::write(d.join("log.csv"), lines.join("\n") + "\n").unwrap();
    let out = stdout(&replay_cli(&d, &[]));
    assert!(
        out.contains("first difference at period 500, field `q`"),
        "{out}"
    );
}

#[test]
fn rotated_segments_are_replayed_as_one_log() {
    let s = Scratch::new("rp-rot");
    let cfg = s.path().join("rot.toml");
    std::fs::write(&cfg, "[logging]\nrotate_size = 65536\n").unwrap();
    let run = stalled_run(
        "rp-rot",
        "1500ms",
        &["--config", cfg.to_str().unwrap()],
        Duration::from_millis(500),
    );
    let segments = fuzzyloop_engine::log_segments(&run.dir).unwrap();
    assert!(segments.len() >= 3, "{segments:?}");
    assert_reproduced(&run.dir, 1500);
}

#[test]
fn a_restarted_logger_is_reproduced_up_to_its_gap_and_matches_after_it() {
    let scratch = Scratch::new("rp-logkill");
    let inst = instance("rp-logkill");
    let out = scratch.path().join("runs");
    let run = Guarded::spawn(&mut loop_run(&exe(), &inst, "3s", &out));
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
    assert!(o.status.success(), "{}", stderr(&o));
    let dir = run_dir_in(&out);
    let log = read_run_log::<1>(&dir).unwrap();
    let gap = log
        .windows(2)
        .find(|w| w[1].k != w[0].k + 1)
        .expect("a gap");
    let (from, to) = (gap[0].k + 1, gap[1].k);
    let o = replay_cli(&dir, &[]);
    let text = stdout(&o);
    let range = if to - from == 1 {
        format!("period {from} is not in the log")
    } else {
        format!("periods {from}–{} are not in the log", to - 1)
    };
    assert!(
        text.contains(&format!(
            "reproduced {from} of 3000 periods bit for bit (up to the first loss: {range}"
        )),
        "{text}"
    );
    // After the gap the rest matches, unless the plant missed deadlines inside the gap (a
    // loaded machine): the log cannot say so, and the replay must say that it differs (exit 3)
    // and why. The misses in the gap are the plant's count less the log's.
    let p: PlantSummary = summary::read(&dir.join("plant.json")).unwrap();
    let logged_misses: u64 = text
        .split(" recorded misses")
        .next()
        .and_then(|t| t.rsplit(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no recorded misses count in {text}"));
    if p.deadline_misses == logged_misses {
        assert!(text.contains("logged periods after it match too"), "{text}");
        assert_eq!(o.status.code(), Some(4), "{text}");
    } else {
        assert!(
            p.deadline_misses > logged_misses
                && text.contains("(the log does not say what happened in the gap)"),
            "plant misses {} vs {logged_misses} in the log: {text}",
            p.deadline_misses
        );
        assert_eq!(o.status.code(), Some(3), "{text}");
    }
}

#[test]
fn set_names_the_key_it_refuses() {
    let run = motor_run();
    for (arg, needle) in [
        ("controller.robust.gamma=3", "controller.robust.gamma"),
        ("controller.robust.gamma1=-1", "controller.robust.gamma1"),
        ("controller.robust.lambda=fast", "controller.robust.lambda"),
        ("nonsense", "KEY=VALUE"),
        ("timing.period=0.002", "timing.period"),
        ("controller.robust.k.x=1", "controller.robust.k"),
        // A key of before the per-law tables names its new place.
        (
            "controller.gamma1=4",
            "has moved to `controller.robust.gamma1`",
        ),
        ("plant.inertia=0.003", "has moved to `plant.motor.inertia`"),
    ] {
        let o = replay_cli(&run.dir, &["--set", arg, "--no-plots"]);
        assert_eq!(o.status.code(), Some(2), "{arg}: {}", stderr(&o));
        assert!(stderr(&o).contains(needle), "{arg}: {}", stderr(&o));
    }
}

#[test]
fn a_sweep_writes_its_table_and_figure_and_marks_the_recorded_setting() {
    let run = motor_run();
    let s = Scratch::new("rp-sweep");
    let out = s.path().join("sweep");
    let o = replay_cli(
        &run.dir,
        &[
            "--sweep",
            "controller.robust.gamma1=0.5:4:4",
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}\n{}", stdout(&o), stderr(&o));
    let csv = std::fs::read_to_string(out.join("sweep.csv")).unwrap();
    assert_eq!(csv.lines().count(), 5, "{csv}");
    assert!(out.join("sweep.png").is_file());
    let j = read_json(&out.join("sweep.json"));
    assert_eq!(j["axes"][0]["recorded"], 2.0);
    // The sweep point at the recorded setting is the replay of the recorded run: its RMS is
    // the log's.
    let o = replay_cli(
        &run.dir,
        &[
            "--sweep",
            "controller.robust.gamma1=2:2:1",
            "--out",
            out.to_str().unwrap(),
            "--no-plots",
        ],
    );
    assert!(o.status.success());
    let j = read_json(&out.join("sweep.json"));
    assert_eq!(j["points"][0]["metrics"], j["recorded"]);
    // Two keys: a heat map per figure.
    let o = replay_cli(
        &run.dir,
        &[
            "--sweep",
            "controller.robust.gamma1=1:3:3",
            "--sweep",
            "controller.robust.k=0.1:0.3:2",
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        std::fs::read_to_string(out.join("sweep.csv"))
            .unwrap()
            .lines()
            .count(),
        7
    );
    assert!(out.join("sweep_rms.png").is_file() && out.join("sweep_max_u.png").is_file());
}
