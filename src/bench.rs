//! `fuzzyloop bench jitter`: the three-process loop and cyclictest, alternately, with the same
//! period, priority and CPU, so both see the same hypervisor noise. Figures go to
//! `docs/results/` as JSON (every percentile, counts, machine), Markdown and PNG.

use crate::plot::{write_ccdf_png, write_png, Panel, Series};
use crate::run::{self, RunOptions};
use anyhow::{bail, Context, Result};
use fuzzyloop_config::Config;
use hdrhistogram::Histogram;
use plotters::style::{RGBColor, BLUE, RED};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

const GREEN: RGBColor = RGBColor(0, 140, 0);

/// Background load during both halves of a round.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Load {
    None,
    Cpu,
    Mem,
    Io,
}

/// Options of `bench jitter`.
pub struct JitterOptions {
    pub config: Config,
    pub duration: f64,
    pub period: f64,
    pub rounds: u32,
    pub load: Load,
    pub out: PathBuf,
}

fn new_hist() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 100_000_000_000, 3)
        .unwrap_or_else(|_| unreachable!("constant bounds are valid"))
}

fn add_buckets(h: &mut Histogram<u64>, buckets: &Value, scale: u64) {
    if let Some(arr) = buckets.as_array() {
        for b in arr {
            if let (Some(v), Some(c)) = (b[0].as_u64(), b[1].as_u64()) {
                h.saturating_record_n((v * scale).max(1), c);
            }
        }
    }
}

/// Every percentile of a histogram in ns.
pub fn percentiles(h: &Histogram<u64>) -> Value {
    if h.is_empty() {
        return json!({ "count": 0 });
    }
    json!({
        "count": h.len(),
        "min": h.min(),
        "mean": h.mean(),
        "p50": h.value_at_quantile(0.5),
        "p90": h.value_at_quantile(0.9),
        "p99": h.value_at_quantile(0.99),
        "p99_9": h.value_at_quantile(0.999),
        "p99_99": h.value_at_quantile(0.9999),
        "max": h.max(),
    })
}

fn machine() -> Value {
    let read = |p: &str| {
        std::fs::read_to_string(p)
            .unwrap_or_default()
            .trim()
            .to_string()
    };
    let cpu = read("/proc/cpuinfo")
        .lines()
        .find(|l| l.starts_with("model name"))
        .and_then(|l| l.split(':').nth(1))
        .unwrap_or("")
        .trim()
        .to_string();
    let uname = |flag: &str| {
        Command::new("uname")
            .arg(flag)
            .output()
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
            .unwrap_or_default()
    };
    let version = uname("-v");
    let preempt = if read("/sys/kernel/realtime") == "1" || version.contains("PREEMPT_RT") {
        "PREEMPT_RT"
    } else if version.contains("PREEMPT_DYNAMIC") {
        "PREEMPT_DYNAMIC"
    } else if version.contains("PREEMPT") {
        "PREEMPT"
    } else {
        "none"
    };
    json!({
        "kernel": uname("-r"),
        "kernel_version": version,
        "preemption": preempt,
        "cpu": cpu,
        "cpus": std::thread::available_parallelism().map(|n| n.get()).unwrap_or(0),
        "root": unsafe { libc::geteuid() } == 0,
    })
}

fn have(cmd: &str) -> bool {
    Command::new("sh")
        .args(["-c", &format!("command -v {cmd} >/dev/null 2>&1")])
        .status()
        .map(|s| s.success())
        .unwrap_or(false)
}

/// A bounded stress-ng load, ended on drop.
struct LoadGuard(Option<Child>);

impl Drop for LoadGuard {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn start_load(load: Load, seconds: f64) -> Result<LoadGuard> {
    if load == Load::None {
        return Ok(LoadGuard(None));
    }
    if !have("stress-ng") {
        bail!("--load needs stress-ng: apt-get install stress-ng");
    }
    let timeout = format!("{}s", seconds.ceil() as u64 + 5);
    let args: Vec<&str> = match load {
        Load::Cpu => vec!["--cpu", "2"],
        Load::Mem => vec!["--vm", "2", "--vm-bytes", "512M"],
        Load::Io => vec!["--hdd", "1", "--hdd-bytes", "256M", "--io", "1"],
        Load::None => unreachable!(),
    };
    let child = Command::new("stress-ng")
        .args(&args)
        .args(["--timeout", &timeout, "--quiet"])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .context("cannot start stress-ng")?;
    Ok(LoadGuard(Some(child)))
}

struct CyclictestResult {
    wakeup: Histogram<u64>,
    over_period: u64,
    overflows: u64,
    cycles: u64,
}

fn cyclictest(cfg: &Config, duration: f64, period: f64, dir: &Path) -> Result<CyclictestResult> {
    let period_us = (period * 1e6).round().max(1.0) as u64;
    let limit_us = (10 * period_us).max(20_000);
    let json_path = dir.join("cyclictest.json");
    let mut cmd = Command::new("cyclictest");
    cmd.args(["-m", "-q", "-t", "1"])
        .arg(format!("-p{}", cfg.rt.plant_priority.max(1)))
        .arg(format!("-i{period_us}"))
        .arg(format!("-D{}", duration.ceil() as u64))
        .arg(format!("-h{limit_us}"))
        .arg(format!("--json={}", json_path.display()))
        .arg(format!(
            "--histfile={}",
            dir.join("cyclictest.hist").display()
        ));
    if cfg.rt.plant_cpu >= 0 {
        cmd.arg(format!("-a{}", cfg.rt.plant_cpu));
    }
    let out = cmd
        .stdin(Stdio::null())
        .output()
        .context("cannot run cyclictest")?;
    if !out.status.success() {
        bail!(
            "cyclictest failed ({}): {}",
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    let v: Value = serde_json::from_str(
        &std::fs::read_to_string(&json_path).context("cyclictest wrote no JSON")?,
    )
    .context("cyclictest JSON")?;
    let mut wakeup = new_hist();
    let mut over = 0;
    let th = &v["thread"]["0"];
    if let Some(map) = th["histogram"].as_object() {
        for (us, count) in map {
            let (Ok(us), Some(c)) = (us.parse::<u64>(), count.as_u64()) else {
                continue;
            };
            wakeup.saturating_record_n((us * 1000).max(1), c);
            if us >= period_us {
                over += c;
            }
        }
    }
    // Overflows (beyond the histogram range) are over-period by construction.
    let hist_text = std::fs::read_to_string(dir.join("cyclictest.hist")).unwrap_or_default();
    let overflows = hist_text
        .lines()
        .find(|l| l.starts_with("# Histogram Overflows"))
        .and_then(|l| l.split(':').nth(1))
        .and_then(|s| s.trim().parse::<u64>().ok())
        .unwrap_or(0);
    if overflows > 0 {
        let max_us = th["max"].as_u64().unwrap_or(limit_us);
        wakeup.saturating_record_n(max_us * 1000, overflows);
    }
    Ok(CyclictestResult {
        cycles: wakeup.len(),
        wakeup,
        over_period: over + overflows,
        overflows,
    })
}

fn ratio(a: &Value, b: &Value, key: &str) -> Value {
    match (a[key].as_f64(), b[key].as_f64()) {
        (Some(x), Some(y)) if y > 0.0 => json!(x / y),
        _ => Value::Null,
    }
}

fn us(v: &Value) -> String {
    v.as_f64()
        .map(|x| format!("{:.1}", x / 1000.0))
        .unwrap_or_else(|| "–".into())
}

/// Run the benchmark; returns the JSON report path.
pub fn jitter(opts: JitterOptions) -> Result<PathBuf> {
    let mut cfg = opts.config.clone();
    cfg.timing.period = opts.period;
    cfg.timing.duration = opts.duration;
    cfg.validate()?;
    let ct_available = have("cyclictest");
    if !ct_available {
        eprintln!("warning: cyclictest not found (apt-get install rt-tests): reporting the loop's own figures only");
    }
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("cannot create {}", opts.out.display()))?;
    let stamp = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    let tag = format!(
        "jitter-{}us-{:?}-{stamp}",
        (opts.period * 1e6).round() as u64,
        opts.load
    )
    .to_lowercase();
    let work = std::env::temp_dir().join(format!("fuzzyloop-{tag}"));
    std::fs::create_dir_all(&work)?;

    let names = ["wakeup", "response", "plant_compute", "period_interval"];
    let mut loop_h: Vec<Histogram<u64>> = names.iter().map(|_| new_hist()).collect();
    let mut ctrl_compute = new_hist();
    let mut ct_h = new_hist();
    let (mut ticks, mut misses, mut safe_entries, mut ct_over, mut ct_cycles, mut ct_overflows) =
        (0u64, 0u64, 0u64, 0u64, 0u64, 0u64);
    let (mut states_pub, mut states_recv, mut states_lost) = (0u64, 0u64, 0u64);
    let mut rounds = Vec::new();
    let mut series: Vec<(f64, f64)> = Vec::new();
    let mut miss_marks: Vec<(f64, f64)> = Vec::new();
    let bar = indicatif::ProgressBar::new(opts.rounds as u64 * 2);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} halves  {msg}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    for round in 1..=opts.rounds {
        bar.set_message(format!("round {round}: loop"));
        let _load = start_load(opts.load, opts.duration)?;
        let mut rcfg = cfg.clone();
        rcfg.ipc.instance = format!("bench{}-{round}", std::process::id());
        let run_dir = run::run(RunOptions {
            config: rcfg,
            out: work.clone(),
            require_rt: false,
            plots: false,
            quiet: true,
            report: false,
        })?;
        drop(_load);
        bar.inc(1);
        let read = |name: &str| run::read_json(&run_dir.join(name));
        let plant = read("plant.json")?;
        let ph = read("plant-histograms.json")?;
        let ch = read("controller-histograms.json")?;
        let logger = read("logger.json")?;
        for (h, n) in loop_h.iter_mut().zip(names) {
            add_buckets(h, &ph[n], 1);
        }
        add_buckets(&mut ctrl_compute, &ch["compute"], 1);
        let r_ticks = plant["ticks"].as_u64().unwrap_or(0);
        let r_misses = plant["deadline_misses"].as_u64().unwrap_or(0);
        ticks += r_ticks;
        misses += r_misses;
        safe_entries += plant["safe_state_entries"].as_u64().unwrap_or(0);
        states_pub += plant["states_published"].as_u64().unwrap_or(0);
        states_recv += logger["states_received"].as_u64().unwrap_or(0);
        states_lost += logger["states_lost"].as_u64().unwrap_or(0);
        if round == 1 {
            // Time series of the response (command published − state published) from the log.
            let text = std::fs::read_to_string(run_dir.join("log.csv")).unwrap_or_default();
            for line in text.lines().skip(1) {
                let f: Vec<&str> = line.split(',').collect();
                let t: f64 = f.get(1).and_then(|v| v.parse().ok()).unwrap_or(0.0);
                let flags: u32 = f.get(19).and_then(|v| v.parse().ok()).unwrap_or(0);
                let sp: Option<u64> = f.get(15).and_then(|v| v.parse().ok());
                let cp: Option<u64> = f.get(17).and_then(|v| v.parse().ok());
                if let (Some(sp), Some(cp)) = (sp, cp) {
                    series.push((t, cp.saturating_sub(sp) as f64 / 1000.0));
                }
                if flags & 1 != 0 {
                    miss_marks.push((t, opts.period * 1e6));
                }
            }
        }
        let mut r = json!({ "round": round, "loop": { "ticks": r_ticks, "deadline_misses": r_misses, "wakeup_ns": plant["latency_ns"]["wakeup"], "response_ns": plant["latency_ns"]["response"] } });
        if ct_available {
            bar.set_message(format!("round {round}: cyclictest"));
            let _load = start_load(opts.load, opts.duration)?;
            let ct = cyclictest(&cfg, opts.duration, opts.period, &work)?;
            drop(_load);
            r["cyclictest"] = json!({ "cycles": ct.cycles, "over_period": ct.over_period, "wakeup_ns": percentiles(&ct.wakeup) });
            ct_h.add(&ct.wakeup).ok();
            ct_over += ct.over_period;
            ct_cycles += ct.cycles;
            ct_overflows += ct.overflows;
        }
        bar.inc(1);
        rounds.push(r);
    }
    bar.finish_and_clear();

    let loop_wakeup = percentiles(&loop_h[0]);
    let ct_wakeup = percentiles(&ct_h);
    let mut report = json!({
        "benchmark": "jitter",
        "machine": machine(),
        "period_s": opts.period,
        "duration_s": opts.duration,
        "rounds": opts.rounds,
        "load": format!("{:?}", opts.load).to_lowercase(),
        "priority": cfg.rt.plant_priority,
        "cpus": { "plant": cfg.rt.plant_cpu, "controller": cfg.rt.controller_cpu },
        "loop": {
            "ticks": ticks,
            "deadline_misses": misses,
            "miss_ratio": if ticks > 0 { misses as f64 / ticks as f64 } else { 0.0 },
            "safe_state_entries": safe_entries,
            "states_published": states_pub,
            "states_logged": states_recv,
            "states_lost": states_lost,
            "latency_ns": {
                "wakeup": loop_wakeup,
                "response": percentiles(&loop_h[1]),
                "plant_compute": percentiles(&loop_h[2]),
                "period_interval": percentiles(&loop_h[3]),
                "controller_compute": percentiles(&ctrl_compute),
            },
        },
        "per_round": rounds,
    });
    if ct_available {
        report["cyclictest"] = json!({ "cycles": ct_cycles, "over_period_wakeups": ct_over, "histogram_overflows": ct_overflows, "wakeup_ns": ct_wakeup });
        report["ratios_loop_over_cyclictest"] = json!({
            "wakeup_p99": ratio(&loop_wakeup, &ct_wakeup, "p99"),
            "wakeup_p99_9": ratio(&loop_wakeup, &ct_wakeup, "p99_9"),
            "wakeup_max": ratio(&loop_wakeup, &ct_wakeup, "max"),
            "response_p99_vs_cyclictest_p99": ratio(&report["loop"]["latency_ns"]["response"], &ct_wakeup, "p99"),
            "misses_vs_over_period": if ct_over > 0 { json!(misses as f64 / ct_over as f64) } else { Value::Null },
        });
    } else {
        report["cyclictest"] = json!({ "available": false, "install": "apt-get install rt-tests" });
    }

    let json_path = opts.out.join(format!("{tag}.json"));
    std::fs::write(&json_path, serde_json::to_string_pretty(&report)?)
        .with_context(|| format!("cannot write {}", json_path.display()))?;
    let md = markdown(&report);
    std::fs::write(opts.out.join(format!("{tag}.md")), &md)?;
    print!("{md}");

    // Plots: distributions on a log scale, and the response time series with misses marked.
    let dist = |h: &Histogram<u64>| -> Vec<(f64, f64)> {
        let total = h.len().max(1) as f64;
        let mut above = h.len();
        let mut pts = Vec::new();
        for v in h.iter_recorded() {
            above -= v.count_at_value();
            pts.push((v.value_iterated_to() as f64 / 1000.0, above as f64 / total));
        }
        pts
    };
    let mut series_dist = vec![
        Series {
            label: "loop tick wake-up",
            points: dist(&loop_h[0]),
            color: BLUE,
        },
        Series {
            label: "loop controller response",
            points: dist(&loop_h[1]),
            color: GREEN,
        },
    ];
    if ct_available {
        series_dist.push(Series {
            label: "cyclictest wake-up",
            points: dist(&ct_h),
            color: RED,
        });
    }
    let png1 = opts.out.join(format!("{tag}_latency.png"));
    write_ccdf_png(
        &png1,
        "Latency tails: loop vs cyclictest (same period, priority, CPU)",
        &series_dist,
    )?;
    let png2 = opts.out.join(format!("{tag}_timeseries.png"));
    write_png(
        &png2,
        &[Panel {
            title:
                "Round 1: command published - state published, deadline misses at the period line",
            x_label: "t [s]",
            y_label: "us",
            series: vec![
                Series {
                    label: "response",
                    points: series,
                    color: BLUE,
                },
                Series {
                    label: "deadline miss",
                    points: miss_marks,
                    color: RED,
                },
            ],
            log_y: true,
        }],
        1000,
    )?;
    println!(
        "\nreport: {}\nplots:  {}\n        {}",
        json_path.display(),
        png1.display(),
        png2.display()
    );
    let _ = std::fs::remove_dir_all(&work);
    Ok(json_path)
}

fn markdown(r: &Value) -> String {
    let l = &r["loop"]["latency_ns"];
    let c = &r["cyclictest"]["wakeup_ns"];
    let row = |name: &str, v: &Value| {
        format!(
            "| {name} | {} | {} | {} | {} | {} | {} |\n",
            us(&v["p50"]),
            us(&v["p90"]),
            us(&v["p99"]),
            us(&v["p99_9"]),
            us(&v["p99_99"]),
            us(&v["max"])
        )
    };
    let mut s = format!(
        "# Jitter benchmark: period {} us, {} x {} s, load {}\n\nMachine: {} ({}), kernel {}, {} CPUs. SCHED_FIFO {}, plant CPU {}, controller CPU {}.\n\n",
        (r["period_s"].as_f64().unwrap_or(0.0) * 1e6).round(),
        r["rounds"],
        r["duration_s"],
        r["load"].as_str().unwrap_or(""),
        r["machine"]["cpu"].as_str().unwrap_or(""),
        r["machine"]["preemption"].as_str().unwrap_or(""),
        r["machine"]["kernel"].as_str().unwrap_or(""),
        r["machine"]["cpus"],
        r["priority"],
        r["cpus"]["plant"],
        r["cpus"]["controller"],
    );
    s += &format!(
        "**Deadline misses:** loop {} of {} ticks ({:.3} %), safe state entered {}x; cyclictest over-period wake-ups {} of {} cycles.\n\n",
        r["loop"]["deadline_misses"],
        r["loop"]["ticks"],
        r["loop"]["miss_ratio"].as_f64().unwrap_or(0.0) * 100.0,
        r["loop"]["safe_state_entries"],
        r["cyclictest"]["over_period_wakeups"],
        r["cyclictest"]["cycles"],
    );
    s += "| latency [us] | p50 | p90 | p99 | p99.9 | p99.99 | max |\n|---|---|---|---|---|---|---|\n";
    s += &row("loop tick wake-up", &l["wakeup"]);
    s += &row("cyclictest wake-up", c);
    s += &row(
        "controller response (state pub -> cmd at plant)",
        &l["response"],
    );
    s += &row("period-to-period interval", &l["period_interval"]);
    s += &row("plant compute", &l["plant_compute"]);
    s += &row("controller compute", &l["controller_compute"]);
    let q = &r["ratios_loop_over_cyclictest"];
    let f = |v: &Value| {
        v.as_f64()
            .map(|x| format!("{x:.2}"))
            .unwrap_or_else(|| "–".into())
    };
    s += &format!(
        "\nRatios loop / cyclictest: wake-up p99 {}, p99.9 {}, max {}; response p99 / cyclictest p99 {}; misses / over-period wake-ups {}.\n",
        f(&q["wakeup_p99"]),
        f(&q["wakeup_p99_9"]),
        f(&q["wakeup_max"]),
        f(&q["response_p99_vs_cyclictest_p99"]),
        f(&q["misses_vs_over_period"])
    );
    s
}
