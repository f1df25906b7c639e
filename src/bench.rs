//! `fuzzyloop bench jitter`: the three-process loop and cyclictest, alternately, with the same
//! period, priority and CPU, so both see the same hypervisor noise. Figures go to
//! `docs/results/` as JSON (every percentile, counts, machine), Markdown and PNG.

use crate::plot::{write_ccdf_png, write_png, Panel, Series};
use crate::run::{self, RunOptions, Summaries};
use anyhow::{bail, Context, Result};
use fuzzyloop_config::{Config, ValidConfig};
use fuzzyloop_config::{CpuDmaLatency, WaitMode};
use fuzzyloop_engine::{read_run_log, with_dof, DofVisitor};
use fuzzyloop_rt::Percentiles;
use fuzzyloop_samples::STATE_FLAG_COMMAND_MISSED;
use hdrhistogram::Histogram;
use plotters::style::{RGBColor, BLACK, BLUE, MAGENTA, RED};
use serde::Serialize;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

const GREEN: RGBColor = RGBColor(0, 140, 0);
const ORANGE: RGBColor = RGBColor(230, 120, 0);
const PURPLE: RGBColor = RGBColor(130, 40, 160);
const GREY: RGBColor = RGBColor(90, 90, 90);
const TEAL: RGBColor = RGBColor(0, 130, 130);
const BROWN: RGBColor = RGBColor(140, 80, 30);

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
    pub config: ValidConfig,
    pub duration: f64,
    pub period: f64,
    pub rounds: u32,
    pub load: Load,
    pub out: PathBuf,
    /// PM QoS choices to run, each with its own cyclictest (empty: the config's).
    pub cpu_dma_latency: Vec<CpuDmaLatency>,
    /// Wait strategies of the loop to run (empty: the config's).
    pub waits: Vec<WaitMode>,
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
pub(crate) struct Machine {
    pub(crate) kernel: String,
    kernel_version: String,
    pub(crate) preemption: &'static str,
    pub(crate) cpu: String,
    pub(crate) cpus: usize,
    root: bool,
}

pub(crate) fn machine() -> Machine {
    let read = |p: &str| {
        std::fs::read_to_string(p)
            .unwrap_or_default()
            .trim()
            .to_string()
    };
    let u = crate::machine::uname();
    let version = u.version;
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
        kernel: u.release,
        kernel_version: version,
        preemption,
        cpu: crate::machine::cpu_model(),
        cpus: crate::machine::cpus(),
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
    priorities: Prios,
    cpus: Cpus,
    /// How misses are counted on both sides (the same way).
    counting: &'static str,
    /// One per PM QoS choice: the loop under each wait strategy and cyclictest, same QoS.
    conditions: Vec<Condition>,
}

const COUNTING: &str = "a missed deadline is a period whose deadline passed unmet: for the loop, every period whose command k did not reach the plant before t_{k+1} (a 5 ms stall counts about 5); for cyclictest, per thread, every wake-up later than one period plus every cycle it skipped after oversleeping (planned cycles - cycles counted); cyclictest's comparable count is the sum over its threads (one per loop thread, same CPU and priority), an upper bound of the periods in which any of them missed";

#[derive(Serialize)]
struct Prios {
    plant: u8,
    controller: u8,
}

#[derive(Serialize)]
struct Cpus {
    plant: i32,
    controller: i32,
}

#[derive(Serialize)]
struct Condition {
    /// rt.cpu_dma_latency_us of the loop's processes and the hold during cyclictest.
    cpu_dma_latency_us: CpuDmaLatency,
    loops: Vec<LoopVariant>,
    cyclictest: CyclictestTotals,
    /// Loop / cyclictest, per wait strategy (None where cyclictest did not run).
    ratios: Vec<Ratios>,
}

#[derive(Serialize)]
struct LoopVariant {
    wait: WaitMode,
    /// Some run of this variant did not get the PM QoS it asked for (see warnings).
    qos_not_held: bool,
    totals: LoopTotals,
    per_round: Vec<RoundLoop>,
}

/// The loop's figures over all rounds of one variant.
#[derive(Serialize)]
struct LoopTotals {
    ticks: u64,
    deadline_misses: u64,
    /// = deadline_misses (already every period), the count compared with cyclictest's.
    comparable_misses: u64,
    miss_ratio: f64,
    safe_state_entries: u64,
    states_published: u64,
    states_logged: u64,
    states_lost: u64,
    /// CPU time / wall time of each process (mean over rounds).
    cpu_fraction: Sides,
    /// Time spent polling / wall time (mean over rounds).
    spin_cpu_fraction: Sides,
    latency_ns: LoopLatency,
}

#[derive(Serialize, Default, Clone, Copy)]
struct Sides {
    plant: f64,
    controller: f64,
}

#[derive(Serialize)]
struct LoopLatency {
    wakeup: Percentiles,
    response: Percentiles,
    plant_compute: Percentiles,
    period_interval: Percentiles,
    controller_compute: Percentiles,
    /// Spin strategy: the controller's absolute-sleep lateness (its CPU's timer wake-up).
    controller_timer_wakeup: Percentiles,
}

#[derive(Serialize)]
struct RoundLoop {
    round: u32,
    ticks: u64,
    deadline_misses: u64,
    /// Time the hypervisor ran something else on our vCPUs during the run, all CPUs
    /// [USER_HZ ticks of /proc/stat "steal"].
    steal_ticks: u64,
    /// The plant's own code past its deadline (not a late wake-up): periods, longest [ns].
    plant_self_overrun: fuzzyloop_services::summary::Overrun,
    wakeup_ns: Percentiles,
    response_ns: Percentiles,
}

#[derive(Serialize)]
struct CtThread {
    /// Which loop thread it stands for.
    role: &'static str,
    cpu: i32,
    priority: u8,
    planned_cycles: u64,
    cycles: u64,
    over_period_wakeups: u64,
    skipped_cycles: u64,
    histogram_overflows: u64,
    wakeup_ns: Percentiles,
}

#[derive(Serialize)]
struct RoundCt {
    round: u32,
    comparable_misses: u64,
    /// As for the loop's rounds.
    steal_ticks: u64,
    threads: Vec<CtThread>,
}

#[derive(Serialize)]
#[serde(untagged)]
enum CyclictestTotals {
    Measured {
        /// Raw counts, summed over rounds, per thread (plant's CPU first).
        threads: Vec<CtThread>,
        /// Sum over threads of over-period wake-ups + skipped cycles.
        comparable_misses: u64,
        per_round: Vec<RoundCt>,
    },
    Unavailable {
        available: bool,
        /// Why it was not run, and what to do.
        reason: String,
    },
}

#[derive(Serialize)]
struct Ratios {
    wait: WaitMode,
    /// Loop tick wake-up / cyclictest's thread on the plant's CPU.
    wakeup_p50: Option<f64>,
    wakeup_p99: Option<f64>,
    wakeup_max: Option<f64>,
    /// Comparable misses, loop / cyclictest.
    misses: Option<f64>,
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

/// One cyclictest thread's result.
struct CtResult {
    role: &'static str,
    cpu: i32,
    priority: u8,
    wakeup: Histogram<u64>,
    planned: u64,
    over_period: u64,
    overflows: u64,
}

impl CtResult {
    fn cycles(&self) -> u64 {
        self.wakeup.len()
    }
    fn skipped(&self) -> u64 {
        self.planned.saturating_sub(self.cycles())
    }
    fn comparable_misses(&self) -> u64 {
        self.over_period + self.skipped()
    }
    fn thread(&self) -> CtThread {
        CtThread {
            role: self.role,
            cpu: self.cpu,
            priority: self.priority,
            planned_cycles: self.planned,
            cycles: self.cycles(),
            over_period_wakeups: self.over_period,
            skipped_cycles: self.skipped(),
            histogram_overflows: self.overflows,
            wakeup_ns: percentiles(&self.wakeup),
        }
    }
    fn add(&mut self, o: &CtResult) {
        self.wakeup.add(&o.wakeup).ok();
        self.planned += o.planned;
        self.over_period += o.over_period;
        self.overflows += o.overflows;
    }
}

/// cyclictest like the loop: one process per loop thread (plant, controller), each one thread
/// on that thread's CPU at its SCHED_FIFO priority (cyclictest gives all threads of one process
/// the same priority, the loop's differ), both at once; `--laptop` so that cyclictest does not
/// set the PM QoS itself — the bench holds `qos` for it, as the loop's processes hold theirs.
fn cyclictest(
    cfg: &Config,
    qos: CpuDmaLatency,
    duration: f64,
    period: f64,
    dir: &Path,
) -> Result<Vec<CtResult>> {
    let _hold = match qos.us() {
        Some(us) => Some(fuzzyloop_rt::CpuDmaLatencyHold::new(us).with_context(|| {
            format!(
                "cannot hold {} at {us} us for cyclictest",
                fuzzyloop_rt::CPU_DMA_LATENCY
            )
        })?),
        None => None,
    };
    let period_us = (period * 1e6).round().max(1.0) as u64;
    let limit_us = (10 * period_us).max(20_000);
    let seconds = duration.ceil() as u64;
    let threads = [
        ("plant", cfg.rt.plant_cpu, cfg.rt.plant_priority.max(1)),
        (
            "controller",
            cfg.rt.controller_cpu,
            cfg.rt.controller_priority.max(1),
        ),
    ];
    let mut children = Vec::new();
    for (i, (role, cpu, prio)) in threads.iter().enumerate() {
        let mut cmd = Command::new("cyclictest");
        cmd.args(["-m", "-q", "-t", "1", "--laptop"])
            .arg(format!("-p{prio}"))
            .arg(format!("-i{period_us}"))
            .arg(format!("-D{seconds}"))
            .arg(format!("-h{limit_us}"))
            .arg(format!(
                "--json={}",
                dir.join(format!("cyclictest-{i}.json")).display()
            ))
            .arg(format!(
                "--histfile={}",
                dir.join(format!("cyclictest-{i}.hist")).display()
            ));
        if *cpu >= 0 {
            cmd.arg(format!("-a{cpu}"));
        }
        let child = cmd
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .context("cannot run cyclictest")?;
        children.push((*role, *cpu, *prio, child));
    }
    let mut results = Vec::new();
    for (i, (role, cpu, prio, child)) in children.into_iter().enumerate() {
        let out = child.wait_with_output().context("cyclictest")?;
        if !out.status.success() {
            bail!(
                "cyclictest failed ({}): {}",
                out.status,
                String::from_utf8_lossy(&out.stderr).trim()
            );
        }
        let json_path = dir.join(format!("cyclictest-{i}.json"));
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
        let hist_text =
            std::fs::read_to_string(dir.join(format!("cyclictest-{i}.hist"))).unwrap_or_default();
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
        results.push(CtResult {
            role,
            cpu,
            priority: prio,
            wakeup,
            planned: (seconds as f64 / period).round() as u64,
            over_period: over + overflows,
            overflows,
        });
    }
    Ok(results)
}

/// The steal time of all CPUs so far [USER_HZ ticks] (0 where /proc/stat has none).
fn steal_ticks() -> u64 {
    std::fs::read_to_string("/proc/stat")
        .ok()
        .and_then(|s| {
            s.lines()
                .next()
                .and_then(|l| l.split_whitespace().nth(8))
                .and_then(|v| v.parse().ok())
        })
        .unwrap_or(0)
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

/// (t, command published − state published [us]), and the misses by cause (see
/// [`MissMarks`]).
type Series2 = (Vec<(f64, f64)>, MissMarks);

/// Deadline misses of the time series by what the log shows of their cause.
#[derive(Clone, Default)]
struct MissMarks {
    /// The plant woke half a period or more after its tick at the miss or the period after
    /// (a stall of the plant: its own overrun, preemption or the hypervisor), drawn at that
    /// lateness [us].
    plant_late: Vec<(f64, f64)>,
    /// The command came after the deadline, drawn at its response [us].
    command_late: Vec<(f64, f64)>,
    /// No command at all for that period, drawn at one period.
    no_command: Vec<(f64, f64)>,
}

impl MissMarks {
    fn len(&self) -> usize {
        self.plant_late.len() + self.command_late.len() + self.no_command.len()
    }
}

impl DofVisitor for ResponseSeries<'_> {
    type Output = Result<Series2>;
    fn visit<const N: usize>(self) -> Result<Series2> {
        let (mut series, mut misses) = (Vec::new(), MissMarks::default());
        let rows = read_run_log::<N>(self.run_dir)?;
        let late_us = |i: usize| {
            rows.get(i)
                .and_then(|r| r.timing)
                .map(|t| t.t_wake_ns.saturating_sub(t.t_tick_ns) as f64 / 1000.0)
                .unwrap_or(0.0)
        };
        for (i, r) in rows.iter().enumerate() {
            let Some(t) = &r.timing else { continue };
            let response = t
                .t_cmd_pub_ns
                .map(|cp| cp.saturating_sub(t.t_state_pub_ns) as f64 / 1000.0);
            if let Some(v) = response {
                series.push((r.t, v));
            }
            if t.plant_flags & STATE_FLAG_COMMAND_MISSED != 0 {
                let late = late_us(i).max(late_us(i + 1));
                if late >= self.period_us / 2.0 {
                    misses.plant_late.push((r.t, late));
                } else if let Some(v) = response {
                    misses.command_late.push((r.t, v.max(self.period_us)));
                } else {
                    misses.no_command.push((r.t, self.period_us));
                }
            }
        }
        Ok((series, misses))
    }
}

/// One loop variant's accumulators over the rounds.
struct LoopAcc {
    wait: WaitMode,
    h: Vec<Histogram<u64>>,
    ctrl_compute: Histogram<u64>,
    timer_wakeup: Histogram<u64>,
    ticks: u64,
    misses: u64,
    safe_entries: u64,
    states_pub: u64,
    states_logged: u64,
    states_lost: u64,
    cpu: Sides,
    spin: Sides,
    qos_not_held: bool,
    rounds: Vec<RoundLoop>,
    /// Round 1's response series and miss markers.
    series: Series2,
}

const LOOP_HISTOGRAMS: [&str; 4] = ["wakeup", "response", "plant_compute", "period_interval"];

impl LoopAcc {
    fn new(wait: WaitMode) -> Self {
        Self {
            wait,
            h: LOOP_HISTOGRAMS.iter().map(|_| new_hist()).collect(),
            ctrl_compute: new_hist(),
            timer_wakeup: new_hist(),
            ticks: 0,
            misses: 0,
            safe_entries: 0,
            states_pub: 0,
            states_logged: 0,
            states_lost: 0,
            cpu: Sides::default(),
            spin: Sides::default(),
            qos_not_held: false,
            rounds: Vec::new(),
            series: Default::default(),
        }
    }

    fn variant(&self, rounds: u32) -> LoopVariant {
        let n = rounds.max(1) as f64;
        let mean = |s: Sides| Sides {
            plant: s.plant / n,
            controller: s.controller / n,
        };
        LoopVariant {
            wait: self.wait,
            qos_not_held: self.qos_not_held,
            totals: LoopTotals {
                ticks: self.ticks,
                deadline_misses: self.misses,
                comparable_misses: self.misses,
                miss_ratio: ratio(self.misses, self.ticks).unwrap_or(0.0),
                safe_state_entries: self.safe_entries,
                states_published: self.states_pub,
                states_logged: self.states_logged,
                states_lost: self.states_lost,
                cpu_fraction: mean(self.cpu),
                spin_cpu_fraction: mean(self.spin),
                latency_ns: LoopLatency {
                    wakeup: percentiles(&self.h[0]),
                    response: percentiles(&self.h[1]),
                    plant_compute: percentiles(&self.h[2]),
                    period_interval: percentiles(&self.h[3]),
                    controller_compute: percentiles(&self.ctrl_compute),
                    controller_timer_wakeup: percentiles(&self.timer_wakeup),
                },
            },
            per_round: Vec::new(),
        }
    }
}

/// Run the benchmark; returns the JSON report path.
pub fn jitter(opts: JitterOptions) -> Result<PathBuf> {
    let (cfg, _) = opts.config.modified(|c| {
        c.timing.period = opts.period;
        c.timing.duration = opts.duration;
    })?;
    let qos_list = if opts.cpu_dma_latency.is_empty() {
        vec![cfg.rt.cpu_dma_latency_us]
    } else {
        opts.cpu_dma_latency.clone()
    };
    let wait_list = if opts.waits.is_empty() {
        vec![cfg.rt.wait]
    } else {
        opts.waits.clone()
    };
    // Every variant must be a valid run before the first one starts.
    for &q in &qos_list {
        for &w in &wait_list {
            cfg.modified(|v| {
                v.rt.cpu_dma_latency_us = q;
                v.rt.wait = w;
            })
            .with_context(|| format!("variant cpu_dma_latency {q}, wait {w:?}"))?;
        }
    }
    let mut ct_available = have("cyclictest");
    let mut ct_reason = String::from("cyclictest not found: apt-get install rt-tests");
    if !ct_available {
        eprintln!("warning: {ct_reason}; reporting the loop's own figures only");
    }
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("cannot create {}", opts.out.display()))?;
    let stamp = crate::outdir::utc_stamp(std::time::SystemTime::now());
    let tag = format!(
        "jitter-{}us-{}-{stamp}",
        (opts.period * 1e6).round() as u64,
        format!("{:?}", opts.load).to_lowercase()
    );
    let work = std::env::temp_dir().join(format!("fuzzyloop-{tag}"));
    std::fs::create_dir_all(&work)?;

    // Per condition: the loop variants and cyclictest's threads.
    let mut loops: Vec<Vec<LoopAcc>> = qos_list
        .iter()
        .map(|_| wait_list.iter().map(|&w| LoopAcc::new(w)).collect())
        .collect();
    let mut cts: Vec<Vec<CtResult>> = qos_list.iter().map(|_| Vec::new()).collect();
    let mut ct_rounds: Vec<Vec<RoundCt>> = qos_list.iter().map(|_| Vec::new()).collect();
    let halves = opts.rounds as u64 * qos_list.len() as u64 * (wait_list.len() as u64 + 1);
    let bar = indicatif::ProgressBar::new(halves);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} runs  {msg}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    for round in 1..=opts.rounds {
        for (qi, &qos) in qos_list.iter().enumerate() {
            for acc in loops[qi].iter_mut() {
                bar.set_message(format!(
                    "round {round}: loop, cpu_dma_latency {qos}, {} wait",
                    wait_name(acc.wait)
                ));
                let _load = start_load(opts.load, opts.duration)?;
                let steal0 = steal_ticks();
                let (rcfg, _) = cfg.modified(|rcfg| {
                    rcfg.rt.cpu_dma_latency_us = qos;
                    rcfg.rt.wait = acc.wait;
                    rcfg.ipc.instance = format!("bench{}-{round}", std::process::id());
                })?;
                let run_dir = run::run(RunOptions {
                    config: rcfg,
                    out: Some(work.clone()),
                    require_rt: false,
                    plots: false,
                    quiet: true,
                    report: false,
                    json: false,
                    thresholds: Default::default(),
                    external: None,
                    peer_timeout: 0.0,
                })?;
                let steal = steal_ticks().saturating_sub(steal0);
                drop(_load);
                bar.inc(1);
                let Summaries {
                    plant,
                    controller,
                    logger,
                } = Summaries::read(&run_dir)?;
                if qos.us().is_some()
                    && (plant.rt.cpu_dma_latency_us != qos.us()
                        || controller.rt.cpu_dma_latency_us != qos.us())
                {
                    acc.qos_not_held = true;
                    eprintln!(
                        "warning: round {round}: the loop did not hold cpu_dma_latency {qos} (root needed); its figures are marked qos_not_held"
                    );
                }
                // The histogram buckets have no schema of ours: (value ns, count) pairs.
                let ph = run::read_json(&run_dir.join("plant-histograms.json"))?;
                let ch = run::read_json(&run_dir.join("controller-histograms.json"))?;
                for (h, n) in acc.h.iter_mut().zip(LOOP_HISTOGRAMS) {
                    add_buckets(h, &ph[n], 1);
                }
                add_buckets(&mut acc.ctrl_compute, &ch["compute"], 1);
                add_buckets(&mut acc.timer_wakeup, &ch["timer_wakeup"], 1);
                acc.ticks += plant.ticks;
                acc.misses += plant.deadline_misses;
                acc.safe_entries += plant.safe_state_entries;
                acc.states_pub += plant.states_published;
                acc.states_logged += logger.rows;
                acc.states_lost += logger.states_lost;
                acc.cpu.plant += plant.cpu_time_s / plant.wall_time_s.max(1e-9);
                acc.cpu.controller += controller.cpu_time_s / controller.wall_time_s.max(1e-9);
                acc.spin.plant += plant.wait.spin_cpu_fraction;
                acc.spin.controller += controller.wait.spin_cpu_fraction;
                if round == 1 {
                    // Time series of the response (command published − state published).
                    acc.series = with_dof(
                        cfg.dof(),
                        ResponseSeries {
                            run_dir: &run_dir,
                            period_us: opts.period * 1e6,
                        },
                    )??;
                }
                acc.rounds.push(RoundLoop {
                    round,
                    ticks: plant.ticks,
                    deadline_misses: plant.deadline_misses,
                    steal_ticks: steal,
                    plant_self_overrun: plant.self_overrun,
                    wakeup_ns: plant.latency_ns.wakeup,
                    response_ns: plant.latency_ns.response,
                });
                let _ = std::fs::remove_dir_all(&run_dir);
            }
            if ct_available {
                bar.set_message(format!("round {round}: cyclictest, cpu_dma_latency {qos}"));
                let _load = start_load(opts.load, opts.duration)?;
                let steal0 = steal_ticks();
                let ct = cyclictest(&cfg, qos, opts.duration, opts.period, &work);
                let steal = steal_ticks().saturating_sub(steal0);
                drop(_load);
                bar.inc(1);
                // Without the rights cyclictest needs (SCHED_FIFO, mlockall, the PM QoS file)
                // the loop's own figures are still a result: keep them, say why the anchor is
                // missing.
                match ct {
                    Ok(threads) => {
                        ct_rounds[qi].push(RoundCt {
                            round,
                            comparable_misses: threads
                                .iter()
                                .map(CtResult::comparable_misses)
                                .sum(),
                            steal_ticks: steal,
                            threads: threads.iter().map(CtResult::thread).collect(),
                        });
                        if cts[qi].is_empty() {
                            cts[qi] = threads;
                        } else {
                            for (acc, t) in cts[qi].iter_mut().zip(&threads) {
                                acc.add(t);
                            }
                        }
                    }
                    Err(e) => {
                        ct_reason = format!(
                            "cyclictest failed ({e:#}); it needs root or CAP_SYS_NICE + CAP_IPC_LOCK"
                        );
                        eprintln!("warning: {ct_reason}; reporting the loop's own figures only");
                        ct_available = false;
                    }
                }
            } else {
                bar.inc(1);
            }
        }
    }
    bar.finish_and_clear();

    let mut conditions = Vec::new();
    for (qi, &qos) in qos_list.iter().enumerate() {
        let variants: Vec<LoopVariant> = loops[qi]
            .iter_mut()
            .map(|a| {
                let mut v = a.variant(opts.rounds);
                v.per_round = std::mem::take(&mut a.rounds);
                v
            })
            .collect();
        let (cyclictest, ratios) = if ct_available && !cts[qi].is_empty() {
            let plant_ct = percentiles(&cts[qi][0].wakeup);
            let ct_misses: u64 = cts[qi].iter().map(CtResult::comparable_misses).sum();
            let ratios = variants
                .iter()
                .map(|v| {
                    let w = &v.totals.latency_ns.wakeup;
                    Ratios {
                        wait: v.wait,
                        wakeup_p50: ratio(w.p50, plant_ct.p50),
                        wakeup_p99: ratio(w.p99, plant_ct.p99),
                        wakeup_max: ratio(w.max, plant_ct.max),
                        misses: ratio(v.totals.comparable_misses, ct_misses),
                    }
                })
                .collect();
            (
                CyclictestTotals::Measured {
                    threads: cts[qi].iter().map(CtResult::thread).collect(),
                    comparable_misses: ct_misses,
                    per_round: std::mem::take(&mut ct_rounds[qi]),
                },
                ratios,
            )
        } else {
            (
                CyclictestTotals::Unavailable {
                    available: false,
                    reason: ct_reason.clone(),
                },
                Vec::new(),
            )
        };
        conditions.push(Condition {
            cpu_dma_latency_us: qos,
            loops: variants,
            cyclictest,
            ratios,
        });
    }
    let report = JitterReport {
        benchmark: "jitter",
        machine: machine(),
        period_s: opts.period,
        duration_s: opts.duration,
        rounds: opts.rounds,
        load: format!("{:?}", opts.load).to_lowercase(),
        priorities: Prios {
            plant: cfg.rt.plant_priority,
            controller: cfg.rt.controller_priority,
        },
        cpus: Cpus {
            plant: cfg.rt.plant_cpu,
            controller: cfg.rt.controller_cpu,
        },
        counting: COUNTING,
        conditions,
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
        // P(latency >= x): the largest value keeps its own share (with "> x" it would be 0,
        // which a log axis cannot show, and the curve stopped short of the maximum).
        for v in h.iter_recorded() {
            pts.push((v.value_iterated_to() as f64 / 1000.0, above as f64 / total));
            above -= v.count_at_value();
        }
        pts
    };
    let palette = [BLUE, GREEN, RED, ORANGE, PURPLE, GREY, TEAL, BROWN];
    let mut colors = palette.iter().cycle();
    let mut series_dist = Vec::new();
    let mut panels = Vec::new();
    for (qi, &qos) in qos_list.iter().enumerate() {
        for (wi, acc) in loops[qi].iter().enumerate() {
            let w = wait_name(acc.wait);
            if wi == 0 {
                series_dist.push(Series::new(
                    format!("loop tick wake-up, QoS {qos}"),
                    dist(&acc.h[0]),
                    *colors.next().unwrap_or(&BLUE),
                ));
            }
            series_dist.push(Series::new(
                format!("response latency ({w} wait), QoS {qos}"),
                dist(&acc.h[1]),
                *colors.next().unwrap_or(&BLUE),
            ));
            let (series, marks) = acc.series.clone();
            // Short enough for a 1000 px wide panel.
            panels.push((
                format!(
                    "Response latency (cmd pub - state pub), round 1, PM QoS {qos}, {w} wait: {} misses",
                    acc.series.1.len()
                ),
                series,
                marks,
            ));
        }
        if let Some(t) = cts[qi].first().filter(|_| ct_available) {
            series_dist.push(Series::new(
                format!("cyclictest wake-up (plant CPU), QoS {qos}"),
                dist(&t.wakeup),
                *colors.next().unwrap_or(&RED),
            ));
        }
    }
    let png1 = opts.out.join(format!("{tag}_latency.png"));
    write_ccdf_png(
        &png1,
        "Latency tails: loop vs cyclictest (same period, priorities, CPUs, PM QoS)",
        &series_dist,
    )?;
    let png2 = opts.out.join(format!("{tag}_timeseries.png"));
    let panels: Vec<Panel> = panels
        .into_iter()
        .map(|(title, series, marks)| Panel {
            title,
            x_label: "t [s]",
            y_label: "us",
            series: {
                let mut v = vec![Series::new("response latency", series, BLUE).thin()];
                // Misses are events: one marker each, by cause, at the value that shows it.
                for (label, pts, color) in [
                    (
                        "miss: plant woke late (stall), at its lateness",
                        marks.plant_late,
                        MAGENTA,
                    ),
                    (
                        "miss: command late, at its latency",
                        marks.command_late,
                        RED,
                    ),
                    ("miss: no command, at 1 period", marks.no_command, BLACK),
                ] {
                    if !pts.is_empty() {
                        v.push(Series::markers(
                            format!("{label} ({})", pts.len()),
                            pts,
                            color,
                        ));
                    }
                }
                v
            },
            log_y: true,
        })
        .collect();
    write_png(&png2, &panels, 1000)?;
    println!(
        "\nreport: {}\nplots:  {}\n        {}",
        json_path.display(),
        png1.display(),
        png2.display()
    );
    let _ = std::fs::remove_dir_all(&work);
    Ok(json_path)
}

fn wait_name(w: WaitMode) -> &'static str {
    match w {
        WaitMode::Event => "event",
        WaitMode::Spin => "spin",
    }
}

fn markdown(r: &JitterReport) -> String {
    let f2 = |v: Option<f64>| v.map(|x| format!("{x:.2}")).unwrap_or_else(|| "–".into());
    let pct = |x: f64| format!("{:.1}", 100.0 * x);
    let mut s = format!(
        "# Jitter benchmark: period {} us, {} x {} s, load {}\n\nMachine: {} ({}), kernel {}, {} CPUs. SCHED_FIFO plant {} on CPU {}, controller {} on CPU {}; cyclictest: one process per loop thread, same CPU and priority, `--laptop` with the PM QoS held by the bench as the loop holds it.\n\nCounting: {}.\n\n",
        (r.period_s * 1e6).round(),
        r.rounds,
        r.duration_s,
        r.load,
        r.machine.cpu,
        r.machine.preemption,
        r.machine.kernel,
        r.machine.cpus,
        r.priorities.plant,
        r.cpus.plant,
        r.priorities.controller,
        r.cpus.controller,
        r.counting,
    );
    s += "| PM QoS | wait | loop wake-up p50 / p99 [us] | cyclictest (plant CPU) p50 / p99 [us] | ratio p50 / p99 | response p50 / p99 [us] | misses loop / cyclictest | ratio | CPU plant / controller [%] | of it spinning [%] |\n|---|---|---|---|---|---|---|---|---|---|\n";
    for c in &r.conditions {
        let (ct_w, ct_m) = match &c.cyclictest {
            CyclictestTotals::Measured {
                threads,
                comparable_misses,
                ..
            } => (
                threads.first().map(|t| &t.wakeup_ns),
                Some(*comparable_misses),
            ),
            CyclictestTotals::Unavailable { .. } => (None, None),
        };
        for (i, v) in c.loops.iter().enumerate() {
            let l = &v.totals.latency_ns;
            let q = c.ratios.get(i);
            s += &format!(
                "| {}{} | {} | {} / {} | {} / {} | {} / {} | {} / {} | {} / {} | {} | {} / {} | {} / {} |\n",
                c.cpu_dma_latency_us,
                if v.qos_not_held { " (not held)" } else { "" },
                wait_name(v.wait),
                us(Some(&l.wakeup), |p| p.p50),
                us(Some(&l.wakeup), |p| p.p99),
                us(ct_w, |p| p.p50),
                us(ct_w, |p| p.p99),
                f2(q.and_then(|q| q.wakeup_p50)),
                f2(q.and_then(|q| q.wakeup_p99)),
                us(Some(&l.response), |p| p.p50),
                us(Some(&l.response), |p| p.p99),
                v.totals.comparable_misses,
                ct_m.map(|m| m.to_string()).unwrap_or_else(|| "–".into()),
                f2(q.and_then(|q| q.misses)),
                pct(v.totals.cpu_fraction.plant),
                pct(v.totals.cpu_fraction.controller),
                pct(v.totals.spin_cpu_fraction.plant),
                pct(v.totals.spin_cpu_fraction.controller),
            );
        }
    }
    s += "\nPer round (misses; worst tick wake-up, i.e. the longest stall, in us; hypervisor steal time during the run in 10 ms ticks; the plant's own overruns — periods its code was still running at the next tick, and the longest):\n\n| PM QoS | run | round | misses | worst wake-up [us] | steal | plant overruns (longest us) |\n|---|---|---|---|---|---|---|\n";
    for c in &r.conditions {
        for v in &c.loops {
            for x in &v.per_round {
                s += &format!(
                    "| {} | loop, {} wait | {} | {} | {} | {} | {} ({:.1}) |\n",
                    c.cpu_dma_latency_us,
                    wait_name(v.wait),
                    x.round,
                    x.deadline_misses,
                    us(Some(&x.wakeup_ns), |p| p.max),
                    x.steal_ticks,
                    x.plant_self_overrun.periods,
                    x.plant_self_overrun.max_ns as f64 / 1000.0
                );
            }
        }
        if let CyclictestTotals::Measured { per_round, .. } = &c.cyclictest {
            for x in per_round {
                let worst = x.threads.iter().map(|t| t.wakeup_ns.max).max().unwrap_or(0);
                s += &format!(
                    "| {} | cyclictest ({}) | {} | {} | {:.1} | {} | – |\n",
                    c.cpu_dma_latency_us,
                    x.threads
                        .iter()
                        .map(|t| format!(
                            "{}: {} over + {} skipped",
                            t.role, t.over_period_wakeups, t.skipped_cycles
                        ))
                        .collect::<Vec<_>>()
                        .join(", "),
                    x.round,
                    x.comparable_misses,
                    worst as f64 / 1000.0,
                    x.steal_ticks
                );
            }
        }
    }
    s += "\n| latency [us] | p50 | p90 | p99 | p99.9 | p99.99 | max |\n|---|---|---|---|---|---|---|\n";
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
    for c in &r.conditions {
        let q = c.cpu_dma_latency_us;
        for v in &c.loops {
            let l = &v.totals.latency_ns;
            let w = wait_name(v.wait);
            s += &row(&format!("QoS {q}, {w}: loop tick wake-up"), Some(&l.wakeup));
            s += &row(
                &format!("QoS {q}, {w}: response (state pub -> cmd at plant)"),
                Some(&l.response),
            );
            s += &row(
                &format!("QoS {q}, {w}: period-to-period interval"),
                Some(&l.period_interval),
            );
            s += &row(
                &format!("QoS {q}, {w}: plant compute"),
                Some(&l.plant_compute),
            );
            s += &row(
                &format!("QoS {q}, {w}: controller compute"),
                Some(&l.controller_compute),
            );
            if l.controller_timer_wakeup.count > 0 {
                s += &row(
                    &format!("QoS {q}, {w}: controller timer wake-up"),
                    Some(&l.controller_timer_wakeup),
                );
            }
        }
        if let CyclictestTotals::Measured { threads, .. } = &c.cyclictest {
            for t in threads {
                s += &row(
                    &format!(
                        "QoS {q}: cyclictest wake-up, {} CPU {} prio {}",
                        t.role, t.cpu, t.priority
                    ),
                    Some(&t.wakeup_ns),
                );
            }
        }
    }
    s
}
