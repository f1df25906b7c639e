//! The JSON report of `bench jitter` (every percentile, counts, machine) and its Markdown.

use super::env::Machine;
use fuzzyloop_config::{CpuDmaLatency, WaitMode};
use fuzzyloop_rt::Percentiles;
use serde::Serialize;

/// The JSON report of `bench jitter`.
#[derive(Serialize)]
pub(super) struct JitterReport {
    pub(super) benchmark: &'static str,
    pub(super) machine: Machine,
    pub(super) period_s: f64,
    pub(super) duration_s: f64,
    pub(super) rounds: u32,
    pub(super) load: String,
    pub(super) priorities: Prios,
    pub(super) cpus: Cpus,
    /// How misses are counted on both sides (the same way).
    pub(super) counting: &'static str,
    /// One per PM QoS choice: the loop under each wait strategy and cyclictest, same QoS.
    pub(super) conditions: Vec<Condition>,
}

pub(super) const COUNTING: &str = "a missed deadline is a period whose deadline passed unmet: for the loop, every period whose command k did not reach the plant before t_{k+1} (a 5 ms stall counts about 5); for cyclictest, per thread, every wake-up later than one period plus every cycle it skipped after oversleeping (planned cycles - cycles counted); cyclictest's comparable count is the sum over its threads (one per loop thread, same CPU and priority), an upper bound of the periods in which any of them missed";

#[derive(Serialize)]
pub(super) struct Prios {
    pub(super) plant: u8,
    pub(super) controller: u8,
}

#[derive(Serialize)]
pub(super) struct Cpus {
    pub(super) plant: i32,
    pub(super) controller: i32,
}

#[derive(Serialize)]
pub(super) struct Condition {
    /// rt.cpu_dma_latency_us of the loop's processes and the hold during cyclictest.
    pub(super) cpu_dma_latency_us: CpuDmaLatency,
    pub(super) loops: Vec<LoopVariant>,
    pub(super) cyclictest: CyclictestTotals,
    /// Loop / cyclictest, per wait strategy (None where cyclictest did not run).
    pub(super) ratios: Vec<Ratios>,
}

#[derive(Serialize)]
pub(super) struct LoopVariant {
    pub(super) wait: WaitMode,
    /// Some run of this variant did not get the PM QoS it asked for (see warnings).
    pub(super) qos_not_held: bool,
    pub(super) totals: LoopTotals,
    pub(super) per_round: Vec<RoundLoop>,
}

/// The loop's figures over all rounds of one variant.
#[derive(Serialize)]
pub(super) struct LoopTotals {
    pub(super) ticks: u64,
    pub(super) deadline_misses: u64,
    /// = deadline_misses (already every period), the count compared with cyclictest's.
    pub(super) comparable_misses: u64,
    pub(super) miss_ratio: f64,
    pub(super) safe_state_entries: u64,
    pub(super) states_published: u64,
    pub(super) states_logged: u64,
    pub(super) states_lost: u64,
    /// CPU time / wall time of each process (mean over rounds).
    pub(super) cpu_fraction: Sides,
    /// Time spent polling / wall time (mean over rounds).
    pub(super) spin_cpu_fraction: Sides,
    pub(super) latency_ns: LoopLatency,
}

#[derive(Serialize, Default, Clone, Copy)]
pub(super) struct Sides {
    pub(super) plant: f64,
    pub(super) controller: f64,
}

#[derive(Serialize)]
pub(super) struct LoopLatency {
    pub(super) wakeup: Percentiles,
    pub(super) response: Percentiles,
    pub(super) plant_compute: Percentiles,
    pub(super) period_interval: Percentiles,
    pub(super) controller_compute: Percentiles,
    /// Spin strategy: the controller's absolute-sleep lateness (its CPU's timer wake-up).
    pub(super) controller_timer_wakeup: Percentiles,
}

#[derive(Serialize)]
pub(super) struct RoundLoop {
    pub(super) round: u32,
    pub(super) ticks: u64,
    pub(super) deadline_misses: u64,
    /// Time the hypervisor ran something else on our vCPUs during the run, all CPUs
    /// [USER_HZ ticks of /proc/stat "steal"].
    pub(super) steal_ticks: u64,
    /// The plant's own code past its deadline (not a late wake-up): periods, longest [ns].
    pub(super) plant_self_overrun: fuzzyloop_services::summary::Overrun,
    pub(super) wakeup_ns: Percentiles,
    pub(super) response_ns: Percentiles,
}

#[derive(Serialize)]
pub(super) struct CtThread {
    /// Which loop thread it stands for.
    pub(super) role: &'static str,
    pub(super) cpu: i32,
    pub(super) priority: u8,
    pub(super) planned_cycles: u64,
    pub(super) cycles: u64,
    pub(super) over_period_wakeups: u64,
    pub(super) skipped_cycles: u64,
    pub(super) histogram_overflows: u64,
    pub(super) wakeup_ns: Percentiles,
}

#[derive(Serialize)]
pub(super) struct RoundCt {
    pub(super) round: u32,
    pub(super) comparable_misses: u64,
    /// As for the loop's rounds.
    pub(super) steal_ticks: u64,
    pub(super) threads: Vec<CtThread>,
}

#[derive(Serialize)]
#[serde(untagged)]
pub(super) enum CyclictestTotals {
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
pub(super) struct Ratios {
    pub(super) wait: WaitMode,
    /// Loop tick wake-up / cyclictest's thread on the plant's CPU.
    pub(super) wakeup_p50: Option<f64>,
    pub(super) wakeup_p99: Option<f64>,
    pub(super) wakeup_max: Option<f64>,
    /// Comparable misses, loop / cyclictest.
    pub(super) misses: Option<f64>,
}

/// A latency in us with one decimal, "–" when there is none.
pub(super) fn us(p: Option<&Percentiles>, v: fn(&Percentiles) -> u64) -> String {
    match p {
        Some(p) if p.count > 0 => format!("{:.1}", v(p) as f64 / 1000.0),
        _ => "–".into(),
    }
}

pub(super) fn wait_name(w: WaitMode) -> &'static str {
    match w {
        WaitMode::Event => "event",
        WaitMode::Spin => "spin",
    }
}

pub(super) fn markdown(r: &JitterReport) -> String {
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
