//! The benchmarks run and write complete, consistent reports. No timing thresholds: only that
//! counts add up and percentiles are ordered.

mod common;

use common::*;
use fuzzyloop_rt::Percentiles;
use serde_json::Value;
use std::process::Command;
use std::time::Duration;

/// The percentiles at `v`, in the schema the services and the benchmark share.
fn percentiles(name: &str, v: &Value) -> Percentiles {
    serde_json::from_value(v.clone()).unwrap_or_else(|e| panic!("{name}: {e}: {v}"))
}

/// The benchmarks of this file, one at a time: each pins SCHED_FIFO processes to both
/// CPUs, and a spinning one would hold the CPU the other bench's processes need.
static ONE_BENCH_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn one_bench_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    // A panicking holder (a failed test) leaves the guard poisoned; the next one may still run.
    ONE_BENCH_AT_A_TIME
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// The JSON report a benchmark wrote into `dir`.
fn the_json_report(dir: &std::path::Path) -> Value {
    let json = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .find(|p| p.extension().is_some_and(|e| e == "json"))
        .expect("json report");
    read_json(&json)
}

fn assert_ordered(name: &str, v: &Value) -> Percentiles {
    let p = percentiles(name, v);
    assert!(p.count > 0, "{name}: empty {p:?}");
    let vals = [p.min, p.p50, p.p90, p.p99, p.p99_9, p.p99_99, p.max];
    assert!(
        vals.windows(2).all(|w| w[0] <= w[1]),
        "{name}: percentiles out of order {p:?}"
    );
    assert!(
        p.mean >= p.min as f64 && p.mean <= p.max as f64,
        "{name}: mean outside [min, max] {p:?}"
    );
    p
}

#[test]
fn jitter_benchmark_report_is_complete_and_consistent() {
    let _one = one_bench_at_a_time();
    let dir = Scratch::new("jitter");
    // The spin strategy needs plant and controller on CPUs of their own (said explicitly).
    let cfg_dir = Scratch::new("jitter-cfg");
    let cfg = cfg_dir.path().join("two-cpus.toml");
    std::fs::write(&cfg, "[rt]\nplant_cpu = 0\ncontroller_cpu = 1\n").unwrap();
    run_ok(
        Command::new(bin("fuzzyloop"))
            .arg("bench")
            .arg("jitter")
            .arg("--config")
            .arg(&cfg)
            .args([
                "--duration",
                "2s",
                "--rounds",
                "1",
                "--cpu-dma-latency",
                "off",
                "--wait",
                "event,spin",
                "--out",
            ])
            .arg(dir.path()),
        Duration::from_secs(180),
    );
    let files: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .collect();
    let json = files
        .iter()
        .find(|p| p.extension().is_some_and(|e| e == "json"))
        .expect("json report");
    for ext in ["md", "png"] {
        assert!(
            files
                .iter()
                .any(|p| p.extension().is_some_and(|e| e == ext)),
            "no .{ext} written"
        );
    }
    let r = read_json(json);
    for k in ["kernel", "cpu", "preemption"] {
        assert!(
            r["machine"][k].as_str().is_some_and(|s| !s.is_empty()),
            "machine.{k}: {}",
            r["machine"]
        );
    }
    assert!(r["counting"]
        .as_str()
        .is_some_and(|s| s.contains("skipped")));
    let conditions = r["conditions"].as_array().expect("conditions");
    assert_eq!(conditions.len(), 1);
    let c = &conditions[0];
    assert_eq!(c["cpu_dma_latency_us"], "off");
    let loops = c["loops"].as_array().expect("loops");
    assert_eq!(loops.len(), 2, "one variant per wait strategy");
    for (v, wait) in loops.iter().zip(["event", "spin"]) {
        assert_eq!(v["wait"], wait);
        let l = &v["totals"];
        assert_eq!(l["ticks"].as_u64(), Some(2000), "{wait}");
        assert!(l["deadline_misses"].as_u64().unwrap() <= 2000);
        assert_eq!(l["comparable_misses"], l["deadline_misses"]);
        assert_eq!(
            l["states_logged"].as_u64().unwrap() + l["states_lost"].as_u64().unwrap(),
            l["states_published"].as_u64().unwrap()
        );
        for h in [
            "wakeup",
            "response",
            "plant_compute",
            "period_interval",
            "controller_compute",
        ] {
            assert_ordered(h, &l["latency_ns"][h]);
        }
        // Every tick the plant slept for recorded one wake-up latency; the others ran late
        // without sleeping and are counted apart (as cyclictest skips them). One interval
        // between every two ticks.
        let overdue = l["overdue_ticks"]
            .as_u64()
            .unwrap_or_else(|| panic!("totals.overdue_ticks: {l}"));
        assert_eq!(
            percentiles("wakeup", &l["latency_ns"]["wakeup"]).count + overdue,
            2000,
            "{wait}: slept-for wake-ups + {overdue} overdue ticks"
        );
        assert_eq!(
            percentiles("period_interval", &l["latency_ns"]["period_interval"]).count,
            1999
        );
        // Event waits never poll; the spin strategy polls on both sides (a share of the
        // wall time in (0, 1)) and its controller sleeps to the lead before each tick.
        let spin = &l["spin_cpu_fraction"];
        let timer = percentiles("timer", &l["latency_ns"]["controller_timer_wakeup"]);
        for side in ["plant", "controller"] {
            let f = spin[side].as_f64().unwrap();
            if wait == "event" {
                assert_eq!(f, 0.0, "{side}");
            } else {
                assert!(f > 0.0 && f < 1.0, "{side}: {f}");
            }
            let cpu = l["cpu_fraction"][side].as_f64().unwrap();
            assert!(cpu > 0.0 && cpu >= f, "{side}: cpu {cpu}, spinning {f}");
        }
        if wait == "event" {
            assert_eq!(timer.count, 0);
        } else {
            assert!(timer.count > 1000, "{timer:?}");
        }
        // The round's figures are the plant's summary of that round (one round: the totals).
        let round = &v["per_round"][0];
        assert_eq!(round["ticks"], l["ticks"]);
        assert_eq!(round["deadline_misses"], l["deadline_misses"]);
        let w = percentiles("per_round wakeup", &round["wakeup_ns"]);
        assert_eq!(round["overdue_ticks"], l["overdue_ticks"]);
        assert_eq!(w.count + overdue, 2000);
        assert_eq!(
            w.max,
            percentiles("wakeup", &l["latency_ns"]["wakeup"]).max,
            "round max vs merged buckets"
        );
    }
    // The response's floors, measured in the same invocation (issue 25 item 1): both
    // hand-over kinds, one round of round trips each; each variant's ratio is against the round
    // trip of its own wait kind plus its own controller compute.
    let floors = &c["floors"];
    let per_round = floors["iterations_per_round"].as_u64().expect("iterations");
    for kind in ["busy", "event", "busy_paced", "event_paced"] {
        for h in ["one_way_ns", "round_trip_ns"] {
            let p = assert_ordered(&format!("floors.{kind}.{h}"), &floors[kind][h]);
            assert_eq!(p.count, per_round, "{kind} {h}");
        }
    }
    let ratios = c["ratios"].as_array().expect("ratios");
    assert_eq!(
        ratios.len(),
        2,
        "one per variant, with or without cyclictest"
    );
    for ((q, v), kind) in ratios.iter().zip(loops).zip(["event", "busy"]) {
        assert_eq!(q["wait"], v["wait"]);
        let rtt = percentiles("rtt", &floors[kind]["round_trip_ns"]);
        let l = &v["totals"]["latency_ns"];
        let compute = percentiles("compute", &l["controller_compute"]);
        let response = percentiles("response", &l["response"]);
        let f = &q["response_floor"];
        assert_eq!(
            f["floor_p50_ns"].as_u64(),
            Some(rtt.p50 + compute.p50),
            "{f}"
        );
        assert_eq!(
            f["floor_p99_ns"].as_u64(),
            Some(rtt.p99 + compute.p99),
            "{f}"
        );
        let r50 = f["p50"].as_f64().expect("p50 ratio");
        assert!(
            (r50 - response.p50 as f64 / (rtt.p50 + compute.p50) as f64).abs() < 1e-9,
            "{f}"
        );
        assert!(f["p99"].as_f64().is_some_and(|r| r > 0.0), "{f}");
        // Each variant's second floor: the round trip of its kind paced as the loop.
        let paced = &q["response_floor_paced"];
        let rtt = percentiles(
            "paced rtt",
            &floors[format!("{kind}_paced")]["round_trip_ns"],
        );
        assert_eq!(
            paced["floor_p50_ns"].as_u64(),
            Some(rtt.p50 + compute.p50),
            "{paced}"
        );
        assert!(paced["p50"].as_f64().is_some_and(|r| r > 0.0), "{paced}");
    }
    let ct = &c["cyclictest"];
    if ct["available"].as_bool() != Some(false) {
        // One cyclictest thread per loop thread: the plant's CPU and priority, then the
        // controller's; misses counted as the loop counts them.
        let threads = ct["threads"].as_array().expect("threads");
        assert_eq!(threads.len(), 2);
        let mut comparable = 0;
        for (t, role) in threads.iter().zip(["plant", "controller"]) {
            assert_eq!(t["role"], role);
            let planned = t["planned_cycles"].as_u64().unwrap();
            let cycles = t["cycles"].as_u64().unwrap();
            let skipped = t["skipped_cycles"].as_u64().unwrap();
            assert_eq!(planned, 2000);
            assert!(cycles > 1000 && cycles <= planned, "{t}");
            assert_eq!(cycles + skipped, planned, "{t}");
            assert_ordered(role, &t["wakeup_ns"]);
            comparable += t["over_period_wakeups"].as_u64().unwrap() + skipped;
        }
        assert_eq!(
            (threads[0]["cpu"].as_i64(), threads[1]["cpu"].as_i64()),
            (Some(0), Some(1))
        );
        assert_eq!(
            (
                threads[0]["priority"].as_u64(),
                threads[1]["priority"].as_u64()
            ),
            (Some(80), Some(79))
        );
        assert_eq!(ct["comparable_misses"].as_u64(), Some(comparable));
        assert!(ratios[0]["wakeup_p50"].as_f64().is_some());
    } else {
        // Under CI=true this fails, naming what is missing (.ci/run installs rt-tests).
        skip("cyclictest (apt-get install rt-tests): loop-only report checked");
    }
}

/// Plant and controller on one CPU (issue 25 item 5 compares it with two): the bench measures
/// only the event hand-over its event waits use. It used to measure the busy one as well and
/// failed after 10 s ("no pong for ping 0"): two spinning SCHED_FIFO sides on one CPU.
#[test]
fn jitter_benchmark_runs_with_plant_and_controller_on_one_cpu() {
    let _one = one_bench_at_a_time();
    let dir = Scratch::new("jitter-one-cpu");
    let cfg_dir = Scratch::new("jitter-one-cpu-cfg");
    let cfg = cfg_dir.path().join("one-cpu.toml");
    std::fs::write(&cfg, "[rt]\nplant_cpu = 0\ncontroller_cpu = 0\n").unwrap();
    run_ok(
        Command::new(bin("fuzzyloop"))
            .args(["bench", "jitter", "--config"])
            .arg(&cfg)
            .args([
                "--duration",
                "1s",
                "--rounds",
                "1",
                "--cpu-dma-latency",
                "off",
            ])
            .arg("--out")
            .arg(dir.path()),
        Duration::from_secs(120),
    );
    let r = the_json_report(dir.path());
    assert_eq!(
        (
            r["cpus"]["plant"].as_i64(),
            r["cpus"]["controller"].as_i64()
        ),
        (Some(0), Some(0))
    );
    let c = &r["conditions"][0];
    let floors = &c["floors"];
    let per_round = floors["iterations_per_round"].as_u64().expect("iterations");
    let event = assert_ordered(
        "floors.event.round_trip_ns",
        &floors["event"]["round_trip_ns"],
    );
    assert_eq!(event.count, per_round);
    // The event round trip paced as the loop works on one CPU too (nobody spins).
    assert_eq!(
        percentiles("event_paced", &floors["event_paced"]["round_trip_ns"]).count,
        per_round,
        "{floors}"
    );
    for kind in ["busy", "busy_paced"] {
        assert_eq!(
            percentiles(kind, &floors[kind]["round_trip_ns"]).count,
            0,
            "no spin variant, so no busy hand-over: {floors}"
        );
    }
    let loops = c["loops"].as_array().expect("loops");
    assert_eq!(loops.len(), 1);
    assert_eq!(loops[0]["wait"], "event");
    assert!(
        c["ratios"][0]["response_floor"]["p50"]
            .as_f64()
            .is_some_and(|x| x > 0.0),
        "{c}"
    );
}

#[test]
fn ipc_benchmark_report_is_complete_and_consistent() {
    let _one = one_bench_at_a_time();
    let dir = Scratch::new("ipc");
    run_ok(
        Command::new(bin("fuzzyloop"))
            .args([
                "bench",
                "ipc",
                "--iterations",
                "300",
                "--cpu-dma-latency",
                "off,0",
                "--out",
            ])
            .arg(dir.path()),
        Duration::from_secs(120),
    );
    let report = the_json_report(dir.path());
    let conditions = report["conditions"].as_array().expect("conditions");
    assert_eq!(conditions[0]["cpu_dma_latency_us"], "off");
    assert_eq!(conditions[1]["cpu_dma_latency_us"], 0);
    for r in conditions {
        if let Some(why) = r["skipped"].as_str() {
            // Only the PM QoS hold may be missing, and only without root.
            assert!(!is_root() && r["cpu_dma_latency_us"] == 0, "{why}");
            continue;
        }
        for case in [
            "threads_busy_wait_floor",
            "iceoryx2_two_process_busy_wait",
            "iceoryx2_two_process_event",
        ] {
            for k in ["one_way_ns", "round_trip_ns"] {
                let p = &r["cases"][case][k];
                assert_eq!(p["count"].as_u64(), Some(300), "{case}.{k}");
                let v: Vec<u64> = ["p50", "p90", "p99", "p99_9", "max"]
                    .iter()
                    .map(|q| p[*q].as_u64().unwrap())
                    .collect();
                assert!(
                    v.windows(2).all(|w| w[0] <= w[1]),
                    "{case}.{k} out of order: {p}"
                );
            }
            // A round trip contains a one-way trip.
            assert!(
                r["cases"][case]["round_trip_ns"]["p50"].as_u64()
                    >= r["cases"][case]["one_way_ns"]["p50"].as_u64()
            );
        }
    }
}
