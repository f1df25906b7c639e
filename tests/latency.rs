//! The latency settings of issue 10 on real runs of the three processes over iceoryx2: the
//! spin strategy and the PM QoS hold are applied by both processes and reported (report.json,
//! the printed report, the summaries), the retired key and a spin on a shared CPU are refused
//! by name. No timing is asserted: the benchmarks measure (docs/latency.md).

mod common;

use common::*;
use fuzzyloop_services::summary::{self, ControllerSummary, PlantSummary};
use std::process::Command;
use std::time::Duration;

const T: Duration = Duration::from_secs(90);

#[test]
fn spin_strategy_and_pm_qos_are_applied_and_reported() {
    let dir = Scratch::new("latency");
    let cfg = dir.path().join("spin.toml");
    std::fs::write(
        &cfg,
        "[rt]\ncontroller_cpu = 1\nwait = \"spin\"\nspin_window = \"150us\"\nspin_lead = \"10us\"\ncpu_dma_latency_us = 0\n",
    )
    .unwrap();
    let inst = instance("spin");
    let out = run_ok(
        loop_run(&bin("fuzzyloop"), &inst, "2s", &dir.path().join("r"))
            .arg("--config")
            .arg(&cfg),
        T,
    );
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    let run_dir = run_dir_in(&dir.path().join("r"));
    let j = read_report(&run_dir.join("report.json"));
    let p: PlantSummary = summary::read(&run_dir.join("plant.json")).unwrap();
    let c: ControllerSummary = summary::read(&run_dir.join("controller.json")).unwrap();
    for (side, w, rt) in [
        ("plant", &p.wait, &j.realtime.plant),
        ("controller", &c.wait, &j.realtime.controller),
    ] {
        assert_eq!(w.strategy, "spin", "{side}");
        assert_eq!(w.spin_window_ns, 150_000, "{side}");
        // Every wait either found its sample while polling or polled its whole window.
        assert!(w.spin_hits > 0, "{side}: {w:?}");
        assert!(w.spin_fallbacks <= 2000, "{side}: {w:?}");
        assert!(
            w.spin_cpu_fraction > 0.0 && w.spin_cpu_fraction < 1.0,
            "{side}: {w:?}"
        );
        assert!(
            w.spin_ns_total as f64 <= 2000.0 * 150_000.0 + 150_000.0,
            "{side}: {w:?}"
        );
        assert_eq!(rt.wait.strategy, "spin", "{side}");
        assert_eq!(rt.wait.spin_hits, w.spin_hits, "{side}");
        if is_root() {
            assert_eq!(rt.cpu_dma_latency_us, Some(0), "{side}");
        } else {
            // Not granted: said, and the run went on best effort.
            assert_eq!(rt.cpu_dma_latency_us, None, "{side}");
            assert!(
                rt.warnings
                    .iter()
                    .any(|w| w.contains("/dev/cpu_dma_latency")),
                "{side}: {rt:?}"
            );
        }
    }
    // The controller's absolute sleep before each tick was measured (one per answered state,
    // less the first and those that came too late to sleep).
    assert!(c.latency_ns.timer_wakeup.count > 1000, "{:?}", c.latency_ns);
    let waits = text
        .lines()
        .find(|l| l.starts_with("  waits "))
        .unwrap_or_else(|| panic!("no waits line in\n{text}"));
    assert!(
        waits.contains("plant spin (150 us window") && waits.contains("controller spin"),
        "{waits}"
    );
    let qos = text
        .lines()
        .find(|l| l.starts_with("  cpu_dma_latency "))
        .unwrap_or_else(|| panic!("no cpu_dma_latency line in\n{text}"));
    if is_root() {
        assert!(
            qos.contains("plant held at 0 us, controller held at 0 us"),
            "{qos}"
        );
    } else {
        assert!(qos.contains("plant off, controller off"), "{qos}");
    }
    assert_eq!(p.ticks, 2000);
}

#[test]
fn retired_and_contradictory_latency_settings_are_refused_by_name() {
    let dir = Scratch::new("latency-bad");
    for (toml, key, says) in [
        (
            "[rt]\nbusy_wait = true\n",
            "rt.busy_wait",
            "rt.wait = \"spin\"",
        ),
        (
            "[rt]\nwait = \"spin\"\nplant_cpu = 0\ncontroller_cpu = 0\n",
            "rt.wait",
            "share CPU 0",
        ),
        (
            "[rt]\nspin_window = \"2ms\"\n",
            "rt.spin_window",
            "timing.period",
        ),
        (
            "[rt]\ncpu_dma_latency_us = \"low\"\n",
            "cpu_dma_latency_us",
            "off",
        ),
    ] {
        let f = dir.path().join("bad.toml");
        std::fs::write(&f, toml).unwrap();
        let o = run(
            Command::new(bin("fuzzyloop"))
                .args(["config", "check"])
                .arg(&f),
            T,
        );
        assert_eq!(o.status.code(), Some(2), "{toml}");
        let e = stderr(&o);
        assert!(e.contains(key) && e.contains(says), "{toml}: {e}");
    }
}

/// Issue 25, item 4: a plant stopped for 20 ms (SIGSTOP … SIGCONT) comes back with t_k long
/// past and runs the ticks it missed back to back. It did not sleep for those: the wake-up
/// histogram leaves them out and the report counts them apart (`deadlines.overdue_ticks`),
/// as cyclictest records one wake-up per sleep and skips the cycles it overslept. Counts
/// only, no timing: each stall is at least 20 ms, i.e. at least ~19 overdue ticks.
#[test]
fn ticks_run_late_after_a_stall_are_counted_apart_from_wake_ups() {
    use fuzzyloop_engine::{read_log, LogRow};
    use fuzzyloop_ipc::{Instance, Role};
    use fuzzyloop_samples::STATE_FLAG_TICK_OVERDUE;
    const STALLS: u64 = 3;
    let dir = Scratch::new("stall");
    let inst = instance("stall");
    let out = dir.path().join("r");
    let run = Guarded::spawn(&mut loop_run(&bin("fuzzyloop"), &inst, "3s", &out));
    let i = Instance::new(&inst).unwrap();
    let start = std::time::Instant::now();
    let plant = loop {
        if let Some(pid) = i.running(Role::Plant) {
            break pid;
        }
        assert!(start.elapsed() < T, "the run's plant never started");
        std::thread::sleep(Duration::from_millis(10));
    };
    // Ticking by now (the controller connects within a few hundred ms).
    std::thread::sleep(Duration::from_millis(800));
    for _ in 0..STALLS {
        unsafe { libc::kill(plant, libc::SIGSTOP) };
        std::thread::sleep(Duration::from_millis(20));
        unsafe { libc::kill(plant, libc::SIGCONT) };
        std::thread::sleep(Duration::from_millis(300));
    }
    let o = run.wait(T);
    assert!(o.status.success(), "{}", stderr(&o));
    let run_dir = run_dir_in(&out);
    let j = read_report(&run_dir.join("report.json"));
    let overdue = j.deadlines.overdue_ticks;
    let w = &j.latency_ns.wakeup;
    // Every tick is either a wake-up or overdue, never both.
    assert_eq!(w.count + overdue, j.ticks, "{w:?}, {overdue} overdue");
    assert!(
        overdue >= STALLS * 15,
        "{overdue} overdue ticks after {STALLS} stalls of 20 ms"
    );
    // The log carries the same ticks (STATE_FLAG_TICK_OVERDUE), in runs: one per stall.
    let rows: Vec<LogRow<1>> = read_log(&run_dir.join("log.csv")).unwrap();
    let flagged = |r: &LogRow<1>| {
        r.timing
            .as_ref()
            .is_some_and(|t| t.plant_flags & STATE_FLAG_TICK_OVERDUE != 0)
    };
    let logged_overdue = rows.iter().filter(|r| flagged(r)).count() as u64;
    if j.logged.states_lost == 0 {
        assert_eq!(logged_overdue, overdue);
    }
    let episodes = rows
        .windows(2)
        .filter(|p| !flagged(&p[0]) && flagged(&p[1]))
        .count() as u64;
    assert!(episodes >= STALLS, "{episodes} runs of overdue ticks");
    // The stall shows in one wake-up (the tick the plant slept through), not in one per
    // tick it caught up: at most one wake-up of a period or more per run of overdue ticks.
    let h = read_json(&run_dir.join("plant-histograms.json"));
    let p: PlantSummary = summary::read(&run_dir.join("plant.json")).unwrap();
    // A bucket's value is its upper edge (3 significant digits): stay clear of it.
    let period_ns = p.period_ns + p.period_ns / 100;
    let over_period: u64 = h["wakeup"]
        .as_array()
        .expect("wakeup buckets")
        .iter()
        .filter(|b| b[0].as_u64().unwrap_or(0) >= period_ns)
        .map(|b| b[1].as_u64().unwrap_or(0))
        .sum();
    assert!(
        over_period <= episodes,
        "{over_period} wake-ups of a period or more for {episodes} stalls: the ticks run late after a stall were recorded as wake-ups"
    );
}
