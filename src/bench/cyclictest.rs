//! cyclictest (rt-tests) run like the loop, and its JSON and histogram files read back.

use super::hist::{new_hist, percentiles};
use super::results::CtThread;
use anyhow::{bail, Context, Result};
use fuzzyloop_config::{Config, CpuDmaLatency};
use hdrhistogram::Histogram;
use serde_json::Value;
use std::path::Path;
use std::process::{Command, Stdio};

/// One cyclictest thread's result.
pub(super) struct CtResult {
    pub(super) role: &'static str,
    pub(super) cpu: i32,
    pub(super) priority: u8,
    pub(super) wakeup: Histogram<u64>,
    pub(super) planned: u64,
    pub(super) over_period: u64,
    pub(super) overflows: u64,
}

impl CtResult {
    pub(super) fn cycles(&self) -> u64 {
        self.wakeup.len()
    }
    pub(super) fn skipped(&self) -> u64 {
        self.planned.saturating_sub(self.cycles())
    }
    pub(super) fn comparable_misses(&self) -> u64 {
        self.over_period + self.skipped()
    }
    pub(super) fn thread(&self) -> CtThread {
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
    pub(super) fn add(&mut self, o: &CtResult) {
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
pub(super) fn cyclictest(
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
        let hist_text =
            std::fs::read_to_string(dir.join(format!("cyclictest-{i}.hist"))).unwrap_or_default();
        let (wakeup, over_period, overflows) = wakeups(&v, &hist_text, period_us, limit_us);
        results.push(CtResult {
            role,
            cpu,
            priority: prio,
            wakeup,
            planned: (seconds as f64 / period).round() as u64,
            over_period,
            overflows,
        });
    }
    Ok(results)
}

/// Thread 0's wake-up latencies from cyclictest's `--json` output and `--histfile` text, with
/// `-i{period_us}` and `-h{limit_us}`: the histogram [ns], the wake-ups later than one period
/// (overflows included) and the overflows (beyond `-h`, recorded at the thread's max).
pub(super) fn wakeups(
    json: &Value,
    hist_text: &str,
    period_us: u64,
    limit_us: u64,
) -> (Histogram<u64>, u64, u64) {
    let mut wakeup = new_hist();
    let mut over = 0;
    let th = &json["thread"]["0"];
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
    (wakeup, over + overflows, overflows)
}
