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
    /// The build that ran (`fuzzyloop_ipc::build_id`): figures compare only between runs of
    /// known builds.
    pub(super) build: String,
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

pub(super) const COUNTING: &str = "a missed deadline is a period whose deadline passed unmet: for the loop, every period whose command k did not reach the plant before t_{k+1} (a 5 ms stall counts about 5); for cyclictest, per thread, every wake-up later than one period plus every cycle it skipped after oversleeping (planned cycles - cycles counted); cyclictest's comparable count is the sum over its threads (one per loop thread, same CPU and priority), an upper bound of the periods in which any of them missed; a wake-up is counted only for a tick slept for: the loop leaves out the ticks it ran at once after a stall, t_k already past (overdue_ticks), as cyclictest after oversleeping moves its next wake-up past the present and skips the cycles in between (skipped_cycles)";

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
    /// The iceoryx2 hand-overs between the loop's two CPUs under this condition, the floor of
    /// the response.
    pub(super) floors: Floors,
    /// Per wait strategy: loop / cyclictest (None where cyclictest did not run), and the
    /// response / its floor.
    pub(super) ratios: Vec<Ratios>,
}

/// The hand-overs `bench jitter` measures beside the loop (issue 25 item 1): two processes
/// over iceoryx2, the sender pinned and prioritised as the plant, the echo as the controller,
/// samples of the loop's sizes, under the condition's PM QoS and load, after each round's loop
/// runs. Event mode sleeps 200 µs between round trips, so every wake-up is from idle; the
/// paced kinds exchange once a period, as the loop does.
#[derive(Serialize)]
pub(super) struct Floors {
    /// Round trips per kind and round.
    pub(super) iterations_per_round: u64,
    /// Busy-wait on both sides (the spin strategy's hand-over).
    pub(super) busy: HandOver,
    /// Sleeping on iceoryx2 events (the event strategy's).
    pub(super) event: HandOver,
    /// Busy-wait on both sides, one round trip per period, each side waking from its sleep
    /// as the loop's spin strategy does (the main side at the tick, the echo `rt.spin_lead`
    /// before it): the back-to-back `busy` figure without its hot caches. The spin
    /// variants' second floor (`ratios[].response_floor_paced`).
    pub(super) busy_paced: HandOver,
    /// Event waits on both sides, one round trip per period, as the loop's event strategy
    /// makes it (the main side sleeps to the tick, the echo sleeps on its event all period):
    /// the `event` figure with the loop's idle time before each wake-up instead of 200 µs.
    /// The event variants' second floor.
    pub(super) event_paced: HandOver,
    /// The PM QoS could not be held for some round's floor (see warnings).
    pub(super) qos_not_held: bool,
    /// What the real-time setup of the measurement could not get (no root: no FIFO).
    pub(super) warnings: Vec<String>,
}

#[derive(Serialize)]
pub(super) struct HandOver {
    pub(super) one_way_ns: Percentiles,
    pub(super) round_trip_ns: Percentiles,
}

impl Floors {
    /// The hand-over a wait strategy uses.
    pub(super) fn of(&self, wait: WaitMode) -> &HandOver {
        match wait {
            WaitMode::Spin => &self.busy,
            WaitMode::Event => &self.event,
        }
    }

    /// The round trip of `wait`'s kind paced as the loop (one exchange per period).
    pub(super) fn paced_of(&self, wait: WaitMode) -> &HandOver {
        match wait {
            WaitMode::Spin => &self.busy_paced,
            WaitMode::Event => &self.event_paced,
        }
    }
}

/// The response of a variant against its floor: the round trip of its wait kind plus the
/// controller's compute in the loop's own runs, quantile by quantile.
#[derive(Serialize, Debug, PartialEq)]
pub(super) struct ResponseFloor {
    pub(super) floor_p50_ns: u64,
    pub(super) floor_p99_ns: u64,
    /// Response p50 / floor p50.
    pub(super) p50: Option<f64>,
    /// Response p99 / floor p99.
    pub(super) p99: Option<f64>,
}

impl ResponseFloor {
    pub(super) fn new(
        response: &Percentiles,
        round_trip: &Percentiles,
        compute: &Percentiles,
    ) -> Self {
        let some = |p: &Percentiles, v: u64| (p.count > 0).then_some(v);
        let sum = |a: Option<u64>, b: Option<u64>| a.zip(b).map(|(a, b)| a + b);
        let f50 = sum(some(round_trip, round_trip.p50), some(compute, compute.p50));
        let f99 = sum(some(round_trip, round_trip.p99), some(compute, compute.p99));
        let r =
            |x: Option<u64>, f: Option<u64>| f.zip(x).and_then(|(f, x)| super::hist::ratio(x, f));
        Self {
            floor_p50_ns: f50.unwrap_or(0),
            floor_p99_ns: f99.unwrap_or(0),
            p50: r(some(response, response.p50), f50),
            p99: r(some(response, response.p99), f99),
        }
    }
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
    /// Ticks the plant ran at once, t_k already past (after a stall): not in the wake-up
    /// histogram, whose count + this = ticks (cyclictest's analogue: skipped_cycles).
    pub(super) overdue_ticks: u64,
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
    /// As in the totals.
    pub(super) overdue_ticks: u64,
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
    /// Response / (round trip of this wait kind + controller compute).
    pub(super) response_floor: ResponseFloor,
    /// Response / (round trip of this wait kind paced as the loop + controller compute).
    pub(super) response_floor_paced: Option<ResponseFloor>,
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
        "# Jitter benchmark: period {} us, {} x {} s, load {}\n\nMachine: {} ({}), kernel {}, {} CPUs. SCHED_FIFO plant {} on CPU {}, controller {} on CPU {}; cyclictest: one process per loop thread, same CPU and priority, `--laptop` with the PM QoS held by the bench as the loop holds it. Build {}.\n\nCounting: {}.\n\n",
        (r.period_s * 1e6).round(),
        r.rounds,
        r.duration_s,
        r.load,
        r.machine.cpu,
        r.machine.preemption_label(),
        r.machine.kernel,
        r.machine.cpus,
        r.priorities.plant,
        r.cpus.plant,
        r.priorities.controller,
        r.cpus.controller,
        r.build,
        r.counting,
    );
    s += "| PM QoS | wait | loop wake-up (ticks slept for) p50 / p99 [us] | cyclictest (plant CPU) p50 / p99 [us] | ratio p50 / p99 | response p50 / p99 [us] | misses loop / cyclictest | ratio | CPU plant / controller [%] | of it spinning [%] |\n|---|---|---|---|---|---|---|---|---|---|\n";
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
    s += "\nResponse against its floor, measured in this invocation: the iceoryx2 round trip of the variant's wait kind between two processes on the loop's CPUs and priorities, under the row's PM QoS and load, plus the controller's compute in the loop's own runs (quantile by quantile):\n\n| PM QoS | wait | response p50 / p99 [us] | round trip p50 / p99 [us] | compute p50 / p99 [us] | floor p50 / p99 [us] | ratio p50 / p99 |\n|---|---|---|---|---|---|---|\n";
    for c in &r.conditions {
        for (v, q) in c.loops.iter().zip(&c.ratios) {
            let l = &v.totals.latency_ns;
            let rt = &c.floors.of(v.wait).round_trip_ns;
            let f = &q.response_floor;
            let ns = |v: u64| {
                if v == 0 {
                    "–".to_string()
                } else {
                    format!("{:.1}", v as f64 / 1000.0)
                }
            };
            s += &format!(
                "| {}{} | {} | {} / {} | {} / {} | {} / {} | {} / {} | {} / {} |\n",
                c.cpu_dma_latency_us,
                if c.floors.qos_not_held {
                    " (not held)"
                } else {
                    ""
                },
                wait_name(v.wait),
                us(Some(&l.response), |p| p.p50),
                us(Some(&l.response), |p| p.p99),
                us(Some(rt), |p| p.p50),
                us(Some(rt), |p| p.p99),
                us(Some(&l.controller_compute), |p| p.p50),
                us(Some(&l.controller_compute), |p| p.p99),
                ns(f.floor_p50_ns),
                ns(f.floor_p99_ns),
                f2(f.p50),
                f2(f.p99),
            );
        }
    }
    let paced: Vec<_> = r
        .conditions
        .iter()
        .flat_map(|c| c.loops.iter().zip(&c.ratios).map(move |(v, q)| (c, v, q)))
        .filter_map(|(c, v, q)| q.response_floor_paced.as_ref().map(|f| (c, v, f)))
        .collect();
    if !paced.is_empty() {
        s += "\nEach strategy against the round trip of its kind paced as the loop (one exchange per period, each side waking from its sleep: the main side at the tick; the echo `rt.spin_lead` before it with spin, on its event all period with event), plus the controller's compute: what the loop's own code adds to a hand-over made the loop's way:\n\n| PM QoS | wait | response p50 / p99 [us] | paced round trip p50 / p99 [us] | floor p50 / p99 [us] | ratio p50 / p99 |\n|---|---|---|---|---|---|\n";
        for (c, v, f) in paced {
            let l = &v.totals.latency_ns;
            let rt = &c.floors.paced_of(v.wait).round_trip_ns;
            s += &format!(
                "| {} | {} | {} / {} | {} / {} | {:.1} / {:.1} | {} / {} |\n",
                c.cpu_dma_latency_us,
                wait_name(v.wait),
                us(Some(&l.response), |p| p.p50),
                us(Some(&l.response), |p| p.p99),
                us(Some(rt), |p| p.p50),
                us(Some(rt), |p| p.p99),
                f.floor_p50_ns as f64 / 1000.0,
                f.floor_p99_ns as f64 / 1000.0,
                f2(f.p50),
                f2(f.p99),
            );
        }
    }
    s += "\n| PM QoS | hand-over (two processes) | one-way p50 / p99 [us] | round trip p50 / p99 [us] | round trips |\n|---|---|---|---|---|\n";
    for c in &r.conditions {
        for (name, h) in [
            ("busy wait", &c.floors.busy),
            ("event", &c.floors.event),
            ("busy wait, paced as the loop", &c.floors.busy_paced),
            ("event, paced as the loop", &c.floors.event_paced),
        ] {
            // A kind none of the bench's wait strategies uses is not measured.
            if h.round_trip_ns.count == 0 {
                continue;
            }
            s += &format!(
                "| {} | {name} | {} / {} | {} / {} | {} |\n",
                c.cpu_dma_latency_us,
                us(Some(&h.one_way_ns), |p| p.p50),
                us(Some(&h.one_way_ns), |p| p.p99),
                us(Some(&h.round_trip_ns), |p| p.p50),
                us(Some(&h.round_trip_ns), |p| p.p99),
                h.round_trip_ns.count,
            );
        }
    }
    s += "\nPer round (misses; worst tick wake-up, i.e. the longest stall, in us; ticks run late without sleeping — the loop's overdue ticks after a stall, cyclictest's skipped cycles on the plant's CPU; hypervisor steal time during the run in 10 ms ticks; the plant's own overruns — periods its code was still running at the next tick, and the longest):\n\n| PM QoS | run | round | misses | worst wake-up [us] | ran late without sleeping | steal | plant overruns (longest us) |\n|---|---|---|---|---|---|---|---|\n";
    for c in &r.conditions {
        for v in &c.loops {
            for x in &v.per_round {
                s += &format!(
                    "| {} | loop, {} wait | {} | {} | {} | {} | {} | {} ({:.1}) |\n",
                    c.cpu_dma_latency_us,
                    wait_name(v.wait),
                    x.round,
                    x.deadline_misses,
                    us(Some(&x.wakeup_ns), |p| p.max),
                    x.overdue_ticks,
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
                    "| {} | cyclictest ({}) | {} | {} | {:.1} | {} | {} | – |\n",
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
                    x.threads.first().map_or(0, |t| t.skipped_cycles),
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

#[cfg(test)]
mod tests {
    use super::*;
    use fuzzyloop_services::summary::Overrun;

    fn p(p50_ns: u64, p99_ns: u64, max_ns: u64) -> Percentiles {
        Percentiles {
            count: 1000,
            min: 1000,
            mean: p50_ns as f64,
            p50: p50_ns,
            p90: p50_ns,
            p99: p99_ns,
            p99_9: p99_ns,
            p99_99: max_ns,
            max: max_ns,
            clamped: 0,
        }
    }

    fn loop_variant() -> LoopVariant {
        let w = p(12_340, 45_670, 1_234_000);
        LoopVariant {
            wait: WaitMode::Event,
            qos_not_held: false,
            totals: LoopTotals {
                ticks: 1000,
                deadline_misses: 3,
                comparable_misses: 3,
                miss_ratio: 0.003,
                safe_state_entries: 0,
                states_published: 1000,
                states_logged: 1000,
                states_lost: 0,
                overdue_ticks: 4,
                cpu_fraction: Sides {
                    plant: 0.125,
                    controller: 0.5,
                },
                spin_cpu_fraction: Sides::default(),
                latency_ns: LoopLatency {
                    wakeup: w,
                    response: p(30_000, 80_000, 900_000),
                    plant_compute: p(2_000, 3_000, 4_000),
                    period_interval: p(1_000_000, 1_010_000, 2_000_000),
                    controller_compute: p(5_000, 6_000, 7_000),
                    controller_timer_wakeup: Percentiles::default(),
                },
            },
            per_round: vec![RoundLoop {
                round: 1,
                ticks: 1000,
                deadline_misses: 3,
                steal_ticks: 7,
                plant_self_overrun: Overrun {
                    periods: 2,
                    max_ns: 1500,
                    max_at_period: 17,
                },
                overdue_ticks: 4,
                wakeup_ns: w,
                response_ns: p(30_000, 80_000, 900_000),
            }],
        }
    }

    fn report(cyclictest: CyclictestTotals, ratios: Vec<Ratios>) -> JitterReport {
        JitterReport {
            benchmark: "jitter",
            machine: Machine {
                kernel: "6.18.44".into(),
                kernel_version: "#1 SMP PREEMPT_DYNAMIC @0".into(),
                preemption: "PREEMPT_DYNAMIC",
                preempt_mode: None,
                cpu: "Test CPU".into(),
                cpus: 2,
                root: true,
            },
            build: "0.1.0-test".into(),
            period_s: 0.001,
            duration_s: 2.0,
            rounds: 1,
            load: "none".into(),
            priorities: Prios {
                plant: 80,
                controller: 79,
            },
            cpus: Cpus {
                plant: 1,
                controller: 0,
            },
            counting: COUNTING,
            conditions: vec![Condition {
                cpu_dma_latency_us: CpuDmaLatency::Us(0),
                loops: vec![loop_variant()],
                cyclictest,
                floors: Floors {
                    iterations_per_round: 2000,
                    busy: HandOver {
                        one_way_ns: p(1_500, 3_000, 9_000),
                        round_trip_ns: p(3_100, 6_000, 20_000),
                    },
                    event: HandOver {
                        one_way_ns: p(25_000, 40_000, 90_000),
                        round_trip_ns: p(45_000, 70_000, 150_000),
                    },
                    busy_paced: HandOver {
                        one_way_ns: Percentiles::default(),
                        round_trip_ns: Percentiles::default(),
                    },
                    event_paced: HandOver {
                        one_way_ns: Percentiles::default(),
                        round_trip_ns: Percentiles::default(),
                    },
                    qos_not_held: false,
                    warnings: Vec::new(),
                },
                ratios,
            }],
        }
    }

    fn unavailable() -> CyclictestTotals {
        CyclictestTotals::Unavailable {
            available: false,
            reason: "cyclictest not found: apt-get install rt-tests".into(),
        }
    }

    #[test]
    fn a_latency_shows_in_us_with_one_decimal_or_a_dash() {
        assert_eq!(us(Some(&p(12_345, 0, 0)), |p| p.p50), "12.3");
        assert_eq!(us(Some(&p(0, 0, 1_234_000)), |p| p.max), "1234.0");
        assert_eq!(us(Some(&Percentiles::default()), |p| p.p50), "–");
        assert_eq!(us(None, |p| p.p50), "–");
    }

    #[test]
    fn markdown_without_cyclictest_has_the_loops_figures_and_dashes() {
        let md = markdown(&report(unavailable(), Vec::new()));
        assert!(md.starts_with(
            "# Jitter benchmark: period 1000 us, 1 x 2 s, load none\n\nMachine: Test CPU (PREEMPT_DYNAMIC), kernel 6.18.44, 2 CPUs. SCHED_FIFO plant 80 on CPU 1, controller 79 on CPU 0;"
        ));
        assert!(md.contains("as the loop holds it. Build 0.1.0-test.\n\nCounting: "));
        assert!(md.contains(
            "\n| 0 us | event | 12.3 / 45.7 | – / – | – / – | 30.0 / 80.0 | 3 / – | – | 12.5 / 50.0 | 0.0 / 0.0 |\n"
        ));
        assert!(md.contains("\n| 0 us | loop, event wait | 1 | 3 | 1234.0 | 4 | 7 | 2 (1.5) |\n"));
        assert!(md.contains(
            "\n| QoS 0 us, event: loop tick wake-up | 12.3 | 12.3 | 45.7 | 45.7 | 1234.0 | 1234.0 |\n"
        ));
        // No spin: no controller timer wake-up row.
        assert!(!md.contains("controller timer wake-up"));
    }

    #[test]
    fn markdown_with_cyclictest_has_its_figures_and_the_ratios() {
        let t = || CtThread {
            role: "plant",
            cpu: 1,
            priority: 80,
            planned_cycles: 2000,
            cycles: 1999,
            over_period_wakeups: 1,
            skipped_cycles: 1,
            histogram_overflows: 0,
            wakeup_ns: p(6_170, 22_835, 300_000),
        };
        let ct = CyclictestTotals::Measured {
            threads: vec![t()],
            comparable_misses: 2,
            per_round: vec![RoundCt {
                round: 1,
                comparable_misses: 2,
                steal_ticks: 4,
                threads: vec![t()],
            }],
        };
        let ratios = vec![Ratios {
            wait: WaitMode::Event,
            wakeup_p50: Some(2.0),
            wakeup_p99: Some(2.0),
            wakeup_max: Some(4.113),
            misses: Some(1.5),
            response_floor: ResponseFloor {
                floor_p50_ns: 50_000,
                floor_p99_ns: 76_000,
                p50: Some(30.0 / 50.0),
                p99: Some(80.0 / 76.0),
            },
            response_floor_paced: None,
        }];
        let md = markdown(&report(ct, ratios));
        assert!(md.contains(
            "\n| 0 us | event | 12.3 / 45.7 | 6.2 / 22.8 | 2.00 / 2.00 | 30.0 / 80.0 | 3 / 2 | 1.50 | 12.5 / 50.0 | 0.0 / 0.0 |\n"
        ));
        assert!(md.contains(
            "\n| 0 us | cyclictest (plant: 1 over + 1 skipped) | 1 | 2 | 300.0 | 1 | 4 | – |\n"
        ));
        // The response against its floor: event round trip + controller compute.
        assert!(
            md.contains("\n| 0 us | event | 30.0 / 80.0 | 45.0 / 70.0 | 5.0 / 6.0 | 50.0 / 76.0 | 0.60 / 1.05 |\n"),
            "{md}"
        );
        assert!(md.contains("\n| 0 us | busy wait | 1.5 / 3.0 | 3.1 / 6.0 | 1000 |\n"));
        assert!(md.contains(
            "\n| QoS 0 us: cyclictest wake-up, plant CPU 1 prio 80 | 6.2 | 6.2 | 22.8 | 22.8 | 300.0 | 300.0 |\n"
        ));
    }

    #[test]
    fn the_floor_is_the_round_trip_plus_the_compute_quantile_by_quantile() {
        let f = ResponseFloor::new(
            &p(94_000, 148_000, 400_000),
            &p(45_000, 70_000, 150_000),
            &p(2_000, 4_000, 9_000),
        );
        assert_eq!((f.floor_p50_ns, f.floor_p99_ns), (47_000, 74_000));
        assert_eq!(f.p50, Some(2.0));
        assert_eq!(f.p99, Some(2.0));
        // No floor measured (or no response): no ratio, not a division by zero.
        let none = ResponseFloor::new(
            &p(94_000, 148_000, 400_000),
            &Percentiles::default(),
            &p(2_000, 4_000, 9_000),
        );
        assert_eq!((none.floor_p50_ns, none.p50, none.p99), (0, None, None));
        let no_response = ResponseFloor::new(
            &Percentiles::default(),
            &p(45_000, 70_000, 150_000),
            &p(2_000, 4_000, 9_000),
        );
        assert_eq!((no_response.p50, no_response.p99), (None, None));
    }

    #[test]
    fn json_names_every_figure_and_marks_a_missing_cyclictest() {
        let v = serde_json::to_value(report(unavailable(), Vec::new())).unwrap();
        assert_eq!(v["benchmark"], "jitter");
        assert_eq!(v["machine"]["preemption"], "PREEMPT_DYNAMIC");
        assert_eq!(v["machine"]["preempt_mode"], serde_json::Value::Null);
        assert_eq!(v["machine"]["root"], true);
        assert_eq!(v["build"], "0.1.0-test");
        assert_eq!(v["priorities"]["controller"], 79);
        let c = &v["conditions"][0];
        assert_eq!(c["cpu_dma_latency_us"], 0);
        // Untagged: only the fields of the variant.
        assert_eq!(
            c["cyclictest"],
            serde_json::json!({"available": false, "reason": "cyclictest not found: apt-get install rt-tests"})
        );
        let l = &c["loops"][0];
        assert_eq!(l["wait"], "event");
        assert_eq!(l["totals"]["comparable_misses"], 3);
        assert_eq!(l["totals"]["latency_ns"]["wakeup"]["p99"], 45_670);
        assert_eq!(l["per_round"][0]["plant_self_overrun"]["max_ns"], 1500);
        assert_eq!(l["per_round"][0]["steal_ticks"], 7);
        assert_eq!(l["totals"]["overdue_ticks"], 4);
        assert_eq!(l["per_round"][0]["overdue_ticks"], 4);
    }
}
