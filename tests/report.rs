//! A tool people script and trust (issue 15), checked on real runs of the three processes
//! over iceoryx2: `report.json` holds the printed figures, thresholds fail a run with the
//! reason, SIGINT ends a run with the report of what ran, the logger's segments lose no row
//! and a restarted logger never overwrites one, role logs carry no colour codes, `sim` and
//! `bench` do not mix results into a used folder, completions and man pages generate, and
//! durations need a unit on the command line.

mod common;

use common::*;
use fuzzyloop::report::RunReport;
use fuzzyloop_services::summary::{self, LoggerSummary, PlantSummary};
use serde_json::Value;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

const T: Duration = Duration::from_secs(90);

fn fl() -> Command {
    Command::new(bin("fuzzyloop"))
}

/// The report line whose label is `label` (two-space indent, label padded to 21 columns).
fn line<'a>(report: &'a str, label: &str) -> &'a str {
    report
        .lines()
        .find(|l| l.starts_with(&format!("  {label:<21} ")))
        .unwrap_or_else(|| panic!("no line {label:?} in\n{report}"))
}

fn us(v: u64) -> String {
    format!("{:.1}", v as f64 / 1000.0)
}

#[test]
fn report_json_holds_the_printed_figures_and_thresholds_pass_or_fail_with_the_reason() {
    let dir = Scratch::new("rjson");
    // A passing run (generous limits): exit 0, "passed", and every printed figure is the
    // file's.
    let inst = instance("rjson");
    let out = run_ok(
        loop_run(&bin("fuzzyloop"), &inst, "2500ms", &dir.path().join("a")).args([
            "--max-misses",
            "1000000",
            "--max-rms",
            "1",
            "--max-response-p99",
            "10s",
        ]),
        T,
    );
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    let run_dir = run_dir_in(&dir.path().join("a"));
    let j = read_report(&run_dir.join("report.json"));
    assert_eq!(j.schema, 1);
    assert_eq!(j.instance, inst);
    assert_eq!(j.law, "robust");
    assert_eq!(j.config_sha256.len(), 64);
    assert!(j.machine.cpus >= 1);
    assert!(!j.machine.kernel.is_empty());
    assert!(j.build.build_id.starts_with("0."));
    assert!(!j.interrupted);
    assert_eq!(
        line(&text, "ticks"),
        format!("  ticks                 {} of 2500 planned", j.ticks)
    );
    let tracking = j.tracking.as_ref().expect("tracking");
    let rms = tracking.rms_error_after_2s.unwrap();
    // n = 1: the overall figure is the joint's, no per-joint key (the file's shape, read raw)
    // or line.
    assert!(read_json(&run_dir.join("report.json"))["tracking"]
        .get("rms_error_after_2s_per_joint")
        .is_none());
    assert!(!text.contains("RMS per joint"), "{text}");
    assert_eq!(
        line(&text, "tracking RMS error"),
        format!(
            "  tracking RMS error    {rms:.4e} rad after 2 s ({} periods)",
            tracking.periods_after_2s
        )
    );
    let d = &j.deadlines;
    assert_eq!(
        line(&text, "deadline misses"),
        format!(
            "  deadline misses       {} (max consecutive {}, safe-state entries {})",
            d.misses, d.max_consecutive, d.safe_state_entries
        )
    );
    let r = &j.latency_ns.response;
    assert_eq!(
        line(&text, "response latency"),
        format!(
            "  response latency      p50 {} us  p99 {} us  p99.9 {} us  max {} us  (state published -> command at plant)",
            us(r.p50), us(r.p99), us(r.p99_9), us(r.max)
        )
    );
    let g = &j.logged;
    assert_eq!(
        line(&text, "samples logged"),
        format!(
            "  samples logged        states {} of {} published (lost {}), commands {} (lost {}), rows {}",
            g.states, g.states_published, g.states_lost, g.commands, g.commands_lost, g.rows
        )
    );
    // The file's figures are the summaries' (one source).
    let plant: PlantSummary = summary::read(&run_dir.join("plant.json")).unwrap();
    assert_eq!(j.ticks, plant.ticks);
    assert_eq!(d.misses, plant.deadline_misses);
    assert_eq!(r.p99, plant.latency_ns.response.p99);
    assert_eq!(
        j.log_files[0],
        run_dir.join("log.csv").display().to_string()
    );
    assert_eq!(line(&text, "thresholds"), "  thresholds            passed");
    assert!(j.breaches.is_empty(), "{:?}", j.breaches);

    // A failing run printed as JSON: exit 3, the reasons name the limit and the measured
    // value, and stdout is the file.
    let inst = instance("rfail");
    let out = run(
        loop_run(&bin("fuzzyloop"), &inst, "2500ms", &dir.path().join("b")).args([
            "--json",
            "--max-rms",
            "1e-12",
            "--max-response-p99",
            "1ns",
        ]),
        T,
    );
    assert_eq!(out.status.code(), Some(3), "{}", stderr(&out));
    let run_dir = run_dir_in(&dir.path().join("b"));
    let file = std::fs::read_to_string(run_dir.join("report.json")).unwrap();
    assert_eq!(String::from_utf8_lossy(&out.stdout), file);
    let j: RunReport = serde_json::from_str(&file).unwrap();
    let rms = j.tracking.as_ref().unwrap().rms_error_after_2s.unwrap();
    let p99 = us(j.latency_ns.response.p99);
    let err = stderr(&out);
    for want in [
        format!("--max-rms 1e-12: tracking RMS error {rms:.4e} rad after 2 s"),
        format!("--max-response-p99 1ns: response latency p99 {p99} us"),
    ] {
        assert!(err.contains(&want), "{want:?} not in {err}");
        assert!(
            j.breaches.contains(&want),
            "{want:?} not in {:?}",
            j.breaches
        );
    }
}

#[test]
fn sigint_ends_a_run_with_the_report_of_what_ran() {
    let dir = Scratch::new("sigint");
    let inst = instance("sigint");
    let sup = Guarded::spawn(&mut loop_run(&bin("fuzzyloop"), &inst, "30s", dir.path()));
    // Wait for the plant to tick, then Ctrl-C the supervisor alone (a terminal would signal
    // the whole group; the services handle SIGINT as SIGTERM either way).
    let start = Instant::now();
    while !std::fs::read_dir(dir.path())
        .unwrap()
        .flatten()
        .any(|e| e.path().join("plant.ready").exists())
    {
        assert!(start.elapsed() < T, "plant never became ready");
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(1500));
    sup.signal(libc::SIGINT);
    let out = sup.wait(T);
    assert_eq!(out.status.code(), Some(130), "{}", stderr(&out));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("(interrupted: figures of what ran)"),
        "{text}"
    );
    let j = read_report(&run_dir_in(dir.path()).join("report.json"));
    assert!(j.interrupted);
    let ticks = j.ticks;
    assert!(ticks > 500 && ticks < 30_000, "{ticks}");
    assert_eq!(j.planned_ticks, 30_000);
    assert_eq!(
        line(&text, "ticks"),
        format!("  ticks                 {ticks} of 30000 planned")
    );
    assert!(
        stderr(&out).contains(&format!(
            "interrupted by SIGINT after {ticks} of 30000 ticks"
        )),
        "{}",
        stderr(&out)
    );
}

#[test]
fn rotated_segments_hold_every_row_once_and_role_logs_have_no_colour_codes() {
    let dir = Scratch::new("rotate");
    let cfg = dir.path().join("rotate.toml");
    std::fs::write(&cfg, "[logging]\nrotate_size = 65536\n").unwrap();
    let inst = instance("rotate");
    let out_dir = dir.path().join("runs");
    let out = run_ok(
        loop_run(&bin("fuzzyloop"), &inst, "3s", &out_dir)
            .arg("--config")
            .arg(&cfg),
        T,
    );
    let run_dir = run_dir_in(&out_dir);
    let segments = fuzzyloop_engine::log_segments(&run_dir).unwrap();
    assert!(segments.len() >= 5, "{segments:?}");
    let header = fuzzyloop_engine::log_header::<1>(true);
    for s in &segments {
        let text = std::fs::read_to_string(s).unwrap();
        assert!(text.starts_with(&format!("{header}\n")), "{}", s.display());
        assert!(text.ends_with('\n'), "{} ends in half a row", s.display());
        assert!(
            text.len() < 65536 + 1024,
            "{} is {} bytes",
            s.display(),
            text.len()
        );
    }
    let rows = fuzzyloop_engine::read_run_log::<1>(&run_dir).unwrap();
    let plant: PlantSummary = summary::read(&run_dir.join("plant.json")).unwrap();
    let logger: LoggerSummary = summary::read(&run_dir.join("logger.json")).unwrap();
    // Rows across segments = ticks, in order, no period missing or twice.
    assert_eq!(rows.len() as u64, plant.ticks);
    assert_eq!(logger.rows, plant.ticks);
    assert!(rows.iter().enumerate().all(|(i, r)| r.k == i as u64));
    let listed: Vec<String> = segments.iter().map(|p| p.display().to_string()).collect();
    assert_eq!(logger.segments, listed);
    let report = read_report(&run_dir.join("report.json"));
    assert_eq!(report.log_files, listed);
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        text.lines().filter(|l| l.starts_with("  log   ")).count(),
        segments.len(),
        "{text}"
    );
    for role in ["plant", "controller", "logger"] {
        let log = std::fs::read(run_dir.join(format!("{role}.log"))).unwrap();
        assert!(!log.is_empty(), "{role}.log is empty");
        assert!(!log.contains(&0x1b), "{role}.log has ANSI escape bytes");
    }
}

#[test]
fn a_logger_restarted_in_its_run_dir_starts_a_new_segment() {
    let dir = Scratch::new("relog");
    let inst = instance("relog");
    // n: the logger's first segment number (its summary is named after it).
    let logger = |n: usize| {
        let ready = dir.path().join("logger.ready");
        let _ = std::fs::remove_file(&ready);
        let g = Guarded::spawn(
            role_cmd("logger")
                .args(["--instance", &inst, "--run-dir"])
                .arg(dir.path()),
        );
        wait_for_file(&ready, T);
        g.signal(libc::SIGTERM);
        let out = g.wait(T);
        assert!(out.status.success(), "logger {n}: {}", stderr(&out));
        // Each logger's summary is named after its first segment (logger.json for log.csv,
        // logger-2.json for log-2.csv, …), so a restart never overwrites the first one's.
        let name = if n == 1 {
            "logger.json".to_string()
        } else {
            format!("logger-{}.json", n)
        };
        summary::read::<LoggerSummary>(&dir.path().join(name)).unwrap()
    };
    let first = logger(1);
    assert_eq!(
        first.segments,
        [dir.path().join("log.csv").display().to_string()]
    );
    let before = std::fs::read(dir.path().join("log.csv")).unwrap();
    let second = logger(2);
    assert_eq!(
        second.segments,
        [dir.path().join("log-2.csv").display().to_string()]
    );
    assert_eq!(std::fs::read(dir.path().join("log.csv")).unwrap(), before);
    // A gap is never filled: with log-2 removed and log-3 present the next is log-4.
    std::fs::remove_file(dir.path().join("log-2.csv")).unwrap();
    std::fs::copy(dir.path().join("log.csv"), dir.path().join("log-3.csv")).unwrap();
    let third = logger(4);
    assert_eq!(
        third.segments,
        [dir.path().join("log-4.csv").display().to_string()]
    );
}

#[test]
fn sim_and_bench_refuse_a_used_folder_and_sim_clean_removes_only_its_files() {
    let dir = Scratch::new("used");
    let out = dir.path();
    std::fs::write(out.join("robust.csv"), "stale\n").unwrap();
    std::fs::write(out.join("notes.txt"), "mine\n").unwrap();
    let r = run(fl().args(["sim", "--no-plots", "--out"]).arg(out), T);
    assert_eq!(r.status.code(), Some(2), "{}", stderr(&r));
    assert!(
        stderr(&r).contains("is not empty") && stderr(&r).contains("--clean"),
        "{}",
        stderr(&r)
    );
    assert_eq!(
        std::fs::read_to_string(out.join("robust.csv")).unwrap(),
        "stale\n"
    );
    let r = run_ok(
        fl().args(["sim", "--no-plots", "--clean", "--out"])
            .arg(out),
        T,
    );
    assert!(
        String::from_utf8_lossy(&r.stdout)
            .contains(&format!("removed {}", out.join("robust.csv").display())),
        "{}",
        String::from_utf8_lossy(&r.stdout)
    );
    assert_eq!(
        std::fs::read_to_string(out.join("notes.txt")).unwrap(),
        "mine\n"
    );
    let csv = std::fs::read_to_string(out.join("robust.csv")).unwrap();
    assert_eq!(csv.lines().count(), 10_001);
    // The benches refuse before running anything.
    for args in [
        vec![
            "bench",
            "jitter",
            "--duration",
            "1s",
            "--rounds",
            "1",
            "--out",
        ],
        vec!["bench", "ipc", "--iterations", "10", "--out"],
    ] {
        let started = Instant::now();
        let r = run(fl().args(&args).arg(out), T);
        assert_eq!(r.status.code(), Some(2), "{args:?}: {}", stderr(&r));
        assert!(stderr(&r).contains("--append"), "{}", stderr(&r));
        assert!(started.elapsed() < Duration::from_secs(5));
    }
    // Their default folder is not the checkout's docs/results.
    let help = run_ok(fl().args(["bench", "jitter", "--help"]), T);
    let help = String::from_utf8_lossy(&help.stdout);
    assert!(help.contains("bench-out/<UTC time>-jitter/"), "{help}");
}

/// A readable UTC time stamp: 20261217T041500Z (optionally -N when the second repeats).
fn is_stamped(name: &str, suffix: &str) -> bool {
    let Some(rest) = name.strip_suffix(suffix) else {
        return false;
    };
    let stamp = rest;
    stamp.len() == 16
        && stamp.as_bytes()[8] == b'T'
        && stamp.ends_with('Z')
        && stamp[..8]
            .bytes()
            .chain(stamp[9..15].bytes())
            .all(|b| b.is_ascii_digit())
}

#[test]
fn without_out_every_invocation_gets_its_own_stamped_folder_and_latest_links_the_newest() {
    let dir = Scratch::new("defaults");
    let cwd = dir.path();
    // Twice in a row, as a user would: no --clean, no refusal.
    for _ in 0..2 {
        let r = run_ok(
            fl().current_dir(cwd)
                .args(["sim", "--no-plots", "--controller", "robust"]),
            T,
        );
        assert!(
            String::from_utf8_lossy(&r.stdout).contains("sim-out/"),
            "{}",
            String::from_utf8_lossy(&r.stdout)
        );
    }
    let mut made: Vec<String> = std::fs::read_dir(cwd.join("sim-out"))
        .unwrap()
        .flatten()
        .filter(|e| !e.path().is_symlink())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    made.sort();
    assert_eq!(made.len(), 2, "{made:?}");
    for m in &made {
        let base = m.trim_end_matches("-2");
        assert!(is_stamped(base, "-robust"), "{m}");
        assert!(
            cwd.join("sim-out").join(m).join("robust.csv").exists(),
            "{m}"
        );
    }
    // `latest` is the second one (a -2 suffix if both fell in the same second).
    let latest = std::fs::read_link(cwd.join("sim-out/latest")).unwrap();
    assert_eq!(latest, Path::new(made.last().unwrap()), "{made:?}");
    // The benches likewise: jitter then ipc into the default parent, both succeed.
    let r = run_ok(
        fl().current_dir(cwd).args([
            "bench",
            "ipc",
            "--iterations",
            "10",
            "--cpu-dma-latency",
            "off",
        ]),
        Duration::from_secs(120),
    );
    assert!(
        String::from_utf8_lossy(&r.stdout).contains("bench-out/"),
        "{}",
        String::from_utf8_lossy(&r.stdout)
    );
    let r = run_ok(
        fl().current_dir(cwd).args([
            "bench",
            "ipc",
            "--iterations",
            "10",
            "--cpu-dma-latency",
            "off",
        ]),
        Duration::from_secs(120),
    );
    assert!(r.status.success());
    let benches: Vec<String> = std::fs::read_dir(cwd.join("bench-out"))
        .unwrap()
        .flatten()
        .filter(|e| !e.path().is_symlink())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(benches.len(), 2, "{benches:?}");
    assert!(
        benches
            .iter()
            .all(|b| is_stamped(b.trim_end_matches("-2"), "-ipc")),
        "{benches:?}"
    );
}

#[test]
fn completions_and_man_pages_generate() {
    for shell in ["bash", "zsh", "fish", "elvish", "powershell"] {
        let out = run_ok(fl().args(["completions", shell]), T);
        let text = String::from_utf8_lossy(&out.stdout);
        assert!(
            text.contains("max-response-p99") && text.contains("completions"),
            "{shell}: {}",
            &text[..text.len().min(300)]
        );
    }
    let page = run_ok(fl().arg("man"), T);
    let page = String::from_utf8_lossy(&page.stdout);
    assert!(page.contains(".TH fuzzyloop 1"), "{page}");
    let dir = Scratch::new("man");
    let out = run_ok(fl().args(["man", "--out"]).arg(dir.path()), T);
    let listed = String::from_utf8_lossy(&out.stdout);
    for name in [
        "fuzzyloop.1",
        "fuzzyloop-run.1",
        "fuzzyloop-bench-jitter.1",
        "fuzzyloop-status.1",
    ] {
        let p = dir.path().join(name);
        assert!(listed.contains(&p.display().to_string()), "{listed}");
        let text = std::fs::read_to_string(&p).unwrap();
        assert!(text.contains(".TH"), "{name}");
    }
    // Every page the SEE ALSO sections name is written.
    for entry in std::fs::read_dir(dir.path()).unwrap().flatten() {
        let text = std::fs::read_to_string(entry.path()).unwrap();
        for word in text.split(|c: char| c.is_whitespace() || c == ',') {
            if let Some(name) = word.strip_suffix("(1)") {
                let name = name
                    .replace("\\-", "-")
                    .replace("\\fB", "")
                    .replace("\\fR", "");
                let name = name.trim_matches(|c: char| !c.is_alphanumeric() && c != '-');
                assert!(
                    dir.path().join(format!("{name}.1")).exists(),
                    "{} names {name}(1), which is not generated",
                    entry.path().display()
                );
            }
        }
    }
    let run_page = std::fs::read_to_string(dir.path().join("fuzzyloop-run.1")).unwrap();
    assert!(run_page.contains("max\\-misses"), "{run_page}");
}

#[test]
fn durations_need_a_unit_on_the_command_line_and_read_the_same_in_the_config_file() {
    let r = run(fl().args(["run", "--quiet", "--duration", "5"]), T);
    assert_eq!(r.status.code(), Some(2), "{}", stderr(&r));
    assert!(
        stderr(&r).contains("give a unit, e.g. 5s"),
        "{}",
        stderr(&r)
    );
    let r = run(fl().args(["run", "--controller", "both"]), T);
    assert_eq!(r.status.code(), Some(2), "{}", stderr(&r));
    // The registry's laws, then "external": the command line lists what the registry has.
    let mut laws: Vec<&str> = fuzzyloop_config::LawKind::ALL
        .iter()
        .map(|l| l.name())
        .collect();
    laws.push("external");
    let values = format!("[possible values: {}]", laws.join(", "));
    assert!(stderr(&r).contains(&values), "{values}: {}", stderr(&r));
    let dir = Scratch::new("dur");
    let f = dir.path().join("d.toml");
    std::fs::write(&f, "[timing]\nperiod = \"1ms\"\nduration = \"2.5s\"\n").unwrap();
    let out = run_ok(fl().args(["config", "print", "--config"]).arg(&f), T);
    let toml = String::from_utf8_lossy(&out.stdout);
    assert!(
        toml.contains("period = 0.001\n") && toml.contains("duration = 2.5\n"),
        "{toml}"
    );
    std::fs::write(&f, "[timing]\nduration = \"5 parsecs\"\n").unwrap();
    let r = run(fl().args(["config", "check"]).arg(&f), T);
    assert_eq!(r.status.code(), Some(2), "{}", stderr(&r));
    assert!(stderr(&r).contains("duration"), "{}", stderr(&r));
}

#[test]
fn status_lists_running_instances_and_watches_one_until_its_plant_stops() {
    let dir = Scratch::new("watch");
    let inst = instance("watch");
    let sup = Guarded::spawn(&mut loop_run(&bin("fuzzyloop"), &inst, "3s", dir.path()));
    // The instance appears in --list once its services exist.
    let start = Instant::now();
    let listed = loop {
        let out = run(fl().args(["status", "--list", "--json"]), T);
        let v: Value = serde_json::from_slice(&out.stdout).unwrap_or(Value::Null);
        if let Some(e) = v
            .as_array()
            .and_then(|a| a.iter().find(|e| e["instance"] == inst.as_str()))
        {
            if e["pids"]["plant"].is_number() {
                break e.clone();
            }
        }
        assert!(start.elapsed() < T, "{inst} never listed");
        std::thread::sleep(Duration::from_millis(50));
    };
    assert_eq!(listed["running"], true, "{listed}");
    // --watch prints one JSON object per line until the plant has stopped, then exits 0.
    let out = run_ok(
        fl().args([
            "status",
            "--watch",
            "--interval",
            "200ms",
            "--json",
            "--instance",
            &inst,
        ]),
        T,
    );
    let ticks: Vec<u64> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| {
            serde_json::from_str::<Value>(l).unwrap()["ticks"]
                .as_u64()
                .unwrap()
        })
        .collect();
    assert!(ticks.len() >= 4, "{ticks:?}");
    assert!(ticks.windows(2).all(|w| w[0] <= w[1]), "{ticks:?}");
    assert!(
        stderr(&out).contains("the plant has stopped"),
        "{}",
        stderr(&out)
    );
    assert!(sup.wait(T).status.success());
}
