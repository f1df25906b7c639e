//! `fuzzyloop bench jitter`: the three-process loop and cyclictest, alternately, with the same
//! period, priority and CPU, so both see the same hypervisor noise. Figures go to
//! `docs/results/` as JSON (every percentile, counts, machine), Markdown and PNG.

use crate::plot::{write_ccdf_png, write_png, Panel, Series};
use crate::run::{self, RunOptions, Summaries};
use anyhow::{bail, Context, Result};
use fuzzyloop_config::Config;
use fuzzyloop_engine::{read_run_log, with_dof, DofVisitor};
use fuzzyloop_rt::Percentiles;
use fuzzyloop_samples::STATE_FLAG_COMMAND_MISSED;
use hdrhistogram::Histogram;
use plotters::style::{RGBColor, BLUE, RED};
use serde::Serialize;
use serde_json::Value;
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

/// Every percentile of a histogram in ns (all 0 when empty).
pub fn percentiles(h: &Histogram<u64>) -> Percentiles {
    if h.is_empty() {
        return Percentiles::default();
    }
    Percentiles {
        count: h.len(),
        min: h.min(),
        mean: h.mean(),
        p50: h.value_at_quantile(0.5),
        p90: h.value_at_quantile(0.9),
        p99: h.value_at_quantile(0.99),
        p99_9: h.value_at_quantile(0.999),
        p99_99: h.value_at_quantile(0.9999),
        max: h.max(),
        clamped: 0,
    }
}

/// The machine a benchmark ran on.
#[derive(Serialize)]
struct Machine {
    kernel: String,
    kernel_version: String,
    preemption: &'static str,
    cpu: String,
    cpus: usize,
    root: bool,
}

fn machine() -> Machine {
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
    let preemption = if read("/sys/kernel/realtime") == "1" || version.contains("PREEMPT_RT") {
        "PREEMPT_RT"
    } else if version.contains("PREEMPT_DYNAMIC") {
        "PREEMPT_DYNAMIC"
    } else if version.contains("PREEMPT") {
        "PREEMPT"
    } else {
        "none"
    };
    Machine {
        kernel: uname("-r"),
        kernel_version: version,
        preemption,
        cpu,
        cpus: std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(0),
        // SAFETY: geteuid has no preconditions.
        root: unsafe { libc::geteuid() } == 0,
    }
}

/// The JSON report of `bench jitter`.
#[derive(Serialize)]
struct JitterReport {
    benchmark: &'static str,
    machine: Machine,
    period_s: f64,
    duration_s: f64,
    rounds: u32,
    load: String,
    priority: u8,
    cpus: Cpus,
    #[serde(rename = "loop")]
    loop_: LoopTotals,
    per_round: Vec<Round>,
    cyclictest: CyclictestTotals,
    #[serde(skip_serializing_if = "Option::is_none")]
    ratios_loop_over_cyclictest: Option<Ratios>,
}

#[derive(Serialize)]
struct Cpus {
    plant: i32,
    controller: i32,
}

/// The loop's figures over all rounds.
#[derive(Serialize)]
struct LoopTotals {
    ticks: u64,
    deadline_misses: u64,
    miss_ratio: f64,
    safe_state_entries: u64,
    states_published: u64,
    states_logged: u64,
    states_lost: u64,
    latency_ns: LoopLatency,
}

#[derive(Serialize)]
struct LoopLatency {
    wakeup: Percentiles,
    response: Percentiles,
    plant_compute: Percentiles,
    period_interval: Percentiles,
    controller_compute: Percentiles,
}

#[derive(Serialize)]
struct Round {
    round: u32,
    #[serde(rename = "loop")]
    loop_: RoundLoop,
    #[serde(skip_serializing_if = "Option::is_none")]
    cyclictest: Option<RoundCyclictest>,
}

#[derive(Serialize)]
struct RoundLoop {
    ticks: u64,
    deadline_misses: u64,
    wakeup_ns: Percentiles,
    response_ns: Percentiles,
}

#[derive(Serialize)]
struct RoundCyclictest {
    cycles: u64,
    over_period: u64,
    wakeup_ns: Percentiles,
}

#[derive(Serialize)]
#[serde(untagged)]
enum CyclictestTotals {
    Measured {
        cycles: u64,
        over_period_wakeups: u64,
        histogram_overflows: u64,
        wakeup_ns: Percentiles,
    },
    Unavailable {
        available: bool,
        /// Why it was not run, and what to do.
        reason: String,
    },
}

#[derive(Serialize)]
struct Ratios {
    wakeup_p99: Option<f64>,
    wakeup_p99_9: Option<f64>,
    wakeup_max: Option<f64>,
    response_p99_vs_cyclictest_p99: Option<f64>,
    misses_vs_over_period: Option<f64>,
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

fn ratio(x: u64, y: u64) -> Option<f64> {
    (y > 0).then(|| x as f64 / y as f64)
}

/// A latency in us with one decimal, "–" when there is none.
fn us(p: Option<&Percentiles>, v: fn(&Percentiles) -> u64) -> String {
    match p {
        Some(p) if p.count > 0 => format!("{:.1}", v(p) as f64 / 1000.0),
        _ => "–".into(),
    }
}

/// Round 1's response time series and deadline misses from the run's log, for its n.
struct ResponseSeries<'a> {
    /// The run directory (all its log segments).
    run_dir: &'a Path,
    /// Where the misses are marked [us].
    period_us: f64,
}

/// (t, command published − state published [us]) and (t, period) at each miss.
type Series2 = (Vec<(f64, f64)>, Vec<(f64, f64)>);

impl DofVisitor for ResponseSeries<'_> {
    type Output = Result<Series2>;
    fn visit<const N: usize>(self) -> Result<Series2> {
        let (mut series, mut misses) = (Vec::new(), Vec::new());
        for r in read_run_log::<N>(self.run_dir)? {
            let Some(t) = &r.timing else { continue };
            if let Some(cp) = t.t_cmd_pub_ns {
                series.push((r.t, cp.saturating_sub(t.t_state_pub_ns) as f64 / 1000.0));
            }
            if t.plant_flags & STATE_FLAG_COMMAND_MISSED != 0 {
                misses.push((r.t, self.period_us));
            }
        }
        Ok((series, misses))
    }
}

/// Run the benchmark; returns the JSON report path.
pub fn jitter(opts: JitterOptions) -> Result<PathBuf> {
    let mut cfg = opts.config.clone();
    cfg.timing.period = opts.period;
    cfg.timing.duration = opts.duration;
    cfg.validate()?;
    let mut ct_available = have("cyclictest");
    let mut ct_reason = String::from("cyclictest not found: apt-get install rt-tests");
    if !ct_available {
        eprintln!("warning: {ct_reason}; reporting the loop's own figures only");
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
            out: Some(work.clone()),
            require_rt: false,
            plots: false,
            quiet: true,
            report: false,
            json: false,
            thresholds: Default::default(),
        })?;
        drop(_load);
        bar.inc(1);
        let Summaries { plant, logger, .. } = Summaries::read(&run_dir)?;
        // The histogram buckets have no schema of ours: (value ns, count) pairs.
        let ph = run::read_json(&run_dir.join("plant-histograms.json"))?;
        let ch = run::read_json(&run_dir.join("controller-histograms.json"))?;
        for (h, n) in loop_h.iter_mut().zip(names) {
            add_buckets(h, &ph[n], 1);
        }
        add_buckets(&mut ctrl_compute, &ch["compute"], 1);
        ticks += plant.ticks;
        misses += plant.deadline_misses;
        safe_entries += plant.safe_state_entries;
        states_pub += plant.states_published;
        states_recv += logger.rows;
        states_lost += logger.states_lost;
        if round == 1 {
            // Time series of the response (command published − state published) from the log.
            (series, miss_marks) = with_dof(
                cfg.dof(),
                ResponseSeries {
                    run_dir: &run_dir,
                    period_us: opts.period * 1e6,
                },
            )??;
        }
        let mut r = Round {
            round,
            loop_: RoundLoop {
                ticks: plant.ticks,
                deadline_misses: plant.deadline_misses,
                wakeup_ns: plant.latency_ns.wakeup,
                response_ns: plant.latency_ns.response,
            },
            cyclictest: None,
        };
        if ct_available {
            bar.set_message(format!("round {round}: cyclictest"));
            let _load = start_load(opts.load, opts.duration)?;
            let ct = cyclictest(&cfg, opts.duration, opts.period, &work);
            drop(_load);
            // Without the rights cyclictest needs (SCHED_FIFO, mlockall) the loop's own figures
            // are still a result: keep them, say why the anchor is missing.
            let ct = match ct {
                Ok(ct) => ct,
                Err(e) => {
                    ct_reason = format!(
                        "cyclictest failed ({e:#}); it needs root or CAP_SYS_NICE + CAP_IPC_LOCK"
                    );
                    eprintln!("warning: {ct_reason}; reporting the loop's own figures only");
                    ct_available = false;
                    bar.inc(1);
                    rounds.push(r);
                    continue;
                }
            };
            r.cyclictest = Some(RoundCyclictest {
                cycles: ct.cycles,
                over_period: ct.over_period,
                wakeup_ns: percentiles(&ct.wakeup),
            });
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
    let loop_response = percentiles(&loop_h[1]);
    let ct_wakeup = percentiles(&ct_h);
    let report = JitterReport {
        benchmark: "jitter",
        machine: machine(),
        period_s: opts.period,
        duration_s: opts.duration,
        rounds: opts.rounds,
        load: format!("{:?}", opts.load).to_lowercase(),
        priority: cfg.rt.plant_priority,
        cpus: Cpus {
            plant: cfg.rt.plant_cpu,
            controller: cfg.rt.controller_cpu,
        },
        loop_: LoopTotals {
            ticks,
            deadline_misses: misses,
            miss_ratio: ratio(misses, ticks).unwrap_or(0.0),
            safe_state_entries: safe_entries,
            states_published: states_pub,
            states_logged: states_recv,
            states_lost,
            latency_ns: LoopLatency {
                wakeup: loop_wakeup,
                response: loop_response,
                plant_compute: percentiles(&loop_h[2]),
                period_interval: percentiles(&loop_h[3]),
                controller_compute: percentiles(&ctrl_compute),
            },
        },
        per_round: rounds,
        cyclictest: if ct_available {
            CyclictestTotals::Measured {
                cycles: ct_cycles,
                over_period_wakeups: ct_over,
                histogram_overflows: ct_overflows,
                wakeup_ns: ct_wakeup,
            }
        } else {
            CyclictestTotals::Unavailable {
                available: false,
                reason: ct_reason.clone(),
            }
        },
        ratios_loop_over_cyclictest: ct_available.then(|| Ratios {
            wakeup_p99: ratio(loop_wakeup.p99, ct_wakeup.p99),
            wakeup_p99_9: ratio(loop_wakeup.p99_9, ct_wakeup.p99_9),
            wakeup_max: ratio(loop_wakeup.max, ct_wakeup.max),
            response_p99_vs_cyclictest_p99: ratio(loop_response.p99, ct_wakeup.p99),
            misses_vs_over_period: ratio(misses, ct_over),
        }),
    };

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
        Series::new("loop tick wake-up", dist(&loop_h[0]), BLUE),
        Series::new("loop controller response", dist(&loop_h[1]), GREEN),
    ];
    if ct_available {
        series_dist.push(Series::new("cyclictest wake-up", dist(&ct_h), RED));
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
                "Round 1: command published - state published, deadline misses at the period line"
                    .into(),
            x_label: "t [s]",
            y_label: "us",
            series: vec![
                Series::new("response", series, BLUE).thin(),
                // Misses are events: one marker each, not a line joining the first to the last.
                Series::markers(
                    format!("deadline miss ({})", miss_marks.len()),
                    miss_marks,
                    RED,
                ),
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

fn markdown(r: &JitterReport) -> String {
    let l = &r.loop_.latency_ns;
    let (ct_wakeup, ct_line) = match &r.cyclictest {
        CyclictestTotals::Measured {
            cycles,
            over_period_wakeups,
            wakeup_ns,
            ..
        } => (
            Some(wakeup_ns),
            format!("cyclictest over-period wake-ups {over_period_wakeups} of {cycles} cycles"),
        ),
        CyclictestTotals::Unavailable { reason, .. } => {
            (None, format!("cyclictest not run: {reason}"))
        }
    };
    let row = |name: &str, v: Option<&Percentiles>| {
        format!(
            "| {name} | {} | {} | {} | {} | {} | {} |\n",
            us(v, |p| p.p50),
            us(v, |p| p.p90),
            us(v, |p| p.p99),
            us(v, |p| p.p99_9),
            us(v, |p| p.p99_99),
            us(v, |p| p.max)
        )
    };
    let mut s = format!(
        "# Jitter benchmark: period {} us, {} x {} s, load {}\n\nMachine: {} ({}), kernel {}, {} CPUs. SCHED_FIFO {}, plant CPU {}, controller CPU {}.\n\n",
        (r.period_s * 1e6).round(),
        r.rounds,
        r.duration_s,
        r.load,
        r.machine.cpu,
        r.machine.preemption,
        r.machine.kernel,
        r.machine.cpus,
        r.priority,
        r.cpus.plant,
        r.cpus.controller,
    );
    s += &format!(
        "**Deadline misses:** loop {} of {} ticks ({:.3} %), safe state entered {}x; {ct_line}.\n\n",
        r.loop_.deadline_misses,
        r.loop_.ticks,
        r.loop_.miss_ratio * 100.0,
        r.loop_.safe_state_entries,
    );
    s += "| latency [us] | p50 | p90 | p99 | p99.9 | p99.99 | max |\n|---|---|---|---|---|---|---|\n";
    s += &row("loop tick wake-up", Some(&l.wakeup));
    s += &row("cyclictest wake-up", ct_wakeup);
    s += &row(
        "controller response (state pub -> cmd at plant)",
        Some(&l.response),
    );
    s += &row("period-to-period interval", Some(&l.period_interval));
    s += &row("plant compute", Some(&l.plant_compute));
    s += &row("controller compute", Some(&l.controller_compute));
    if let Some(q) = &r.ratios_loop_over_cyclictest {
        let f = |v: Option<f64>| v.map(|x| format!("{x:.2}")).unwrap_or_else(|| "–".into());
        s += &format!(
            "\nRatios loop / cyclictest: wake-up p99 {}, p99.9 {}, max {}; response p99 / cyclictest p99 {}; misses / over-period wake-ups {}.\n",
            f(q.wakeup_p99),
            f(q.wakeup_p99_9),
            f(q.wakeup_max),
            f(q.response_p99_vs_cyclictest_p99),
            f(q.misses_vs_over_period)
        );
    }
    s
}
