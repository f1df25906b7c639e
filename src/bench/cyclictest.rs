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

#[cfg(test)]
mod tests {
    use super::{new_hist, wakeups, CtResult};

    /// `cyclictest -m -q -t 1 --laptop -p80 -i1000 -D1 -h20000 --json=… --histfile=…`
    /// (rt-tests 2.40) on a 2-vCPU VM: its `--json` file, trimmed of nothing that is read.
    const JSON: &str = r##"{
  "file_version": 1,
  "rt_test_version:": "2.40",
  "return_code": 0,
  "sysinfo": {"sysname": "Linux", "release": "6.18.44-fc-v2836",
              "version": "#1 SMP PREEMPT_DYNAMIC @0", "machine": "x86_64", "realtime": 0},
  "num_threads": 1,
  "resolution_in_ns": 0,
  "thread": {
    "0": {
      "histogram": {
        "7": 2, "8": 15, "9": 106, "10": 127, "11": 103, "12": 67, "13": 76, "14": 101,
        "15": 89, "16": 94, "17": 137, "18": 57, "19": 15, "20": 3, "21": 3, "22": 3,
        "24": 1, "27": 1
      },
      "cycles": 1000, "min": 7, "max": 27, "avg": 13.42, "cpu": 0, "node": 0
    }
  }
}"##;

    /// The tail of the same run's `--histfile` (the 20000 bucket lines above it omitted).
    const HIST: &str = "19999 000000\n# Histogram\n# Total: 000001000\n# Min Latencies: 00007\n\
        # Avg Latencies: 00013\n# Max Latencies: 00027\n# Histogram Overflows: 00000\n\
        # Histogram Overflow at cycle number:\n# Thread 0:\n";

    fn json() -> serde_json::Value {
        serde_json::from_str(JSON).unwrap()
    }

    #[test]
    fn a_real_cyclictest_run_reads_as_its_histogram_in_ns() {
        let (h, over, overflows) = wakeups(&json(), HIST, 1000, 20_000);
        assert_eq!(h.len(), 1000);
        assert_eq!(h.min(), 7000);
        // hdrhistogram reports the top of the max's bucket (3 significant digits).
        assert!(h.equivalent(h.max(), 27_000), "max {}", h.max());
        assert_eq!(h.count_at(17_000), 137);
        assert!((h.mean() - 13_420.0).abs() < 10.0, "mean {}", h.mean());
        // Nothing near the 1 ms period.
        assert_eq!((over, overflows), (0, 0));
    }

    #[test]
    fn wake_ups_of_one_period_or_more_are_over_period() {
        // With a 20 us period: the buckets 20, 21, 22, 24 and 27 us (3 + 3 + 3 + 1 + 1).
        let (_, over, _) = wakeups(&json(), HIST, 20, 20_000);
        assert_eq!(over, 11);
    }

    #[test]
    fn overflows_are_over_period_and_recorded_at_the_threads_max() {
        let hist = HIST.replace("Overflows: 00000", "Overflows: 00003");
        let (h, over, overflows) = wakeups(&json(), &hist, 1000, 20_000);
        assert_eq!(overflows, 3);
        assert_eq!(over, 3);
        assert_eq!(h.len(), 1003);
        assert_eq!(h.count_at(27_000), 1 + 3);
        // Without a max in the JSON, at the histogram's limit.
        let mut v = json();
        v["thread"]["0"].as_object_mut().unwrap().remove("max");
        let (h, _, _) = wakeups(&v, &hist, 1000, 20_000);
        assert_eq!(h.count_at(20_000_000), 3);
    }

    #[test]
    fn no_output_is_no_wake_ups() {
        let (h, over, overflows) = wakeups(&serde_json::json!({}), "", 1000, 20_000);
        assert_eq!((h.len(), over, overflows), (0, 0, 0));
    }

    fn thread(planned: u64, cycles: u64, over_period: u64) -> CtResult {
        let mut wakeup = new_hist();
        wakeup.record_n(10_000, cycles).unwrap();
        CtResult {
            role: "plant",
            cpu: 1,
            priority: 80,
            wakeup,
            planned,
            over_period,
            overflows: 0,
        }
    }

    #[test]
    fn skipped_cycles_count_as_misses_with_the_late_wake_ups() {
        let t = thread(1000, 990, 5);
        assert_eq!(t.cycles(), 990);
        assert_eq!(t.skipped(), 10);
        assert_eq!(t.comparable_misses(), 15);
        // More cycles than planned (the run ended late) skip none.
        assert_eq!(thread(1000, 1001, 0).skipped(), 0);
        let j = t.thread();
        assert_eq!(
            (
                j.planned_cycles,
                j.cycles,
                j.skipped_cycles,
                j.over_period_wakeups
            ),
            (1000, 990, 10, 5)
        );
        assert!(t.wakeup.equivalent(j.wakeup_ns.p50, 10_000));
    }

    #[test]
    fn rounds_add_up_per_thread() {
        let mut t = thread(1000, 990, 5);
        t.add(&thread(1000, 1000, 2));
        assert_eq!((t.planned, t.cycles(), t.over_period), (2000, 1990, 7));
        assert_eq!(t.comparable_misses(), 17);
    }
}
